"""A car's profile fitted to its drives (``tireobs-can calibrate``): no truth needed, only the
car's accelerometer beside its wheel torques (adapter around one least-squares fit).

Summed over the four wheels, the wheel equation J w' = T - r F and the car's M v' = sum F - Cx
v^2 - M g sin(grade) give, with the accelerometer's a = v' + g sin(grade),

    sum_i (T_i - J w_i') / r = M a + Cx v^2 + F_roll,      T_i = k_d D_i+ + D_i- - k_b B_i

where D+ is the drive torque at the wheels while it pulls (the profile's efficiency in it),
D- while the engine drags, B the brake torque the profile makes of its signal. Least squares
over the samples where the bus defines the wheel torque, the speed is valid and the car moves
give k_d (the efficiency's correction), k_b (the brake's scale) and F_roll, each only where
the drives excite it, and bounded.

The rolling radius is not fitted: with a wheel speed sent in km/h (every shipped car) the
balance tells only torque over radius (folded into k_d and k_b), and the accelerometer against
the wheels' own acceleration, a = s (r w)' + offset, is biased by the tires' slip: 0.974 on a
plant drive whose speed signal is exact, more than the radius errors it would correct.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from tireobs_can.config import load_profile, observer_params, shipped_profiles
from tireobs_can.core.acceleration import accel_params
from tireobs_can.core.calibration import BOUNDS, MAX_ACCEL, MIN_SPEED, PARAMETERS, Calibration
from tireobs_can.core.params import DEFAULT_BRAKE_GAIN, ObserverParams
from tireobs_can.core.vehicle import WHEELS
from tireobs_can.errors import UsageError
from tireobs_can.offline.estimation import StreamEstimator, held
from tireobs_can.offline.logs import log_chunks
from tireobs_can.protocol.profile import VehicleProfile
from tireobs_can.protocol.vehicle_network import Binding, bind_profile

SMOOTH = 0.1  # s: every series averaged over this (the accelerometer's noise, the frames' skew)
MIN_ROWS = 200  # samples to fit on
MIN_EXCITED = 100  # samples that excite a parameter before it is fitted
EXCITE_TORQUE = 100.0  # N m at the wheels: a sample that pulls or brakes at least this


@dataclass(frozen=True)
class Fit:
    """The fitted corrections and the fit's quality."""

    samples: int
    drive_scale: float | None  # k_d; None: not excited
    brake_scale: float | None  # k_b
    rolling: float  # N
    bounded: tuple[str, ...]  # fitted beyond its bounds (clipped, not written): drive, ...
    rms_before: float  # N: the four forces' balance with the profile as it is
    rms_after: float
    r2: float


