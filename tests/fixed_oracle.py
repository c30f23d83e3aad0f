"""The compiled kernel's test oracle: fxp.c written again in Python, integer for integer.

Test-only (the package has one compiled observer and one float reference): the tests check
that the kernel, host and firmware builds alike, gives these integers bit for bit on random and
simulated inputs, so that a change to fxp.c that changes a number is seen, and where.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from tireobs_can.core.ecu import EcuGains, EcuOutput, Fault
from tireobs_can.core.fixed import (
    I32_MAX,
    ONE_S,
    RECIP_C1,
    RECIP_C2,
    STEP_CAP,
    TORQUE_MAX,
    FixedFusion,
    FixedGains,
    q,
    sat32,
)
from tireobs_can.core.interval import IntervalLearner
from tireobs_can.core.params import (
    DEFAULT_BRAKE_GAIN,
    DESIGNS,
    MAX_SPEED,
    WINDOW_CAP,
    FusionParams,
    ObserverParams,
)
from tireobs_can.core.types import NOT_VALID, Health, VehicleEstimate, WheelEstimate
from tireobs_can.core.vehicle import WHEELS, not_valid, run_columns, wheel_torque

U32_MAX = 2**32 - 1


def unseen_q4(unseen: float) -> int:
    """wheel_step's unseen in Q4: not positive (or NaN) is none (D30)."""
    return q(min(unseen, TORQUE_MAX), 4) if unseen > 0.0 else 0


def mul(a: int, b: int, shift: int) -> int:
    """(a * b) >> shift with rounding, saturated to int32 (int64 product in C)."""
    return sat32((a * b + (1 << (shift - 1))) >> shift) if shift > 0 else sat32(a * b)


def ratio(a: int, d: int, shift: int) -> int:
    """round(a * 2^shift / d) for 0 < d < 2^31, saturated, without a division.

    d is normalised to dn = d 2^k in [2^30, 2^31); x ~ 2^60 / dn (1/d' in Q29, at most 2^30)
    from the linear guess and three Newton steps x += x (1 - d' x) (error 17^-8, below the Q29
    LSB); then a / d = a x 2^(k-60). Every product is int32 x int32 (one SMULL on a Cortex-M4).
    Requires 60 - k - shift >= 1 (every caller's range does: see fxp.c)."""
    k = 31 - d.bit_length()
    dn = d << k
    x = RECIP_C1 - ((RECIP_C2 * dn) >> 31)
    for _ in range(3):
        x += (x * ((1 << 29) - ((dn * x) >> 31))) >> 29
    s = 60 - k - shift
    return sat32((a * x + (1 << (s - 1))) >> s)


def clip(x: int, lo: int, hi: int) -> int:
    return lo if x < lo else hi if x > hi else x


def steps_of(dt: float, h: float) -> int:
    """round(dt / h) nominal steps, 0..STEP_CAP (any n beyond the gap limit resets alike, so
    1e305 s is no overflow): the float boundary's step count, as _smo.c's."""
    return min(round(min(dt / h, 1e15)), STEP_CAP) if dt > 0.0 and math.isfinite(dt) else 0


