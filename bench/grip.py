"""The road's grip on every shipped scenario at production input rates (docs/accuracy.md).

    PYTHONPATH=. python3 bench/grip.py [--periods 1,10,20] [--jitter 0.2]

Each scenario replayed as the daemon sees the bus (tireobs_can.tools.bench.rates), default
configuration; the replay's mu columns scored against the plant's peak friction under each wheel
(tireobs_can.tools.bench.grip): the share of the wheel samples UNKNOWN / ESTIMATED / MEASURED,
mu_max's largest error where MEASURED, the truth inside the interval where ESTIMATED, the
braking or traction samples known within an interval no wider than 0.3, the surface class's
misclassification, and the longest time from a road change (once the wheel is excited on the
new road) to an estimate that holds the new peak.
"""

from __future__ import annotations

import argparse
import math

from firmware_sim.scenario import load_scenario, shipped_scenarios
from firmware_sim.simulate import run
from tireobs_can.offline.estimation import estimate_columns
from tireobs_can.tools.bench.grip import grip_score
from tireobs_can.tools.bench.rates import as_on_the_bus


def _pct(x: float) -> str:
    return "-" if math.isnan(x) else f"{100 * x:.0f} %"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--periods", default="1,10,20", help="input periods, ms")
    ap.add_argument("--jitter", type=float, default=0.2, help="timing jitter, of the period")
    args = ap.parse_args()
    print("| scenario | inputs | UNKNOWN / ESTIMATED / MEASURED | MEASURED: max error | "
          "ESTIMATED: truth inside | excited: interval <= 0.3 | class wrong (of classified) "
          "| road change: to a right estimate |")
    print("|---|---|---|---:|---:|---:|---:|---:|")
    worst_err, worst_inside, wrong, classified = 0.0, 1.0, 0.0, 0
    for path in shipped_scenarios():
        sc = load_scenario(path)
        cols = run(sc)
        for p in (float(x) for x in args.periods.split(",")):
            est = estimate_columns(as_on_the_bus(cols, p * 1e-3, args.jitter), None,
                                   sc.brake_gain)
            g = grip_score(est, cols, sc.vehicle.normal_load)
            if not math.isnan(g.measured_err):
                worst_err = max(worst_err, g.measured_err)
            if not math.isnan(g.inside):
                worst_inside = min(worst_inside, g.inside)
            if g.classified:
                wrong += g.misclassified * g.classified
                classified += g.classified
            err = "-" if math.isnan(g.measured_err) else f"{g.measured_err:.3f}"
            delay = "-" if not g.jumps else ("never" if math.isinf(g.jump_delay)
                                            else f"{g.jump_delay:.2f} s")
            cls = "-" if not g.classified else \
                f"{100 * g.misclassified:.1f} % (of {100 * g.classified / g.samples:.0f} %)"
            print(f"| {sc.name} | {p:g} ms | {_pct(g.unknown)} / {_pct(g.estimated)} / "
                  f"{_pct(g.measured)} | {err} | {_pct(g.inside)} | {_pct(g.narrow)} | {cls} "
                  f"| {delay} |")
    mis = wrong / classified if classified else math.nan
    print(f"\nworst MEASURED error {worst_err:.3f} (target <= 0.05); worst ESTIMATED coverage "
          f"{100 * worst_inside:.0f} % (target >= 95 %); surface misclassified on "
          f"{100 * mis:.1f} % of {classified} classified samples (target <= 5 %)")


if __name__ == "__main__":
    main()
