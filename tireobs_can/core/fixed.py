"""The compiled kernel's integer constants (pure): Q formats, bounds and the gains of the step.

The one compiled observer is the integer step of ``fxp.c`` (the daemon's, the replay's and the
MCU firmware's). Every state is an int32 in a fixed Q format but the consistency window's four
sums (int64 accumulators of products over at most WINDOW_CAP steps); products are formed in
int64 and shifted back, every result saturates to int32; there is no division (the implicit
relaxation term multiplies by a Newton reciprocal). All gains are int32, computed here once
from :class:`ObserverParams` for the nominal step h: :class:`FixedGains` is also the table of
the C struct ``fxp_gains`` (:mod:`tireobs_can.core.abi`).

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

from tireobs_can.core.params import DESIGNS, MAX_SPEED, FusionParams, Gains, ObserverParams

I32_MAX = 2**31 - 1
I32_MIN = -(2**31)
ONE_S = 1 << 15  # s = 1.0 in Q15
STEP_CAP = 1 << 30  # steps: longer intervals count as this (any beyond max_gap resets alike)
# Newton's first guess of 1/d on [0.5, 1): 48/17 - 32/17 d, Q29 (error below 1/17)
RECIP_C1 = 1515870810
RECIP_C2 = 1010580540
TORQUE_MAX = 1e5  # N m: a wheel torque beyond this is clipped at the float boundary


def sat32(x: int) -> int:
    return I32_MIN if x < I32_MIN else I32_MAX if x > I32_MAX else x


def q(x: float, frac: int) -> int:
    """Float to saturated fixed point (used only when building gains and at the boundary)."""
    if not math.isfinite(x):
        return 0
    return sat32(round(max(min(x * (1 << frac), 2.0**31), -(2.0**31))))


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
    k_free: int  # h / free_time, Q16 (D32)
    k_free_v: int  # h / free_speed_time, Q16 (D34)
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
    free_tv: int  # free_tv: |T| v (Q4 x Q16 >> 4) below it, Q16 N m m/s (D24)
    w_max: int  # Q16: MAX_SPEED / r
    stale_steps: tuple[int, ...]  # per design
    hold_steps: tuple[int, ...]  # per design: tau / h, how long s is held between samples
    k_recip: tuple[int, ...]  # per design: 2^24 / steps, the ramp's slope over an interval (D22)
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
    k_ju: int  # inertia_uncertainty J/(r h), Q16 omega -> Q4 force x steps, shift 28
    m_unc: int  # mass_uncertainty, Q16
    v_dispute: int  # speed_dispute, Q16 m/s
    v_dispute_max: int  # speed_dispute_max, Q16 m/s
    v_cap: int  # 2 MAX_SPEED, Q16: the bound of the speed's dynamics sums
    th1_init: int  # Q4
    th2_init: int  # Q16
    slip_kappa: int  # kappa, N/m: kappa x Q20 slip is th2 (Q16) x force (Q4) (D37)
    slip_kk: int  # kappa slip_deviations, N/m
    slip_learn: int  # Q16
    slip_floor: int  # r speed_resolution, Q16 m/s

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
            k_free=q(h / p.free_time, 16),
            k_free_v=q(h / p.free_speed_time, 16),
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
            free_tv=q(fg.free_tv, 16),
            w_max=q(MAX_SPEED / p.radius, 16),
            stale_steps=tuple(round(t / h) for t in fg.stale),
            hold_steps=tuple(round(tau / h) for tau in fg.layer),
            k_recip=tuple(round((1 << 24) / n) for n in range(1, DESIGNS + 1)),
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
            k_ju=q(p.inertia_uncertainty * p.inertia / (p.radius * h), 16),
            m_unc=q(p.mass_uncertainty, 16),
            v_dispute=q(p.speed_dispute, 16),
            v_dispute_max=q(p.speed_dispute_max, 16),
            v_cap=q(2.0 * MAX_SPEED, 16),
            th1_init=q(p.theta1_init, 4),
            th2_init=q(p.theta2_init, 16),
            slip_kappa=q(k, 0),
            slip_kk=q(k * p.slip_deviations, 0),  # (saturated: a huge allowance, never fired)
            slip_learn=q(p.slip_learn, 16),
            slip_floor=q(fg.slip_floor, 16),
        )


@dataclass(frozen=True)
class FixedFusion:
    """The fused speed's parameters (vehicle.FusionParams) in integers for the nominal step h
    (Q16 m/s, Q16 fractions): ``fxp_fusion``."""

    outlier_abs: int
    outlier_rel: int
    k_pull: int  # h / speed_time, Q16 per step

    @classmethod
    def from_params(cls, p: FusionParams, h: float) -> FixedFusion:
        return cls(q(p.outlier_abs, 16), q(p.outlier_rel, 16), q(h / p.speed_time, 16))
