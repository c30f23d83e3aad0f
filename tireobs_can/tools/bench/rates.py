"""Inputs as a production bus delivers them, and what VALID is worth on them (pure numpy).

A plant run (1 kHz rows) is turned into what the daemon sees when the wheel speeds, brake
pressures and drive torques come every ``period`` s, each with its own timestamp jitter and its
DBC resolution: a message lands on the first 1 ms tick at or after its (jittered) send time;
between two frames every input is missing (NaN): the observer predicts the wheel speed, and the
replay holds the pressure and torque (``offline.replay.held``, as the daemon holds its freshest
inputs).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tireobs_can.core.types import Health
from tireobs_can.core.vehicle import WHEELS

# Resolutions of dbc/tireobs.dbc: WheelSpeed 1/16 rad/s, BrakePressure 0.1 bar, DriveTorque 1 N m
LSB = {"omega": 0.0625, "brake_pressure": 0.1, "drive_torque": 1.0}
FORCE_BOUND = 0.1  # of the wheel load: a VALID force further off than this is a false VALID
SPEED_BOUND = 1.0  # m/s: a VALID speed further off than this is a false VALID


def arrivals(t: np.ndarray, period: float, jitter: float, rng: np.random.Generator) -> np.ndarray:
    """Row indices where a message of nominal ``period`` arrives (send times k*period, each
    moved by up to +-``jitter`` of the period, landing on the next row)."""
    n = int((t[-1] - t[0]) / period) + 1
    sent = t[0] + period * (np.arange(n) + rng.uniform(-jitter, jitter, n))
    sent[0] = t[0]
    rows = np.unique(np.searchsorted(t, np.sort(sent) - 1e-9))
    return rows[rows < len(t)]


def as_on_the_bus(cols: dict[str, np.ndarray], period: float, jitter: float = 0.2,
                  seed: int = 0, together: bool = False) -> dict[str, np.ndarray]:
    """The run's inputs at ``period`` with +-``jitter`` timing and the DBC's quantisation;
    ``together``: every input sampled at the same instants (one frame carries them all)."""
    rng = np.random.default_rng(seed)
    t = cols["t"]
    out = dict(cols)
    common = arrivals(t, period, jitter, rng) if together else None
    for name, lsb in LSB.items():
        rows = common if common is not None else arrivals(t, period, jitter, rng)
        for w in WHEELS:
            key = f"{name}_{w}"
            if key not in cols:
                continue
            col = np.full(len(t), np.nan)
            col[rows] = np.round(cols[key][rows] / lsb) * lsb
            out[key] = col
    if "accel" in cols:  # the accelerometer's frames (VehicleAccel, 0.01 m/s^2), as often
        rows = common if common is not None else arrivals(t, period, jitter, rng)
        out["accel"] = np.full(len(t), np.nan)
        out["accel"][rows] = np.round(cols["accel"][rows] / 0.01) * 0.01
    return out


@dataclass(frozen=True)
class Honesty:
    """How much a run's VALID bits can be trusted."""

    valid_share: float  # wheel samples flagged VALID after the settle time
    false_valid_share: float  # VALID samples whose force or speed is outside the bound
    f_rmse_valid: float  # N: force error over the VALID samples (what a controller acts on)


def honesty(est: dict[str, np.ndarray], truth: dict[str, np.ndarray], normal_load: float,
            settle: float = 0.5) -> Honesty:
    after = est["t"] >= settle
    v_err = np.abs(est["v_hat"] - truth["v_true"])[after]
    valid, false, sq = [], [], []
    for w in WHEELS:
        h = est[f"health_{w}"][after].astype(np.int64)
        ok = (h & Health.VALID) != 0
        f_err = np.abs(est[f"F_hat_{w}"] - truth[f"F_true_{w}"])[after]
        valid.append(ok)
        false.append(ok & ((f_err > FORCE_BOUND * normal_load) | (v_err > SPEED_BOUND)))
        sq.append(f_err[ok] ** 2)
    squares = np.concatenate(sq)
    rmse = float(np.sqrt(np.mean(squares))) if squares.size else float("nan")
    return Honesty(float(np.mean(valid)), float(np.mean(false)), rmse)


def missed_ticks(n: int, share: float, longest: int, rng: np.random.Generator) -> np.ndarray:
    """Rows a 1 kHz loop runs on when ``share`` of its ticks come late by 1 to ``longest`` - 1
    periods, skipping the deadlines passed (what a loaded machine does to the daemon)."""
    gaps = np.where(rng.random(n) < share, rng.integers(2, longest + 1, n), 1)
    rows = np.concatenate([[0], np.cumsum(gaps)])
    return rows[rows < n]


def at_ticks(cols: dict[str, np.ndarray], rows: np.ndarray) -> dict[str, np.ndarray]:
    """The inputs as a loop ticking only on ``rows`` sees them: at each tick the latest frame
    received since the previous tick (NaN when none came), the truth at the tick itself."""
    out = {k: v[rows] for k, v in cols.items()}
    keys = [f"{name}_{w}" for name in LSB for w in WHEELS] + ["accel"]
    for key in keys:
        if key not in cols:
            continue
        col = cols[key]
        idx = np.where(np.isfinite(col), np.arange(len(col)), -1)
        last = np.maximum.accumulate(idx)[rows]  # the latest frame up to each tick
        since = np.concatenate([[-1], rows[:-1]])
        out[key] = np.where(last > since, col[np.maximum(last, 0)], np.nan)
    return out
