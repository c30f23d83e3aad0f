"""The C tick (daemon/_tick.c) against the Python tick (EstimatorService.tick): the same frames
bit for bit, and the same counts, on plant runs with every kind of bus fault, ticks missed,
outages and frames no check lets through; then on a real socket, frames in and out."""

from __future__ import annotations

import math
import os
import socket
import time
from types import SimpleNamespace

import can
import numpy as np
import pytest
from capture_bus import CaptureBus

from firmware_sim.bus_node import PlantNode
from firmware_sim.faults import FaultInjector, FaultKind, FaultSpec
from firmware_sim.scenario import load_scenario
from tireobs_can.config import Config, ServiceConfig
from tireobs_can.daemon import ctick
from tireobs_can.daemon.service import EstimatorService
from tireobs_can.errors import FrameError, Reject
from tireobs_can.protocol import e2e
from tireobs_can.protocol.network import Network
from tireobs_can.runtime.timing import Histogram, Pacer
from tireobs_can.tools.bench.buses import UnixSocketBus

pytestmark = pytest.mark.skipif(ctick._LIB is None, reason=ctick.WHY_NOT)
NET = Network()
INPUTS = ("WheelSpeeds", "BrakePressures", "DriveTorque", "VehicleAccel")


def _frames(name: str, seed: int, periods: dict[str, float] | None = None
            ) -> list[tuple[float, int, bytes, int]]:
    """A plant run's input frames with faults of every kind, and some the checks must
    reject that the plant never sends (out of range with a right CRC, unknown IDs, remote
    frames): (stamp, ID, data, flags)."""
    faults = FaultInjector([FaultSpec(k, 0.01, INPUTS) for k in FaultKind
                            if k is not FaultKind.OUTAGE]
                           + [FaultSpec(FaultKind.OUTAGE, 0.0005, ("WheelSpeeds",))], seed=seed)
    node = PlantNode(CaptureBus(), load_scenario(name), faults=faults, periods=periods)
    rng = np.random.default_rng(seed)
    out = []
    for msg in node.record_offline():
        data, flags, fid = bytearray(msg.data), 0, msg.arbitration_id
        u = rng.random()
        if u < 0.003 and fid == NET["WheelSpeeds"].frame_id and len(data) == 8:
            word = int.from_bytes(data, "little")  # WheelSpeed_FL (bits 12-24) 506 rad/s:
            word = (word & ~(0x1FFF << 12)) | (8100 << 12)  # out of range, not the invalid
            data[:] = word.to_bytes(8, "little")
            e2e.protect(data, data[1] & 0x0F, NET["WheelSpeeds"].data_ids)
        elif u < 0.005:
            fid = 0x3FF  # no input's
        elif u < 0.006:
            flags = ctick.FLAGS["remote"]
        out.append((float(msg.timestamp), fid, bytes(data), flags))
    return out


def _ticks(frames: list[tuple[float, int, bytes, int]], seed: int):
    """1 kHz ticks over the frames, with missed deadlines: (now, dt, slot, misses, the frames
    read at the tick: each before the first tick at or after its stamp, at most 64)."""
    rng = np.random.default_rng(seed)
    t0, k, now, last, ticks, missed = frames[0][0], 0, 0.0, 0.0, 0, 0
    while now < frames[-1][0] - t0 + 0.05:
        skip = int(rng.choice([0] * 30 + [1, 3]))  # deadlines missed before this tick
        missed += skip
        now += 1e-3 * (1 + skip)
        batch = []
        while k < len(frames) and frames[k][0] - t0 <= now and len(batch) < 64:
            batch.append(frames[k])
            k += 1
        yield now, now - last, ticks + missed, missed, batch
        ticks += 1
        last = now


def _service() -> EstimatorService:
    """A service on a network of its own (a codec's transmit counter is the codec's)."""
    return EstimatorService(Config(service=ServiceConfig(interface="virtual")), CaptureBus(),
                            Network())


