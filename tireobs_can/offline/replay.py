"""Run the estimator over recorded columns (pure: arrays in, arrays out).

Input columns: ``t`` (s) and, for one wheel, ``omega`` (rad/s) with ``torque`` (N m, braking
negative) or ``brake_pressure`` (bar, with optional ``drive_torque``); for four wheels the same
names with the suffixes ``_fl _fr _rl _rr``. A missing (NaN) wheel speed is a lost sample; a
missing torque or pressure holds the last one (inputs at their own, slower rates); gaps in ``t``
are integrated by the observer. Other columns are ignored.
"""

from __future__ import annotations

import numpy as np

from tireobs_can.core.estimator import Backend, make_estimator
from tireobs_can.core.observer import ObserverParams
from tireobs_can.core.reference import ReferenceParams, WheelSpeedReference
from tireobs_can.core.types import Health
from tireobs_can.core.vehicle import DEFAULT_BRAKE_GAIN, WHEELS
from tireobs_can.errors import ColumnsError


def held(col: np.ndarray) -> np.ndarray:
    """Each missing (NaN) value replaced by the last one before it (zero-order hold, as the
    daemon holds its freshest inputs between frames); 0 before the first."""
    ok = np.isfinite(col)
    if ok.all():
        return col
    idx = np.maximum.accumulate(np.where(ok, np.arange(len(col)), -1))
    return np.where(idx >= 0, col[np.maximum(idx, 0)], 0.0)


def _torque(cols: dict[str, np.ndarray], suffix: str, brake_gain: float) -> np.ndarray:
    if f"torque{suffix}" in cols:
        return held(cols[f"torque{suffix}"])
    if f"brake_pressure{suffix}" in cols:
        drive = cols.get(f"drive_torque{suffix}", np.zeros_like(cols["t"]))
        p = held(cols[f"brake_pressure{suffix}"])
        # wheel_torque() on every row: max(p, 0.0) is 0.0 only where p < 0.0
        return held(drive) - brake_gain * np.where(p < 0.0, 0.0, p)
    raise ColumnsError(f"missing column torque{suffix} (or brake_pressure{suffix})")


def wheel_layout(cols: dict[str, np.ndarray]) -> tuple[str, ...]:
    """Column suffixes of the wheels in the input: four wheels or one unsuffixed wheel."""
    if "t" not in cols:
        raise ColumnsError("missing column t")
    if all(f"omega_{w}" in cols for w in WHEELS):
        return tuple(f"_{w}" for w in WHEELS)
    if "omega" in cols:
        return ("",)
    raise ColumnsError("missing column omega (or omega_fl, omega_fr, omega_rl, omega_rr)")


def estimate_columns(cols: dict[str, np.ndarray], params: ObserverParams | None = None,
                     brake_gain: float = DEFAULT_BRAKE_GAIN, *, fixed: bool = False,
                     backend: Backend = "auto", torque: bool = True) -> dict[str, np.ndarray]:
    """Estimates for every input row: ``t, v_hat, v_valid`` and per wheel ``F_hat, v_hat,
    slip_hat, health`` (suffixed for four wheels), from a fresh estimator
    (:func:`make_estimator`'s ``fixed`` and ``backend``: the compiled kernel when built, the
    same numbers bit for bit). ``torque=False``: the input has no wheel torque (a car whose bus
    carries none): the speed from the wheel speeds alone, no force (F_hat NaN, health STALE).
    A ``reverse`` column (1: the car reverses) takes VALID and v_valid away on its rows."""
    suffixes = wheel_layout(cols)
    t = cols["t"]
    if len(t) == 0:
        raise ColumnsError("no rows")
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) < 0):
        raise ColumnsError("column t must be finite and non-decreasing")
    omega = np.array([cols[f"omega{s}"] for s in suffixes], dtype=np.float64)
    if torque:
        wheel_torque = np.array([_torque(cols, s, brake_gain) for s in suffixes],
                                dtype=np.float64)
        est = make_estimator(params, fixed=fixed, backend=backend, brake_gain=brake_gain)
        res = est.run(t, omega, wheel_torque)
        # the fused speed is trusted unless every wheel is dead-reckoned (vehicle.step)
        res["v_valid"] = ~np.all(res["health"] & int(Health.DEAD_RECKONED) != 0, axis=0)
    else:
        radius = (params or ObserverParams()).radius
        res = WheelSpeedReference(ReferenceParams(radius=radius)).run(t, omega)
    if "reverse" in cols:  # backwards: nothing is VALID (the wheel speeds' magnitude was used)
        back = cols["reverse"] == 1.0
        res["v_valid"] = res["v_valid"] & ~back
        res["health"] = np.where(back, (res["health"] & ~int(Health.VALID))
                                 | int(Health.STALE), res["health"])
    out = {"t": t, "v_hat": res["v_hat"], "v_valid": res["v_valid"].astype(np.float64)}
    for i, s in enumerate(suffixes):
        if s:
            out[f"v_hat{s}"] = res["v_wheel"][i]
        out[f"F_hat{s}"] = res["F_hat"][i]
        out[f"slip_hat{s}"] = res["slip_hat"][i]
        out[f"health{s}"] = res["health"][i]
    return out
