"""The car's longitudinal accelerometer beside the wheel observers (pure, no I/O, no clock).

An accelerometer on the body reads the specific force along the car,

    a_m = v' + g sin(grade) + bias,

which no wheel can fool: it is how the speed is known while every wheel slips, and the check of
the four forces' sum. Two uses (docs/observer.md#the-accelerometer):

**Speed.** While the wheels give the speed (the estimate's speed is valid), a second-order
complementary filter follows it and learns the reading's offset b = g sin(grade) + bias:

    v_a' = a_m - b + 2 wn (v - v_a),    b' = -wn^2 (v - v_a)        (critically damped, wn)

While no wheel gives it (locked or spinning, the release of a lock) v_a runs on a_m - b alone,
b frozen, and is the car's speed; its error grows with the offset's change since (a grade that
changes, the body's pitch under braking): 0.1 m/s^2 for 2 s is 0.2 m/s. When the wheels give a
speed again it is taken only once it agrees with v_a within ``agree`` plus that growth: a wheel
observer restarted on a wrong speed after a lock says "valid" of a speed that is not.

**Balance.** The tires push the car: sum F = M a_m + Cx v^2 + F_roll (the grade is in a_m; the
rolling resistance is in every wheel's force, as the wheel equation sees it). Both sides are
low-passed alike over ``balance_time``; where they differ by more than

    gate = balance_abs + balance_rel * |M a_m|

for ``balance_hold`` s, no force is VALID (health UNCONVERGED): one of them is wrong, and which
one the balance cannot tell. The gate is the reading's zero error and noise times the mass, and
the mass's own uncertainty.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from tireobs_can.core.params import Gains, ObserverParams, rolls_free
from tireobs_can.core.types import Health, VehicleEstimate, WheelEstimate

G = 9.81
_OBSERVER = ObserverParams()  # the defaults' free-rolling test (D24, D32), for D33's
_GAINS = Gains.from_params(_OBSERVER)


@dataclass(frozen=True)
class AccelParams:
    mass: float = 1600.0  # M, kg: the car's
    drag: float = 1.2  # Cx, N s^2/m^2: the car's aerodynamic drag
    rolling: float = 0.0  # F_roll, N: the four tires' rolling resistance
    radius: float = 0.3  # m: the observers' wheel (the slips in a dead-reckoned speed)
    low_speed: float = 0.5  # m/s: slip denominator floor (as the observers')
    wn: float = 1.0  # rad/s: the speed filter's bandwidth, once the offset is learnt
    learn_time: float = 0.05  # s of quiet valid speed before the offset is known ...
    learn_window: float = 2.0  # ... its mean over this long first, then the filter
    offset_sigma: float = 0.05  # m/s^2: the shortest learning dead-reckons only this well known
    offset_max: float = 3.0  # m/s^2: |b| beyond (a 30 % grade) is a broken sensor
    agree: float = 0.5  # m/s: the wheels' speed taken back within this of v_a ...
    agree_rate: float = 0.15  # ... plus this per s the speed was dead-reckoned
    retake_time: float = 0.3  # s of disagreement before the wheels' speed is taken back
    quiet_accel: float = 1.0  # m/s^2: the offset is learnt only below this acceleration ...
    steady: float = 0.3  # m/s^2 ... within this of its mean over steady_time
    steady_time: float = 0.1  # s
    jump: float = 0.1  # m/s: the wheels' speed moving more in a step is no step to learn from
    rolling_slip: float = 0.03  # every |slip| below: the wheels roll, their speed is the car's
    dead_reckon_max: float = 5.0  # s: then the wheels' speed is taken whatever it is
    stale: float = 0.1  # s without a reading before it is not used
    balance_time: float = 0.05  # s: low-pass of both sides of the balance
    balance_abs: float = 600.0  # N
    balance_rel: float = 0.15
    balance_hold: float = 0.03  # s the balance must fail before the forces lose VALID
    balance_clear: float = 0.1  # s it must hold again before they may be VALID
    balance_memory: float = 0.2  # s a failed balance is remembered while it cannot be checked
    min_speed: float = 2.0  # m/s: below, the drag and the standing wheels make no balance
    # the wheels' speed against the reading since a wheel last rolled free (D33): the
    # observers' free-rolling test (D24, D32), and the offset's error where none is learnt
    free_t: float = _GAINS.free_t  # N m
    free_tv: float = _GAINS.free_tv  # N m m/s
    free_time: float = _OBSERVER.free_time  # s
    offset_prior: float = 0.3  # m/s^2: a 3 % grade
    # m/s: the learnt speed's error, slow (an observer settling), so not in the residuals: the
    # offset is doubted at least 2 x this over the time learnt (D33)
    learn_speed_error: float = 0.01
    free_agree: float = 0.2  # m/s: D33: v_f and the wheels' speed apart at a free wheel (noise)
    speed_bound: float = 1.0  # m/s: VALID's speed; v_f's doubt past it vouches for none

    def tire_force(self, a: Any, v: Any) -> Any:
        """The four tires' force the car's motion needs, M a + Cx v^2 + F_roll (``a`` the
        accelerometer's reading: the grade is in it); floats or arrays alike."""
        return self.mass * a + self.drag * v * v + self.rolling


def accel_params(params: ObserverParams, rolling: float = 0.0) -> AccelParams:
    """The car of the observers' parameters (four quarter cars)."""
    g = Gains.from_params(params)
    return AccelParams(mass=4.0 * params.mass, drag=4.0 * params.drag, rolling=rolling,
                       radius=params.radius, low_speed=params.low_speed, free_t=g.free_t,
                       free_tv=g.free_tv, free_time=params.free_time)


class AccelerationAid:
    """The accelerometer's speed and the forces' balance, one tick at a time (``step``)."""

    def __init__(self, params: AccelParams | None = None) -> None:
        self.p = params or AccelParams()
        self.reset()

    def reset(self) -> None:
        self.a = math.nan  # m/s^2, the freshest reading
        self.latest_wheel_speed = [math.nan] * 4  # aid_columns': held across its chunks
        self.a_lp = 0.0  # m/s^2, its mean over steady_time
        self.since = math.inf  # s since it arrived
        self.v = 0.0  # v_a
        self.offset = 0.0  # b
        self._forget()
        self.w_prev = 0.0  # the speed of the last step (m/s)
        self.prev_valid = False  # the estimate's speed was valid at the previous tick
        self.disagree_for = 0.0  # s the wheels' valid speed has disagreed with v_a
        self.lp_force = self.lp_ma = 0.0  # both sides of the balance, low-passed
        self.bad_for = self.good_for = 0.0
        self.since_bad = math.inf  # s since the balance last failed
        self.balance_ok = True
        self.primed = False  # the low-passes hold a value
        self.torque_lp = [0.0] * 4  # N m, each wheel's torque over free_time (D33)
        self.v_free = 0.0  # the reading's speed, run on it alone since a wheel last rolled free
        self.since_free = math.inf  # s since (inf: not known)

    def _forget(self) -> None:
        """What was learnt of the offset, and the speed to dead-reckon from: gone (a reading
        that went stale)."""
        self.learnt = 0.0  # s of quiet valid speed learnt from
        self.integral = 0.0  # the learning's sum of a_m dt - dv
        self.s_t = self.s_r = self.s_rt = self.s_tt = self.s_rr = 0.0  # its least squares' sums
        self.n_learnt = 0
        self.offset_sigma = math.inf  # m/s^2: the fit's standard error (inf: unknown)
        self.dead_reckoned = 0.0  # s v_a has been the speed; 0: the wheels give it
        self.tracking = False  # v_a has followed a valid speed
        self.quiet_before = False  # the last step was one to learn from

    def _clipped(self, b: float) -> float:
        return min(max(b, -self.p.offset_max), self.p.offset_max)

    def reading(self, a: float) -> None:
        """A reading of the accelerometer, m/s^2 (forward positive); NaN: not available."""
        if math.isfinite(a):
            self.a, self.since = a, 0.0

    @property
    def fresh(self) -> bool:
        return self.since <= self.p.stale

    @property
    def residual(self) -> float:
        """N: sum F - (M a + Cx v^2 + F_roll), both low-passed (the balance's last look)."""
        return self.lp_force - self.lp_ma

    def _learn(self, dt: float, a: float, dv: float) -> None:
        """One step of r(t) = int (a dt - dv) into the least-squares fit r = c + b t: the
        offset b and its standard error, from the fit's residuals (once a step, here)."""
        self.integral += dt * a - dv
        self.learnt += dt
        self.s_t += self.learnt
        self.s_r += self.integral
        self.s_rt += self.integral * self.learnt
        self.s_tt += self.learnt * self.learnt
        self.s_rr += self.integral * self.integral
        self.n_learnt = n = self.n_learnt + 1
        sxx = self.s_tt - self.s_t * self.s_t / n
        sxy = self.s_rt - self.s_t * self.s_r / n
        self.offset = self._clipped(sxy / sxx if sxx > 0.0 else 0.0)
        if n < 4 or sxx <= 0.0:
            self.offset_sigma = math.inf
        else:
            sse = max(self.s_rr - self.s_r * self.s_r / n - sxy * sxy / sxx, 0.0)
            self.offset_sigma = math.sqrt(sse / (n - 2) / sxx)

    @property
    def offset_known(self) -> bool:
        """Learnt long and well enough to dead-reckon on (or learnt by the filter since)."""
        return self.learnt >= self.p.learn_window or (
            self.learnt >= self.p.learn_time and self.offset_sigma <= self.p.offset_sigma)

    def step(self, dt: float, est: VehicleEstimate, wheel_speed: Sequence[float],
             torque: Sequence[float] | None = None) -> VehicleEstimate:
        """The estimate with the accelerometer's speed where the wheels give none and the
        forces' VALID withdrawn where they do not balance the car, or where their speed
        moved other than the reading since they last rolled free; itself without a reading.
        ``wheel_speed``: the latest measured wheel speeds (rad/s, held between frames);
        ``torque``: the wheels' torques (N m; None: not known, no D33)."""
        p = self.p
        self.since += dt
        free_speed = self._rolling_free(dt, est, wheel_speed, torque)
        if not self.fresh or dt <= 0.0:
            if not self.fresh:
                self._forget()
                self.since_free = math.inf
            self.prev_valid = est.v_valid
            return est
        a = self.a
        slipped = self._slipped(dt, a, est, free_speed)
        if self.prev_valid:
            self.a_lp += min(1.0, dt / p.steady_time) * (a - self.a_lp)
        else:
            self.a_lp = a
        dr = self.dead_reckoned
        if est.v_valid and dr > 0.0 and abs(est.v - self.v) > p.agree + p.agree_rate * dr:
            # the wheels say valid of a speed the accelerometer disagrees with: a wheel observer
            # restarted wrong after a lock, or the reading's offset wrong; the wheels win after
            # retake_time (or dead_reckon_max), and meanwhile no force is VALID
            self.disagree_for += dt
            if self.disagree_for < p.retake_time and dr < p.dead_reckon_max:
                self.v = max(self.v + dt * (a - self.offset), 0.0)
                self.dead_reckoned += dt
                self.prev_valid = est.v_valid
                return _withdraw(self._speed(est, wheel_speed))
        self.disagree_for = 0.0
        v_kernel = est.v
        # the offset: first, over 2 s of steps where the speed is valid and the car
        # accelerates little and steadily (a speed from the wheels, a filter's output, lags a
        # change), the least-squares slope of r(t) = int (a dt - dv) = b t (the last speed
        # alone carried its noise / t; no derivative taken); then the filter's
        spread = p.radius * (max(wheel_speed) - min(wheel_speed))  # (no list a tick)
        quiet = (est.v_valid and spread <= p.rolling_slip * max(v_kernel, p.low_speed)
                 # (D33: a wheel rolls free, and the wheels' speed is its)
                 and (torque is None
                      or abs(v_kernel - free_speed) <= p.rolling_slip * v_kernel)
                 and abs(a - (self.offset if self.learnt >= p.learn_time else 0.0)) <= p.quiet_accel
                 and abs(a - self.a_lp) <= p.steady)
        dv = v_kernel - self.w_prev
        if quiet and self.learnt < p.learn_window and self.quiet_before and \
                abs(dv) <= 2.0 * p.quiet_accel * dt + p.jump:  # (a restarted speed)
            self._learn(dt, a, dv)
        self.quiet_before, self.w_prev = quiet, v_kernel
        if est.v_valid:
            # every wheel rolls: the wheels' speed is the car's (the filter follows it, its
            # offset the grade); one slips (an ABS stop): the filter's is (the wheels' only
            # slowly, the reading's quickly)
            rolling = all(abs(w.slip) <= p.rolling_slip for w in est.wheels)
            if not self.offset_known or not self.tracking:
                self.v = v_kernel
            else:  # the complementary filter
                e = v_kernel - self.v
                self.v += dt * (a - self.offset + 2.0 * p.wn * e)
                if rolling and self.learnt >= p.learn_window:
                    self.offset = self._clipped(self.offset - dt * p.wn * p.wn * e)
            self.dead_reckoned = 0.0
            self.tracking = True  # v_a has followed a valid speed (one to dead-reckon from)
            if not rolling and self.learnt >= p.learn_window:  # (a short window's offset is
                est = self._speed(est, wheel_speed, False)  # too rough)
        elif self.offset_known and self.tracking:
            self.v = max(self.v + dt * (a - self.offset), 0.0)
            self.dead_reckoned += dt
            est = self._speed(est, wheel_speed)
            if self.dead_reckoned >= p.dead_reckon_max:  # too long to trust the offset
                self.tracking = False
        self.prev_valid = est.v_valid
        est = self._balance(dt, a, est)
        if slipped and self.offset_known:  # (D33: the reading's speed is the better one)
            est = self._speed(est, wheel_speed, v=self.v_free)
        elif slipped:  # the wheels' speed stays, not VALID either past speed_bound
            est = _withdraw(est)
            if slipped == 2:
                est = replace(est, v_valid=False)
        return est

    def run_columns(self, t: np.ndarray, accel: np.ndarray, omega: np.ndarray,
                    res: dict[str, np.ndarray], t_prev: float | None = None,
                    torque: np.ndarray | None = None) -> None:
        """:func:`aid_columns` on this aid (the interface of kernel.CompiledAid)."""
        aid_columns(self, t, accel, omega, res, t_prev, torque)

    def _rolling_free(self, dt: float, est: VehicleEstimate, wheel_speed: Sequence[float],
                      torque: Sequence[float] | None) -> float:
        """The car's speed from the wheels that roll free (D24, D32: a torque and a mean torque
        small enough on the softest road), their mean r w, where they agree within
        rolling_slip; NaN where none does (or no torque is known)."""
        if torque is None or len(torque) != len(self.torque_lp):
            return math.nan
        p = self.p
        k = min(1.0, dt / p.free_time) if dt > 0.0 else 0.0
        total, n, lo, hi = 0.0, 0, math.inf, -math.inf
        for i, T in enumerate(torque):
            T = T if math.isfinite(T) else self.torque_lp[i]
            self.torque_lp[i] += k * (T - self.torque_lp[i])
            w = wheel_speed[i]
            if math.isfinite(w) and rolls_free(max(abs(T), abs(self.torque_lp[i])), est.v,
                                               p.free_t, p.free_tv):
                total += w
                n += 1
                lo, hi = min(lo, w), max(hi, w)
        if n == 0 or hi - lo > p.rolling_slip * max(hi, p.low_speed / p.radius):
            return math.nan
        return p.radius * total / n

    def _slipped(self, dt: float, a: float, est: VehicleEstimate, free_speed: float) -> int:
        """D33: the wheels' valid speed moved other than the reading says since a wheel last
        rolled free (``free_speed``, NaN: none does now), by more than agree, agree_rate and the
        offset's error (the learnt one's standard error, else offset_prior) allow for the time
        since: the wheels slip more than the observers' tire model lets them (a soft road,
        the mass off), and no force is VALID. The reading only withdraws here; it never makes
        a speed valid. A free wheel's r w is the car's speed, whatever the observers
        (converging still, dead-reckoned) make of it. Nor is a speed VALID that v_f sees a gap
        to (beyond free_agree) and can no longer vouch for within speed_bound: the gap plus
        v_f's own doubt beyond it. (No gap: the reading neither confirms nor denies.) 0: no
        slip seen, 1: the forces not VALID, 2: nor the speed."""
        p = self.p
        if math.isfinite(free_speed):
            self.v_free, self.since_free = free_speed, 0.0
            return 0
        if not math.isfinite(self.since_free):
            return 0
        sigma = max(self.offset_sigma, 2.0 * p.learn_speed_error / self.learnt) \
            if self.offset_known else math.inf
        b = self.offset if self.offset_known else 0.0
        self.v_free = max(self.v_free + dt * (a - b), 0.0)
        self.since_free += dt
        doubt = (p.agree_rate + min(sigma, p.offset_prior)) * self.since_free
        d = abs(est.v - self.v_free)
        if not (est.v_valid and d > p.free_agree):
            return 0
        if d + doubt > p.speed_bound:
            return 2  # (the speed itself not vouched for)
        return int(d > p.free_agree + doubt)

    def _speed(self, est: VehicleEstimate, wheel_speed: Sequence[float],
               dead_reckoned: bool = True, v: float | None = None) -> VehicleEstimate:
        """The estimate with v_a (or ``v``) and the slips it gives; dead-reckoned, never
        VALID."""
        p = self.p
        v = self.v if v is None else v
        wheels = []
        for e, w in zip(est.wheels, wheel_speed):
            rw = p.radius * w
            slip = (rw - v) / max(v, rw, p.low_speed) if math.isfinite(rw) else e.slip
            health = e.health
            if dead_reckoned:  # (a VALID taken away says why: not known to be right)
                health = (health & ~Health.VALID) | Health.DEAD_RECKONED | (
                    Health.UNCONVERGED if health & Health.VALID else Health(0))
            wheels.append(replace(e, v=v, slip=slip, health=health))
        return VehicleEstimate(v, est.v_valid and not dead_reckoned, est.wheels_used,
                               tuple(wheels))

    def _balance(self, dt: float, a: float, est: VehicleEstimate) -> VehicleEstimate:
        """Checked where the four forces are VALID (their sum is the car's then), primed
        anew each time they become so; a failed balance is remembered ``balance_memory`` s
        (the forces that failed it come back VALID, not right)."""
        p = self.p
        self.since_bad += dt
        if len(est.wheels) != 4 or est.v < p.min_speed or not all(
                e.health & Health.VALID for e in est.wheels):
            self.primed, self.bad_for = False, 0.0
            if self.since_bad > p.balance_memory:
                self.balance_ok = True
            return est if self.balance_ok else _withdraw(est)
        force = 0.0
        for e in est.wheels:
            force += e.force
        v = est.v
        first = not self.primed
        k = 1.0 if first else min(1.0, dt / p.balance_time)
        self.primed = True
        ma = p.mass * a
        self.lp_force += k * (force - self.lp_force)
        self.lp_ma += k * (p.tire_force(a, v) - self.lp_ma)
        if abs(self.residual) > p.balance_abs + p.balance_rel * abs(ma):
            self.bad_for += dt
            self.good_for = 0.0
            if first or self.bad_for >= p.balance_hold:  # (a first look needs no second)
                self.balance_ok, self.since_bad = False, 0.0
        else:
            self.good_for += dt
            self.bad_for = 0.0
            if self.good_for >= p.balance_clear:
                self.balance_ok = True
        return est if self.balance_ok else _withdraw(est)


def _withdraw(est: VehicleEstimate) -> VehicleEstimate:
    """Every force's VALID withdrawn (UNCONVERGED: not known to be right)."""
    if not any(e.health & Health.VALID for e in est.wheels):
        return est
    wheels = tuple(replace(e, health=(e.health & ~Health.VALID) | Health.UNCONVERGED)
                   for e in est.wheels)
    return VehicleEstimate(est.v, est.v_valid, est.wheels_used, wheels)


def aid_columns(aid: AccelerationAid, t: np.ndarray, accel: np.ndarray, omega: np.ndarray,
                res: dict[str, np.ndarray], t_prev: float | None = None,
                torque: np.ndarray | None = None) -> None:
    """:meth:`AccelerationAid.step` over a run's rows, in place: ``res`` as the estimators'
    ``run`` gives it with ``v_valid`` (``v_hat, v_valid, F_hat, v_wheel, slip_hat, health``),
    ``accel`` one reading a row (NaN: none new), ``omega`` (4, rows) the measured wheel speeds
    (NaN: none new; held, as the daemon holds its latest frame), ``torque`` (4, rows) the
    wheels' torques (N m; None: not known)."""
    v_hat, v_valid, health = res["v_hat"], res["v_valid"], res["health"]
    force, v_wheel, slip = res["F_hat"], res["v_wheel"], res["slip_hat"]
    prev = t_prev if t_prev is not None else (float(t[0]) if len(t) else 0.0)
    latest = aid.latest_wheel_speed
    for k in range(len(t)):
        for i in range(4):
            w = float(omega[i, k])
            if math.isfinite(w):
                latest[i] = w
        wheels = tuple(WheelEstimate(latest[i], float(v_wheel[i, k]), float(force[i, k]),
                                     float(slip[i, k]), 0.0, 0.0, Health(int(health[i, k])))
                       for i in range(4))
        est = VehicleEstimate(float(v_hat[k]), bool(v_valid[k]), 4, wheels)
        aid.reading(float(accel[k]))
        out = aid.step(float(t[k]) - prev, est, latest,
                       None if torque is None else torque[:, k].tolist())
        prev = float(t[k])
        if out is est:
            continue
        v_hat[k], v_valid[k] = out.v, out.v_valid
        for i, e in enumerate(out.wheels):
            v_wheel[i, k], slip[i, k], health[i, k] = e.v, e.slip, int(e.health)