def _run_both(frames: list[tuple[float, int, bytes, int]], seed: int
              ) -> tuple[list[tuple[int, bytes]], list[tuple[int, bytes]], EstimatorService,
                         EstimatorService]:
    """The Python tick (frames through on_frame) and the C tick over the same ticks: the
    frames each sent (the diag pages aside: Python's in both), and the two services."""
    py, c = _service(), _service()
    assert py.ctick is None and ctick.why_not(c) == ""
    c.ctick = ct = ctick.CTick(c, "record")
    pacer = SimpleNamespace(ticks=0, missed=0, lateness=Histogram())
    py.pacer = c.pacer = pacer  # type: ignore[assignment]
    diag = NET["EstimatorDiag"].frame_id
    sent_c: list[tuple[int, bytes]] = []
    for now, dt, slot, missed, batch in _ticks(frames, seed):
        pacer.ticks, pacer.missed = slot - missed, missed
        for stamp, fid, data, flags in batch:
            py.on_frame(can.Message(timestamp=stamp, arbitration_id=fid, data=data,
                                    is_remote_frame=bool(flags & ctick.FLAGS["remote"]),
                                    is_extended_id=False), now)
        before = len(py.bus.sent)
        py.tick(now, dt)
        sent_c += ct.run_frames(now, dt, slot, missed,
                                [(fid, data, stamp, flags) for stamp, fid, data, flags in batch])
        assert bool(ct.s.diag_due) == any(f[0] == diag for f in py.bus.sent[before:])
    ct.sync()
    return [f for f in py.bus.sent if f[0] != diag], sent_c, py, c


@pytest.mark.parametrize(("name", "seed", "periods"), [
    ("mu_jump", 1, None), ("abs_cycling", 2, None), ("wet_lock", 3, None),
    ("wet_abs", 4, {"WheelSpeeds": 0.01, "BrakePressures": 0.01}),
    ("abs_cycling", 5, {"WheelSpeeds": 0.02, "BrakePressures": 0.02})])
def test_the_c_tick_sends_the_python_tick_s_frames(name, seed, periods):
    want, got, py, c = _run_both(_frames(name, seed, periods), seed)
    assert len(want) > 2000
    assert got == want, next(i for i, (a, b) in enumerate(zip(got, want)) if a != b)
    # every check had frames to reject, and both ticks counted alike
    assert all(py.inputs.rejected[r] > 0 for r in Reject), py.inputs.rejected
    assert c.inputs.rejected == py.inputs.rejected and py.inputs.lost > 0
    assert c.inputs.accepted == py.inputs.accepted and c.inputs.lost == py.inputs.lost
    assert c.inputs.superseded == py.inputs.superseded
    assert c.health == py.health
    assert {k: n for k, n in c.sent.items() if k != "EstimatorDiag"} == \
        {k: n for k, n in py.sent.items() if k != "EstimatorDiag"}
    # the road's grip went out from both, known on some of the ABS's (friction.c in both)
    grip = [d for f, d in want if f == NET["GripFront"].frame_id]
    assert grip and (name != "abs_cycling"
                     or any(NET["GripFront"].decode(d)["MuState_FL"] > 0 for d in grip))
    # the calibration, fed from the C tick's records, learnt what the Python tick's did
    assert c.calibration is not None and py.calibration is not None
    assert c.calibration.calibration == py.calibration.calibration


@pytest.mark.parametrize("name", ["WheelSpeeds", "BrakePressures", "DriveTorque",
                                  "VehicleAccel"])
def test_the_c_codec_decodes_random_frames_as_the_python_codec(name):
    """Random frames, half of them with a right CRC, some too short or long: the same reason
    for each rejected one, the same values (bit for bit, NaN for NaN) for each taken one."""
    py, c = NET[name], ctick.Codec(NET[name])
    rng = np.random.default_rng(11)
    taken = 0
    for _ in range(5000):
        frame = bytearray(rng.integers(0, 256, int(rng.choice([8, 8, 8, 7, 2])), dtype=np.uint8))
        if rng.random() < 0.5 and len(frame) >= 2:
            e2e.protect(frame, frame[1] & 0x0F, py.data_ids)
        try:
            want: dict[str, float] | Reject = py.decode(frame)
        except FrameError as err:
            want = err.reason
        got = c.decode(bytes(frame))
        if isinstance(want, Reject):
            assert got == want, frame.hex()
            continue
        taken += 1
        assert isinstance(got, dict) and set(got) == set(want)
        for k, x in want.items():
            assert np.float64(x).view(np.int64) == np.float64(got[k]).view(np.int64), k
    assert taken > 100


@pytest.mark.parametrize("name", ["TireForces", "VehicleSpeedEst", "EstimatorStatus", "RoadGrip",
                                  "GripFront", "GripRear"])
