"""Run the estimator over recorded columns (pure: arrays in, arrays out).

Input columns: ``t`` (s) and, for one wheel, ``omega`` (rad/s) with ``torque`` (N m, braking
negative) or ``brake_pressure`` (bar, with optional ``drive_torque``); for four wheels the same
names with the suffixes ``_fl _fr _rl _rr``. A missing (NaN) wheel speed is a lost sample;
gaps in ``t`` are integrated by the observer. Other columns are ignored.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from tireobs_can import kernel
from tireobs_can.observer import ObserverParams, SlidingModeObserver
from tireobs_can.observer_fixed import FixedPointObserver
from tireobs_can.vehicle import WHEELS, VehicleEstimator


class InputError(ValueError):
    """The columns do not describe a run the estimator can use."""


def _torque(cols: dict[str, np.ndarray], suffix: str, brake_gain: float) -> np.ndarray:
    if f"torque{suffix}" in cols:
        return np.nan_to_num(cols[f"torque{suffix}"])
    if f"brake_pressure{suffix}" in cols:
        drive = cols.get(f"drive_torque{suffix}", np.zeros_like(cols["t"]))
        p = np.nan_to_num(cols[f"brake_pressure{suffix}"])
        # wheel_torque() on every row: max(p, 0.0) is 0.0 only where p < 0.0
        return np.nan_to_num(drive) - brake_gain * np.where(p < 0.0, 0.0, p)
    raise InputError(f"missing column torque{suffix} (or brake_pressure{suffix})")


def wheel_layout(cols: dict[str, np.ndarray]) -> tuple[str, ...]:
    """Column suffixes of the wheels in the input: four wheels or one unsuffixed wheel."""
    if "t" not in cols:
        raise InputError("missing column t")
    if all(f"omega_{w}" in cols for w in WHEELS):
        return tuple(f"_{w}" for w in WHEELS)
    if "omega" in cols:
        return ("",)
    raise InputError("missing column omega (or omega_fl, omega_fr, omega_rl, omega_rr)")


def estimate_columns(
    cols: dict[str, np.ndarray],
    params: ObserverParams | None = None,
    brake_gain: float = 25.0,
    factory: Callable[[ObserverParams], SlidingModeObserver] = SlidingModeObserver,
    compiled: bool = True,
) -> dict[str, np.ndarray]:
    """Estimates for every input row: ``t, v_hat`` and per wheel ``F_hat, v_hat, slip_hat,
    health`` (suffixed for four wheels).

    The rows run through the compiled kernel when it is built (same numbers, bit for bit);
    ``compiled=False``, or an observer class of one's own, runs the Python loop.
    """
    suffixes = wheel_layout(cols)
    t = cols["t"]
    if len(t) == 0:
        raise InputError("no rows")
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) < 0):
        raise InputError("column t must be finite and non-decreasing")
    n, nw = len(t), len(suffixes)
    omega = [cols[f"omega{s}"] for s in suffixes]
    torque = [_torque(cols, s, brake_gain) for s in suffixes]
    if compiled and kernel.available() and factory in (SlidingModeObserver, FixedPointObserver):
        res = kernel.run_columns(t, np.array(omega), np.array(torque), params, brake_gain,
                                 fixed=factory is FixedPointObserver)
        return _columns(t, suffixes, res["v_hat"], res["F_hat"], res["v_wheel"],
                        res["slip_hat"], res["health"])
    est = VehicleEstimator(params, brake_gain, factory=factory)
    if nw == 1:  # one wheel: no fusion partner, the wheel's own estimate is the speed
        est.observers = est.observers[:1]
    v_hat = np.empty(n)
    per = {k: np.empty((nw, n)) for k in ("F_hat", "v_hat", "slip_hat")}
    health = np.empty((nw, n), dtype=np.int64)
    zeros = [0.0] * nw
    prev = t[0]
    for k in range(n):
        ws = [float(o[k]) for o in omega]
        tq = [float(q[k]) for q in torque]
        if nw == 1:
            e = est.observers[0].step(float(t[k] - prev), ws[0], tq[0])
            wheels, v = (e,), e.v
        else:
            ve = est.step(float(t[k] - prev), ws, zeros, tq)
            wheels, v = ve.wheels, ve.v
        prev = t[k]
        v_hat[k] = v
        for i, e in enumerate(wheels):
            per["F_hat"][i, k] = e.force
            per["v_hat"][i, k] = e.v
            per["slip_hat"][i, k] = e.slip
            health[i, k] = int(e.health)
    return _columns(t, suffixes, v_hat, per["F_hat"], per["v_hat"], per["slip_hat"],
                    health)


def _columns(t: np.ndarray, suffixes: tuple[str, ...], v_hat: np.ndarray, f_hat: np.ndarray,
             v_wheel: np.ndarray, slip: np.ndarray, health: np.ndarray) -> dict[str, np.ndarray]:
    out = {"t": t, "v_hat": v_hat}
    for i, s in enumerate(suffixes):
        if s:
            out[f"v_hat{s}"] = v_wheel[i]
        out[f"F_hat{s}"] = f_hat[i]
        out[f"slip_hat{s}"] = slip[i]
        out[f"health{s}"] = health[i]
    return out
