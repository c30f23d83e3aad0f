"""The pieces of a tick, each against the naive path: the observer step, the frame codec, a
whole tick without I/O (warm loops: a lower bound of the live cost)."""

from __future__ import annotations

from functools import partial
from typing import Any, cast

from cantools.autosar import compute_profile2_crc

from tireobs_can.config import Config, ServiceConfig
from tireobs_can.core import kernel
from tireobs_can.core.estimator import make_estimator
from tireobs_can.daemon import ctick
from tireobs_can.daemon.service import EstimatorService
from tireobs_can.protocol.inputs import Inputs
from tireobs_can.protocol.network import Network, wheel_signals
from tireobs_can.tools.bench.buses import NullBus
from tireobs_can.tools.bench.measure import per_call


def observer_steps(repeat: int) -> dict[str, float]:
    """One 4-wheel step (observers + fused speed), us: the float reference and the kernel."""
    ws, bp, dq = [95.0, 95.2, 94.9, 95.1], [8.0] * 4, [0.0] * 4
    out = {}
    for name, make, n in (
            ("python float reference", lambda: make_estimator(backend="python"), 2000),
            ("compiled kernel", lambda: make_estimator(backend="c"), 20000)):
        if name.startswith("compiled") and not kernel.available():
            continue
        veh = make()
        for _ in range(50):  # rolling, settled
            veh.step(0.001, ws, bp, dq)
        out[name] = per_call(partial(veh.step, 0.001, ws, bp, dq), n, repeat) * 1e6
    return out


def naive_crc(data: bytes | bytearray, data_ids: tuple[int, ...]) -> int:
    return compute_profile2_crc(bytes(data), data_ids[data[1] & 0xF]) or 0


def codec_costs(net: Network, repeat: int) -> dict[str, Any]:
    """Decode and encode of one WheelSpeeds frame, us: cantools' own path (decode_message /
    encode_message and its profile 2 helper) against the project's codec; values checked equal."""
    db, ws = net.db, net["WheelSpeeds"]
    values = {s: 88.8 + i for i, s in enumerate(wheel_signals("WheelSpeeds"))}
    frame = bytes(ws.encode(values, counter=5))
    naive = cast("dict[str, float]", db.decode_message(ws.frame_id, frame, decode_choices=False))
    ours = ws.decode(frame)
    if any(abs(naive[k] - ours[k]) > 1e-9 for k in values):
        raise AssertionError(f"codec paths disagree: {naive} != {ours}")
    raw = {**values, "WheelSpeeds_Crc": 0, "WheelSpeeds_Counter": 5}
    naive_frame = bytearray(db.encode_message(ws.frame_id, raw))
    naive_frame[0] = naive_crc(naive_frame, ws.data_ids)
    if bytes(naive_frame) != frame:
        raise AssertionError("encoders disagree")

    def naive_decode() -> object:
        if frame[0] != naive_crc(frame, ws.data_ids):
            raise ValueError
        return db.decode_message(ws.frame_id, frame, decode_choices=False)

    def naive_encode() -> object:
        data = bytearray(db.encode_message(ws.frame_id, raw))
        data[0] = naive_crc(data, ws.data_ids)
        return data

    n = 20000
    return {
        "cantools decode_message": per_call(
            lambda: db.decode_message(ws.frame_id, frame, decode_choices=False), n, repeat) * 1e6,
        "naive decode (decode_message + cantools E2E)": per_call(naive_decode, n, repeat) * 1e6,
        "project decode (length, CRC, range, invalid)": per_call(
            lambda: ws.decode(frame), n, repeat) * 1e6,
        "cantools encode_message": per_call(
            lambda: db.encode_message(ws.frame_id, raw), n, repeat) * 1e6,
        "naive encode (encode_message + cantools E2E)": per_call(naive_encode, n, repeat) * 1e6,
        "project encode (clamp, invalid, counter, CRC)": per_call(
            lambda: ws.encode(values), n, repeat) * 1e6,
        "checked equal": True,
    }


def tick_costs(net: Network, repeat: int) -> dict[str, float]:
    """One whole tick, us, in a tight loop (warm caches: a lower bound of the live cost): one
    WheelSpeeds frame received and checked, four wheels, the accelerometer's aid (its frame
    every 10 ticks, as the plant sends it), both 1 ms estimate frames encoded."""
    ws, acc, out = net["WheelSpeeds"], net["VehicleAccel"], {}
    frames = [ws.encode(dict.fromkeys(wheel_signals("WheelSpeeds"), 88.8), counter=c)
              for c in range(16)]
    readings = [acc.encode({"LongAccel": -0.5}, counter=c) for c in range(16)]
    for compiled in (False, True):
        if compiled and not kernel.available():
            continue
        cfg = Config(service=ServiceConfig(compiled_kernel=compiled))
        svc = EstimatorService(cfg, NullBus(), net)
        inp = svc.inputs
        for name in ("BrakePressures", "DriveTorque"):
            codec = net[name]
            inp.receive(codec.frame_id, codec.encode(
                dict.fromkeys(wheel_signals(name), 5.0)), 0.0)
        state = {"k": 0, "t": 0.0}

        def tick(svc: EstimatorService = svc, inp: Inputs = inp,
                 state: dict[str, Any] = state) -> None:
            k = state["k"] = state["k"] + 1
            state["t"] += 1e-3
            inp.receive(ws.frame_id, frames[k & 15], state["t"])
            if k % 10 == 0:
                inp.receive(acc.frame_id, readings[(k // 10) & 15], state["t"])
            svc.tick(state["t"], 1e-3)
        out["compiled kernel" if compiled else "python float reference"] = (
            per_call(tick, 3000, repeat) * 1e6)
        svc.bus.shutdown()
    if ctick.why_not(svc) == "":  # the C tick: one call, frames in and out through memory
        host = EstimatorService(Config(), NullBus(), net)
        c_tick = ctick.CTick(host, "record")
        for name in ("BrakePressures", "DriveTorque"):
            codec = net[name]
            c_tick.run_frames(0.0, 1e-3, 0, 0, [(codec.frame_id, codec.encode(
                dict.fromkeys(wheel_signals(name), 5.0)), None, 0)])
        clock = {"k": 0}

        def c_step(ct: ctick.CTick = c_tick, clock: dict[str, int] = clock) -> None:
            k = clock["k"] = clock["k"] + 1
            batch = [(ws.frame_id, frames[k & 15], None, 0)]
            if k % 10 == 0:
                batch.append((acc.frame_id, readings[(k // 10) & 15], None, 0))
            ct.run_frames(1e-3 * k, 1e-3, k, 0, batch)
        out["C tick (with its Python wrapper)"] = per_call(c_step, 3000, repeat) * 1e6
        host.bus.shutdown()
    return out
