"""Sliding-mode observer of El Hadri et al. for one wheel: float reference (pure, no I/O).

State x = (x1, x2, x3) = (omega, v, F), model (eq. 14, vs = r*omega - v, braking negative):

    x1' = -fw/J x1 - r/J x3 + T/J
    x2' = -cx/m x2^2 + x3/m
    x3' = kappa r x1 - kappa x2 + th1 x2 - th2 x2 x3

with kappa = 2 kx l, th1 = F0/sigma, th2 = 1/sigma.

Observer (eq. 19) with the measured y = x1 and the injection s = sign(y - x1^):

    x1^' = -fw/J y - r/J x3^ + T/J + lambda1 s
    x2^' = -cx/m x2^^2 + x3^/m + lambda2(x2^) s
    x3^' = kappa r y - kappa x2^ + th1^ x2^ - th2^ x2^ x3^ + lambda3(x2^) s
    th1^' =  q1 x2^ e3,  th2^' = -q2 x2^ x3^ e3,  e3 = -(J lambda1 / r) s   (eq. 33, x3~ on S)

Gains from pole placement of the reduced error dynamics at -p1, -p2 (after eq. 34, re-derived):

    lambda2 = J l1 (4 cx^2 x2^2 - 2 m cx x2 (p1 + p2) - m kappa + m^2 p1 p2) / (r m^2 kappa)
    lambda3 = J l1 (2 cx x2 - m (p1 + p2)) / (r m)

Discretisation and everything beyond the paper (boundary layer, implicit stiff term, bounds,
lock/standstill handling, divergence reset) is explained in docs/observer.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from tireobs_can.core.types import NOT_VALID, Health, WheelEstimate
from tireobs_can.errors import ConfigError
from tireobs_can.fields import number

# Parameters that may be zero (the rest must be positive); theta1_init may be negative too.
NON_NEGATIVE = frozenset({"viscous", "q1", "q2"})
SIGNED = frozenset({"theta1_init"})


@dataclass(frozen=True)
class ObserverParams:
    """Model parameters and gains; the defaults are the paper's (Table I and Section V)."""

    mass: float = 400.0  # m, quarter-car mass, kg
    inertia: float = 1.3  # J, kg m^2
    radius: float = 0.3  # r, m (must be known or calibrated: see docs/observer.md)
    drag: float = 0.3  # cx, N s^2/m^2
    viscous: float = 0.0  # fw, N m s
    kx: float = 17e6  # tread stiffness per unit length, N/m^2
    half_contact_length: float = 0.05  # l, m; kappa = 2 kx l
    normal_load: float = 4000.0  # Fz, N
    lambda1: float = 140.0
    q1: float = 2.5
    q2: float = 3.5e-5
    p1: float = 500.0
    p2: float = 300.0
    theta1_init: float = -1.5e4
    theta2_init: float = 15.0
    # Beyond the paper (docs/observer.md):
    boundary_layer: float = 0.02  # s: time constant of the wheel-speed channel inside |s| < 1
    mu_max: float = 1.3  # |F| <= mu_max * Fz
    theta1_limit: float = 2.0e5  # |th1| bound, N/m
    theta2_min: float = 14.2  # 1/m: kappa / (30 Fz), the stiffest plausible tire (docs)
    theta2_max: float = 600.0  # kappa / (0.7 Fz): an icy road
    low_speed: float = 0.5  # m/s, slip denominator floor (as the plant's)
    free_roll_force: float = 120.0  # N: below this (and torque below r times it) slip is ~0
    lock_hold_time: float = 0.1  # s: low-pass time constant of the force held at lock
    deep_slip: float = 0.25  # |slip| beyond which the speed is dead-reckoned (past the peak)
    lock_speed: float = 0.3  # m/s: r*y below this while the car moves is a locked wheel
    standstill_speed: float = 0.3  # m/s: v^ and r*y below this is standstill
    valid_speed: float = 1.5  # m/s: v^ and r*w below this are flagged STANDSTILL (not VALID)
    max_step: float = 0.001  # s: longer dt are integrated in sub-steps of at most this
    stale_after: float = 0.05  # s without a wheel speed before the estimate is flagged stale
    max_gap: float = 0.5  # s: a longer gap is not integrated; the observer re-initialises
    divergence_time: float = 0.05  # s of saturated injection before a reset
    reset_hold: float = 0.1  # s the RESET and UNCONVERGED bits stay latched
    # Sampled-data design for the measured wheel-speed interval T (docs/observer.md, D14):
    pole_rate: float = 3.2  # poles scaled so that T (p1 + p2) stays below this ...
    pole_floor: float = 320.0  # rad/s ... but p1 + p2 never below this (p1 + p2 itself above)
    layer_intervals: float = 1.0  # boundary layer tau >= this many intervals
    stale_intervals: float = 3.0  # stale after this many measured intervals (>= stale_after)
    # Consistency monitor (docs/observer.md, D15): the wheel equation over a window of samples
    consistency_window: float = 0.02  # s: shortest window between two samples
    consistency_force: float = 0.05  # fraction of Fz: allowed error of the window's mean force
    slew_force: float = 0.1  # fraction of Fz: an estimate moving more between two samples lags
    # A wheel speed that moved more than twice what the torque and the road can explain since
    # the last sample, or an undriven wheel faster than the car by more than deep_slip, by more
    # than this, is a jump (a restarted sensor or plant): the observer starts over from it (D18)
    jump_speed: float = 1.5  # m/s of r*omega

    def __post_init__(self) -> None:
        """Every value a finite number, positive unless it may be zero or signed: a bad value
        built in Python fails here, as clearly as one read from YAML."""
        for f in fields(self):
            value = getattr(self, f.name)
            x = number(value, f.name, 0.0 if f.name in NON_NEGATIVE else None,
                       positive=f.name not in NON_NEGATIVE | SIGNED)
            object.__setattr__(self, f.name, x)
        if self.theta2_min >= self.theta2_max:
            raise ConfigError("theta2_min: must be below theta2_max")

    @property
    def kappa(self) -> float:
        return 2.0 * self.kx * self.half_contact_length


