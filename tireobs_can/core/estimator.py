"""The estimator of a car: one type whatever runs underneath (C or Python, float or fixed).

    est = make_estimator(params, fixed=False, backend="auto")
    estimate = est.step(dt, wheel_speeds, brake_pressures, drive_torques)   # one tick
    columns = est.run(t, omega, torque)                                    # a whole run

``backend="auto"`` runs the compiled kernel when it was built and loads, else the Python
reference (the same numbers, bit for bit, about 20 times slower); ``"c"`` insists on the kernel,
``"python"`` on the reference. ``fixed=True`` is the one way to ask for the integer observers.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal, Protocol

import numpy as np

from tireobs_can.core import kernel
from tireobs_can.core.observer import ObserverParams
from tireobs_can.core.types import VehicleEstimate
from tireobs_can.core.vehicle import DEFAULT_BRAKE_GAIN, FusionParams, VehicleEstimator
from tireobs_can.errors import ConfigError

Backend = Literal["auto", "c", "python"]


class _Vehicle(Protocol):
    """What both backends do (kernel.CompiledVehicle, vehicle.VehicleEstimator)."""

    def reset(self) -> None: ...

    def step(self, dt: float, wheel_speed: Sequence[float | None],
             brake_pressure: Sequence[float], drive_torque: Sequence[float]
             ) -> VehicleEstimate: ...

    def run(self, t: np.ndarray, omega: np.ndarray, torque: np.ndarray,
            t_prev: float | None = None) -> dict[str, np.ndarray]: ...


class Estimator:
    """The car's four wheel observers and their fused speed.

    ``step`` is one tick: ``dt`` s since the previous one, the four wheel speeds (rad/s, None or
    NaN for a lost sample), brake pressures (bar) and drive torques (N m), FL FR RL RR.
    ``run`` is a whole recorded run: ``t`` (rows), wheel speed and wheel torque (N m, braking
    negative) as (wheels, rows) arrays with 1 or 4 wheels; it returns ``v_hat`` (rows) and
    ``F_hat``, ``v_wheel``, ``slip_hat``, ``health`` (wheels, rows), and leaves the estimator
    where the run ended: a run fed in chunks passes each chunk's ``t_prev``, the last time of
    the one before, and gets the numbers of the whole run.
    """

    def __init__(self, impl: _Vehicle, params: ObserverParams, brake_gain: float,
                 fixed: bool, backend: Literal["c", "python"]) -> None:
        self._impl = impl
        self.params = params
        self.brake_gain = brake_gain
        self.fixed = fixed
        self.backend = backend

    def step(self, dt: float, wheel_speed: Sequence[float | None],
             brake_pressure: Sequence[float], drive_torque: Sequence[float]) -> VehicleEstimate:
        return self._impl.step(dt, wheel_speed, brake_pressure, drive_torque)

    def run(self, t: np.ndarray, omega: np.ndarray, torque: np.ndarray,
            t_prev: float | None = None) -> dict[str, np.ndarray]:
        omega, torque = np.atleast_2d(omega), np.atleast_2d(torque)
        if omega.shape[0] not in (1, 4) or omega.shape != torque.shape or \
                omega.shape[1] != len(t):
            raise ValueError(f"run: omega {omega.shape} and torque {torque.shape} must be "
                             f"(1 or 4 wheels, {len(t)} rows)")
        return self._impl.run(np.asarray(t, dtype=np.float64), omega, torque, t_prev)

    def reset(self) -> None:
        """Every wheel back to waiting for its first wheel speed."""
        self._impl.reset()

    @property
    def description(self) -> str:
        """Which observers run, for a log line: "compiled float observers" and the like."""
        kind = "fixed-point" if self.fixed else "float"
        return f"{'compiled' if self.backend == 'c' else 'Python'} {kind} observers"

    def __repr__(self) -> str:
        return f"Estimator(backend={self.backend!r}, fixed={self.fixed})"


def make_estimator(params: ObserverParams | None = None, *, fixed: bool = False,
                   backend: Backend = "auto", brake_gain: float = DEFAULT_BRAKE_GAIN,
                   fusion: FusionParams | None = None) -> Estimator:
    """The car's estimator: float or fixed point, on the compiled kernel or in Python."""
    params = params or ObserverParams()
    if backend not in ("auto", "c", "python"):
        raise ConfigError(f"backend: {backend!r} is not one of auto, c, python")
    if backend == "c" and not kernel.available():
        raise ConfigError(f"backend: the compiled kernel is unavailable ({kernel.WHY_NOT})")
    if backend != "python" and kernel.available():
        return Estimator(kernel.CompiledVehicle(params, brake_gain, fusion, fixed), params,
                         brake_gain, fixed, "c")
    return Estimator(VehicleEstimator(params, brake_gain, fusion, fixed), params, brake_gain,
                     fixed, "python")
