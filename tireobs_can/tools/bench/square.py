"""A brake torque that modulates: a 3 Hz square between -200 and -700 N m on every wheel, and
what the estimate and VALID are worth on it at the wheel-speed samples (pure numpy).

Dry road from 30 m/s, rounded edges (20 ms), one wheel scored; wheel speed and torque sampled
together (one frame carries both) at the DBC's wheel-speed resolution. Scored at the samples
(what VALID claims: the estimate corrected by a sample) after 0.5 s, and at every 1 ms tick
(between two samples the estimate is a prediction with the held torque).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from firmware_sim.scenario import parse_scenario
from firmware_sim.simulate import run
from tireobs_can.core.params import DEFAULT_BRAKE_GAIN, ObserverParams
from tireobs_can.core.types import Health
from tireobs_can.offline.estimation import estimate_columns
from tireobs_can.tools.bench.rates import FORCE_BOUND, LSB, SPEED_BOUND, arrivals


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


def square_run() -> dict[str, np.ndarray]:
    """The plant's run of the square (4 s)."""
    return run(parse_scenario({"duration": 4.0, "initial": {"speed": 30.0},
                               "brake_pressure": {"all": square()}}))


def sampled(cols: dict[str, np.ndarray], period: float, jitter: float = 0.0
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The front-left wheel as one frame every ``period`` s (+-``jitter`` of it) carries it:
    the rows of the frames, the wheel speed at the DBC's resolution on those rows (NaN between)
    and the wheel torque of each frame."""
    t = cols["t"]
    rows = arrivals(t, period, jitter, np.random.default_rng(0))
    omega = np.full(len(t), np.nan)
    omega[rows] = np.round(cols["omega_true_fl"][rows] / LSB["omega"]) * LSB["omega"]
    return rows, omega, -DEFAULT_BRAKE_GAIN * cols["brake_pressure_fl"][rows]


@dataclass(frozen=True)
class SquareScore:
    f_rmse: float  # N, over every sample
    f_rmse_valid: float  # N, over the VALID samples
    valid: float  # share of the samples VALID
    false_valid: float  # share of the samples VALID and wrong
    false_valid_ticks: float  # share of the 1 ms ticks VALID and wrong


def score_square(cols: dict[str, np.ndarray], period: float, jitter: float = 0.0,
                 model: float = 1.0) -> SquareScore:
    """The front-left wheel's scores, inputs every ``period`` s (+-``jitter`` of it), the
    observer's mass and inertia times ``model``."""
    t = cols["t"]
    rows, omega, frames = sampled(cols, period, jitter)
    torque = np.full(len(t), np.nan)
    torque[rows] = frames
    p = ObserverParams()
    p = dataclasses.replace(p, mass=p.mass * model, inertia=p.inertia * model)
    est = estimate_columns({"t": t, "omega": omega, "torque": torque}, p)
    err = est["F_hat"] - cols["F_true_fl"]
    ok = (est["health"].astype(np.int64) & Health.VALID) != 0
    wrong = (np.abs(err) > FORCE_BOUND * p.normal_load) | (
        np.abs(est["v_hat"] - cols["v_true"]) > SPEED_BOUND)
    after = t >= 0.5
    s = after & np.isfinite(omega)
    f_valid = float(np.sqrt(np.mean(err[s & ok] ** 2))) if (s & ok).any() else float("nan")
    return SquareScore(float(np.sqrt(np.mean(err[s] ** 2))), f_valid, float(ok[s].mean()),
                       float(np.mean(ok[s] & wrong[s])), float(np.mean(ok[after] & wrong[after])))