@dataclass(frozen=True)
class Gains:
    """Constants of the step precomputed from :class:`ObserverParams` (no work in the loop)."""

    inv_j: float
    r_over_j: float
    inv_m: float
    cx_over_m: float
    fw: float
    r: float
    kappa: float
    lambda1: float
    e3_gain: float  # J lambda1 / r: x3~ = -e3_gain * s on the sliding surface
    # One design per measured interval of 1..DESIGNS nominal steps (index d = steps - 1):
    l2: tuple[float, ...]  # lambda2 = l2[3d] + l2[3d+1] v + l2[3d+2] v^2
    l3: tuple[float, ...]  # lambda3 = l3[2d] + l3[2d+1] v
    layer: tuple[float, ...]  # boundary-layer time constant tau
    stale: tuple[float, ...]  # s without a sample before STALE
    q1: float
    q2: float
    f_max: float
    a_max: float  # mu_max Fz / m: bound on |v'|
    inv_hold: float  # 1 / lock_hold_time: low-pass of the force held at lock
    inv_r: float
    j_over_r: float
    f_tol: float  # consistency_force * Fz: allowed error of a window's mean force, N
    valid_v: float  # STANDSTILL below this v^ ...
    valid_rw: float  # ... and this r w
    jump_w: float  # jump_speed / r: the margin of the jump test, rad/s
    jump_f: float  # 2 r f_max / J: twice the wheel's largest acceleration from the road
    jump_t: float  # 2 / J: ... and from each N m of torque
    jump_v: float  # jump_speed: an undriven wheel's margin above the car's speed, m/s
    jump_a: float  # 2 a_max: twice the car's largest acceleration
    jump_k: float  # 1 - deep_slip: an undriven wheel slower than the car by at most this share
    free_t: float  # r free_roll_force: no more torque than this is no drive
    f_slew: float  # slew_force Fz, N

    @classmethod
    def from_params(cls, p: ObserverParams) -> Gains:
        k = p.kappa
        base2 = p.inertia * p.lambda1 / (p.radius * p.mass**2 * k)
        base3 = p.inertia * p.lambda1 / (p.radius * p.mass)
        intervals = [n * p.max_step for n in range(1, DESIGNS + 1)]
        l2: list[float] = []
        l3: list[float] = []
        for p1, p2 in (design_poles(p, t) for t in intervals):
            l2 += [base2 * (p.mass**2 * p1 * p2 - p.mass * k),
                   base2 * (-2.0 * p.mass * p.drag * (p1 + p2)), base2 * 4.0 * p.drag**2]
            l3 += [base3 * (-p.mass * (p1 + p2)), base3 * 2.0 * p.drag]
        return cls(
            inv_j=1.0 / p.inertia,
            r_over_j=p.radius / p.inertia,
            inv_m=1.0 / p.mass,
            cx_over_m=p.drag / p.mass,
            fw=p.viscous,
            r=p.radius,
            kappa=k,
            lambda1=p.lambda1,
            e3_gain=p.inertia * p.lambda1 / p.radius,
            l2=tuple(l2),
            l3=tuple(l3),
            layer=tuple(max(p.boundary_layer, p.layer_intervals * t) for t in intervals),
            stale=tuple(max(p.stale_after, p.stale_intervals * t) for t in intervals),
            q1=p.q1,
            q2=p.q2,
            f_max=p.mu_max * p.normal_load,
            a_max=p.mu_max * p.normal_load / p.mass,
            inv_hold=1.0 / p.lock_hold_time,
            inv_r=1.0 / p.radius,
            j_over_r=p.inertia / p.radius,
            f_tol=p.consistency_force * p.normal_load,
            valid_v=max(p.valid_speed, p.standstill_speed),
            valid_rw=max(p.valid_speed, p.lock_speed),
            jump_w=p.jump_speed / p.radius,
            jump_f=2.0 * p.mu_max * p.normal_load * p.radius / p.inertia,
            jump_t=2.0 / p.inertia,
            jump_v=p.jump_speed,
            jump_a=2.0 * p.mu_max * p.normal_load / p.mass,
            free_t=p.radius * p.free_roll_force,
            jump_k=1.0 - p.deep_slip,
            f_slew=p.slew_force * p.normal_load,
        )


