"""The vehicle speed from the wheel speeds alone, for a car whose bus carries no torque (pure).

Without the torque the wheel equation says nothing about the force, so the sliding-mode observer
has nothing to work with (run with a zero torque it dead-reckons the speed 0.9-1.4 m/s wrong in
braking, docs/vehicles.md). What the wheel speeds alone do tell is the speed while the tires
barely slip. This estimator gives the mean speed of one axle (accelerating the slower one,
braking the faster one: the axle that slips less), rate-limited as an ABS reference is and
lightly low-passed, and calls it valid only after ``settle`` s in a row of

    |(FL - FR) - (RL - RR)| <= gate    a turn makes both axles' left-right difference alike
    |front - rear| <= gate             the axles agree
    |axle - rate-limited axle| <= gate no wheel slows or speeds up faster than a car can
    -decel_valid <= acceleration <= accel_valid      gate = max(agree_abs, agree_rel * v)

or once four standing wheels can be a standing car (the car had time to stop from the speed
it last had for sure: a car sliding on locked wheels looks the same for a while).

Its error when valid is the slip the reference axle's tires need for that acceleration (about
0.6 % of the speed, docs/vehicles.md) plus the rolling radius's calibration: the promise is
0.15 m/s or 1 % of the speed. Forces are not estimated: every wheel goes out with force 0 and
health STALE (an input the force needs is missing), never VALID.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from tireobs_can.core.params import MAX_SPEED
from tireobs_can.core.types import Health, VehicleEstimate, WheelEstimate
from tireobs_can.core.vehicle import run_columns


@dataclass(frozen=True)
class ReferenceParams:
    radius: float = 0.3  # m: wheel speed omega to r*omega
    agree_abs: float = 0.3  # m/s: the four wheels within this ...
    agree_rel: float = 0.02  # ... or this fraction of the speed of each other
    # Beyond these the reference axle slips measurably: accelerating, the slower axle (an
    # undriven one barely slips); braking, the faster one (the rear, braked less) - about 0.6 %
    # of the speed at 2 m/s^2 with a slip stiffness of 20 per unit slip (docs/vehicles.md).
    accel_valid: float = 2.5  # m/s^2
    decel_valid: float = 2.0  # m/s^2
    accel_time: float = 0.08  # s: time constant of the acceleration's low-pass
    settle: float = 0.2  # s the conditions must hold before the speed is valid
    standstill: float = 0.3  # m/s: every wheel slower than this is a standing car
    low_speed: float = 0.5  # m/s: slip denominator floor (as the observers')
    max_interval: float = 0.2  # s: a longer gap between samples starts the settling over
    decel_max: float = 12.0  # m/s^2: the speed falls no faster (wheels that do are locking)
    accel_max: float = 6.0  # m/s^2: nor rises faster (wheels that do are spinning)
    decel_stop: float = 1.0  # m/s^2: the least deceleration of a car sliding to a stop
    smooth_time: float = 0.02  # s: time constant of the speed's low-pass


class WheelSpeedReference:
    """The car's speed and the wheels' slips from four wheel speeds (no torque, no force)."""

    backend = "python"
    fixed = False
    description = "wheel-speed reference (no wheel torque on this bus)"

    def __init__(self, params: ReferenceParams | None = None) -> None:
        self.p = params or ReferenceParams()
        self.reset()

    def reset(self) -> None:
        self.v = 0.0
        self.accel = 0.0
        self.ok_for = 0.0
        self.still_for = 0.0  # s every wheel has stood
        # the speed when it was last valid; none yet: as fast as a car goes (a car first seen on
        # locked wheels stands only once it can have stopped from any speed)
        self.v_last_valid = MAX_SPEED
        self.since = math.inf  # s since the last complete sample
        self.has_sample = False
        self.valid = False
        self._r = [0.0] * 4

    def step(self, dt: float, wheel_speed: Sequence[float | None],
             brake_pressure: Sequence[float] = (), drive_torque: Sequence[float] = (),
             unseen: Sequence[float] | None = None) -> VehicleEstimate:
        """One tick: ``wheel_speed`` FL FR RL RR in rad/s (None/NaN: no new sample); the
        torque's inputs are the observers' signature only."""
        p = self.p
        dt = dt if dt > 0.0 and math.isfinite(dt) else 0.0
        self.since += dt
        r = self._r
        new = True
        for i, w in enumerate(wheel_speed):
            if w is None or not math.isfinite(w):
                new = False
                break
            r[i] = p.radius * abs(w)
        if new:
            self._sample(r)
        elif self.since > p.max_interval:
            self.valid, self.ok_for = False, 0.0
        if self.valid:
            self.v_last_valid = self.v
        v = self.v
        health = Health.STALE | (Health.STANDSTILL if v < p.standstill else Health(0))
        if not self.valid:
            health |= Health.DEAD_RECKONED
        wheels = tuple(WheelEstimate(
            r[i] / p.radius, v, 0.0,
            (r[i] - v) / max(v, r[i], p.low_speed) if self.has_sample else 0.0,
            0.0, 0.0, health) for i in range(4))
        return VehicleEstimate(v, self.valid, 4 if self.valid else 0, wheels)

    def _sample(self, r: list[float]) -> None:
        """A new set of wheel speeds (r*omega, FL FR RL RR)."""
        p = self.p
        fl, fr, rl, rr = r
        front, rear = 0.5 * (fl + fr), 0.5 * (rl + rr)
        # Accelerating, the slower axle slips less (it may be undriven); braking, the faster.
        axle = min(front, rear) if self.accel >= 0.0 else max(front, rear)
        interval, self.since = self.since, 0.0
        gate = max(p.agree_abs, p.agree_rel * axle)
        standing = max(r) < p.standstill
        if self.has_sample and 0.0 < interval <= p.max_interval:
            # No car brakes harder than decel_max: wheels slowing faster are locking, and the
            # speed is carried down at decel_max (the classic ABS reference), not valid.
            target = min(max(axle, self.v - p.decel_max * interval),
                         self.v + p.accel_max * interval)
            # a light low-pass against the sensors' noise (its lag is a * smooth_time)
            v = self.v + min(1.0, interval / p.smooth_time) * (target - self.v)
            a = (v - self.v) / interval
            self.accel += min(1.0, interval / p.accel_time) * (a - self.accel)
            # In a turn the outer wheels run faster, alike on both axles: a wheel that slips
            # breaks that pattern (left-right differences unequal, or the axles apart).
            steady = (abs((fl - fr) - (rl - rr)) <= gate and abs(front - rear) <= gate
                      and abs(axle - target) <= gate
                      and -p.decel_valid <= self.accel <= p.accel_valid)
            self.ok_for = self.ok_for + interval if steady else 0.0
            self.still_for = self.still_for + interval if standing else 0.0
        else:  # the first sample, or after a gap: settle again
            v, self.accel, self.ok_for = axle, 0.0, 0.0
            self.still_for = 0.0
            if standing and not self.has_sample:
                self.v_last_valid = 0.0  # a car that starts standing stands
        self.has_sample = True
        # Four standing wheels are a standing car only once the car can have stopped from the
        # speed it last had for sure (sliding on locked wheels looks the same for a while).
        stopped = standing and self.still_for >= self.v_last_valid / p.decel_stop
        if stopped:
            v = 0.0
        self.v = v
        # (a microsecond of slack: ten 20 ms intervals sum to 0.19999999999999998 s)
        self.valid = stopped or (self.ok_for >= p.settle - 1e-6 and not standing)

    def run(self, t: np.ndarray, omega: np.ndarray, torque: np.ndarray | None = None,
            t_prev: float | None = None) -> dict[str, np.ndarray]:
        """Every row of a run, as :meth:`Estimator.run` gives them (four wheels)."""
        nw, n = omega.shape
        if nw != 4:
            raise ValueError("the wheel-speed reference needs four wheels")
        out = run_columns(4, n)
        out["v_valid"] = np.zeros(n, dtype=bool)
        prev = t_prev if t_prev is not None else t[0] if n else 0.0
        for k in range(n):
            est = self.step(float(t[k] - prev), omega[:, k].tolist())
            prev = t[k]
            out["v_hat"][k] = est.v
            out["v_valid"][k] = est.v_valid
            for i, e in enumerate(est.wheels):
                out["F_hat"][i, k] = math.nan
                out["v_wheel"][i, k] = e.v
                out["slip_hat"][i, k] = e.slip
                out["health"][i, k] = int(e.health)
        return out
