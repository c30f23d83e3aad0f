"""Fault-injection run: the plant's faults against the estimator over a bus, and what it did.

    python bench/reliability.py [--scenario paper_braking] [--seed 3]

The plant emulator and the estimator run together on the in-process virtual bus in real time
(the demo's set-up) with every fault kind switched on for WheelSpeeds and BrakePressures. The
table compares what was injected with what the estimator rejected (by reason) and lost, counts
the estimate frames it sent invalid, and times its recovery after each outage (100 frames not
sent): from the first frame back on the bus to the first TireForces frame valid again. The run
fails (exit 1) if any count disagrees, if a frame sent valid was lost, or if a recovery takes
longer than 20 ms.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

from firmware_sim.faults import FaultInjector, FaultKind, parse_fault
from firmware_sim.scenario import load_scenario
from tireobs_can.config import Config, ServiceConfig
from tireobs_can.tools.demo import run_demo

RATES = {"drop": 0.01, "delay": 0.01, "duplicate": 0.01, "crc": 0.01, "counter": 0.01,
         "dlc": 0.01, "burst": 0.005, "outage": 0.0007}
EXPECT = {  # kind -> (reject reason or None, frames lost per fault)
    "drop": (None, 1), "delay": ("COUNTER", 1), "duplicate": ("COUNTER", 0), "crc": ("CRC", 1),
    "counter": ("COUNTER", 1), "dlc": ("LENGTH", 1), "burst": (None, 0), "outage": (None, 0)}
MAX_RECOVERY = 0.020  # s


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="paper_braking")  # a stop VALID holds through
    ap.add_argument("--seed", type=int, default=3)
    args = ap.parse_args()
    inj = FaultInjector([parse_fault(f"{k}:{r}") for k, r in RATES.items()], seed=args.seed)
    cfg = Config(service=ServiceConfig(interface="virtual", rt_priority=0, lock_memory=False))
    with tempfile.TemporaryDirectory() as tmp:
        res = run_demo(load_scenario(args.scenario), cfg, Path(tmp) / "bus.log", live=None,
                       faults=inj)
    got = {k.value: 0 for k in FaultKind}
    for counts in inj.injected.values():
        for k, n in counts.items():
            got[k] += n
    s = res.stats
    expect_rej = {r: 0 for r in s.rejected}
    expect_lost = 0
    for kind, n in got.items():
        reason, lost = EXPECT[kind]
        if reason:
            expect_rej[reason] += n
        expect_lost += lost * n
    forces = res.frames["TireForces"]
    t, f = forces["t_bus"], np.stack([forces[f"TireForce_{w}"] for w in ("FL", "FR", "RL",
                                                                         "RR")], axis=1)
    valid = np.all(np.isfinite(f), axis=1)
    settled = t > t[0] + 0.5
    recoveries = []
    ws = res.frames["WheelSpeeds"]["t_bus"]
    bp = res.frames["BrakePressures"]["t_bus"]
    for t0, name, kind in inj.events:
        if kind != "outage":
            continue
        arrivals = ws if name == "WheelSpeeds" else bp
        back = arrivals[arrivals > t0 + 0.05]
        if not back.size:
            continue
        ok = t[(t >= back[0]) & valid]
        recoveries.append(float(ok[0] - back[0]) if ok.size else float("inf"))
    print(f"{args.scenario}, {s.ticks} ticks, {sum(res.plant_sent.values())} plant frames, "
          f"seed {args.seed}\n")
    print("| fault | injected | rejected as | frames lost |\n|---|---:|---|---:|")
    for kind, n in got.items():
        reason, lost = EXPECT[kind]
        print(f"| {kind} | {n} | {(reason or '-').lower()} | {lost * n} |")
    print("\n| figure | value | bound |\n|---|---:|---|")
    rows = [
        *[(f"rejected: {r.lower()}", s.rejected[r], f"= {expect_rej[r]}") for r in s.rejected],
        ("input frames lost (counter gaps)", s.lost, f"= {expect_lost}"),
        ("valid frames lost", s.lost - expect_lost, "= 0"),
        ("estimate frames sent invalid (after 0.5 s)", int(np.sum(~valid[settled])), "-"),
        ("outages", len(recoveries), "-"),
        ("recovery after an outage, max (ms)",
         f"{1e3 * max(recoveries):.1f}" if recoveries else "-", f"<= {1e3 * MAX_RECOVERY:.0f}"),
        ("F RMSE of the valid frames (N)", f"{res.accuracy.f_rmse:.1f}", "-"),
        ("deadline misses", s.missed, "-"),
    ]
    for name, value, bound in rows:
        print(f"| {name} | {value} | {bound} |")
    failures = [r for r in s.rejected if s.rejected[r] != expect_rej[r]]
    if s.lost != expect_lost:
        failures.append("lost")
    if recoveries and max(recoveries) > MAX_RECOVERY:
        failures.append("recovery")
    if not recoveries:
        failures.append("no outage was injected: raise its rate or change the seed")
    if failures:
        print(f"\nFAILED: {', '.join(failures)}")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