DESIGNS = 64  # gain designs, for measured intervals of 1..64 nominal steps (max_step)
WINDOW_CAP = 256  # nominal steps: a longer consistency window is dropped (bounds its sums)
LEARN_CAP = 1 << 22  # steps: a longer interval is learned as this (keeps ema8 an int32)


def design_poles(p: ObserverParams, interval: float) -> tuple[float, float]:
    """The reduced error dynamics' poles for a wheel-speed sample every ``interval`` s: the
    configured p1, p2, scaled down so that interval * (p1 + p2) <= pole_rate, but never below
    p1 + p2 = pole_floor (docs/observer.md, D14: the loop gain against the interval)."""
    total = p.p1 + p.p2
    c = min(1.0, max(p.pole_rate / (interval * total), p.pole_floor / total))
    return c * p.p1, c * p.p2


MAX_SPEED = 150.0  # m/s: bound of every speed estimate
STEP_SLACK = 0.1  # fraction of max_step a step may exceed before it is split in sub-steps


def _clip(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


class IntervalLearner:
    """The wheel-speed interval, learned in whole nominal steps: the same integers in both
    Python observers (and in the C kernel's learn_interval)."""

    iv1: int  # the last two intervals, steps (0: none yet)
    iv2: int
    ema8: int  # their running mean, steps x 256
    design: int  # the design in use: index of the learned interval, steps - 1
    too_slow: bool  # the last interval was longer than any design

    def _forget_interval(self) -> None:
        self.iv1 = self.iv2 = self.ema8 = self.design = 0
        self.too_slow = False

    def _learn_interval(self, steps: int) -> None:
        """The largest of the median of the last three intervals (one dropped or late frame
        does not keep a slow design), their running mean (a slower bus counts within a few
        frames) and the interval just ended (its own sample is corrected with the design for
        its length: fast gains across a long step ring; D14)."""
        steps = min(max(steps, 1), LEARN_CAP)
        a, b = (self.iv1, self.iv2) if self.iv1 else (steps, steps)
        median = max(min(a, b), min(max(a, b), steps))
        self.ema8 = steps << 8 if not self.iv1 else self.ema8 + (((steps << 8) - self.ema8) >> 2)
        self.iv1, self.iv2 = b, steps
        self.design = min(max(median, (self.ema8 + 128) >> 8, steps), DESIGNS) - 1
        # slower than any design: the estimate is not known to be right until a faster sample
        self.too_slow = steps > DESIGNS


class SlidingModeObserver(IntervalLearner):
    """One wheel's observer. ``step`` does bounded work and creates no containers (but one
    tuple per consistency window)."""

    # the consistency window (D15): first sample, length, sums of F, F^2, T/r, (T/r)^2
    y_win: float | None
    win_t: float
    sf: float
    sf2: float
    sd: float
    sd2: float
    prev: tuple[float, float, float, float, float, float] | None

    def __init__(self, params: ObserverParams | None = None) -> None:
        self.p = params or ObserverParams()
        self.g = Gains.from_params(self.p)
        self.reset(None)

    def reset(self, omega: float | None, v: float | None = None, force: float = 0.0) -> None:
        """Re-initialise at a measured wheel speed; ``v`` defaults to free rolling r*omega.

        ``omega=None`` leaves the observer waiting for its first valid wheel speed.
        """
        p = self.p
        self.initialised = omega is not None and math.isfinite(omega)
        self.v_init = v
        w = omega if omega is not None and self.initialised else 0.0
        self.w = _clip(w, 0.0, MAX_SPEED / p.radius)
        v = p.radius * self.w if v is None or not math.isfinite(v) else v
        self.v = _clip(v, 0.0, MAX_SPEED)
        self.f = _clip(force if math.isfinite(force) else 0.0, -self.g.f_max, self.g.f_max)
        self.f_held = self.f
        self.th1 = p.theta1_init
        self.th2 = p.theta2_init
        self.s = 0.0
        self.torque = 0.0  # held input (zero-order hold)
        self.since_meas = 0.0
        self.saturated_for = 0.0
        self.reset_for = 0.0
        self.locked = False
        self.deep = False
        self.y_last: float | None = None  # last sample since the reset (lock, standstill)
        self.converged = False  # a consistency window has passed since the reset
        # the speed is supported by the measurements (D18): free rolling at the start, at
        # standstill, or taken from the car's trusted speed since it was last dead-reckoned
        # with a force not known to be right
        self.anchored = True
        self.f_sample = self.f  # the force estimate at the last sample
        self.unconverged_for = 0.0
        self._open_window(None)
        if not self.initialised:  # the bus's rate outlives a divergence reset, not this one
            self._forget_interval()

    def _open_window(self, y: float | None, keep: bool = False) -> None:
        """A new window from sample ``y`` (None: none yet); ``keep`` keeps the one that just
        closed, so that every sample until the next closes is judged over both."""
        if keep:
            self.prev = (self.y_win or 0.0, self.win_t, self.sf, self.sf2, self.sd, self.sd2)
        else:
            self.prev = None
        self.y_win = y  # the sample the consistency window starts at (None: none yet)
        self.win_t = self.sf = self.sf2 = self.sd = self.sd2 = 0.0

    def step(self, dt: float, wheel_speed: float | None, torque: float) -> WheelEstimate:
        p = self.p
        if not self.initialised:
            # The first valid wheel speed initialises the observer (free rolling unless a
            # speed was given to reset()).
            if wheel_speed is None or not math.isfinite(wheel_speed):
                self.torque = torque if math.isfinite(torque) else 0.0
                self.since_meas += dt if dt > 0.0 and math.isfinite(dt) else 0.0
                return self.estimate()
            self.reset(_clip(wheel_speed, 0.0, MAX_SPEED / p.radius), self.v_init, self.f)
            dt = 0.0
        torque = _clip(torque, -1e5, 1e5) if math.isfinite(torque) else self.torque
        y = wheel_speed if wheel_speed is not None and math.isfinite(wheel_speed) else None
        if y is not None:
            # wheels turn forward in this model (a brake cannot reverse them), and no faster
            # than the speed bound: an absurd reading cannot push the state to overflow
            y = _clip(y, 0.0, MAX_SPEED / p.radius)
        if not (dt > 0.0) or not math.isfinite(dt):
            dt = 0.0
        if dt > p.max_gap or (y is not None and self.since_meas + dt > p.max_gap):
            # A gap this long (one long step, or many steps without a measurement) cannot be
            # bridged by prediction: start over from the measurement.
            integrated = dt <= p.max_gap  # (predicted through, sample by sample, until now)
            self.reset(y if y is not None else self.w, self.v, self.f)
            self.reset_for = p.reset_hold
            self.anchored = integrated  # else the car moved on unobserved: speed unknown
            dt = 0.0
        if dt == 0.0:  # nothing to integrate (first sample, repeated time stamp)
            self.torque = torque
            if y is not None:
                self.since_meas = 0.0
            return self.estimate()
        # Up to 10 % over max_step is one step: bus timestamps jitter by microseconds and the
        # phase-locked tick moves by up to 50 us, and splitting such a step in two would make the
        # integration depend on that jitter (docs/observer.md, D13).
        n = max(1, math.ceil(dt / p.max_step - STEP_SLACK))
        h = dt / n
        for _ in range(n - 1):  # prediction through the gap, measurement only at its end
            self._substep(h, None)
        self._substep(h, y)
        self.torque = torque
        return self.estimate()

    def _substep(self, h: float, y: float | None) -> None:
        p, g = self.p, self.g
        T = self.torque
        d = self.design
        # Between measurements the injection is held (zero-order hold of s) for at most the
        # boundary layer's time constant: a step split by a late sample, or inputs slower than
        # the tick, keep the injection's average instead of losing it (docs/observer.md, D12).
        held = y is None and self.since_meas + h <= g.layer[d]
        interval = self.since_meas + h
        self.since_meas = 0.0 if y is not None else interval
        self.unconverged_for = max(self.unconverged_for - h, 0.0)
        if self.y_win is not None:  # the wheel equation's terms over the window (D15)
            tr = (T - g.fw * self.w) * g.inv_r
            self.win_t += h
            self.sf += h * self.f
            self.sf2 += h * self.f * self.f
            self.sd += h * tr
            self.sd2 += h * tr * tr
        if y is not None:
            if self.y_last is not None:
                if self._jumped(y, T, interval):
                    self._jump(y)
                    return
                self._learn_interval(round(interval / p.max_step))
            self.y_last = y
        d = self.design  # the sample's own interval counts at once
        v = self.v
        was_locked = self.locked
        # Lock: the wheel stands while the car moves. The brake torque is then static friction,
        # not the commanded torque, so the wheel equation carries no force information. Between
        # samples the last one decides (a slow bus must not unlock the wheel every tick).
        yl = self.y_last
        slow = yl is not None and p.radius * yl < p.lock_speed
        self.locked = slow and v > p.standstill_speed
        if self.locked and not was_locked and self.unconverged:
            self.anchored = False  # the force held through the lock was never verified
        if slow and not self.locked:
            self._standstill(h, yl)  # type: ignore[arg-type]  # slow implies a sample
            return
        if y is not None:
            self._check_window(y)
            # The estimate is about one interval behind the force: moving more than this
            # between two samples, it may be off by as much (a brake ramp on a slow bus, D19).
            if abs(self.f - self.f_sample) > g.f_slew:
                self.unconverged_for = max(self.unconverged_for, interval)
            self.f_sample = self.f
        # x1^' = -fw/J y - r/J x3^ + T/J + lambda1 s                       (eq. 19, row 1)
        # and, as in the plant, a brake stops the wheel but never turns it backwards
        w_pred = _clip(self.w + h * g.inv_j * (T - g.fw * self.w - g.r * self.f),
                       0.0, MAX_SPEED / p.radius)
        if self.locked:
            s = 0.0
            self.w = y if y is not None else w_pred
        elif y is None:
            s = self.s if held else 0.0
            self.w = max(w_pred + h * g.lambda1 * s, 0.0)
        else:
            # Boundary layer s = sat((y - x1^)/phi), phi = lambda1 tau, taken implicitly: the x1
            # channel is a first-order lag of time constant tau, stable for every h (deadbeat at
            # tau = 0, the discrete equivalent control).
            s = _clip((y - w_pred) / (g.lambda1 * (g.layer[d] + h)), -1.0, 1.0)
            self.w = max(w_pred + h * g.lambda1 * s, 0.0)
        self.s = s
        if y is not None and abs(s) >= 1.0:  # outside the boundary layer: sliding is lost
            self.unconverged_for = max(self.unconverged_for, g.layer[d])
        if self.locked:
            # Hold the force from just before lock (sliding friction is close to it; the
            # low-passed value, because a tone wheel is coarse near zero speed) and dead-reckon
            # the speed with it. The force must prove itself again after the release.
            self.f = self.f_held
            self.converged = False
            self._open_window(None)
            dv = _clip(self.f * g.inv_m - g.cx_over_m * v * v, -g.a_max, g.a_max)
            self.v = _clip(v + h * dv, 0.0, MAX_SPEED)
            return
        # Deep slip (past the friction peak): the tire curve is flat, so slip carries no
        # speed information. Keep the force channel (wheel equation) but dead-reckon v^ with
        # F^/m and stop adapting the tire parameters until the wheel is back in the linear range.
        rw = g.r * self.w
        self.deep = abs(rw - v) > p.deep_slip * max(v, rw, p.low_speed)
        if (self.deep or not self.anchored) and abs(self.f) < p.free_roll_force \
                and abs(T) < g.free_t:
            # A wheel with almost no torque and force rolls freely: no slip, so deep slip is
            # impossible and v^ = r w (e.g. after a lock or a jump): re-anchor the speed on it.
            self.v = v = rw
            self.deep = False
            self.anchored = True
        if self.deep and self.unconverged:
            self.anchored = False  # dead-reckoned with a force not known to be right
        lam2 = 0.0 if self.deep else g.l2[3 * d] + v * (g.l2[3 * d + 1] + v * g.l2[3 * d + 2])
        lam3 = g.l3[2 * d] + v * g.l3[2 * d + 1]
        # x2^' = -cx/m x2^^2 + x3^/m + lambda2 s                           (eq. 19, row 2)
        # bounded by the largest acceleration the road can give, so that a wheel running away
        # past the friction peak (locking or spinning) cannot drag the speed estimate with it.
        dv = _clip(self.f * g.inv_m - g.cx_over_m * v * v + lam2 * s, -g.a_max, g.a_max)
        v_new = v + h * dv
        # x3^' = kappa r w - kappa x2^ + th1 x2^ - th2 x2^ x3^ + lambda3 s   (eq. 19, row 3)
        # with the -th2 x2^ x3^ relaxation term implicit (stiff at high speed).
        if self.deep:
            # Past the peak the relaxation model's slip drive is wrong (force no longer grows
            # with slip): track the force from the wheel equation alone (x3^' = lambda3 s).
            f_new = self.f + h * lam3 * s
        else:
            f_new = (self.f + h * (g.kappa * (g.r * self.w - v) + self.th1 * v + lam3 * s)) / (
                1.0 + h * self.th2 * v)
        # th^' = Q Psi^T x3~, x3~ ~ -(J lambda1 / r) s                      (eqs. 30, 33)
        e3 = 0.0 if self.deep else -g.e3_gain * s
        th1 = self.th1 + h * g.q1 * v * e3
        th2 = self.th2 - h * g.q2 * v * self.f * e3
        self.th2 = th2 = _clip(th2, p.theta2_min, p.theta2_max)
        self.v = _clip(v_new, 0.0, MAX_SPEED)
        self.f = f = _clip(f_new, -g.f_max, g.f_max)
        # Projection: F0 = th1/th2 is the intercept of the force-slip tangent, which for a tire
        # curve lies between 0 and F; outside that th1 would trade for a vehicle-speed offset.
        self.th1 = _clip(th1, th2 * min(f, 0.0), th2 * max(f, 0.0))
        if not self.deep:  # the force held at lock is the one from before the peak was passed
            self.f_held += h * g.inv_hold * (self.f - self.f_held)
        self._watch_divergence(h, s, y)

    def _check_window(self, y: float) -> None:
        """Consistency monitor (docs/observer.md, D15), at every sample: over a window of at
        least consistency_window the wheel equation J (y_b - y_a) = int(T - fw w) - r int(F)
        gives the mean force from measurements alone; the estimate's mean must agree with it
        within f_tol, and the estimate must not swing more than the torque explains (the
        oscillation of a loop too fast for the interval). A failed window latches UNCONVERGED.
        Windows tumble; a sample before the current one is long enough is judged over it and
        the one before it, so a fault is seen at the first sample after it."""
        p = self.p
        # (half a nominal step of slack: a sum of steps is not exact, and the fixed-point twin
        # counts whole steps)
        if self.y_win is None or self.win_t > (WINDOW_CAP + 0.5) * p.max_step:
            self._open_window(y)  # none yet, or one too long to judge (samples this slow
            return  # never converge: _learn_interval)
        if self.win_t >= p.consistency_window - 0.5 * p.max_step:
            self._judge(y - self.y_win, self.win_t, self.sf, self.sf2, self.sd, self.sd2)
            self._open_window(y, keep=True)
        elif self.prev is not None:
            y0, t, sf, sf2, sd, sd2 = self.prev
            self._judge(y - y0, t + self.win_t, sf + self.sf, sf2 + self.sf2, sd + self.sd,
                        sd2 + self.sd2)

    def _judge(self, dy: float, t: float, sf: float, sf2: float, sd: float, sd2: float) -> None:
        g = self.g
        allowed = g.f_tol * t
        mean_err = sf - (sd - g.j_over_r * dy)
        swing_f = sf2 * t - sf * sf  # t^2 var(F^)
        swing_d = sd2 * t - sd * sd  # t^2 var((T - fw w) / r)
        if abs(mean_err) <= allowed and swing_f <= 2.0 * (allowed * allowed + swing_d):
            self.converged = True
        else:
            self.unconverged_for = self.p.reset_hold

    def _jumped(self, y: float, torque: float, interval: float) -> bool:
        """Whether the sample moved further than torque and road can move a wheel (twice their
        bound, and the margin), or an undriven wheel turns faster than the car goes (with more
        than deep slip: a slip of a few % is the speed estimate's to correct, not a jump)."""
        g = self.g
        dy = y - self.y_last  # type: ignore[operator]  # called with a last sample only
        return (dy > g.jump_w + interval * (g.jump_f + max(torque, 0.0) * g.jump_t)
                or -dy > g.jump_w + interval * (g.jump_f + max(-torque, 0.0) * g.jump_t)
                or (torque < g.free_t
                    and g.jump_k * (g.r * y) > self.v + g.jump_v + interval * g.jump_a))

    def _jump(self, y: float) -> None:
        """A sample no torque and no road explains (a restarted sensor, the plant's loop): start
        over from it, free rolling, as from a first sample (D18)."""
        self.reset(y, None, 0.0)
        self.reset_for = self.p.reset_hold

    def _standstill(self, h: float, y: float) -> None:
        # Car stopped: no slip, no longitudinal force; keep the state at rest so the observer
        # starts cleanly when the wheel turns again (and proves itself again then).
        self.anchored = True
        self.w = y
        self.v = self.p.radius * y
        self.f = 0.0
        self.s = 0.0
        self.locked = False
        self.converged = False
        self._open_window(None)

    def _watch_divergence(self, h: float, s: float, y: float | None) -> None:
        p = self.p
        self.saturated_for = self.saturated_for + h if abs(s) >= 1.0 else 0.0
        self.reset_for = max(self.reset_for - h, 0.0)
        if self.saturated_for > p.divergence_time and y is not None:
            # Sliding lost for too long (x1^ cannot follow y): start the wheel and force channels
            # again from the measurement; the speed estimate is kept (the wheel may be slipping).
            anchored = self.anchored  # the speed is kept, and so is what supports it
            self.reset(y, self.v, self.f_held)
            self.reset_for = p.reset_hold
            self.anchored = anchored

    def align_speed(self, v: float) -> None:
        """Take the vehicle speed from outside (the fused reference) when this wheel has lost it."""
        if math.isfinite(v):
            self.v = _clip(v, 0.0, MAX_SPEED)
            self.anchored = True

    def pull_speed(self, v: float, gain: float) -> None:
        """Move the vehicle speed estimate toward ``v`` (the fused speed) by ``gain`` (0..1)."""
        if math.isfinite(v):
            self.v = _clip(self.v + gain * (v - self.v), 0.0, MAX_SPEED)

    @property
    def speed_trusted(self) -> bool:
        """Whether this wheel's own speed estimate is informative (linear tire range, fresh)."""
        return not (self.deep or self.locked or self.since_meas > self.g.stale[self.design]
                    or self.reset_for > 0.0 or self.unconverged or not self.anchored)

    @property
    def unconverged(self) -> bool:
        """Not known to be right: no consistency window passed yet, or one failed lately."""
        # (the latch counts down in steps that need not sum exactly: half a step of slack)
        return (not self.converged or self.unconverged_for > 0.5 * self.p.max_step
                or self.too_slow)

    def estimate(self) -> WheelEstimate:
        p = self.p
        rw = p.radius * self.w
        v = self.v
        health = Health(0)
        # below valid_speed a tone wheel is too coarse and slip ill-defined: STANDSTILL
        standstill = v <= self.g.valid_v and rw < self.g.valid_rw
        if standstill:
            health |= Health.STANDSTILL
        if self.locked:
            health |= Health.LOCKED
        if self.since_meas > self.g.stale[self.design]:
            health |= Health.STALE
        if self.reset_for > 0.0:
            health |= Health.RESET
        if abs(self.f) >= self.g.f_max:
            health |= Health.SATURATED
        if self.unconverged:
            health |= Health.UNCONVERGED
        if self.deep or self.locked or not self.anchored:
            health |= Health.DEAD_RECKONED
        if self.initialised and self.anchored and not health & NOT_VALID:
            health |= Health.VALID  # (an unanchored speed makes the slip unknown)
        slip = (rw - v) / max(v, rw, p.low_speed)
        return WheelEstimate(self.w, v, self.f, slip, self.th1, self.th2, health)
