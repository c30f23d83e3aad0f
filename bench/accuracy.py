"""Accuracy report: every shipped scenario through the float reference and the compiled kernel.

    python bench/accuracy.py [--plots docs/img]

Prints a Markdown table: F and v RMSE after the first 0.5 s, maximum errors, and the time from
which every force error stays within 10 % of the peak |F|. Extra rows run the paper's scenario
with the observer's m, J, cx 25 % off and with r 25 % off.
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

from firmware_sim.scenario import load_scenario, shipped_scenarios
from firmware_sim.simulate import run
from tireobs_can.core.params import ObserverParams
from tireobs_can.offline.estimation import estimate_columns
from tireobs_can.offline.scoring import score

BASE = ObserverParams()
CASES = [(p.stem, p.stem, BASE) for p in shipped_scenarios()] + [
    ("paper_braking, m J cx +25 %", "paper_braking",
     dataclasses.replace(BASE, mass=BASE.mass * 1.25, inertia=BASE.inertia * 1.25,
                         drag=BASE.drag * 1.25)),
    ("paper_braking, m J cx -25 %", "paper_braking",
     dataclasses.replace(BASE, mass=BASE.mass * 0.75, inertia=BASE.inertia * 0.75,
                         drag=BASE.drag * 0.75)),
    ("paper_braking, r +25 %", "paper_braking", dataclasses.replace(BASE, radius=0.375)),
]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plots", help="folder for PNG plots of the paper's scenario")
    args = ap.parse_args()
    print("| case | observer | F RMSE (N) | F max (N) | v RMSE (m/s) | v max (m/s) "
          "| 10 % band from (s) |")
    print("|---|---|---:|---:|---:|---:|---:|")
    for label, name, params in CASES:
        sc = load_scenario(name)
        cols = run(sc)
        for kind, backend in (("float reference", "python"), ("kernel", "c")):
            est = estimate_columns(cols, params, sc.brake_gain, backend=backend)
            a = score(est, cols)
            print(f"| {label} | {kind} | {a.f_rmse:.1f} | {a.f_max:.0f} | {a.v_rmse:.3f} "
                  f"| {a.v_max:.2f} | {a.t_band:.3f} |")
            if args.plots and backend == "c" and params is BASE and name in (
                    "paper_braking", "abs_cycling", "wet_abs", "wet_lock", "city_drive"):
                from tireobs_can.offline.plot import plot_run

                Path(args.plots).mkdir(parents=True, exist_ok=True)
                plot_run(est, cols, Path(args.plots) / f"{name}.png", title=name)


if __name__ == "__main__":
    main()
