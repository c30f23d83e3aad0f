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

from tireobs_can.core.consistency import ConsistencyMonitor
from tireobs_can.core.interval import IntervalLearner
from tireobs_can.core.params import (
    DESIGNS,
    MAX_SPEED,
    STEP_SLACK,
    Gains,
    ObserverParams,
    rolls_free,
)
from tireobs_can.core.types import NOT_VALID, Health, WheelEstimate


def _clip(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


class SlidingModeObserver(IntervalLearner, ConsistencyMonitor):
    """One wheel's observer. ``step`` does bounded work and creates no containers (but one
    tuple per consistency window)."""

    def __init__(self, params: ObserverParams | None = None) -> None:
        self.p = params or ObserverParams()
        self.g = Gains.from_params(self.p)
        # the car's force (the mean of its wheels', from the fusion: one car, one speed), for
        # the speed's dynamics in D21; a lone wheel's is its own
        self.car, self.f_car = False, 0.0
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
        self.free = False  # rolling free in this step: it measures the car's speed (D34)
        self.y_last: float | None = None  # last sample since the reset (lock, standstill)
        self.converged = False  # a consistency window has passed since the reset
        # the speed is supported by the measurements (D18): free rolling at the start, at
        # standstill, or taken from the car's trusted speed since it was last dead-reckoned
        # with a force not known to be right
        self.anchored = True
        self.f_sample = self.f  # the force estimate at the last sample
        self.torque_in = self.t_sample = 0.0  # the incoming torque; the last sample's (D20)
        self.unseen = 0.0  # how far the incoming torque may have moved since its frames (D30)
        self.sq = 0.0  # int (T - fw w)/r dt since the last sample
        self.dy_sample = self.sq_sample = 0.0  # the last interval's y change and sq
        # the speed when it was last measured (free rolling), and since then what the model's
        # dynamics moved it by, and their magnitude (D21)
        self.v_anchor, self.v_dyn, self.v_abs = self.v, 0.0, 0.0
        self.eq_last, self.eq_known = 0.0, False  # the last interval's mean force (D20)
        # the last sample's slip, the mean absolute deviation of its change between samples,
        # and whether the torque was steady at the last sample (D37)
        self.slip_last, self.has_slip, self.steady_last = 0.0, False, False
        self.slip_dev = 0.0
        self._forget_ramp()
        self.moving = False  # the force moved further than the estimate can follow (D19, D20)
        self.failed = False  # the last window judged alone failed (D15)
        self.unconverged_for = 0.0
        self._open_window(None)
        if not self.initialised:  # the bus's rate outlives a divergence reset, not this one
            self._forget_interval()
            self.t_free = 0.0  # the torque's mean (D32): the input's, no reset's

    def _forget_ramp(self) -> None:
        """No sample to ramp the torque from (D22): the interval is predicted as held."""
        self.ramp_ok, self.ramp_from = False, 0.0
        # the wheel speed's and the force's response to the torque the prediction did not
        # hold: to ramp_from - T (known; ea its integral), to a ramp of unit slope (times the
        # slope, which the next sample tells)
        self.ew = self.ef = self.ea = self.cw = self.cf = 0.0

    def _carry_ramp(self, h: float, y: float | None, T: float, tau: float, torque_in: float,
                    done: bool) -> None:
        """The prediction's response to the torque it did not hold (D22), to first order: the
        step's wheel and force equations linearised about the state (T held, s not a torque's)
        for the known difference to the last sample's torque and for the ramp's, tau after it;
        at a sample the ramp starts from its torque ``torque_in`` (kept through a restart)."""
        if not done:  # (locked, standstill, started over: this interval is not ramped)
            self._forget_ramp()
            return
        if y is not None:
            self._forget_ramp()
            self.ramp_ok, self.ramp_from = True, torque_in
            return
        g = self.g
        a, k = 1.0 - h * g.inv_j * g.fw, h * g.inv_j
        known, ramp = self.ramp_from - T, tau
        self.ew = a * self.ew + k * (known - g.r * self.ef)
        self.cw = a * self.cw + k * (ramp - g.r * self.cf)
        if not self.deep:  # (x3^' = kappa r w^ + ..., the stiff term implicit, as _update)
            den = 1.0 / (1.0 + h * self.th2 * self.v)
            self.ef = (self.ef + h * g.kappa * g.r * self.ew) * den
            self.cf = (self.cf + h * g.kappa * g.r * self.cw) * den
        self.ea += h * known

    def _apply_ramp(self, interval: float, h: float, y: float) -> float:
        """At a sample ``y``: the interval's torque is the ramp from the last sample's torque to
        this one's (D22). The wheel speed and the force take its response, the wheel
        equation's sum its integral, as far as the wheel speed bears it out: the share of the
        response that the sample confirms (0 to 1; a locked wheel, whose brake torque is static
        friction, confirms none). Returns the torque of the step that ends at the sample."""
        if not self.ramp_ok or interval > (DESIGNS + STEP_SLACK) * self.p.max_step:
            return self.torque  # (slower than every design: never VALID, the torque held)
        g = self.g
        c = (self.torque_in - self.ramp_from) / interval
        t0 = interval - h  # (the ramp's integral over the steps before the last, which has it)
        dw = self.ew + c * self.cw
        share = _clip((y - self.w) / dw, 0.0, 1.0) if dw != 0.0 else 0.0
        self.w = _clip(self.w + share * dw, 0.0, MAX_SPEED / self.p.radius)
        self.f = _clip(self.f + share * (self.ef + c * self.cf), -g.f_max, g.f_max)
        self.sq += share * (self.ea + c * 0.5 * t0 * (t0 - h)) * g.inv_r
        return self.ramp_from + c * t0

    def step(self, dt: float, wheel_speed: float | None, torque: float,
             unseen: float = 0.0) -> WheelEstimate:
        """One tick ``dt`` s after the last: the wheel speed (None or NaN: no sample), the
        torque (NaN: the last one held) and how far it may have moved since its frames (N m,
        core/torque_frames.py: D30)."""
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
        if abs(torque - self.t_sample) * self.g.inv_r > self.g.f_slew:
            self.moving = True  # (a torque frame between two wheel speeds: D20)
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
                self.ramp_ok, self.ramp_from = True, torque
            return self.estimate()
        # Up to 10 % over max_step is one step: bus timestamps jitter by microseconds and the
        # phase-locked tick moves by up to 50 us, and splitting such a step in two would make the
        # integration depend on that jitter (docs/observer.md, D13).
        n = max(1, math.ceil(dt / p.max_step - STEP_SLACK))
        h = dt / n
        self.torque_in = torque  # (the sample's own torque: the input's slew test, D20)
        self.unseen = min(unseen, 1e5) if unseen > 0.0 else 0.0  # (D30; NaN: none, as torque)
        for _ in range(n - 1):  # prediction through the gap, measurement only at its end
            self._substep(h, None)
        self._substep(h, y)
        self.torque = torque
        return self.estimate()

    def _substep(self, h: float, y: float | None) -> None:
        """One step of at most max_step, the sample ``y`` (None: none) at its end: at a sample
        the interval's torque ramped (D22), the phases, the ramp's response carried."""
        T, tau, torque_in = self.torque, self.since_meas, self.torque_in
        if y is not None and tau > 0.0:  # (after a sample a step: no ramp to apply)
            T = self._apply_ramp(tau + h, h, y)
        self._carry_ramp(h, y, T, tau, torque_in, self._phases(h, y, T))

    def _phases(self, h: float, y: float | None, T: float) -> bool:
        """The observer's phases, each one's equation above it; False: ended early (a jump,
        a lock, standstill)."""
        self.free = False  # (until _deep_slip finds it rolling free)
        held, interval = self._advance(h, y)
        self._window_sums(h, T)
        self.t_free += h * self.g.inv_free * (T - self.t_free)  # (D32)
        if y is not None and not self._take_sample(y, T, interval):
            return False  # a jump: started over from the sample
        d = self.design  # the sample's own interval counts at once
        v = self.v
        if self._lock_or_standstill():
            return False
        if y is not None:
            self._check_window(y)
        s = self._inject(h, y, T, held, d)
        if self.locked:
            self._hold_locked(h, v)
            return False
        v = self._deep_slip(h, T, v)
        f = self.f
        self._update(h, s, d, v)
        self._adapt(h, s, v, f)
        if y is not None:
            self._check_slew(interval)
        self._watch_divergence(h, s, y)
        return True

    def _advance(self, h: float, y: float | None) -> tuple[bool, float]:
        """Time since the last sample, and whether the injection is held (zero-order hold of s)
        through this step: between samples for at most the boundary layer's time constant, so
        a step split by a late sample, or inputs slower than the tick, keep the injection's
        average instead of losing it (D12)."""
        held = y is None and self.since_meas + h <= self.g.layer[self.design]
        interval = self.since_meas + h
        self.since_meas = 0.0 if y is not None else interval
        self.unconverged_for = max(self.unconverged_for - h, 0.0)
        return held, interval

    def _take_sample(self, y: float, T: float, interval: float) -> bool:
        """A sample: a jump starts the observer over (False); else its interval is learned."""
        if self.y_last is not None:
            if self._jumped(y, T, interval):
                self._jump(y)
                return False
            self._learn_interval(round(interval / self.p.max_step))
            self.dy_sample = y - self.y_last  # (the interval's terms, for D20)
            self.sq_sample = self.sq
        self.y_last = y
        self.sq = 0.0
        return True

    def _lock_or_standstill(self) -> bool:
        """Lock: the wheel stands while the car moves. The brake torque is then static
        friction, not the commanded torque, so the wheel equation carries no force information.
        Between samples the last one decides (a slow bus must not unlock the wheel every tick).
        Standstill (wheel and car stopped) ends the step here (True)."""
        p = self.p
        was_locked = self.locked
        yl = self.y_last
        slow = yl is not None and p.radius * yl < p.lock_speed
        self.locked = slow and self.v > p.standstill_speed
        if self.locked and not was_locked and self.unconverged:
            self.anchored = False  # the force held through the lock was never verified
        if slow and not self.locked:
            self._standstill(yl)  # type: ignore[arg-type]  # slow implies a sample
            return True
        return False

    def _check_slew(self, interval: float) -> None:
        """The slew tests, on the estimate corrected with the sample. The estimate is about one
        interval behind the force: moving more than f_slew between two samples, it may be off
        by as much (a brake ramp on a slow bus, D19); and a torque that moved by more than
        r f_slew since the last sample moved the force by about as much before the estimate
        could follow (D20). Either is MOVING until the next sample, unless the estimate agrees
        with the wheel equation's mean force over the interval just ended (the torque held
        through it; J w'/r with the inertia's uncertainty, and half the change from the interval
        before, in the error): informative once the
        interval is half a consistency window (shorter, the wheel speed's resolution and noise
        swamp the tolerance); a whole window's interval also clears a failed window. An
        informative interval must agree with the estimate (without the half change) whether
        it moved or not: a torque that moved unseen since its frame shows only there (D28)."""
        g = self.g
        # (and, D30, as far as it may have moved unseen since its frames)
        moved = (abs(self.torque_in - self.t_sample) + self.unseen) * g.inv_r  # N of force
        torque_moved = moved > g.f_slew
        half = 2.0 * interval >= g.window
        eq = self.sq_sample - g.j_over_r * self.dy_sample  # the mean force, times interval
        off = abs(self.f * interval - eq) + g.j_unc * abs(self.dy_sample)
        informative = half and self.eq_known
        # the force at the interval's end may be off its mean by half the change between the
        # means (a force still moving after its torque has stopped: the tire's lag)
        settled = informative and (
            off + 0.5 * abs(eq - self.eq_last * interval) <= g.f_tol * interval)
        self.eq_last, self.eq_known = eq / interval, True
        self.moving = (torque_moved or (informative and off > g.f_tol * interval)
                       or (abs(self.f - self.f_sample) > g.f_slew and not settled))
        if settled and not torque_moved and interval >= g.window:
            self.failed = False  # (as informative as a window passed alone)
        self._check_slip(moved <= 0.25 * g.f_slew)
        self.f_sample, self.t_sample = self.f, self.torque_in

    def _check_slip(self, steady: bool) -> None:
        """The slip's change since the last sample against the estimate's (D37): through the
        tire's stiffness C = kappa / th2 a slip that moved by ds moves the force by C ds
        within a relaxation length, where the wheel equation over the interval (its mean) sees
        only a ringing's or a road change's average. Further than the estimate moved, by
        more than the tolerance and slip_deviations of the change's mean absolute deviation
        (learnt where the torque is ``steady``, at this sample and the last, the wheel
        speed's resolution on top): MOVING."""
        g = self.g
        v, rw = self.v, g.r * self.y_last  # type: ignore[operator]  # (a sample: y_last set)
        d = max(v, rw, self.p.low_speed)
        slip = (rw - v) / d
        if self.has_slip and v > g.valid_v and not self.deep:
            ds = slip - self.slip_last
            dev = self.slip_dev + g.slip_floor / d  # (the resolution as slip)
            if steady and self.steady_last:
                # |C ds - dF| > f_tol + C k dev, through by th2 (th2 > 0)
                gap = abs(g.kappa * ds - self.th2 * (self.f - self.f_sample))
                if gap > self.th2 * g.f_tol + g.kappa * g.slip_k * dev:
                    self.moving = True
                # (a tail clipped: an outlier moves it little)
                self.slip_dev += g.slip_learn * (min(abs(ds), 3.75 * dev) - self.slip_dev)
        self.slip_last, self.has_slip, self.steady_last = slip, True, steady

    def _inject(self, h: float, y: float | None, T: float, held: bool, d: int) -> float:
        """x1^' = -fw/J y - r/J x3^ + T/J + lambda1 s                      (eq. 19, row 1)

        with the boundary layer s = sat((y - x1^)/phi), phi = lambda1 tau, taken implicitly:
        the x1 channel is a first-order lag of time constant tau, stable for every h (deadbeat
        at tau = 0, the discrete equivalent control). As in the plant, a brake stops the wheel
        but never turns it backwards. Returns s."""
        g = self.g
        w_pred = _clip(self.w + h * g.inv_j * (T - g.fw * self.w - g.r * self.f),
                       0.0, MAX_SPEED / self.p.radius)
        if self.locked:
            s = 0.0
            self.w = y if y is not None else w_pred
        elif y is None:
            s = self.s if held else 0.0
            self.w = max(w_pred + h * g.lambda1 * s, 0.0)
        else:
            s = _clip((y - w_pred) / (g.lambda1 * (g.layer[d] + h)), -1.0, 1.0)
            self.w = max(w_pred + h * g.lambda1 * s, 0.0)
        self.s = s
        if y is not None and abs(s) >= 1.0:  # outside the boundary layer: sliding is lost
            self.unconverged_for = max(self.unconverged_for, g.layer[d])
        return s

    def _hold_locked(self, h: float, v: float) -> None:
        """Locked: hold the force from just before lock (sliding friction is close to it; the
        low-passed value, because a tone wheel is coarse near zero speed) and dead-reckon
        x2^' = x3^/m - cx/m x2^^2 with it. The force must prove itself again after release."""
        g = self.g
        self.f = self.f_held
        self.converged = False
        self._open_window(None)
        dv = _clip(self.f * g.inv_m - g.cx_over_m * v * v, -g.a_max, g.a_max)
        self.v = _clip(v + h * dv, 0.0, MAX_SPEED)
        self._dynamics(h, dv, abs(dv))

    def _deep_slip(self, h: float, T: float, v: float) -> float:
        """Deep slip |r w - v| > deep_slip max(v, r w, low_speed), past the friction peak: the
        tire curve is flat, so slip carries no speed information; v^ is dead-reckoned and the
        tire parameters are not adapted until the wheel is back in the linear range. A wheel
        with almost no torque and force rolls freely (no slip): v^ = r w re-anchors the speed
        (after a lock or a jump), and otherwise the speed is pulled toward r w, which it
        measures (D34). Returns v^ for the update."""
        p, g = self.p, self.g
        rw = g.r * self.w
        self.deep = abs(rw - v) > p.deep_slip * max(v, rw, p.low_speed)
        # (and a torque so small that on the softest road its slip costs at most anchor_error:
        # D24; the force estimate's own, a car's drag on a lone wheel, is no slip), now and
        # in the mean (D32: a noisy pressure dips a driven wheel's torque to nothing)
        free = abs(self.f) < p.free_roll_force and rolls_free(
            max(abs(T), abs(self.t_free)), v, g.free_t, g.free_tv)
        if (self.deep or not self.anchored) and free and self.converged:  # (a force checked)
            self.v = v = rw
            self.deep = False
            self.anchored = True
        if self.deep and self.unconverged:
            self.anchored = False  # dead-reckoned with a force not known to be right
        self.free = free and not self.deep
        if self.free:  # rolling free: the speed is r w, measured (D21, D34)
            if self.converged:
                self.v = v = v + min(1.0, h * g.inv_free_speed) * (rw - v)
            self._measured_speed(rw)
        return v

    def _update(self, h: float, s: float, d: int, v: float) -> None:
        """x2^' = -cx/m x2^^2 + F_car/m + lambda2(x2^) s                   (eq. 19, row 2)
        x3^' = kappa (r w - x2^) + th1 x2^ - th2 x2^ x3^ + lambda3(x2^) s  (eq. 19, row 3)

        F_car is the car's force per wheel, the mean of its four (D34; a lone wheel's, x3^,
        as in the paper). |x2^'| is bounded by the largest acceleration the road can give (a
        wheel running away past the peak cannot drag the speed with it); the stiff
        -th2 x2^ x3^ term is implicit.
        Past the peak the relaxation model's slip drive is wrong: x3^' = lambda3 s alone."""
        g = self.g
        if not self.converged:
            self._measured_speed()  # (converging, the injection corrects a first guess: D21)
        lam2 = 0.0 if self.deep else g.l2[3 * d] + v * (g.l2[3 * d + 1] + v * g.l2[3 * d + 2])
        lam3 = g.l3[2 * d] + v * g.l3[2 * d + 1]
        drag = g.cx_over_m * v * v
        # one car, one speed: it moves with the car's force, not the wheel's own (D34, D21)
        fc = (self.f_car if self.car else self.f) * g.inv_m
        dv = _clip(fc - drag + lam2 * s, -g.a_max, g.a_max)
        v_new = v + h * dv
        self._dynamics(h, _clip(fc - drag, -g.a_max, g.a_max), abs(fc))
        if self.deep:
            f_new = self.f + h * lam3 * s
        else:
            f_new = (self.f + h * (g.kappa * (g.r * self.w - v) + self.th1 * v + lam3 * s)) / (
                1.0 + h * self.th2 * v)
        self.v = _clip(v_new, 0.0, MAX_SPEED)
        self.f = _clip(f_new, -g.f_max, g.f_max)

    def _adapt(self, h: float, s: float, v: float, f_old: float) -> None:
        """th1^' = q1 x2^ e3, th2^' = -q2 x2^ x3^ e3, e3 = -(J lambda1 / r) s  (eqs. 30, 33)

        with the projection of F0 = th1/th2, the intercept of the force-slip tangent, into
        [min(F, 0), max(F, 0)] (outside it th1 would trade for a vehicle-speed offset); and the
        low-passed force held at lock, from before the peak was passed. ``v`` and ``f_old``
        are x2^ and x3^ before the update."""
        p, g = self.p, self.g
        f = self.f
        e3 = 0.0 if self.deep else -g.e3_gain * s
        th1 = self.th1 + h * g.q1 * v * e3
        self.th2 = th2 = _clip(self.th2 - h * g.q2 * v * f_old * e3, p.theta2_min, p.theta2_max)
        self.th1 = _clip(th1, th2 * min(f, 0.0), th2 * max(f, 0.0))
        if not self.deep:
            self.f_held += h * g.inv_hold * (f - self.f_held)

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
        """A sample no torque and no road explains (a restarted sensor, the plant's loop, a
        lock's release on a coarse tone wheel): start over from it, as from a first sample
        (D18). A wheel faster than the car starts free rolling; one slower keeps the speed
        dead-reckoned until it rolls free (a released wheel spins up to the car's speed)."""
        slower = self.p.radius * y < self.v
        self.reset(y, self.v if slower else None, 0.0)
        self.reset_for = self.p.reset_hold
        if slower:
            self.anchored = False

    def _standstill(self, y: float) -> None:
        # Car stopped: no slip, no longitudinal force; keep the state at rest so the observer
        # starts cleanly when the wheel turns again (and proves itself again then).
        self.anchored = True
        self.w = y
        self.v = self.p.radius * y
        self._measured_speed()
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
            # the speed is kept, and so is what supports it
            kept = self.anchored, self.v_anchor, self.v_dyn, self.v_abs
            self.reset(y, self.v, self.f_held)
            self.reset_for = p.reset_hold
            self.anchored, self.v_anchor, self.v_dyn, self.v_abs = kept

    def align_speed(self, v: float, dispute: float = 0.0, size: float = 0.0) -> None:
        """Take the vehicle speed from outside (the fused reference) when this wheel has lost it,
        with the trusted wheels' dispute and dynamics size (D21): the speed it takes carries
        their checks."""
        if math.isfinite(v):
            self.v = _clip(v, 0.0, MAX_SPEED)
            self.anchored = True
            self.v_anchor, self.v_dyn, self.v_abs = self.v - dispute, 0.0, size

    def pull_speed(self, v: float, gain: float) -> None:
        """Move the vehicle speed estimate toward ``v`` (the fused speed) by ``gain`` (0..1)."""
        if math.isfinite(v):
            self.v = _clip(self.v + gain * (v - self.v), 0.0, MAX_SPEED)

    @property
    def speed_trusted(self) -> bool:
        """Whether this wheel's own speed estimate is informative (linear tire range, fresh)."""
        return not (self.deep or self.locked or self.since_meas > self.g.stale[self.design]
                    or self.reset_for > 0.0 or self.unconverged or not self.anchored
                    or self.disputed)

    @property
    def disputed(self) -> bool:
        """The speed's two sources disagree (D21): since the wheel last rolled free, the
        speed moved other than the force's dynamics say, by more than they can be off (the
        mass's uncertainty times the speed change they made, and speed_dispute; never more
        than speed_dispute_max): the injection or the fused speed moved it, on the tire model's
        word alone."""
        g = self.g
        allowed = min(g.v_dispute + g.m_unc * self.v_abs, g.v_dispute_max)
        return abs(self.v - self.v_anchor - self.v_dyn) > allowed

    def _measured_speed(self, v: float | None = None) -> None:
        """The speed measured (``v``; None: the estimate's own): D21's anchor."""
        self.v_anchor, self.v_dyn, self.v_abs = self.v if v is None else v, 0.0, 0.0

    def _dynamics(self, h: float, dv: float, size: float) -> None:
        """What the model's dynamics moved the speed by (bounded: a run never anchored)"""
        self.v_dyn = _clip(self.v_dyn + h * dv, -2.0 * MAX_SPEED, 2.0 * MAX_SPEED)
        self.v_abs = min(self.v_abs + h * size, 2.0 * MAX_SPEED)

    @property
    def unconverged(self) -> bool:
        """Not known to be right: no consistency window passed yet, or one failed lately."""
        # (the latch counts down in steps that need not sum exactly: half a step of slack)
        return (not self.converged or self.unconverged_for > 0.5 * self.p.max_step
                or self.too_slow or self.moving or self.failed)

    def estimate(self) -> WheelEstimate:
        p = self.p
        rw = p.radius * self.w
        v = self.v
        health = Health(0)
        # below valid_speed a tone wheel is too coarse and slip ill-defined: STANDSTILL; a
        # wheel that slow while the car is not reads its last tooth's decay, not its motion
        # (D36: the wheel equation there is no check)
        slow = rw < self.g.valid_rw
        standstill = v <= self.g.valid_v and slow
        coarse = slow and not standstill and not self.locked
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
        if self.unconverged or self.disputed or coarse:
            health |= Health.UNCONVERGED
        if self.deep or self.locked or not self.anchored:
            health |= Health.DEAD_RECKONED
        if self.initialised and self.anchored and not health & NOT_VALID:
            health |= Health.VALID  # (an unanchored speed makes the slip unknown)
        slip = (rw - v) / max(v, rw, p.low_speed)
        return WheelEstimate(self.w, v, self.f, slip, self.th1, self.th2, health)