class FixedPointObserver(IntervalLearner):
    """Integer twin of :class:`SlidingModeObserver` (same interface, same decisions)."""

    y_win: int | None
    win_n: int
    sf: int
    sf2: int
    sd: int
    sd2: int
    prev: tuple[int, int, int, int, int, int] | None

    def __init__(self, params: ObserverParams | None = None) -> None:
        self.p = params or ObserverParams()
        self.g = FixedGains.from_params(self.p)
        self.car, self.f_car = False, 0
        self.reset(None)

    def reset(self, omega: float | None, v: float | None = None, force: float = 0.0) -> None:
        self.initialised = omega is not None and math.isfinite(omega)
        self.v_init = v
        w = q(omega, 16) if self.initialised else 0  # type: ignore[arg-type]
        v_q = q(v, 16) if v is not None and math.isfinite(v) else mul(w, self.g.r_q16, 16)
        self._reset_q(w, v_q, q(force, 4))
        self.torque = 0
        self.since_meas = 0
        if not self.initialised:  # the bus's rate outlives a divergence reset, not this one
            self._forget_interval()
            self.t_free = 0

    def _reset_q(self, w: int, v: int, f: int) -> None:
        g = self.g
        self.w = w
        self.v = clip(v, 0, I32_MAX)
        self.f = self.f_held = self.f_sample = clip(f, -g.f_max, g.f_max)
        self.th1 = g.th1_init
        self.th2 = g.th2_init
        self.s = 0
        self.saturated_for = 0
        self.reset_for = 0
        self.locked = False
        self.deep = False
        self.free = False
        self.y_last: int | None = None
        self.converged = False
        self.unconverged_for = 0
        self.anchored = True  # SlidingModeObserver.anchored
        self.torque_in = self.t_sample = 0
        self.unseen = 0  # Q4: the sample's torque's possible move since its frames (D30)
        self.sq = self.sq_sample = 0  # saturated int32
        self.dy_sample = self.eq_last = self.eq_steps = 0
        self.moving = self.failed = False
        self.slip_last = self.slip_dev = 0  # Q20 (D37)
        self.has_slip = self.steady_last = False
        self._measured_speed()
        self._open_window(None)
        self._forget_ramp()

    def _forget_ramp(self) -> None:
        self.ramp_ok, self.ramp_from = False, 0
        self.ew = self.ef = self.cw = self.cf = self.ea = 0

    def _apply_ramp(self, interval: int, y: int) -> int:
        """The interval's torque ramped from the last sample's (D22), as far as the wheel speed
        bears it out; the last step's torque."""
        if not self.ramp_ok or interval > DESIGNS:
            return self.torque
        g = self.g
        n1 = interval - 1
        c = mul(sat32(self.torque_in - self.ramp_from), g.k_recip[n1], 20)  # Q8 N m a step
        dw = sat32(self.ew + mul(c, self.cw, 8))
        resid = y - self.w
        if dw == 0 or resid == 0 or (resid > 0) != (dw > 0):
            share = 0
        elif abs(resid) >= abs(dw):
            share = ONE_S
        else:
            share = ratio(sat32(abs(resid)), sat32(abs(dw)), 15)
        if share:
            df = sat32(self.ef + mul(c, self.cf, 8))
            ramp = (c * ((n1 * (n1 - 1)) >> 1)) >> 4
            self.w = clip(self.w + mul(share, dw, 15), 0, g.w_max)
            self.f = clip(self.f + mul(share, df, 15), -g.f_max, g.f_max)
            self.sq = sat32(self.sq + mul(mul(sat32(self.ea + ramp), g.k_ir, 16), share, 15))
        return sat32(self.ramp_from + ((c * n1) >> 4))

    def _carry_ramp(self, y: int | None, T: int, tau: int, torque_in: int, done: bool) -> None:
        g = self.g
        if not done or y is not None:
            self._forget_ramp()
            if done:
                self.ramp_ok, self.ramp_from = True, torque_in
            return
        known, ramp = sat32(self.ramp_from - T), sat32(tau << 4)
        self.ew = sat32(self.ew - mul(self.ew, g.k_fw, 24) + mul(known, g.k_tj, 24)
                        - mul(self.ef, g.k_fj, 24))
        self.cw = sat32(self.cw - mul(self.cw, g.k_fw, 24) + mul(ramp, g.k_tj, 24)
                        - mul(self.cf, g.k_fj, 24))
        if not self.deep:
            den = sat32(min((1 << 16) + mul(mul(self.th2, self.v, 20), g.h_q24, 20), I32_MAX))
            rden = ratio(1 << 16, den, 16)
            self.ef = mul(sat32(self.ef + mul(mul(g.r_q16, self.ew, 16), g.k_kappa, 16)), rden,
                          16)
            self.cf = mul(sat32(self.cf + mul(mul(g.r_q16, self.cw, 16), g.k_kappa, 16)), rden,
                          16)
        self.ea = sat32(self.ea + known)

    def _measured_speed(self, v: int | None = None) -> None:
        self.v_anchor, self.v_dyn, self.v_abs = self.v if v is None else v, 0, 0

    def _dynamics(self, dv: int, size: int) -> None:
        g = self.g
        self.v_dyn = clip(self.v_dyn + mul(dv, g.h_q24, 24), -g.v_cap, g.v_cap)
        self.v_abs = sat32(min(self.v_abs + mul(size, g.h_q24, 24), g.v_cap))

    @property
    def disputed(self) -> bool:
        g = self.g
        allowed = min(g.v_dispute + mul(g.m_unc, self.v_abs, 16), g.v_dispute_max)
        return abs(self.v - self.v_anchor - self.v_dyn) > allowed

    def _open_window(self, y: int | None, keep: bool = False) -> None:
        self.prev = (self.y_win or 0, self.win_n, self.sf, self.sf2, self.sd, self.sd2) if keep \
            else None
        self.y_win = y
        self.win_n = self.sf = self.sf2 = self.sd = self.sd2 = 0  # int64 in C

    def step(self, dt: float, wheel_speed: float | None, torque: float,
             unseen: float = 0.0) -> WheelEstimate:
        """Boundary: floats in, integers through the kernel, floats out."""
        y = q(wheel_speed, 16) if wheel_speed is not None and math.isfinite(wheel_speed) else None
        n = steps_of(dt, self.p.max_step)
        t_q = q(max(min(torque, TORQUE_MAX), -TORQUE_MAX), 4) if math.isfinite(torque) \
            else self.torque
        self.step_n(n, y, t_q, unseen_q4(unseen))
        return self.estimate()

    def step_n(self, n: int, y: int | None, torque_q4: int, unseen: int = 0) -> None:
        """One call in integers: ``n`` (0..STEP_CAP) nominal steps since the last call, the wheel
        speed (Q16) or None, the wheel torque (Q4). The first sample initialises the wheel."""
        if not self.initialised:
            if y is None:
                self.torque = torque_q4
                self.since_meas = min(self.since_meas + n, STEP_CAP)
                return
            self.initialised = True
            v0 = self.v_init
            w = clip(y, 0, self.g.w_max)
            self._reset_q(w, q(v0, 16) if v0 is not None else mul(w, self.g.r_q16, 16), self.f)
            n = 0
        self.step_q(n, y, torque_q4, max(unseen, 0))

    def step_q(self, n: int, y: int | None, torque_q4: int, unseen: int = 0) -> None:
        """Integer kernel: ``n`` nominal steps (prediction), the measurement at the last one."""
        g = self.g
        if y is not None:
            y = clip(y, 0, g.w_max)
        if mul(abs(torque_q4 - self.t_sample), g.k_ir, 16) > g.f_slew:
            self.moving = True  # a torque frame between two wheel speeds (D20)
        if n > g.max_gap_steps or (y is not None and self.since_meas + n > g.max_gap_steps):
            integrated = n <= g.max_gap_steps
            self._reset_q(y if y is not None else self.w, self.v, self.f)
            self.reset_for = g.reset_steps
            self.anchored = integrated
            n = 0
        if n > 0:
            self.torque_in, self.unseen = torque_q4, unseen
        for _ in range(n - 1):
            self._substep(None)
        if n > 0:
            self._substep(y)
        elif y is not None:
            self.since_meas = 0
            self.ramp_ok, self.ramp_from = True, torque_q4
        self.torque = torque_q4

    def _substep(self, y: int | None) -> None:
        T, tau, torque_in = self.torque, self.since_meas, self.torque_in
        if y is not None and tau > 0:
            T = self._apply_ramp(tau + 1, y)
        self._carry_ramp(y, T, tau, torque_in, self._phases(y, T))

    def _phases(self, y: int | None, T: int) -> bool:
        g = self.g
        self.free = False
        d = self.design
        held = y is None and self.since_meas < g.hold_steps[d]  # s held between samples (D12)
        interval = self.since_meas + 1
        self.since_meas = 0 if y is not None else min(interval, STEP_CAP)
        self.unconverged_for = max(self.unconverged_for - 1, 0)
        tr = mul(T, g.k_ir, 16) - mul(self.w, g.k_fwr, 28)
        self.sq = sat32(self.sq + tr)
        if self.y_win is not None:  # the wheel equation's terms over the window (D15)
            self.win_n += 1
            self.sf += self.f
            self.sf2 += self.f * self.f
            self.sd += tr
            self.sd2 += tr * tr
        self.t_free = sat32(self.t_free + mul(T - self.t_free, g.k_free, 16))  # (D32)
        if y is not None:
            if self.y_last is not None:
                if self._jumped(y, T, interval):
                    # a jump: start over from the sample, free rolling if faster than the
                    # car, else with the speed kept, dead-reckoned
                    ry = mul(y, g.r_q16, 16)
                    slower = ry < self.v
                    self._reset_q(y, self.v if slower else ry, 0)
                    self.reset_for = g.reset_steps
                    self.anchored = not slower
                    return False
                self._learn_interval(interval)
                self.dy_sample = sat32(y - self.y_last)
                self.sq_sample = self.sq
            self.y_last = y
            self.sq = 0
        d = self.design
        v = self.v
        was_locked = self.locked
        yl = self.y_last  # between samples the last one decides lock and standstill
        slow = yl is not None and yl < g.lock_w
        self.locked = slow and v > g.standstill_v
        if self.locked and not was_locked and self.unconverged:
            self.anchored = False
        if slow and not self.locked:
            # standstill: w = y, v = r y, F = 0
            self.anchored = True
            self.w, self.v, self.f, self.s = yl, mul(yl, g.r_q16, 16), 0, 0  # type: ignore
            self._measured_speed()
            self.converged = False
            self._open_window(None)
            return False
        if y is not None:
            self._check_window(y)
        # x1^' = -fw/J y - r/J x3^ + T/J + lambda1 s
        w_pred = clip(self.w + mul(T, g.k_tj, 24) - mul(self.f, g.k_fj, 24)
                      - mul(self.w, g.k_fw, 24), 0, g.w_max)  # never backwards
        if self.locked:
            s = 0
            self.w = y if y is not None else w_pred
        elif y is None:
            s = self.s if held else 0
            self.w = clip(w_pred + mul(s, g.k_w, 16), 0, g.w_max)
        else:
            s = clip(mul(y - w_pred, g.k_s[d], 16), -ONE_S, ONE_S)
            self.w = clip(w_pred + mul(s, g.k_w, 16), 0, g.w_max)
        self.s = s
        if y is not None and abs(s) >= ONE_S:  # outside the boundary layer: sliding is lost
            self.unconverged_for = max(self.unconverged_for, g.hold_steps[d])
        if self.locked:
            self.f = self.f_held
            self.converged = False
            self._open_window(None)
            acc = clip(mul(self.f, g.k_fm, 16) - mul(mul(v, v, 16), g.k_cx, 24), -g.a_max,
                       g.a_max)
            self.v = clip(v + mul(acc, g.h_q24, 24), 0, I32_MAX)
            self._dynamics(acc, abs(acc))
            return False
        rw = mul(g.r_q16, self.w, 16)
        vs = rw - v
        self.deep = abs(vs) > mul(g.deep_q16, max(v, rw, g.low_v), 16)
        t = max(abs(T), abs(self.t_free))
        free = abs(self.f) < g.free_f and t < g.free_t and (t * v >> 4) < g.free_tv
        if (self.deep or not self.anchored) and free and self.converged:
            self.v = v = rw  # free rolling: re-anchor the speed on the wheel
            vs = 0
            self.deep = False
            self.anchored = True
        if self.deep and self.unconverged:
            self.anchored = False
        self.free = free and not self.deep
        if self.free:  # the speed measured, r w, and pulled toward it (D34)
            if self.converged:
                self.v = v = clip(v + mul(rw - v, g.k_free_v, 16), 0, I32_MAX)
                vs = rw - v
            self._measured_speed(rw)
        if not self.converged:
            self._measured_speed()
        if self.deep:
            lam2 = 0
        else:
            lam2 = sat32(g.l2[3 * d] + mul(v, g.l2[3 * d + 1], 24)
                         + mul(mul(v, v, 16), g.l2[3 * d + 2], 40))
        lam3 = g.l3[2 * d] + mul(v, g.l3[2 * d + 1], 32)
        # x2^' = -cx/m x2^^2 + F_car/m + lambda2 s, |x2^'| <= a_max (D34)
        fcm = mul(self.f_car if self.car else self.f, g.k_fm, 16)
        acc = fcm - mul(mul(v, v, 16), g.k_cx, 24) + mul(lam2, s, 15)
        v_new = clip(v + mul(clip(acc, -g.a_max, g.a_max), g.h_q24, 24), 0, I32_MAX)
        # x3^ update; lambda3 s h in Q4 = lam3 * s * h >> (15 + 24 - 4)
        inj = mul(lam3 * s, g.h_q24, 35)
        if self.deep:
            f_new = self.f + inj
        else:
            # implicit in F: (1 + h theta2 v) F+ = F + h kappa vs + h theta1 v + inj
            num = sat32(self.f + mul(vs, g.k_kappa, 16) + mul(mul(self.th1, v, 16), g.h_q24, 24)
                        + inj)
            den = min((1 << 16) + mul(mul(self.th2, v, 20), g.h_q24, 20), I32_MAX)  # Q16, >= 1
            f_new = ratio(num, den, 16)
        # theta^' = Q Psi^T x3~, x3~ = -(J lambda1/r) s
        e3 = 0 if self.deep else -mul(g.k_e3, s, 15)
        th1 = self.th1 + mul(mul(v, e3, 16), g.k_q1, 24)
        th2 = self.th2 - mul(mul(mul(v, self.f, 16), e3, 8), g.k_q2, 24)
        self.th2 = th2 = clip(th2, g.th2_min, g.th2_max)
        acc0 = fcm - mul(mul(v, v, 16), g.k_cx, 24)
        self._dynamics(clip(acc0, -g.a_max, g.a_max), abs(fcm))
        self.v = v_new
        self.f = f = clip(sat32(f_new), -g.f_max, g.f_max)
        self.th1 = clip(th1, mul(th2, min(f, 0), 16), mul(th2, max(f, 0), 16))
        if not self.deep:
            self.f_held = sat32(self.f_held + mul(self.f - self.f_held, g.k_hold, 16))
        if y is not None:
            self._check_slew(interval)
        self.saturated_for = self.saturated_for + 1 if abs(s) >= ONE_S else 0
        self.reset_for = max(self.reset_for - 1, 0)
        if self.saturated_for > g.divergence_steps and y is not None:
            kept = self.anchored, self.v_anchor, self.v_dyn, self.v_abs
            self._reset_q(y, self.v, self.f_held)
            self.reset_for = g.reset_steps
            self.anchored, self.v_anchor, self.v_dyn, self.v_abs = kept
        return True

    def _jumped(self, y: int, torque: int, interval: int) -> bool:
        """SlidingModeObserver._jumped in Q16 (omega, m/s) per nominal step."""
        g = self.g
        dy = y - self.y_last  # type: ignore[operator]  # called with a last sample only
        return (dy > g.jump_w + interval * (g.jump_f + mul(max(torque, 0), g.jump_t, 24))
                or -dy > g.jump_w + interval * (g.jump_f + mul(max(-torque, 0), g.jump_t, 24))
                or (torque < g.free_t and mul(mul(g.r_q16, y, 16), g.jump_k, 16)
                    > self.v + g.jump_v + interval * g.jump_a))

    def _check_window(self, y: int) -> None:
        """SlidingModeObserver._check_window in steps: sums in Q4 (Q8 squared) x steps."""
        g = self.g
        if self.y_win is None or self.win_n > WINDOW_CAP:
            self._open_window(y)
            return
        if self.win_n >= g.window_steps:
            self._judge(y - self.y_win, self.win_n, self.sf, self.sf2, self.sd, self.sd2, True)
            self._open_window(y, keep=True)
        elif self.prev is not None:
            y0, n, sf, sf2, sd, sd2 = self.prev
            self._judge(y - y0, n + self.win_n, sf + self.sf, sf2 + self.sf2, sd + self.sd,
                        sd2 + self.sd2, False)

    def _check_slew(self, interval: int) -> None:
        """SlidingModeObserver._check_slew in Q4 force x steps (D19, D20, D28)."""
        g = self.g
        moved = mul(sat32(abs(self.torque_in - self.t_sample) + self.unseen), g.k_ir, 16)
        torque_moved = moved > g.f_slew
        half = 2 * interval >= g.window_steps
        eq = self.sq_sample - mul(self.dy_sample, g.k_jr, 28)
        off = abs(self.f * interval - eq) + mul(abs(self.dy_sample), g.k_ju, 28)
        informative = half and self.eq_steps > 0
        settled = informative and (
            off + (abs(eq - ratio(self.eq_last, self.eq_steps, 0) * interval) >> 1)
            <= g.f_tol * interval)
        self.moving = (torque_moved or (informative and off > g.f_tol * interval)
                       or (abs(self.f - self.f_sample) > g.f_slew and not settled))
        if settled and not torque_moved and interval >= g.window_steps:
            self.failed = False
        self._check_slip(moved <= g.f_slew >> 2)
        self.eq_last = sat32(eq)
        self.eq_steps = interval
        self.f_sample = self.f
        self.t_sample = self.torque_in

    def _check_slip(self, steady: bool) -> None:
        """SlidingModeObserver._check_slip in Q20 slip (D37): 2^36 / d once."""
        g = self.g
        rw = mul(g.r_q16, self.y_last, 16)  # type: ignore[arg-type]
        inv = ratio(1 << 16, sat32(max(self.v, rw, g.low_v)), 20)
        slip = mul(sat32(rw - self.v), inv, 16)
        if self.has_slip and self.v > g.valid_v and not self.deep:
            ds = slip - self.slip_last
            dev = sat32(self.slip_dev + mul(g.slip_floor, inv, 16))
            if steady and self.steady_last:
                gap = abs(g.slip_kappa * ds - self.th2 * (self.f - self.f_sample))
                if gap > self.th2 * g.f_tol + g.slip_kk * dev:
                    self.moving = True
                a = min(abs(ds), (dev * 15) >> 2)
                self.slip_dev = sat32(self.slip_dev + mul(a - self.slip_dev, g.slip_learn, 16))
        self.slip_last, self.has_slip, self.steady_last = slip, True, steady

    def _judge(self, dy: int, n: int, sf: int, sf2: int, sd: int, sd2: int,
               alone: bool) -> None:
        g = self.g
        allowed = g.f_tol * n
        mean_err = sf - (sd - mul(dy, g.k_jr, 28))
        swing_f = sf2 * n - sf * sf
        swing_d = sd2 * n - sd * sd
        if (abs(mean_err) + mul(abs(dy), g.k_ju, 28) <= allowed
                and swing_f <= allowed * allowed + swing_d):
            self.converged = True
            self.failed = self.failed and not alone
        else:
            self.failed = True

    def align_speed(self, v: float) -> None:
        if math.isfinite(v):
            self.align_q(q(v, 16))

    def pull_speed(self, v: float, gain: float) -> None:
        if math.isfinite(v):
            self.pull_q(q(v, 16), q(gain, 16))

    def align_q(self, v: int, dispute: int = 0, size: int = 0) -> None:
        """Take the car's speed (Q16): this wheel's own is not trusted; with the trusted
        wheels' dispute and dynamics size (D21)."""
        self.v = clip(v, 0, I32_MAX)
        self.anchored = True
        self.v_anchor, self.v_dyn, self.v_abs = sat32(self.v - dispute), 0, size

    def pull_q(self, v: int, gain: int) -> None:
        """Move the speed toward the car's (Q16) by ``gain`` (Q16, 0..1)."""
        self.v = clip(self.v + mul(v - self.v, gain, 16), 0, I32_MAX)

    @property
    def speed_trusted(self) -> bool:
        return not (self.deep or self.locked or self.since_meas > self.g.stale_steps[self.design]
                    or self.reset_for > 0 or self.unconverged or not self.anchored
                    or self.disputed)

    @property
    def unconverged(self) -> bool:
        return (not self.converged or self.unconverged_for > 0 or self.too_slow or self.moving
                or self.failed)

    def health_bits(self) -> int:
        """The health bits (types.Health) as an integer: fxp_health."""
        g = self.g
        h = 0
        slow = self.w < g.valid_w
        standstill = self.v <= g.valid_v and slow
        if standstill:
            h |= Health.STANDSTILL
        if self.locked:
            h |= Health.LOCKED
        if self.since_meas > g.stale_steps[self.design]:
            h |= Health.STALE
        if self.reset_for > 0:
            h |= Health.RESET
        if abs(self.f) >= g.f_max:
            h |= Health.SATURATED
        if self.unconverged or self.disputed or (slow and not standstill and not self.locked):
            h |= Health.UNCONVERGED
        if self.deep or self.locked or not self.anchored:
            h |= Health.DEAD_RECKONED
        if self.initialised and self.anchored and not h & NOT_VALID:
            h |= Health.VALID
        return int(h)

    def slip_q15(self) -> int:
        """Slip (r w - v) / max(v, r w, low_speed) in Q15, without a division."""
        g = self.g
        rw = mul(g.r_q16, self.w, 16)
        return ratio(sat32(rw - self.v), max(self.v, rw, g.low_v), 15)

    def estimate(self) -> WheelEstimate:
        # Q16 rounding of r*w may put v a few LSB above the bound; the output keeps the bound.
        w, v, f = self.w / 65536.0, min(self.v / 65536.0, MAX_SPEED), self.f / 16.0
        rw = self.p.radius * w
        slip = (rw - v) / max(v, rw, self.p.low_speed)
        return WheelEstimate(w, v, f, slip, self.th1 / 16.0, self.th2 / 65536.0,
                             Health(self.health_bits()))


