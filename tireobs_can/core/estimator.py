"""The estimator of a car: one type whatever runs underneath.

    est = make_estimator(params, backend="auto")
    estimate = est.step(dt, wheel_speeds, brake_pressures, drive_torques)   # one tick
    columns = est.run(t, omega, torque)                                    # a whole run

``backend="c"`` is the compiled kernel, the integer step of ``fxp.c`` the ECU runs too (what a
replay computes is what the ECU computes, bit for bit); ``"python"`` is the float reference
(observer.py, the equations as written, about 20 times slower, within 0.1 N of the kernel:
docs/accuracy.md). ``"auto"`` runs the kernel when it was built and loads, else the reference,
with a warning that says why. ``fixed=True`` insists on the integer arithmetic: the kernel.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from typing import Literal, Protocol

import numpy as np

from tireobs_can.core import kernel
from tireobs_can.core.acceleration import AccelerationAid, AccelParams
from tireobs_can.core.friction import FrictionEstimator, FrictionParams, Grip
from tireobs_can.core.params import DEFAULT_BRAKE_GAIN, FusionParams, ObserverParams
from tireobs_can.core.types import VehicleEstimate
from tireobs_can.core.vehicle import VehicleEstimator
from tireobs_can.errors import ConfigError

Backend = Literal["auto", "c", "python"]
KERNEL = "compiled fixed-point kernel (fxp.c)"
REFERENCE = "Python float reference (slow)"


def observer_description() -> str:
    """What ``backend="auto"`` runs in this install, and why when it is not the kernel."""
    return KERNEL if kernel.available() else f"{REFERENCE}: kernel {kernel.WHY_NOT}"


class _Vehicle(Protocol):
    """What both backends do (kernel.CompiledVehicle, vehicle.VehicleEstimator)."""

    def reset(self) -> None: ...

    def step(self, dt: float, wheel_speed: Sequence[float | None],
             brake_pressure: Sequence[float], drive_torque: Sequence[float],
             unseen: Sequence[float] | None = None) -> VehicleEstimate: ...

    def run(self, t: np.ndarray, omega: np.ndarray, torque: np.ndarray,
            t_prev: float | None = None, unseen: np.ndarray | None = None
            ) -> dict[str, np.ndarray]: ...


class Aid(Protocol):
    """The accelerometer aid, either backend (acceleration.AccelerationAid, kernel.CompiledAid)."""

    def reset(self) -> None: ...

    def reading(self, a: float) -> None: ...

    def step(self, dt: float, est: VehicleEstimate, wheel_speed: Sequence[float],
             torque: Sequence[float] | None = None) -> VehicleEstimate: ...

    def run_columns(self, t: np.ndarray, accel: np.ndarray, omega: np.ndarray,
                    res: dict[str, np.ndarray], t_prev: float | None = None,
                    torque: np.ndarray | None = None) -> None: ...


def make_aid(params: AccelParams, backend: Backend = "auto") -> Aid:
    """The accelerometer aid: compiled (aid.c) where the kernel is, else its reference (the
    same numbers bit for bit, tests/core/test_aid_kernel.py)."""
    if backend != "python" and kernel.available():
        return kernel.CompiledAid(params)
    return AccelerationAid(params)


class GripEstimator(Protocol):
    """The road's grip, either backend (friction.FrictionEstimator, kernel.CompiledFriction)."""

    def reset(self) -> None: ...

    def step(self, dt: float, force: Sequence[float], wheel_speed: Sequence[float],
             health: Sequence[int], v: float, accel: float = math.nan) -> Grip: ...

    def run_columns(self, t: np.ndarray, force: np.ndarray, wheel_speed: np.ndarray,
                    health: np.ndarray, v: np.ndarray, accel: np.ndarray | None = None,
                    t_prev: float | None = None) -> dict[str, np.ndarray]: ...


def make_grip(params: FrictionParams, wheels: int = 4, backend: Backend = "auto"
              ) -> GripEstimator:
    """The road's grip: compiled (friction.c) where the kernel is, else its reference (the
    same numbers bit for bit, tests/core/test_friction.py)."""
    if backend != "python" and kernel.available():
        return kernel.CompiledFriction(params, wheels)
    return FrictionEstimator(params, wheels)


