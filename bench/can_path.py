"""Cost of the 1 kHz frame path, piece by piece, on this machine (no bus: the CPU work only).

    python bench/can_path.py [--repeat 7] [--json out.json]

Each figure is the median over ``--repeat`` runs of the per-call mean: cantools decode and
encode of one 8-byte frame, the E2E profile 2 CRC, the receiver's whole check of one input frame
(length, CRC, range, counter, values), and one estimator tick (4 observers, fused speed, both
1 ms estimate frames encoded) with the float and the fixed-point observer.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from collections.abc import Callable

import can

from tireobs_can import e2e
from tireobs_can.config import Config
from tireobs_can.network import Network
from tireobs_can.service import EstimatorService

W = ("FL", "FR", "RL", "RR")


def per_call(fn: Callable[[], object], n: int, repeat: int) -> float:
    runs = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        runs.append((time.perf_counter() - t0) / n)
    return statistics.median(runs)


class NullBus(can.BusABC):
    """A bus that accepts every frame and receives none: the tick without I/O."""

    def __init__(self) -> None:
        super().__init__(channel="null")

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        pass

    def _recv_internal(self, timeout: float | None):
        return None, False


def _tick_costs(net: Network, fixed: bool, repeat: int) -> tuple[float, float]:
    """(receive and check one WheelSpeeds frame, one whole tick including that receive)."""
    ws = net["WheelSpeeds"]
    svc = EstimatorService(Config(fixed_point=fixed), NullBus(), net)
    inp = svc.inputs
    frames = [ws.encode({f"WheelSpeed_{w}": 88.8 for w in W}, counter=c) for c in range(16)]
    inp.receive(net["BrakePressures"].frame_id,
                net["BrakePressures"].encode({f"BrakePressure_{w}": 10.0 for w in W}), 0.0)
    inp.receive(net["DriveTorque"].frame_id,
                net["DriveTorque"].encode({f"DriveTorque_{w}": 0.0 for w in W}), 0.0)
    state = {"k": 0, "t": 0.0}

    def receive() -> None:
        state["k"] += 1
        state["t"] += 1e-3
        inp.receive(ws.frame_id, frames[state["k"] & 15], state["t"])

    def tick() -> None:
        receive()
        svc.tick(state["t"], 1e-3)

    rx = per_call(receive, 20000, repeat)
    whole = per_call(tick, 3000, repeat)
    svc.bus.shutdown()
    return rx, whole


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--json", help="write the figures (seconds) to this file")
    args = ap.parse_args()
    net = Network()
    ws = net["WheelSpeeds"]
    values = {f"WheelSpeed_{w}": 88.8 for w in W}
    frame = ws.encode(values)
    raw = {**values, "WheelSpeeds_Crc": 0, "WheelSpeeds_Counter": 3}
    msg = ws.message
    fig: dict[str, float] = {}
    n = 20000
    fig["cantools decode (frame)"] = per_call(lambda: msg.decode(bytes(frame)), n, args.repeat)
    fig["cantools encode (frame)"] = per_call(
        lambda: msg.encode(raw, strict=False), n, args.repeat)
    fig["E2E profile 2 CRC (frame)"] = per_call(
        lambda: e2e.crc(frame, ws.data_ids), n, args.repeat)
    fig["codec encode + E2E (frame)"] = per_call(lambda: ws.encode(values), n, args.repeat)

    fig["receive + check (input frame)"] = _tick_costs(net, False, args.repeat)[0]
    for fixed in (False, True):
        label = "fixed" if fixed else "float"
        fig[f"tick, {label} observers (rx frame + 4 wheels + 2 tx frames)"] = _tick_costs(
            net, fixed, args.repeat)[1]
    print("| step | us |\n|---|---|")
    for k, v in fig.items():
        print(f"| {k} | {v * 1e6:.1f} |")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(fig, fh, indent=1)


if __name__ == "__main__":
    main()
