"""Run the estimator over recorded columns (pure: arrays in, arrays out).

Input columns: ``t`` (s) and, for one wheel, ``omega`` (rad/s) with ``torque`` (N m, braking
negative) or ``brake_pressure`` (bar, with optional ``drive_torque``); for four wheels the same
names with the suffixes ``_fl _fr _rl _rr``. A missing (NaN) wheel speed is a lost sample; a
missing torque or pressure holds the last one (inputs at their own, slower rates), and a row
with a value is that input's frame (how old a torque is at a sample: D30); gaps in ``t`` are
integrated by the observer. Other columns are ignored.
"""

from __future__ import annotations

import itertools

import numpy as np

from tireobs_can.core import kernel
from tireobs_can.core.acceleration import accel_params
from tireobs_can.core.calibration import OnlineCalibration, calibration_columns, calibration_params
from tireobs_can.core.estimator import (
    Backend,
    Estimator,
    GripEstimator,
    make_aid,
    make_estimator,
    make_grip,
)
from tireobs_can.core.friction import GRIP_COLUMNS, friction_params
from tireobs_can.core.params import DEFAULT_BRAKE_GAIN, ObserverParams
from tireobs_can.core.reference import ReferenceParams, WheelSpeedReference
from tireobs_can.core.torque_frames import TorqueFrames
from tireobs_can.core.types import Health
from tireobs_can.core.vehicle import WHEELS
from tireobs_can.errors import ColumnsError


def held(col: np.ndarray, last: float = 0.0) -> np.ndarray:
    """Each missing (NaN) value replaced by the last one before it (zero-order hold, as the
    daemon holds its freshest inputs between frames); ``last`` before the first."""
    ok = np.isfinite(col)
    if ok.all():
        return col
    idx = np.maximum.accumulate(np.where(ok, np.arange(len(col)), -1))
    return np.where(idx >= 0, col[np.maximum(idx, 0)], last)


def wheel_layout(cols: dict[str, np.ndarray]) -> tuple[str, ...]:
    """Column suffixes of the wheels in the input: four wheels or one unsuffixed wheel."""
    if "t" not in cols:
        raise ColumnsError("missing column t")
    if all(f"omega_{w}" in cols for w in WHEELS):
        return tuple(f"_{w}" for w in WHEELS)
    if "omega" in cols:
        return ("",)
    raise ColumnsError("missing column omega (or omega_fl, omega_fr, omega_rl, omega_rr)")