def _smooth(x: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Centred moving mean over SMOOTH s (the samples' own median interval)."""
    if len(x) < 3:
        return x
    step = float(np.median(np.diff(t))) or 1e-3
    n = max(1, round(SMOOTH / step)) | 1
    kernel = np.ones(n) / n
    return np.convolve(np.pad(x, n // 2, mode="edge"), kernel, mode="valid")


def drive_rows(path: str | Path, binding: Binding, params: ObserverParams,
               brake_gain: float = DEFAULT_BRAKE_GAIN) -> dict[str, np.ndarray]:
    """One drive's samples for the fit, at its wheel-speed frames: ``t, v, a, w`` (the four
    wheel speeds' mean), ``wdot`` (their accelerations' sum), ``drive`` and ``brake`` (the
    wheel torques' sums, N m), ``ok`` (the sample may enter the fit)."""
    chunks, _ = log_chunks(path, binding)
    stream = StreamEstimator(params, brake_gain, torque=binding.has_torque)
    parts: list[dict[str, np.ndarray]] = []
    last: dict[str, float] = {}
    for cols, _ in chunks:
        est = stream.feed(cols)
        keep = cols["wheel_speed_row"] == 1.0
        for key in (f"{c}_{w}" for c in ("brake_pressure", "drive_torque") for w in WHEELS):
            # each on its own frames' rows (a torque at the wheels too): held, as the
            # estimator holds it
            cols[key] = held(cols[key], last.get(key, 0.0))
            last[key] = float(cols[key][-1]) if len(cols[key]) else last.get(key, 0.0)
        part = {k: np.asarray(cols[k], dtype=np.float64)[keep] for k in (
            "t", "accel", "torque_defined", *(f"{c}_{w}" for c in (
                "omega", "drive_torque", "brake_pressure") for w in WHEELS))}
        part["v"], part["v_valid"] = est["v_hat"][keep], est["v_valid"][keep]
        parts.append(part)
    cols = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    t = cols["t"]
    omega = np.array([cols[f"omega_{w}"] for w in WHEELS])
    drive = np.nan_to_num(np.sum([cols[f"drive_torque_{w}"] for w in WHEELS], axis=0))
    brake = brake_gain * np.nan_to_num(np.sum([cols[f"brake_pressure_{w}"] for w in WHEELS],
                                              axis=0))
    w = np.mean(omega, axis=0)
    wdot = np.sum([np.gradient(_smooth(om, t), t) for om in omega], axis=0) \
        if len(t) > 2 else np.zeros(len(t))
    a = cols["accel"]
    ok = (np.isfinite(a) & (cols["torque_defined"] == 1.0) & (cols["v_valid"] == 1.0)
          & (cols["v"] >= MIN_SPEED) & np.all(np.isfinite(omega), axis=0))
    # NaN held by the reading before it (the first ones by the first reading)
    first = a[np.argmax(np.isfinite(a))] if np.isfinite(a).any() else 0.0
    a = _smooth(held(a, float(first)), t)
    ok &= np.abs(a) <= MAX_ACCEL
    return {"t": t, "v": cols["v"], "a": a, "w": _smooth(w, t), "wdot": wdot,
            "drive": _smooth(drive, t), "brake": _smooth(brake, t), "ok": ok}


def fit(drives: Sequence[dict[str, np.ndarray]], params: ObserverParams, rolling: float
        ) -> Fit:
    """The least-squares fit over the drives' samples (module docstring)."""
    rows = {k: np.concatenate([d[k][d["ok"]] for d in drives]) for k in drives[0] if k != "ok"}
    n = len(rows["t"])
    if n < MIN_ROWS:
        raise UsageError(f"{n} samples where the wheel torque is known and the car moves: "
                         f"at least {MIN_ROWS} are needed (a longer drive)")
    r, j = params.radius, params.inertia
    # M a + Cx v^2: what the car's motion needs of the tires, but the rolling resistance
    motion = accel_params(params).tire_force(rows["a"], rows["v"])
    pull, drag = np.maximum(rows["drive"], 0.0), np.minimum(rows["drive"], 0.0)
    y = motion + j * rows["wdot"] / r - drag / r
    # a torque too seldom there to fit: its samples are left out, not fitted with it fixed
    fit_drive = np.count_nonzero(pull > EXCITE_TORQUE) >= MIN_EXCITED
    fit_brake = np.count_nonzero(rows["brake"] > EXCITE_TORQUE) >= MIN_EXCITED
    use = np.ones(n, dtype=bool)
    if not fit_drive:
        use &= pull <= 0.1 * EXCITE_TORQUE
    if not fit_brake:
        use &= rows["brake"] <= 0.1 * EXCITE_TORQUE
    if np.count_nonzero(use) < MIN_ROWS:
        raise UsageError(f"{np.count_nonzero(use)} samples to fit on once those of an "
                         f"unfitted torque are left out: at least {MIN_ROWS} are needed")
    columns, names = [], []
    if fit_drive:
        columns.append(pull / r)
        names.append("drive")
    if fit_brake:
        columns.append(-rows["brake"] / r)
        names.append("brake")
    columns.append(-np.ones(n))
    names.append("rolling")
    design = np.column_stack(columns)
    theta = np.linalg.lstsq(design[use], y[use], rcond=None)[0]
    got = dict(zip(names, theta.tolist()))
    bounded = tuple(k for k, (lo, hi) in BOUNDS.items() if k in got and not lo < got[k] < hi)
    kd, kb, f_roll = (float(np.clip(got[k], *BOUNDS[k])) if k in got else None
                      for k in ("drive", "brake", "rolling"))
    assert f_roll is not None
    forces = (((kd or 1.0) * pull + drag - (kb or 1.0) * rows["brake"]) / r
              - j * rows["wdot"] / r)[use]
    rhs = motion[use]
    after = forces - (rhs + f_roll)
    nominal = ((rows["drive"] - rows["brake"] - j * rows["wdot"]) / r)[use] - (rhs + rolling)
    r2 = 1.0 - float(np.var(after)) / float(np.var(forces)) if np.var(forces) > 0 else math.nan
    return Fit(int(np.count_nonzero(use)), kd, kb, f_roll, bounded,
               float(np.sqrt(np.mean(nominal ** 2))), float(np.sqrt(np.mean(after ** 2))), r2)


def overlay(base: str, profile: VehicleProfile, fitted: Fit) -> dict[str, Any]:
    """The profile overlay the fit gives: the keys it changes, over ``base``."""
    out: dict[str, Any] = {"base": base}
    if "rolling" not in fitted.bounded or fitted.rolling == 0.0:  # (a negative one: none)
        out["vehicle"] = {"rolling_resistance": round(fitted.rolling)}
    inputs: dict[str, Any] = {}
    drive = profile.inputs.get("drive_torque")
    if fitted.drive_scale is not None and "drive" not in fitted.bounded and drive is not None \
            and drive.driveline is not None:
        eta = drive.driveline.efficiency * fitted.drive_scale
        inputs["drive_torque"] = {"efficiency": round(min(max(eta, 0.5), 1.0), 3)}
    brake = profile.inputs.get("brake_pressure")
    if fitted.brake_scale is not None and "brake" not in fitted.bounded and brake is not None \
            and brake.shared:
        k = fitted.brake_scale
        if brake.unit == "raw":
            inputs["brake_pressure"] = {"raw_scale": round((brake.raw_scale or 1.0) * k, 4)}
        else:
            inputs["brake_pressure"] = {"brake_gain": [round(brake.share[0] * k, 2),
                                                       round(brake.share[2] * k, 2)]}
    if inputs:
        out["inputs"] = inputs
    return out


def _through_zero(binding: Binding) -> bool:
    """The brake signal's DBC conversion has no offset (zero pressure, zero value)."""
    assert binding.vehicle is not None
    return all(offset == 0.0 for _, offset in binding.vehicle.inputs["brake_pressure"].conv)


def calibrate(logs: Sequence[str | Path], vehicle: str) -> tuple[Fit, dict[str, Any]]:
    """Fit the profile ``vehicle`` (a name or file) to the drives ``logs``."""
    profile = load_profile(vehicle)
    if profile.own_network:
        raise UsageError("calibrate fits a car's profile (--vehicle NAME): the project's own "
                         "network has no drive to fit")
    if "acceleration" not in profile.inputs:
        raise UsageError(f"{profile.name}: no acceleration in the profile: calibrate fits the "
                         "wheel torques against the car's accelerometer")
    params = observer_params(ObserverParams(), profile)
    binding = bind_profile(profile, params.radius, DEFAULT_BRAKE_GAIN)
    brake = profile.inputs.get("brake_pressure")
    if brake is not None and brake.unit == "raw" and brake.raw_scale is None and \
            _through_zero(binding):
        # an unscaled pressure: fitted in units of its signal (scale 1 while fitting); one
        # with an offset (Honda's) has no scale through zero to fit: it stays known only
        # while the pedal is up, and those samples alone are fitted on
        fitting = replace(profile, inputs={**profile.inputs,
                                           "brake_pressure": replace(brake, raw_scale=1.0)})
        binding = bind_profile(fitting, params.radius, DEFAULT_BRAKE_GAIN)
    drives = [drive_rows(p, binding, params) for p in logs]
    fitted = fit(drives, params, profile.vehicle.rolling_resistance)
    base = vehicle if vehicle in shipped_profiles() else str(Path(vehicle).resolve())
    return fitted, overlay(base, profile, fitted)


def online_line(cal: Calibration) -> str:
    """The replay's summary of what the daemon's online calibration learnt over the drive."""
    if not cal.seconds:
        return ("online calibration: nothing learnt (no sample with the torque known, the "
                "speed valid and the car moving)")
    said = []
    for name, what, unit in (("drive", "drive torque x", ""), ("brake", "brake torque x", ""),
                             ("rolling", "rolling resistance", " N")):
        i = PARAMETERS.index(name)
        x, s = cal.value[i], cal.sigma[i]
        fmt = ".0f" if unit else ".3f"
        state = "" if cal.known[i] else (" (at its bound, not known)" if cal.bounded[i]
                                         else " (not known yet)")
        said.append(f"{what} {x:{fmt}} +- {s:{fmt}}{unit}{state}")
    return (f"online calibration over {cal.seconds:.0f} s of driving (balance rms "
            f"{cal.rms:.0f} N): " + ", ".join(said))
