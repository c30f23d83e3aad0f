"""VALID on a brake torque that modulates: a 3 Hz square between -200 and -700 N m per wheel.

    PYTHONPATH=. python3 bench/torque_square.py

Dry road from 30 m/s, every wheel braked alike with rounded edges (20 ms), one wheel scored;
wheel speed and torque sampled together (one frame carries both) every 1, 10, 12 (+-20 %
jitter) and 20 ms at the DBC's wheel-speed resolution, and with the observer's mass and inertia
25 % off. Scored at the wheel-speed samples (what VALID claims: the estimate corrected by a
sample) and, in the last column, at every 1 ms tick (between two samples the estimate is a
prediction with the held torque): F RMSE over every sample and over the VALID ones, the share
VALID, and the false-valid share (VALID with the force off by more than 10 % of Fz or the speed
by more than 1 m/s).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from firmware_sim.scenario import parse_scenario
from firmware_sim.simulate import run
from tireobs_can.core.params import DEFAULT_BRAKE_GAIN, ObserverParams
from tireobs_can.core.types import Health
from tireobs_can.offline.estimation import estimate_columns
from tireobs_can.tools.bench.rates import FORCE_BOUND, LSB, SPEED_BOUND, arrivals

CASES = [(1, 0.0, 1.0), (10, 0.0, 1.0), (12, 0.2, 1.0), (20, 0.0, 1.0), (20, 0.2, 1.0),
         (10, 0.0, 1.25), (20, 0.0, 1.25), (10, 0.0, 0.75)]  # ms, jitter, m and J factor


def square(f: float = 3.0, low: float = 200.0, high: float = 700.0, edge: float = 0.02,
           until: float = 4.0, start: float = 0.3) -> list[list[float]]:
    """The brake pressure profile (bar) of a torque square between ``low`` and ``high`` N m."""
    ts, vs, t, level = [0.0, start], [0.0, low], start, low
    while t < until:
        t += 0.5 / f
        nxt = high if level == low else low
        ts += [t - edge / 2, t + edge / 2]
        vs += [level, nxt]
        level = nxt
    return [[a, b / DEFAULT_BRAKE_GAIN] for a, b in zip(ts, vs, strict=True)]


def main() -> None:
    cols = run(parse_scenario({"duration": 4.0, "initial": {"speed": 30.0},
                               "brake_pressure": {"all": square()}}))
    t = cols["t"]
    load = ObserverParams().normal_load
    print("| inputs | model | F RMSE (N) | F RMSE if VALID (N) | VALID | false VALID "
          "| false VALID, every tick |")
    print("|---|---|---:|---:|---:|---:|---:|")
    for period, jitter, k in CASES:
        rows = arrivals(t, period * 1e-3, jitter, np.random.default_rng(0))
        omega, torque = np.full(len(t), np.nan), np.full(len(t), np.nan)
        omega[rows] = np.round(cols["omega_true_fl"][rows] / LSB["omega"]) * LSB["omega"]
        torque[rows] = -DEFAULT_BRAKE_GAIN * cols["brake_pressure_fl"][rows]
        p = ObserverParams()
        p = dataclasses.replace(p, mass=p.mass * k, inertia=p.inertia * k)
        est = estimate_columns({"t": t, "omega": omega, "torque": torque}, p)
        err = est["F_hat"] - cols["F_true_fl"]
        ok = (est["health"].astype(np.int64) & Health.VALID) != 0
        wrong = (np.abs(err) > FORCE_BOUND * load) | \
            (np.abs(est["v_hat"] - cols["v_true"]) > SPEED_BOUND)
        after = t >= 0.5
        s = after & np.isfinite(omega)
        f_valid = np.sqrt(np.mean(err[s & ok] ** 2)) if (s & ok).any() else float("nan")
        model = "exact" if k == 1.0 else f"m, J x{k:g}"
        print(f"| {period} ms{f' +-{jitter:.0%}' if jitter else ''} | {model} "
              f"| {np.sqrt(np.mean(err[s] ** 2)):.0f} | {f_valid:.0f} | {ok[s].mean():.0%} "
              f"| {np.mean(ok[s] & wrong[s]):.2%} | {np.mean(ok[after] & wrong[after]):.2%} |")


if __name__ == "__main__":
    main()