class StreamEstimator:
    """:func:`estimate_columns` chunk by chunk: a long run is fed in pieces of rows, in order, and
    gives the estimates of the whole run, bit for bit (the estimator, the held inputs and the
    time carry over from one chunk to the next)."""

    def __init__(self, params: ObserverParams | None = None,
                 brake_gain: float = DEFAULT_BRAKE_GAIN, *, fixed: bool = False,
                 backend: Backend = "auto", torque: bool = True, rolling: float = 0.0
                 ) -> None:
        self.params, self.brake_gain, self.torque = params, brake_gain, torque
        self.fixed, self.backend = fixed, backend
        self._est: Estimator | None = None
        self._ref: WheelSpeedReference | None = None
        self._held: dict[str, float] = {}  # each held column's last value
        self._t_prev: float | None = None
        self._known_last = 1.0  # the last chunk's torque_defined
        # the accelerometer (an ``accel`` column, four wheels): the speed while every wheel
        # slips, the forces' balance (core.acceleration)
        self._aid = make_aid(accel_params(params or ObserverParams(), rolling), backend)
        # ... and the online calibration from that balance (core.calibration), as the daemon's
        self.calibration = OnlineCalibration(calibration_params(params or ObserverParams(),
                                                                rolling))
        self.calibrated = False  # the calibration has had rows to learn from
        self._t_cal: float | None = None  # its last row's time
        self._torques: dict[str, tuple[np.ndarray, np.ndarray]] = {}  # drive, brake a wheel
        # each wheel's torque sources as frames (N m, NaN: none in that row), brake and drive,
        # and how far the torque may have moved since them (D30)
        self._frames: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        self._torque_frames: TorqueFrames | kernel.CompiledTorqueFrames | None = None
        self._grip: GripEstimator | None = None  # the road's grip (core.friction), made once
        self._grip_params = friction_params(params or ObserverParams())

    def _hold(self, cols: dict[str, np.ndarray], name: str) -> np.ndarray:
        out = held(cols[name], self._held.get(name, 0.0))
        if len(out):
            self._held[name] = float(out[-1])
        return out

    def _wheel_torque(self, cols: dict[str, np.ndarray], suffix: str) -> np.ndarray:
        if f"torque{suffix}" in cols:
            raw = np.asarray(cols[f"torque{suffix}"], dtype=np.float64)
            self._frames[suffix] = (np.full(len(raw), np.nan), raw)
            torque = self._hold(cols, f"torque{suffix}")
            self._torques[suffix] = (np.maximum(torque, 0.0), np.maximum(-torque, 0.0))
            return torque
        if f"brake_pressure{suffix}" in cols:
            drive = self._hold(cols, f"drive_torque{suffix}") \
                if f"drive_torque{suffix}" in cols else np.zeros_like(cols["t"])
            p = self._hold(cols, f"brake_pressure{suffix}")
            raw_p = np.asarray(cols[f"brake_pressure{suffix}"], dtype=np.float64)
            self._frames[suffix] = (
                self.brake_gain * np.where(raw_p < 0.0, 0.0, raw_p),
                np.asarray(cols[f"drive_torque{suffix}"], dtype=np.float64)
                if f"drive_torque{suffix}" in cols else np.full(len(raw_p), np.nan))
            # wheel_torque() on every row: max(p, 0.0) is 0.0 only where p < 0.0
            brake = self.brake_gain * np.where(p < 0.0, 0.0, p)
            self._torques[suffix] = (drive, brake)
            return drive - brake
        raise ColumnsError(f"missing column torque{suffix} (or brake_pressure{suffix})")

    def _unseen(self, t: np.ndarray, suffixes: tuple[str, ...]) -> np.ndarray:
        """How far each wheel's torque may have moved since its sources' frames, at every row
        (D30): the TorqueFrames the daemon's tick steps, stepped row by row."""
        prev = self._t_prev if self._t_prev is not None else float(t[0]) if len(t) else 0.0
        if self._torque_frames is None:
            self._torque_frames = kernel.CompiledTorqueFrames(len(suffixes)) \
                if self.backend != "python" and kernel.available() \
                else TorqueFrames(2, len(suffixes))
        if isinstance(self._torque_frames, kernel.CompiledTorqueFrames):  # (the same bits)
            return self._torque_frames.run(
                t, np.array([self._frames[s][0] for s in suffixes], dtype=np.float64),
                np.array([self._frames[s][1] for s in suffixes], dtype=np.float64), prev)
        step = self._torque_frames.step
        brake = np.array([self._frames[s][0] for s in suffixes]).T.tolist()
        drive = np.array([self._frames[s][1] for s in suffixes]).T.tolist()
        out = np.zeros((len(t), len(suffixes)))
        for k, tk in enumerate(t.tolist()):
            out[k] = step(tk - prev, (brake[k], drive[k]))
            prev = tk
        return out.T

    def _run_restarting(self, cols: dict[str, np.ndarray], t: np.ndarray, omega: np.ndarray,
                        torque: np.ndarray, unseen: np.ndarray) -> dict[str, np.ndarray]:
        """The estimator's run, started over where a car's bus defines the wheel torque again
        after it did not (``torque_defined`` 0 -> 1, as the daemon does): what the observers
        made of a torque that was not the wheels' is not carried into the estimate."""
        assert self._est is not None
        known = cols.get("torque_defined")
        if known is None:
            return self._est.run(t, omega, torque, self._t_prev, unseen)
        was = np.concatenate([[self._known_last], known[:-1]]) if len(known) else known
        cuts = [0, *np.nonzero((known == 1.0) & (was == 0.0))[0].tolist(), len(t)]
        parts, t_prev = [], self._t_prev
        for a, b in itertools.pairwise(cuts):
            if a and a < b:
                self._est.reset()
            if a < b:
                parts.append(self._est.run(t[a:b], omega[:, a:b], torque[:, a:b], t_prev,
                                           unseen[:, a:b]))
                t_prev = float(t[b - 1])
        if len(known):
            self._known_last = float(known[-1])
        if len(parts) == 1:
            return parts[0]
        return {k: np.concatenate([p[k] for p in parts], axis=-1) for k in parts[0]}

    def _reference(self) -> WheelSpeedReference:
        """The wheel-speed reference (made once): a bus without torque, or a car's torque
        unknown for the moment."""
        if self._ref is None:
            radius = (self.params or ObserverParams()).radius
            self._ref = WheelSpeedReference(ReferenceParams(radius=radius))
        return self._ref

    @property
    def description(self) -> str:
        """What estimates, for a summary line (once the first rows are fed)."""
        if not self.torque:
            return "wheel-speed reference (no torque on this bus)"
        return self._est.description if self._est is not None else ""

    def feed(self, cols: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """The estimates of the next rows (see :func:`estimate_columns`)."""
        suffixes = wheel_layout(cols)
        t = np.asarray(cols["t"], dtype=np.float64)
        if not np.all(np.isfinite(t)) or np.any(np.diff(t) < 0) or (
                len(t) and self._t_prev is not None and t[0] < self._t_prev):
            raise ColumnsError("column t must be finite and non-decreasing")
        omega = np.array([cols[f"omega{s}"] for s in suffixes], dtype=np.float64)
        t_prev = self._t_prev
        wheel_torque: np.ndarray | None = None  # (4, rows), N m, held
        if self.torque:
            if self._est is None:
                self._est = make_estimator(self.params, fixed=self.fixed, backend=self.backend,
                                           brake_gain=self.brake_gain)
            wheel_torque = np.array([self._wheel_torque(cols, s) for s in suffixes],
                                    dtype=np.float64)
            res = self._run_restarting(cols, t, omega, wheel_torque, self._unseen(t, suffixes))
            # the fused speed is trusted unless every wheel is dead-reckoned (vehicle.step)
            res["v_valid"] = ~np.all(res["health"] & int(Health.DEAD_RECKONED) != 0, axis=0)
        else:
            res = self._reference().run(t, omega, t_prev=self._t_prev)
        if "torque_known" in cols and self.torque:  # the daemon's: no force VALID, and the
            unknown = cols["torque_known"] == 0.0  # speed from the wheel speeds alone, where
            ref = self._reference().run(t, omega, t_prev=t_prev)  # the torque is not known
            for k in ("v_hat", "v_valid", "slip_hat"):
                res[k] = np.where(unknown, np.asarray(ref[k], dtype=res[k].dtype), res[k])
            res["health"] = np.where(unknown, (res["health"] & ~int(Health.VALID))
                                     | int(Health.STALE), res["health"])
        if "accel" in cols and len(suffixes) == 4:
            accel = np.asarray(cols["accel"], dtype=np.float64)
            self._aid.run_columns(t, accel, omega, res, t_prev, wheel_torque)
            if self.torque:
                drive = np.sum([self._torques[s][0] for s in suffixes], axis=0)
                brake = np.sum([self._torques[s][1] for s in suffixes], axis=0)
                known = cols.get("torque_known", np.ones(len(t)))
                rows = cols["wheel_speed_row"] == 1.0 if "wheel_speed_row" in cols \
                    else np.ones(len(t), dtype=bool)  # (a bus log's estimates' rows)
                calibration_columns(self.calibration, t[rows], accel[rows],
                                    {k: v[..., rows] for k, v in res.items()},
                                    omega[:, rows], drive[rows], brake[rows], known[rows],
                                    self._t_cal)
                if rows.any():
                    self._t_cal = float(t[rows][-1])
                self.calibrated = True
        if len(t):
            self._t_prev = float(t[-1])
        if "reverse" in cols:  # backwards: nothing is VALID (the wheel speeds' magnitude was used)
            back = cols["reverse"] == 1.0
            res["v_valid"] = res["v_valid"] & ~back
            res["health"] = np.where(back, (res["health"] & ~int(Health.VALID))
                                     | int(Health.STALE), res["health"])
        if self._grip is None:
            self._grip = make_grip(self._grip_params, len(suffixes), self.backend)
        grip = self._grip.run_columns(t, res["F_hat"], omega, res["health"], res["v_hat"],
                                      cols.get("accel"), t_prev)
        out = {"t": t, "v_hat": res["v_hat"], "v_valid": res["v_valid"].astype(np.float64)}
        for i, s in enumerate(suffixes):
            if s:
                out[f"v_hat{s}"] = res["v_wheel"][i]
            out[f"F_hat{s}"] = res["F_hat"][i]
            out[f"slip_hat{s}"] = res["slip_hat"][i]
            out[f"health{s}"] = res["health"][i]
            for name in GRIP_COLUMNS:
                out[f"{name}{s}"] = grip[name][i]
        out["surface"] = grip["car_surface"]
        return out


def estimate_columns(cols: dict[str, np.ndarray], params: ObserverParams | None = None,
                     brake_gain: float = DEFAULT_BRAKE_GAIN, *, fixed: bool = False,
                     backend: Backend = "auto", torque: bool = True) -> dict[str, np.ndarray]:
    """Estimates for every input row: ``t, v_hat, v_valid`` and per wheel ``F_hat, v_hat,
    slip_hat, health`` (suffixed for four wheels), from a fresh estimator
    (:func:`make_estimator`'s ``fixed`` and ``backend``: the compiled kernel when built, the
    same numbers bit for bit). ``torque=False``: the input has no wheel torque (a car whose bus
    carries none): the speed from the wheel speeds alone, no force (F_hat NaN, health STALE).
    A ``reverse`` column (1: the car reverses) takes VALID and v_valid away on its rows, a
    ``torque_known`` column (0: a car's wheel torque is not known there) the forces' VALID
    and v_valid."""
    wheel_layout(cols)
    if len(cols["t"]) == 0:
        raise ColumnsError("no rows")
    return StreamEstimator(params, brake_gain, fixed=fixed, backend=backend,
                           torque=torque).feed(cols)
