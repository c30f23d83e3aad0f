"""Accuracy when wheel speeds arrive slower than the 1 kHz tick (production: 10-20 ms).

    python bench/input_rates.py

The estimator ticks at 1 kHz whatever the input rate; between two WheelSpeeds frames it
predicts. This replays each shipped scenario the way the daemon sees it: wheel speeds quantised
as on the bus (1/16 rad/s), present only every 1, 10 or 20 ms, missing (predict) in between;
brake pressures every tick. Gains: the paper's (p1 500, p2 300) and lower poles for slow inputs
(p1 200, p2 120). Prints a Markdown table of F and v RMSE after 0.5 s.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from firmware_sim.scenario import load_scenario, shipped_scenarios
from firmware_sim.simulate import run
from tireobs_can.core.observer import ObserverParams
from tireobs_can.offline.replay import estimate_columns
from tireobs_can.offline.scoring import score

GAINS = {"paper poles 500/300": ObserverParams(),
         "slow-input poles 200/120": dataclasses.replace(ObserverParams(), p1=200.0, p2=120.0)}
PERIODS_MS = (1, 10, 20)
LSB = 0.0625  # rad/s: WheelSpeed resolution in dbc/tireobs.dbc


def as_on_the_bus(cols: dict[str, np.ndarray], every: int) -> dict[str, np.ndarray]:
    out = dict(cols)
    missing = np.arange(len(cols["t"])) % every != 0
    for w in ("fl", "fr", "rl", "rr"):
        omega = np.round(cols[f"omega_{w}"] / LSB) * LSB
        omega[missing] = np.nan
        out[f"omega_{w}"] = omega
    return out


def main() -> None:
    head = "| scenario | gains |" + "".join(f" {p} ms: F / v RMSE |" for p in PERIODS_MS)
    print(head + "\n|" + "---|" * (2 + len(PERIODS_MS)))
    for path in shipped_scenarios():
        sc = load_scenario(path)
        cols = run(sc)
        every = {p: max(1, round(p * 1e-3 / sc.sample_period)) for p in PERIODS_MS}
        for label, params in GAINS.items():
            cells = []
            for p in PERIODS_MS:
                bus = as_on_the_bus(cols, every[p])
                a = score(estimate_columns(bus, params), bus)
                cells.append(f" {a.f_rmse:.0f} N / {a.v_rmse:.2f} m/s |")
            print(f"| {sc.name} | {label} |" + "".join(cells))


if __name__ == "__main__":
    main()