INV_Q30 = (0, 1 << 30, 1 << 29, 357913941, 1 << 28)  # 1/n in Q30: the mean without a division


def fuse_speed_q(speeds: Sequence[int], trusted: Sequence[bool], f: FixedFusion
                 ) -> tuple[int, int]:
    """fxp_fuse's speed: the median-gated mean of the trusted wheels (all when none is)."""
    pool = [v for v, ok in zip(speeds, trusted) if ok] or list(speeds)
    ordered = sorted(pool)
    n = len(ordered)
    median = ordered[n // 2] if n % 2 else (ordered[n // 2 - 1] + ordered[n // 2]) >> 1
    gate = max(f.outlier_abs, mul(f.outlier_rel, median, 16))
    kept = [v for v in pool if abs(v - median) <= gate]
    if not kept:
        return median, 0
    return sat32((sum(kept) * INV_Q30[len(kept)] + (1 << 29)) >> 30), len(kept)


def fuse_fixed(observers: Sequence[FixedPointObserver], trusted: Sequence[bool], f: FixedFusion,
               n: int) -> tuple[int, int, bool]:
    """fxp_fuse: the fused speed (Q16), the wheels used, whether any wheel is trusted; the
    speed handed back, the pull over ``n`` nominal steps."""
    free = [ok and o.free for o, ok in zip(observers, trusted)]  # (D34)
    v, used = fuse_speed_q([o.v for o in observers], free if any(free) else trusted, f)
    f_car = sat32((sum(o.f for o in observers) * INV_Q30[4] + (1 << 29)) >> 30)
    for o in observers:
        o.car, o.f_car = True, f_car
    valid = any(trusted)
    if valid:
        pull = min(n * f.k_pull, 1 << 16)
        mine = [o for o, ok in zip(observers, trusted) if ok]
        inv = INV_Q30[len(mine)]
        dispute = sat32((sum(o.v - o.v_anchor - o.v_dyn for o in mine) * inv + (1 << 29)) >> 30)
        size = sat32((sum(o.v_abs for o in mine) * inv + (1 << 29)) >> 30)
        for o, ok in zip(observers, trusted):
            if ok:
                o.pull_q(v, pull)
            else:
                o.align_q(v, dispute, size)
    return v, used, valid


class OracleVehicle:
    """_kernel.c's vehicle_step and vehicle_run: four wheels behind the float boundary, the
    time carried over in whole steps (``t_rem``)."""

    def __init__(self, params: ObserverParams | None = None,
                 brake_gain: float = DEFAULT_BRAKE_GAIN, fusion: FusionParams | None = None
                 ) -> None:
        self.params = params or ObserverParams()
        self.brake_gain = brake_gain
        self.fusion = FixedFusion.from_params(fusion or FusionParams(), self.params.max_step)
        self.observers = [FixedPointObserver(self.params) for _ in WHEELS]
        self.t_rem = 0.0

    def reset(self) -> None:
        for o in self.observers:
            o.reset(None)
        self.t_rem = 0.0

    def steps(self, dt: float) -> int:
        """host_steps: whole nominal steps of dt plus the time left over from before."""
        if not (dt > 0.0 and math.isfinite(dt)):
            return 0
        h = self.params.max_step
        t = dt + self.t_rem
        n = min(round(min(t / h, 1e15)), STEP_CAP)
        self.t_rem = t - n * h if n < STEP_CAP else 0.0
        return n

    def _wheel(self, o: FixedPointObserver, n: int, wheel_speed: float, torque: float,
               unseen: float = 0.0) -> WheelEstimate:
        y = q(wheel_speed, 16) if math.isfinite(wheel_speed) else None
        t_q = q(max(min(torque, TORQUE_MAX), -TORQUE_MAX), 4) if math.isfinite(torque) \
            else o.torque
        o.step_n(n, y, t_q, unseen_q4(unseen))
        return o.estimate()

    def step(self, dt: float, wheel_speed: Sequence[float | None],
             brake_pressure: Sequence[float], drive_torque: Sequence[float],
             unseen: Sequence[float] | None = None) -> VehicleEstimate:
        n = self.steps(dt)
        est, trusted = [], []
        for i, o in enumerate(self.observers):
            p = brake_pressure[i]
            w = wheel_speed[i]
            e = self._wheel(o, n, math.nan if w is None else w,
                            wheel_torque(drive_torque[i], p if math.isfinite(p) else 0.0,
                                         self.brake_gain),
                            unseen[i] if unseen is not None else 0.0)
            est.append(e)
            trusted.append(o.speed_trusted and bool(e.health & (Health.VALID
                                                                  | Health.STANDSTILL)))
        v, used, valid = fuse_fixed(self.observers, trusted, self.fusion, n)
        if not valid:
            est = [not_valid(e, Health.DEAD_RECKONED) for e in est]
        return VehicleEstimate(v / 65536.0, valid, used, tuple(est))

    def run(self, t: np.ndarray, omega: np.ndarray, torque: np.ndarray,
            unseen: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """host_vehicle_run: (wheels, rows) inputs with 1 or 4 wheels; one wheel has no fusion
        partner, its own speed is the speed."""
        nw, n = omega.shape
        if unseen is None:
            unseen = np.zeros((nw, n))
        out = run_columns(nw, n)
        prev = t[0] if n else 0.0
        for k in range(n):
            dt = float(t[k] - prev)
            prev = t[k]
            if nw == 1:
                o = self.observers[0]
                e = self._wheel(o, self.steps(dt), float(omega[0, k]), float(torque[0, k]),
                                float(unseen[0, k]))
                wheels, v = (e if o.speed_trusted else not_valid(e),), e.v
            else:
                ve = self.step(dt, omega[:, k].tolist(), [0.0] * 4, torque[:, k].tolist(),
                               unseen[:, k].tolist())
                wheels, v = ve.wheels, ve.v
            out["v_hat"][k] = v
            for i, e in enumerate(wheels):
                out["F_hat"][i, k], out["v_wheel"][i, k] = e.force, e.v
                out["slip_hat"][i, k], out["health"][i, k] = e.slip, int(e.health)
        return out


class EcuEstimator:
    """Four fixed-point wheel observers and the integer fusion behind raw DBC integers."""

    def __init__(self, gains: EcuGains) -> None:
        self.gains = gains
        self.observers = [FixedPointObserver(gains.params) for _ in range(4)]

    def reset(self) -> None:
        """fxp_ecu_init: every wheel waits for its first wheel speed."""
        for o in self.observers:
            o.reset(None)

    def step_raw(self, dt_us: int, wheel_speed: Sequence[int], brake_pressure: Sequence[int],
                 drive_torque: Sequence[int]) -> EcuOutput:
        """fxp_ecu_step. Raw values beyond int32 saturate to it (what C's int32 could hold)."""
        c = self.gains
        sc = c.scaling
        ws_s, bp_s, dq_s = sc.wheel_speed, sc.brake_pressure, sc.drive_torque
        n = min((clip(dt_us, 0, U32_MAX) * c.k_n + (1 << 31)) >> 32, STEP_CAP)
        health, faults, force, slip, trusted = [], [], [], [], []
        for i, o in enumerate(self.observers):
            ws, bp, dq = sat32(wheel_speed[i]), sat32(brake_pressure[i]), sat32(drive_torque[i])
            fault = Fault(0)
            y: int | None = None
            if ws == ws_s.invalid:
                fault |= Fault.SPEED_INVALID
            elif ws < 0 or ws > ws_s.hi:
                fault |= Fault.SPEED_RANGE
            else:
                y = mul(ws, c.k_ws, 8)
            if bp == bp_s.invalid or bp < 0 or bp > bp_s.hi:
                fault |= Fault.PRESSURE
            if dq == dq_s.invalid or dq < -dq_s.hi or dq > dq_s.hi:
                fault |= Fault.TORQUE
            if bp == bp_s.invalid or dq == dq_s.invalid:
                torque = o.torque
            else:  # T = drive torque - brake gain x pressure, Q4
                torque = sat32(mul(clip(dq, -dq_s.hi, dq_s.hi), c.k_dq, 8)
                               - mul(clip(bp, 0, bp_s.hi), c.k_bp, 8))
            o.step_n(n, y, torque)
            h = o.health_bits()
            if fault & (Fault.PRESSURE | Fault.TORQUE):
                h = (h & ~Health.VALID) | Health.STALE
            trusted.append(o.speed_trusted and bool(h & (Health.VALID | Health.STANDSTILL)))
            health.append(int(h))
            faults.append(int(fault))
            force.append(clip(mul(o.f, c.k_fo, 24), -sc.force.hi, sc.force.hi))
            slip.append(clip(mul(o.slip_q15(), c.k_so, 24), -sc.slip.hi, sc.slip.hi))
        v, used, valid = fuse_fixed(self.observers, trusted, c.fusion, n)
        speed = clip(mul(v, c.k_vo, 24), 0, sc.speed.hi) if valid else sc.speed.invalid
        for i in range(4):
            if not valid:
                health[i] = int((health[i] & ~Health.VALID) | Health.DEAD_RECKONED)
            if not health[i] & Health.VALID:
                force[i], slip[i] = sc.force.invalid, sc.slip.invalid
        return EcuOutput(tuple(force), tuple(slip), tuple(health), tuple(faults), speed, valid,
                         used)
