"""Sensor models of the emulated car (pure numpy; randomness from a seeded generator).

The wheel-speed sensor is a tone wheel: an ECU timer stamps each tooth edge with a finite
resolution and reports the speed of the last complete tooth interval. When no edge arrives for
longer than that interval, the reported speed decays as pitch / (time since last edge), so a
locking wheel reads zero instead of holding its last speed (the usual ABS sensor behaviour).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from math import tau

import numpy as np

from firmware_sim.plant import PlantState


@dataclass(frozen=True)
class WheelSpeedSensorConfig:
    model: str = "ideal"  # "ideal" (exact omega) or "tone_wheel"
    teeth: int = 48  # tone-wheel tooth count
    timer_resolution: float = 1e-6  # edge time-stamp quantum, s
    noise_std: float = 0.0  # additive white noise, rad/s
    dropout: float = 0.0  # probability that a sample is lost


class ToneWheel:
    """Times tooth edges from the plant's wheel angle and turns them into a speed reading."""

    def __init__(self, cfg: WheelSpeedSensorConfig, omega0: np.ndarray) -> None:
        self.pitch = tau / cfg.teeth
        self.res = cfg.timer_resolution
        w0 = np.maximum(omega0, 1e-3)
        # History as if the wheel had turned at omega0 before t = 0 (angle starts mid-tooth).
        self.last_edge = -0.5 * self.pitch / w0
        self.prev_edge = self.last_edge - self.pitch / w0
        self.last_tooth = np.zeros(omega0.shape)
        self.prev_tooth = np.full(omega0.shape, -1.0)

    def on_substep(self, t0: float, angle0: np.ndarray, st: PlantState) -> None:
        k0 = np.floor(angle0 / self.pitch)
        k1 = np.floor(st.angle / self.pitch)
        crossed = k1 > k0
        if not crossed.any():
            return
        dangle = np.where(crossed, st.angle - angle0, 1.0)
        frac = np.clip((k1 * self.pitch - angle0) / dangle, 0.0, 1.0)
        t_edge = np.floor((t0 + frac * (st.t - t0)) / self.res) * self.res
        self.prev_edge = np.where(crossed, self.last_edge, self.prev_edge)
        self.prev_tooth = np.where(crossed, self.last_tooth, self.prev_tooth)
        self.last_edge = np.where(crossed, t_edge, self.last_edge)
        self.last_tooth = np.where(crossed, k1, self.last_tooth)

    def crossed(self, wheel: int, t0: float, t1: float, angle0: float, angle1: float) -> None:
        """:meth:`on_substep` of one wheel that crossed an edge, in floats (the same numbers)."""
        k1 = float(math.floor(angle1 / self.pitch))
        frac = min(max((k1 * self.pitch - angle0) / (angle1 - angle0), 0.0), 1.0)
        t_edge = float(math.floor((t0 + frac * (t1 - t0)) / self.res)) * self.res
        self.prev_edge[wheel], self.prev_tooth[wheel] = (self.last_edge[wheel],
                                                          self.last_tooth[wheel])
        self.last_edge[wheel], self.last_tooth[wheel] = t_edge, k1

    def read(self, t: float) -> np.ndarray:
        period = np.maximum(self.last_edge - self.prev_edge, self.res)
        speed = self.pitch * (self.last_tooth - self.prev_tooth) / period
        # No edge for longer than the last interval: the wheel is at most this fast.
        bound = self.pitch / np.maximum(t - self.last_edge, self.res)
        return np.minimum(speed, bound)


@dataclass(frozen=True)
class AccelerometerConfig:
    """The ESC's longitudinal accelerometer: the body's specific force v' + g sin(grade), with
    a zero error and white noise (its own random stream: the other sensors' stay the same)."""

    available: bool = True
    noise: float = 0.05  # m/s^2, standard deviation of a sample
    bias: float = 0.0  # m/s^2, zero error


class SensorSuite:
    """Measurements the car's sensor nodes put on the bus at each sample: of one car (arrays
    (wheels,), one seed) or of a batch (arrays (cars, wheels), one seed a car: each car's noise
    is its own seed's, whatever the batch)."""

    def __init__(
        self,
        wheel_speed: WheelSpeedSensorConfig,
        pressure_noise: float,
        torque_noise: float,
        omega0: np.ndarray,
        seed: int | list[int],
        accelerometer: AccelerometerConfig | None = None,
    ) -> None:
        self.cfg = wheel_speed
        self.pressure_noise = pressure_noise
        self.torque_noise = torque_noise
        seeds = seed if isinstance(seed, list) else [seed]
        self.rngs = [np.random.default_rng(s) for s in seeds]
        self.accel_cfg = accelerometer or AccelerometerConfig()
        self.accel_rngs = [np.random.default_rng([s, 0xACC]) for s in seeds]
        self.batch = omega0.ndim > 1
        self.tone = ToneWheel(wheel_speed, omega0) if wheel_speed.model == "tone_wheel" else None

    def _normal(self, std: float, shape: tuple[int, ...]) -> np.ndarray:
        if not self.batch:
            return self.rngs[0].normal(0.0, std, shape)
        return np.stack([r.normal(0.0, std, shape[1:]) for r in self.rngs])

    def _uniform(self, shape: tuple[int, ...]) -> np.ndarray:
        if not self.batch:
            return self.rngs[0].random(shape)
        return np.stack([r.random(shape[1:]) for r in self.rngs])

    def wheel_speed(self, st: PlantState) -> np.ndarray:
        """Measured wheel speeds, rad/s; NaN marks a dropped sample."""
        w = self.tone.read(st.t) if self.tone is not None else st.omega.copy()
        if self.cfg.noise_std > 0.0:
            w = w + self._normal(self.cfg.noise_std, w.shape)
        if self.cfg.dropout > 0.0:
            w = np.where(self._uniform(w.shape) < self.cfg.dropout, np.nan, w)
        return w

    def brake_pressure(self, p: np.ndarray) -> np.ndarray:
        if self.pressure_noise > 0.0:
            p = p + self._normal(self.pressure_noise, p.shape)
        return np.maximum(p, 0.0)

    def acceleration(self, specific_force: float | np.ndarray) -> float | np.ndarray:
        """The accelerometer's reading (one per car), m/s^2; NaN when the car has none."""
        c = self.accel_cfg
        if not c.available:
            return np.full(np.shape(specific_force), np.nan) if self.batch else math.nan
        if not self.batch:
            return float(specific_force) + c.bias + float(self.accel_rngs[0].normal(0.0, c.noise))
        noise = np.array([r.normal(0.0, c.noise) for r in self.accel_rngs])
        return np.asarray(specific_force) + c.bias + noise

    def drive_torque(self, tq: np.ndarray) -> np.ndarray:
        if self.torque_noise > 0.0:
            tq = tq + self._normal(self.torque_noise, tq.shape)
        return tq