def test_the_c_codec_encodes_random_values_as_the_python_codec(name):
    """Random values inside, at and beyond each signal's range, NaN (the invalid value) where
    the signal has one, halves of a step (the rounding): the same frames."""
    py, c = Network()[name], ctick.Codec(NET[name])
    rng = np.random.default_rng(12)
    for k in range(5000):
        values: dict[str, float | None] = {}
        for sig in c.names:
            spec = py.specs[sig]
            span = spec.maximum - spec.minimum
            x = float(rng.uniform(spec.minimum - 0.1 * span, spec.maximum + 0.1 * span))
            u = rng.random()
            if u < 0.2:  # a half step: round half to even, as Python's round
                x = spec.offset + spec.scale * (np.floor((x - spec.offset) / spec.scale) + 0.5)
            elif u < 0.3 and spec.invalid is not None:
                x = math.nan
            elif u < 0.35:
                x = spec.maximum if rng.random() < 0.5 else spec.minimum
            values[sig] = x
        counter = k & 0x0F
        assert c.encode(values, counter) == bytes(py.encode(values, counter=counter)), values


def test_the_c_tick_reads_and_writes_a_socket(tmp_path):
    """Frames through AF_UNIX sequenced-packet sockets (the bench's link, as a SocketCAN raw
    socket: one datagram a frame): read with recvmmsg, the estimates sent with sendmmsg."""
    here, peer = str(tmp_path / "est"), str(tmp_path / "plant")
    plant_rx = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    plant_rx.bind(peer)
    plant_rx.listen(1)
    bus = UnixSocketBus(here, peer)
    svc = EstimatorService(Config(service=ServiceConfig(interface="virtual")), bus, Network())
    assert svc.ctick is not None and svc.tick_name().startswith("C tick")
    svc.pacer = Pacer(1e-3)
    tx = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    tx.connect(here)
    got: list[int] = []
    conn = None

    def tick() -> None:
        nonlocal conn
        svc._c_ticks(1)  # paced in C on the Pacer's grid
        if conn is None:
            conn = plant_rx.accept()[0]
            conn.setblocking(False)
        while True:  # what the estimator sent, as the plant reads it
            try:
                stamp, fid, dlc, _data = UnixSocketBus.FRAME.unpack(conn.recv(64))
            except BlockingIOError:
                break
            assert abs(stamp - time.time()) < 60.0 and dlc == 8
            got.append(fid)

    frames = _frames("paper_braking", 9)[:600]
    for i, (stamp, fid, data, _flags) in enumerate(frames):
        tx.send(UnixSocketBus.FRAME.pack(stamp, fid, len(data), data.ljust(8, b"\0")))
        if i % 4 == 3:
            tick()
    svc.ctick.sync()
    assert sum(svc.inputs.accepted.values()) + svc.inputs.rejected_total == 600
    ref = _service()  # the Python tick over the same frames at the same ticks
    ref.pacer = SimpleNamespace(ticks=0, missed=0, lateness=Histogram())  # type: ignore
    for k in range(150):
        now = 1.0 + 1e-3 * k
        for stamp, fid, data, _flags in frames[4 * k:4 * k + 4]:  # (the record has none)
            ref.on_frame(can.Message(timestamp=stamp, arbitration_id=fid, data=data,
                                     is_extended_id=False), now)
        ref.tick(now, 1e-3)
        ref.pacer.ticks += 1  # type: ignore[union-attr]
    assert svc.inputs.rejected == ref.inputs.rejected and svc.inputs.rejected_total > 0
    assert svc.inputs.accepted == ref.inputs.accepted
    ticks = svc.pacer.ticks
    assert ticks == 150 and svc.pacer.lateness.count == 150
    assert got.count(NET["TireForces"].frame_id) == ticks == svc.sent["TireForces"]
    assert got.count(NET["VehicleSpeedEst"].frame_id) == ticks
    assert got.count(NET["EstimatorDiag"].frame_id) == svc.sent["EstimatorDiag"] > 0
    assert svc.tx_errors == 0 and math.isfinite(svc.ctick.s.est.v)
    tx.close()
    tick()  # the sender's end: the bus waits for the next one
    assert bus.rx is None
    assert conn is not None
    for sock in (conn, plant_rx):
        sock.close()
    bus.shutdown()
    os.unlink(peer)
