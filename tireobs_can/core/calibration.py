"""The profile's torque scales and rolling resistance learnt while the car drives, from the
forces' balance against the accelerometer (pure, no I/O, no clock): the online twin of
``tireobs-can calibrate``, on its equation (docs/observer.md D27).

Summed over the four wheels, the wheel equation J w' = T - r F and the car's balance sum F =
M a + Cx v^2 + F_roll (``a`` the accelerometer's reading, the grade in it) give, were the true
torques k_d D+ + D- - k_b B (D+ the profile's drive torque at the wheels while it pulls, D-
while the engine drags, B its brake torque),

    y = M a + Cx v^2 + J sum w'/r - D-/r = k_d D+/r - k_b B/r - F_roll.

Not the observers' forces: their sliding-mode injection carries part of a torque's error, and
a fit on them found 1.12 of a drive torque 1.2 times the profile's. Each ``sample_time`` s of
ticks that may enter (the torque known, the speed the wheels', moving, not past the tires'
linear range, no wheel locked or stale) gives one sample: the means of y and of the
regressors, w' as the wheel speeds' change over the sample (no derivative of a noisy signal).
A recursive least squares weighs the last ``memory`` s of samples (older ones fade),
regularised by the profile's values: what the drives do not excite (no braking yet) stays the
profile's, with its prior uncertainty. A value is *known* once its standard error is under
``known``, and is kept within ``BOUNDS``: beyond, the drive or the profile is wrong in a way
no scale fixes, and it is reported at its bound, not known. Nothing here changes the
estimates: the values go on the diag page and in the replay's summary, and ``tireobs-can
calibrate`` writes them into a profile.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from tireobs_can.core.acceleration import accel_params
from tireobs_can.core.params import ObserverParams
from tireobs_can.core.types import Health, VehicleEstimate

PARAMETERS = ("drive", "brake", "rolling")  # k_d, k_b (scales of the profile's), F_roll (N)
# what a drive may move: beyond, the drive or the profile is wrong in a way no scale fixes
BOUNDS = {"drive": (0.5, 1.5), "brake": (0.2, 5.0), "rolling": (0.0, 1000.0)}
MIN_SPEED = 3.0  # m/s: below, the drag and the standing wheels make no balance
MAX_ACCEL = 4.0  # m/s^2: harder is past the tires' linear range (slip, pitch)
# a wheel in one of these has no force to balance (the observers' UNCONVERGED is no reason:
# a mistuned torque is what makes it, and what is to be learnt)
UNUSABLE = Health.STALE | Health.LOCKED | Health.STANDSTILL | Health.RESET | Health.SATURATED


@dataclass(frozen=True)
class CalibrationParams:
    mass: float = 1600.0  # M, kg: the car's
    drag: float = 1.2  # Cx, N s^2/m^2
    radius: float = 0.3  # m
    inertia: float = 1.3  # J, kg m^2: a wheel's
    rolling: float = 0.0  # N: the profile's F_roll (the prior's)
    sample_time: float = 0.1  # s of ticks a sample averages (the reading's noise, the lags)
    memory: float = 600.0  # s of samples: older ones weigh less, by e^-1 each memory
    noise: float = 100.0  # N: a sample's balance error, at least (the data's weight)
    prior: tuple[float, float, float] = (0.2, 0.5, 500.0)  # the profile's uncertainty
    known: tuple[float, float, float] = (0.02, 0.05, 50.0)  # standard error once known


def calibration_params(params: ObserverParams, rolling: float = 0.0) -> CalibrationParams:
    """The car the accelerometer's aid balances (:func:`accel_params`), the wheel's inertia."""
    car = accel_params(params, rolling)
    return CalibrationParams(mass=car.mass, drag=car.drag, radius=car.radius,
                             inertia=params.inertia, rolling=car.rolling)


@dataclass(frozen=True)
class Calibration:
    """The values learnt so far: each with its standard error, known or not."""

    value: tuple[float, float, float]  # k_d, k_b, F_roll (N), within BOUNDS
    sigma: tuple[float, float, float]
    known: tuple[bool, bool, bool]  # standard error under ``known`` and not at a bound
    bounded: tuple[bool, bool, bool]  # the fit went beyond BOUNDS
    seconds: float  # s of samples learnt from
    rms: float  # N: the samples' balance error with the values learnt (NaN: no sample yet)

    def get(self, name: str) -> float | None:
        """A value by name (``drive``, ``brake``, ``rolling``) where it is known, else None."""
        i = PARAMETERS.index(name)
        return self.value[i] if self.known[i] else None


class OnlineCalibration:
    """:class:`Calibration` one tick at a time (``step``); bounded work a tick."""

    def __init__(self, params: CalibrationParams | None = None) -> None:
        self.p = params or CalibrationParams()
        self.reset()

    def reset(self) -> None:
        p = self.p
        self.theta0 = (1.0, 1.0, p.rolling)  # k_d, k_b and F_roll a priori: the profile's
        self.prec0 = tuple(1.0 / (s * s) for s in p.prior)
        # the samples' normal equations, faded: A (upper triangle a00 a01 a02 a11 a12 a22), b
        self.a = [0.0] * 6
        self.b = [0.0] * 3
        self.theta = self.theta0
        self.cov = tuple(s * s for s in p.prior)  # the diagonal of A^-1
        self.err2 = p.noise * p.noise  # the residuals' faded mean square
        self.seconds, self.samples = 0.0, 0
        self.last_reading = (-math.inf, math.nan)  # calibration_columns': (t, a), held
        self._window()

    def _window(self) -> None:
        self.t = self.sy = self.sd = self.sb = 0.0  # the sample's span and integrals
        self.w0 = math.nan  # the wheel speeds' sum at its start (rad/s)

    def step(self, dt: float, a: float, est: VehicleEstimate, wheel_speed: Sequence[float],
             drive: float, brake: float, torque_known: bool) -> None:
        """One tick: ``a`` the accelerometer's fresh reading (m/s^2, NaN: none), ``est`` the
        observers' estimate (after the accelerometer's aid: its speed, and the wheels' health),
        ``wheel_speed`` the latest measured wheel speeds (rad/s), ``drive`` the drive torque at
        the wheels and ``brake`` the brake torque (N m, summed over the wheels, brake
        positive), ``torque_known`` that the bus gave both."""
        usable = len(est.wheels) == 4 and est.v_valid
        for e in est.wheels:
            if e.health & UNUSABLE:
                usable = False
        w = 0.0
        for x in wheel_speed:
            w += x
        self.add(dt, a, est.v, usable, w, drive, brake, torque_known)

    def add(self, dt: float, a: float, v: float, usable: bool, wheel_speed: float,
            drive: float, brake: float, torque_known: bool) -> None:
        """:meth:`step` of the estimate's parts: its speed (m/s), whether it may enter (the
        speed valid, no wheel unusable), the wheel speeds' sum (rad/s)."""
        p = self.p
        if dt <= 0.0:  # (two rows at one time)
            return
        if not (torque_known and usable and v >= MIN_SPEED and abs(a) <= MAX_ACCEL
                and math.isfinite(drive) and math.isfinite(brake)
                and math.isfinite(wheel_speed)):  # (a NaN reading fails abs(a) <= MAX_ACCEL)
            self._window()  # a sample is whole or nothing
            return
        if math.isnan(self.w0):  # the sample starts at this tick's wheel speeds
            self.w0 = wheel_speed
            return
        self.t += dt  # (means over time: a log's rows come at its frames' times)
        self.sy += dt * (p.mass * a + p.drag * v * v - min(drive, 0.0) / p.radius)
        self.sd += dt * max(drive, 0.0)
        self.sb += dt * brake
        if self.t >= p.sample_time:
            k = 1.0 / self.t
            wdot = (wheel_speed - self.w0) * k  # the four wheels' summed acceleration
            y = self.sy * k + p.inertia * wdot / p.radius
            self._learn(y, (self.sd * k / p.radius, -self.sb * k / p.radius, -1.0), self.t)
            self._window()
            self.w0 = wheel_speed  # the next sample starts here

    def _learn(self, y: float, x: tuple[float, float, float], span: float) -> None:
        """One sample into the faded normal equations, and the values they give now: the
        samples weighed by the inverse of their error's mean square (measured, at least
        ``noise``), the profile's values by their prior's."""
        p = self.p
        fade = math.exp(-span / p.memory)
        a, b = self.a, self.b
        for n, (i, j) in enumerate(((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))):
            a[n] = fade * a[n] + x[i] * x[j]
        for i in range(3):
            b[i] = fade * b[i] + x[i] * y
        self.seconds += span
        w = 1.0 / max(self.err2, p.noise * p.noise)
        q0, q1, q2 = self.prec0
        t0 = self.theta0
        m = (w * a[0] + q0, w * a[1], w * a[2], w * a[3] + q1, w * a[4], w * a[5] + q2)
        th, self.cov = _solve3(m, (w * b[0] + q0 * t0[0], w * b[1] + q1 * t0[1],
                                   w * b[2] + q2 * t0[2]))
        self.theta = th
        e = y - (x[0] * th[0] + x[1] * th[1] + x[2] * th[2])
        self.samples += 1  # the residuals' mean square: over the last minute, or all so far
        self.err2 += max(1.0 / self.samples, 1.0 - math.exp(-span / 60.0)) * (e * e - self.err2)

    @property
    def calibration(self) -> Calibration:
        raw = self.theta
        sigma = tuple(math.sqrt(max(c, 0.0)) for c in self.cov)
        value, bounded, known = [], [], []
        for name, x, s, ok in zip(PARAMETERS, raw, sigma, self.p.known):
            lo, hi = BOUNDS[name]
            value.append(min(max(x, lo), hi))
            bounded.append(not lo - 2.0 * s <= x <= hi + 2.0 * s)  # (a bound itself may be
            # the truth: no rolling resistance)
            known.append(s <= ok and not bounded[-1])
        rms = math.sqrt(self.err2) if self.samples else math.nan
        return Calibration(tuple(value), sigma, tuple(known), tuple(bounded),  # type: ignore[arg-type]
                           self.seconds, rms)