class Estimator:
    """The car's four wheel observers and their fused speed.

    ``step`` is one tick: ``dt`` s since the previous one, the four wheel speeds (rad/s, None or
    NaN for a lost sample), brake pressures (bar) and drive torques (N m), FL FR RL RR, and
    optionally how far each wheel's torque may have moved since its frames (N m,
    core/torque_frames.py: D30).
    ``run`` is a whole recorded run: ``t`` (rows), wheel speed and wheel torque (N m, braking
    negative) as (wheels, rows) arrays with 1 or 4 wheels (``unseen`` likewise); it returns
    ``v_hat`` (rows) and ``F_hat``, ``v_wheel``, ``slip_hat``, ``health`` (wheels, rows), and
    leaves the estimator where the run ended: a run fed in chunks passes each chunk's
    ``t_prev``, the last time of the one before, and gets the numbers of the whole run.
    """

    def __init__(self, impl: _Vehicle, params: ObserverParams, brake_gain: float,
                 backend: Literal["c", "python"]) -> None:
        self._impl = impl
        self.params = params
        self.brake_gain = brake_gain
        self.backend = backend
        self.fixed = backend == "c"  # the kernel's arithmetic is integer, the reference's float

    def step(self, dt: float, wheel_speed: Sequence[float | None],
             brake_pressure: Sequence[float], drive_torque: Sequence[float],
             unseen: Sequence[float] | None = None) -> VehicleEstimate:
        return self._impl.step(dt, wheel_speed, brake_pressure, drive_torque, unseen)

    def run(self, t: np.ndarray, omega: np.ndarray, torque: np.ndarray,
            t_prev: float | None = None, unseen: np.ndarray | None = None
            ) -> dict[str, np.ndarray]:
        omega, torque = np.atleast_2d(omega), np.atleast_2d(torque)
        if omega.shape[0] not in (1, 4) or omega.shape != torque.shape or \
                omega.shape[1] != len(t):
            raise ValueError(f"run: omega {omega.shape} and torque {torque.shape} must be "
                             f"(1 or 4 wheels, {len(t)} rows)")
        if unseen is not None:
            unseen = np.atleast_2d(np.asarray(unseen, dtype=np.float64))
            if unseen.shape != torque.shape:
                raise ValueError(f"run: unseen {unseen.shape} must be as torque "
                                 f"{torque.shape}")
        return self._impl.run(np.asarray(t, dtype=np.float64), omega, torque, t_prev, unseen)

    def reset(self) -> None:
        """Every wheel back to waiting for its first wheel speed."""
        self._impl.reset()

    @property
    def description(self) -> str:
        """Which observer runs, for a log line."""
        return KERNEL if self.backend == "c" else REFERENCE

    def __repr__(self) -> str:
        return f"Estimator(backend={self.backend!r}, fixed={self.fixed})"


def make_estimator(params: ObserverParams | None = None, *, fixed: bool = False,
                   backend: Backend = "auto", brake_gain: float = DEFAULT_BRAKE_GAIN,
                   fusion: FusionParams | None = None) -> Estimator:
    """The car's estimator: the compiled kernel, or the float reference (see above)."""
    params = params or ObserverParams()
    if backend not in ("auto", "c", "python"):
        raise ConfigError(f"backend: {backend!r} is not one of auto, c, python")
    if fixed and backend == "python":
        raise ConfigError("fixed_point: the integer observer is the compiled kernel's; "
                          "backend python is the float reference")
    if (backend == "c" or fixed) and not kernel.available():
        raise ConfigError(f"backend: the compiled kernel is unavailable ({kernel.WHY_NOT})")
    if backend != "python" and kernel.available():
        return Estimator(kernel.CompiledVehicle(params, brake_gain, fusion), params, brake_gain,
                         "c")
    if backend == "auto":
        warnings.warn(f"the compiled kernel is unavailable ({kernel.WHY_NOT}): the float "
                      "reference runs, about 20 times slower", RuntimeWarning, stacklevel=2)
    return Estimator(VehicleEstimator(params, brake_gain, fusion), params, brake_gain, "python")
