"""Fixed-point sliding-mode observer: the float reference (observer.py) in integer arithmetic.

Ported line by line to C for a microcontroller (``fxp.c``, the firmware's step and the host
kernel's): every state is an int32 in a fixed Q format but the consistency window's four sums
(int64 accumulators of products over at most WINDOW_CAP steps); products are formed in int64 and
shifted back, every result saturates to int32; there is no division: the implicit relaxation
term multiplies by a Newton reciprocal (:func:`ratio`). All gains are int32 precomputed once from
:class:`ObserverParams` for the nominal step h. Nothing is allocated per step. Only the interface
wrapper (``step``/``estimate``) converts floats at the boundary; the ECU's boundary, raw DBC
integers in and out, is :mod:`tireobs_can.core.ecu`.

Q formats (value = integer / 2^Q):
    omega, v, r*omega, slip velocity ......... Q16   (rad/s, m/s; range +-32768)
    F, T, theta1, e3 ......................... Q4    (N, N m, N/m; resolution 1/16)
    theta2, h*theta2*v ....................... Q16   (1/m, dimensionless)
    s (injection, [-1, 1]) ................... Q15
    accelerations (v') ....................... Q16   (m/s^2)
    h ........................................ Q24   (s)
Gains K_* carry their own shift, named in the comment beside them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from tireobs_can.core.observer import (
    MAX_SPEED,
    WINDOW_CAP,
    Gains,
    IntervalLearner,
    ObserverParams,
)
from tireobs_can.core.types import NOT_VALID, Health, WheelEstimate

I32_MAX = 2**31 - 1
I32_MIN = -(2**31)
ONE_S = 1 << 15  # s = 1.0 in Q15
STEP_CAP = 1 << 30  # steps: longer intervals count as this (any beyond max_gap resets alike)
# Newton's first guess of 1/d on [0.5, 1): 48/17 - 32/17 d, Q29 (error below 1/17)
RECIP_C1 = 1515870810
RECIP_C2 = 1010580540


def sat32(x: int) -> int:
    return I32_MIN if x < I32_MIN else I32_MAX if x > I32_MAX else x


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


def q(x: float, frac: int) -> int:
    """Float to saturated fixed point (used only when building gains and at the boundary)."""
    if not math.isfinite(x):
        return 0
    return sat32(round(max(min(x * (1 << frac), 2.0**31), -(2.0**31))))


def steps_of(dt: float, h: float) -> int:
    """round(dt / h) nominal steps, 0..STEP_CAP (any n beyond the gap limit resets alike, so
    1e305 s is no overflow): the float boundary's step count, as _smo.c's."""
    return min(round(min(dt / h, 1e15)), STEP_CAP) if dt > 0.0 and math.isfinite(dt) else 0


@dataclass(frozen=True)
class FixedGains:
    """Integer constants for the nominal step h (all computed offline)."""

    h_q24: int
    k_tj: int  # h/J, Q4 torque -> Q16 omega, shift 24
    k_fj: int  # r h/J, Q4 force -> Q16 omega, shift 24
    k_fw: int  # fw h/J, Q16 -> Q16, shift 24
    k_s: tuple[int, ...]  # per design: 1/(lambda1 (tau + h)), Q16 omega error -> Q15 s, shift 16
    k_w: int  # h lambda1, Q15 s -> Q16 omega, shift 16
    r_q16: int
    k_fm: int  # 1/m, Q4 force -> Q16 accel, shift 16
    k_cx: int  # cx/m, Q16 v^2 -> Q16 accel, shift 24
    # per design d: lambda2 (Q16) = l2[3d] + (v l2[3d+1] >> 24) + (v^2 l2[3d+2] >> 40)
    l2: tuple[int, ...]
    l3: tuple[int, ...]  # per design d: lambda3 (N/s, Q0) = l3[2d] + (v l3[2d+1] >> 32)
    k_kappa: int  # kappa h, Q16 slip velocity -> Q4 force, shift 16
    k_e3: int  # J lambda1 / r in Q4 force per unit s, shift 15
    k_q1: int  # q1 h, Q4 (v e3) -> Q4 theta1, shift 24
    k_q2: int  # q2 h, Q0 (v F e3) -> Q16 theta2, shift 24
    k_hold: int  # h / lock_hold_time, Q16
    a_max: int  # Q16
    f_max: int  # Q4
    th1_lim: int
    th2_min: int
    th2_max: int
    lock_w: int  # lock_speed / r, Q16 omega
    standstill_v: int  # Q16
    low_v: int  # Q16
    deep_q16: int
    free_f: int  # Q4
    free_t: int  # r * free_roll_force, Q4
    w_max: int  # Q16: MAX_SPEED / r
    stale_steps: tuple[int, ...]  # per design
    hold_steps: tuple[int, ...]  # per design: tau / h, how long s is held between samples
    divergence_steps: int
    reset_steps: int
    max_gap_steps: int
    k_ir: int  # 1/r, Q4 torque -> Q4 force, shift 16
    k_fwr: int  # fw/r, Q16 omega -> Q4 force, shift 28
    k_jr: int  # J/(r h), Q16 omega -> Q4 force x steps, shift 28
    window_steps: int  # consistency_window / h
    f_tol: int  # consistency_force Fz, Q4
    valid_v: int  # STANDSTILL below this v^ (Q16) ...
    valid_w: int  # ... and this w (Q16 omega)
    jump_w: int  # Q16 omega: the jump test's margin
    jump_f: int  # Q16 omega per step: twice the road's largest wheel acceleration
    jump_t: int  # 2 h / J, Q4 torque -> Q16 omega per step, shift 24
    jump_v: int  # Q16 m/s
    jump_a: int  # Q16 m/s per step: twice the car's largest acceleration
    jump_k: int  # 1 - deep_slip, Q16
    f_slew: int  # slew_force Fz, Q4

    @classmethod
    def from_params(cls, p: ObserverParams) -> FixedGains:
        h = p.max_step
        k = p.kappa
        fg = Gains.from_params(p)  # the float gains, quantised below
        return cls(
            h_q24=q(h, 24),
            k_tj=q(h / p.inertia * 2**12, 24),
            k_fj=q(p.radius * h / p.inertia * 2**12, 24),
            k_fw=q(p.viscous * h / p.inertia, 24),
            k_s=tuple(q(2.0**-1 / (p.lambda1 * (tau + h)), 16) for tau in fg.layer),
            k_w=q(h * p.lambda1 * 2.0, 16),
            r_q16=q(p.radius, 16),
            k_fm=q(2**12 / p.mass, 16),
            k_cx=q(p.drag / p.mass, 24),
            l2=tuple(q(x, (16, 24, 40)[i % 3]) for i, x in enumerate(fg.l2)),
            l3=tuple(q(x, 16) if i % 2 else round(x) for i, x in enumerate(fg.l3)),
            k_kappa=q(k * h * 2.0**-12, 16),
            k_e3=q(fg.e3_gain, 4),
            k_q1=q(p.q1 * h, 24),
            k_q2=q(p.q2 * h * 2**16, 24),
            k_hold=q(h / p.lock_hold_time, 16),
            a_max=q(fg.a_max, 16),
            f_max=q(fg.f_max, 4),
            th1_lim=q(p.theta1_limit, 4),
            th2_min=q(p.theta2_min, 16),
            th2_max=q(p.theta2_max, 16),
            lock_w=q(p.lock_speed / p.radius, 16),
            standstill_v=q(p.standstill_speed, 16),
            low_v=q(p.low_speed, 16),
            deep_q16=q(p.deep_slip, 16),
            free_f=q(p.free_roll_force, 4),
            free_t=q(p.radius * p.free_roll_force, 4),
            w_max=q(MAX_SPEED / p.radius, 16),
            stale_steps=tuple(round(t / h) for t in fg.stale),
            hold_steps=tuple(round(tau / h) for tau in fg.layer),
            divergence_steps=round(p.divergence_time / h),
            reset_steps=round(p.reset_hold / h),
            max_gap_steps=round(p.max_gap / h),
            k_ir=q(1.0 / p.radius, 16),
            k_fwr=q(p.viscous / p.radius, 16),
            k_jr=q(p.inertia / (p.radius * h), 16),
            window_steps=round(p.consistency_window / h),
            f_tol=q(fg.f_tol, 4),
            valid_v=q(fg.valid_v, 16),
            valid_w=q(fg.valid_rw / p.radius, 16),
            jump_w=q(fg.jump_w, 16),
            jump_f=q(fg.jump_f * h, 16),
            jump_t=q(2.0 * h / p.inertia * 2**12, 24),
            jump_v=q(fg.jump_v, 16),
            jump_a=q(fg.jump_a * h, 16),
            jump_k=q(fg.jump_k, 16),
            f_slew=q(fg.f_slew, 4),
        )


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

    def _reset_q(self, w: int, v: int, f: int) -> None:
        g = self.g
        self.w = w
        self.v = clip(v, 0, I32_MAX)
        self.f = self.f_held = self.f_sample = clip(f, -g.f_max, g.f_max)
        self.th1 = q(self.p.theta1_init, 4)
        self.th2 = q(self.p.theta2_init, 16)
        self.s = 0
        self.saturated_for = 0
        self.reset_for = 0
        self.locked = False
        self.deep = False
        self.y_last: int | None = None
        self.converged = False
        self.unconverged_for = 0
        self.anchored = True  # SlidingModeObserver.anchored
        self._open_window(None)

    def _open_window(self, y: int | None, keep: bool = False) -> None:
        self.prev = (self.y_win or 0, self.win_n, self.sf, self.sf2, self.sd, self.sd2) if keep \
            else None
        self.y_win = y
        self.win_n = self.sf = self.sf2 = self.sd = self.sd2 = 0  # int64 in C

    def step(self, dt: float, wheel_speed: float | None, torque: float) -> WheelEstimate:
        """Boundary: floats in, integers through the kernel, floats out."""
        y = q(wheel_speed, 16) if wheel_speed is not None and math.isfinite(wheel_speed) else None
        n = steps_of(dt, self.p.max_step)
        t_q = q(max(min(torque, 1e5), -1e5), 4) if math.isfinite(torque) else self.torque
        self.step_n(n, y, t_q)
        return self.estimate()

    def step_n(self, n: int, y: int | None, torque_q4: int) -> None:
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
        self.step_q(n, y, torque_q4)

    def step_q(self, n: int, y: int | None, torque_q4: int) -> None:
        """Integer kernel: ``n`` nominal steps (prediction), the measurement at the last one."""
        g = self.g
        if y is not None:
            y = clip(y, 0, g.w_max)
        if n > g.max_gap_steps or (y is not None and self.since_meas + n > g.max_gap_steps):
            integrated = n <= g.max_gap_steps
            self._reset_q(y if y is not None else self.w, self.v, self.f)
            self.reset_for = g.reset_steps
            self.anchored = integrated
            n = 0
        for _ in range(n - 1):
            self._substep(None)
        if n > 0:
            self._substep(y)
        elif y is not None:
            self.since_meas = 0
        self.torque = torque_q4

    def _substep(self, y: int | None) -> None:
        g = self.g
        T = self.torque
        d = self.design
        held = y is None and self.since_meas < g.hold_steps[d]  # s held between samples (D12)
        interval = self.since_meas + 1
        self.since_meas = 0 if y is not None else min(interval, STEP_CAP)
        self.unconverged_for = max(self.unconverged_for - 1, 0)
        if self.y_win is not None:  # the wheel equation's terms over the window (D15)
            tr = mul(T, g.k_ir, 16) - mul(self.w, g.k_fwr, 28)
            self.win_n += 1
            self.sf += self.f
            self.sf2 += self.f * self.f
            self.sd += tr
            self.sd2 += tr * tr
        if y is not None:
            if self.y_last is not None:
                if self._jumped(y, T, interval):
                    # a jump: start over from the sample, free rolling
                    self._reset_q(y, mul(y, g.r_q16, 16), 0)
                    self.reset_for = g.reset_steps
                    return
                self._learn_interval(interval)
            self.y_last = y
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
            self.converged = False
            self._open_window(None)
            return
        if y is not None:
            self._check_window(y)
            if abs(self.f - self.f_sample) > g.f_slew:  # one interval behind (D19)
                self.unconverged_for = max(self.unconverged_for, interval)
            self.f_sample = self.f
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
            acc = mul(self.f, g.k_fm, 16) - mul(mul(v, v, 16), g.k_cx, 24)
            self.v = clip(v + mul(clip(acc, -g.a_max, g.a_max), g.h_q24, 24), 0, I32_MAX)
            return
        rw = mul(g.r_q16, self.w, 16)
        vs = rw - v
        self.deep = abs(vs) > mul(g.deep_q16, max(v, rw, g.low_v), 16)
        if (self.deep or not self.anchored) and abs(self.f) < g.free_f and abs(T) < g.free_t:
            self.v = v = rw  # free rolling: re-anchor the speed on the wheel
            vs = 0
            self.deep = False
            self.anchored = True
        if self.deep and self.unconverged:
            self.anchored = False
        if self.deep:
            lam2 = 0
        else:
            lam2 = sat32(g.l2[3 * d] + mul(v, g.l2[3 * d + 1], 24)
                         + mul(mul(v, v, 16), g.l2[3 * d + 2], 40))
        lam3 = g.l3[2 * d] + mul(v, g.l3[2 * d + 1], 32)
        # x2^' = -cx/m x2^^2 + x3^/m + lambda2 s, |x2^'| <= a_max
        acc = mul(self.f, g.k_fm, 16) - mul(mul(v, v, 16), g.k_cx, 24) + mul(lam2, s, 15)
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
        self.v = v_new
        self.f = f = clip(sat32(f_new), -g.f_max, g.f_max)
        self.th1 = clip(th1, mul(th2, min(f, 0), 16), mul(th2, max(f, 0), 16))
        if not self.deep:
            self.f_held = sat32(self.f_held + mul(self.f - self.f_held, g.k_hold, 16))
        self.saturated_for = self.saturated_for + 1 if abs(s) >= ONE_S else 0
        self.reset_for = max(self.reset_for - 1, 0)
        if self.saturated_for > g.divergence_steps and y is not None:
            anchored = self.anchored
            self._reset_q(y, self.v, self.f_held)
            self.reset_for = g.reset_steps
            self.anchored = anchored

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
            self._judge(y - self.y_win, self.win_n, self.sf, self.sf2, self.sd, self.sd2)
            self._open_window(y, keep=True)
        elif self.prev is not None:
            y0, n, sf, sf2, sd, sd2 = self.prev
            self._judge(y - y0, n + self.win_n, sf + self.sf, sf2 + self.sf2, sd + self.sd,
                        sd2 + self.sd2)

    def _judge(self, dy: int, n: int, sf: int, sf2: int, sd: int, sd2: int) -> None:
        g = self.g
        allowed = g.f_tol * n
        mean_err = sf - (sd - mul(dy, g.k_jr, 28))
        swing_f = sf2 * n - sf * sf
        swing_d = sd2 * n - sd * sd
        if abs(mean_err) <= allowed and swing_f <= 2 * (allowed * allowed + swing_d):
            self.converged = True
        else:
            self.unconverged_for = g.reset_steps

    def align_speed(self, v: float) -> None:
        if math.isfinite(v):
            self.align_q(q(v, 16))

    def pull_speed(self, v: float, gain: float) -> None:
        if math.isfinite(v):
            self.pull_q(q(v, 16), q(gain, 16))

    def align_q(self, v: int) -> None:
        """Take the car's speed (Q16): this wheel's own is not trusted."""
        self.v = clip(v, 0, I32_MAX)
        self.anchored = True

    def pull_q(self, v: int, gain: int) -> None:
        """Move the speed toward the car's (Q16) by ``gain`` (Q16, 0..1)."""
        self.v = clip(self.v + mul(v - self.v, gain, 16), 0, I32_MAX)

    @property
    def speed_trusted(self) -> bool:
        return not (self.deep or self.locked or self.since_meas > self.g.stale_steps[self.design]
                    or self.reset_for > 0 or self.unconverged or not self.anchored)

    @property
    def unconverged(self) -> bool:
        return not self.converged or self.unconverged_for > 0 or self.too_slow

    def health_bits(self) -> int:
        """The health bits (types.Health) as an integer: fxp_health."""
        g = self.g
        h = 0
        if self.v <= g.valid_v and self.w < g.valid_w:
            h |= Health.STANDSTILL
        if self.locked:
            h |= Health.LOCKED
        if self.since_meas > g.stale_steps[self.design]:
            h |= Health.STALE
        if self.reset_for > 0:
            h |= Health.RESET
        if abs(self.f) >= g.f_max:
            h |= Health.SATURATED
        if self.unconverged:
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
