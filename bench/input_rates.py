"""Accuracy and honesty of VALID when the inputs come at production rates (1-50 ms).

    PYTHONPATH=. python3 bench/input_rates.py [--periods 1,10,20,50] [--jitter 0.2]
        [--tick-misses 0.3] [--backend python]

Every shipped scenario, default configuration, replayed the way the daemon sees a production
bus (tireobs_can.tools.bench.rates): wheel speeds, brake pressures and drive torques each every
``period`` ms with +-20 % timing jitter and the DBC's quantisation; the estimator still ticks at
1 kHz, predicting between wheel-speed frames and holding the other inputs. Columns per period:
F and v RMSE after 0.5 s (every sample), the F RMSE over the VALID samples (what a controller
acting on VALID sees), the share of wheel samples flagged VALID, and the false-valid share:
VALID samples whose force is off by more than 10 % of the wheel load or whose fused speed is off
by more than 1 m/s (the worst defect this product can have).

``--tick-misses P``: the daemon's loop itself misses deadlines (a loaded machine): a share P of
its ticks come 1-9 periods late, each taking the latest frames received since the last one.
"""

from __future__ import annotations

import argparse

import numpy as np

from firmware_sim.scenario import load_scenario, shipped_scenarios
from firmware_sim.simulate import run
from tireobs_can.offline.estimation import estimate_columns
from tireobs_can.offline.scoring import score
from tireobs_can.tools.bench.rates import as_on_the_bus, at_ticks, honesty, missed_ticks


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--periods", default="1,10,20,50", help="input periods, ms")
    ap.add_argument("--jitter", type=float, default=0.2, help="timing jitter, of the period")
    ap.add_argument("--tick-misses", type=float, default=0.0,
                    help="share of the 1 kHz ticks that come 1-9 periods late")
    ap.add_argument("--backend", choices=("auto", "c", "python"), default="auto",
                    help="the compiled kernel (auto: when built) or the float reference")
    args = ap.parse_args()
    periods = [float(p) for p in args.periods.split(",")]
    print("| scenario |" + "".join(f" {p:g} ms: F / v RMSE; F RMSE if VALID; VALID, false VALID |"
                                   for p in periods))
    print("|---|" + "---|" * len(periods))
    worst = 0.0
    for path in shipped_scenarios():
        sc = load_scenario(path)
        cols = run(sc)
        if args.tick_misses:
            ticks = missed_ticks(len(cols["t"]), args.tick_misses, 10, np.random.default_rng(3))
        cells = []
        for p in periods:
            bus = as_on_the_bus(cols, p * 1e-3, args.jitter)
            if args.tick_misses:
                bus = at_ticks(bus, ticks)
            est = estimate_columns(bus, None, sc.brake_gain, backend=args.backend)
            truth = at_ticks(cols, ticks) if args.tick_misses else cols
            a, h = score(est, truth), honesty(est, truth, sc.vehicle.normal_load)
            worst = max(worst, h.false_valid_share)
            cells.append(f" {a.f_rmse:.0f} N / {a.v_rmse:.2f} m/s; {h.f_rmse_valid:.0f} N; "
                         f"{100 * h.valid_share:.0f} %, {100 * h.false_valid_share:.2f} % |")
        print(f"| {sc.name} |" + "".join(cells))
    print(f"\nworst false-valid share: {100 * worst:.2f} % (target <= 0.2 %)")


if __name__ == "__main__":
    main()