def _solve3(m: tuple[float, ...], r: tuple[float, float, float]
            ) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """x of the symmetric positive definite M x = r (M's upper triangle m00 m01 m02 m11 m12
    m22) and the diagonal of M^-1, by the adjugate: three unknowns, no allocation."""
    m00, m01, m02, m11, m12, m22 = m
    c00 = m11 * m22 - m12 * m12
    c01 = m02 * m12 - m01 * m22
    c02 = m01 * m12 - m02 * m11
    c11 = m00 * m22 - m02 * m02
    c12 = m01 * m02 - m00 * m12
    c22 = m00 * m11 - m01 * m01
    det = m00 * c00 + m01 * c01 + m02 * c02  # > 0: the prior alone makes M definite
    k = 1.0 / det
    x = ((c00 * r[0] + c01 * r[1] + c02 * r[2]) * k,
         (c01 * r[0] + c11 * r[1] + c12 * r[2]) * k,
         (c02 * r[0] + c12 * r[1] + c22 * r[2]) * k)
    return x, (c00 * k, c11 * k, c22 * k)


def calibration_columns(cal: OnlineCalibration, t: np.ndarray, accel: np.ndarray,
                        res: dict[str, np.ndarray], omega: np.ndarray, drive: np.ndarray,
                        brake: np.ndarray, known: np.ndarray, t_prev: float | None = None,
                        stale: float = 0.1) -> None:
    """:meth:`OnlineCalibration.step` over a run's rows, as the daemon steps it: ``res`` the
    estimates after the accelerometer's aid (``v_hat, v_valid, health``), ``accel`` one reading
    a row (NaN: none new; the last one used for ``stale`` s), ``omega`` (4, rows) the measured
    wheel speeds, ``drive`` and ``brake`` the wheels' summed torques (N m, brake positive),
    ``known`` 1 where the bus gave them."""
    health = np.asarray(res["health"], dtype=np.int64)
    usable = np.all(health & int(UNUSABLE) == 0, axis=0) & (np.asarray(res["v_valid"]) != 0)
    wheels = np.sum(omega, axis=0)
    prev = t_prev if t_prev is not None else (float(t[0]) if len(t) else 0.0)
    last = cal.last_reading
    for k in range(len(t)):
        tk = float(t[k])
        if math.isfinite(accel[k]):
            last = (tk, float(accel[k]))
        a = last[1] if tk - last[0] <= stale else math.nan
        cal.add(tk - prev, a, float(res["v_hat"][k]), bool(usable[k]), float(wheels[k]),
                float(drive[k]), float(brake[k]), bool(known[k]))
        prev = tk
    cal.last_reading = last
