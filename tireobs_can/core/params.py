"""The observer's parameters and the constants of its step, float (pure, no I/O).

:class:`ObserverParams` are the model and the gains (the paper's Table I and Section V, and
what docs/observer.md adds); :class:`Gains` the values the float step uses, computed once;
:func:`design_poles` the sampled-data pole design (D14). The fixed-point gains of the compiled
kernel are quantised from these (:mod:`tireobs_can.core.fixed`).
"""

from __future__ import annotations

from dataclasses import dataclass, fields

from tireobs_can.errors import ConfigError
from tireobs_can.fields import number

# Parameters that may be zero (the rest must be positive); theta1_init may be negative too.
NON_NEGATIVE = frozenset({"viscous", "q1", "q2", "inertia_uncertainty",
                          "mass_uncertainty"})
SIGNED = frozenset({"theta1_init"})

def rolls_free(torque: float, v: float, free_t: float, free_tv: float) -> bool:
    """Whether a wheel with a torque of magnitude ``torque`` (N m) at ``v`` (m/s) rolls free on
    any road: no drive (below ``free_t``) and a slip on the softest road worth at most
    anchor_error (``torque v`` below ``free_tv``: D24). Gains.free_t and .free_tv."""
    return torque < free_t and torque * v < free_tv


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
    # ... and the speed a free-rolling wheel measures, r w, off by at most this on the softest
    # road: ice's slip stiffness (B C D of its Magic Formula, times Fz) turns F into F / C of
    # slip, v F / C of speed (D24)
    anchor_error: float = 0.2  # m/s
    softest_slip_stiffness: float = 0.8  # per unit slip, of Fz
    # ... the torque's mean over this as small as the torque: a noisy pressure's dip under a
    # driven wheel is no free rolling (D32)
    free_time: float = 0.02  # s
    # ... and there its speed is pulled toward r w with this time constant: a free wheel
    # measures the car's speed (D34)
    free_speed_time: float = 0.02  # s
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
    # the share the wheel inertia may be off: the wheel equation's force carries J w'/r times
    # it, so a check passes only with that in its error (a wheel spinning up after a release)
    inertia_uncertainty: float = 0.25
    # the share the mass may be off, and the speed error allowed beyond it: the force's
    # dynamics and the slip's model (the injection) must agree on the speed within these
    mass_uncertainty: float = 0.1
    speed_dispute: float = 0.5  # m/s
    speed_dispute_max: float = 0.8  # m/s: the allowance never more (the false-valid bound 1)
    # the slip's change between two samples against the estimate's: the tire's stiffness
    # (kappa / th2) turns it into force, which may pass the estimate's change by the tolerance
    # and this many of the change's mean absolute deviations, learnt on the samples of a
    # steady torque with this weight, with the wheel speed's resolution (rad/s) on top (D37)
    slip_deviations: float = 5.0
    slip_learn: float = 0.05
    speed_resolution: float = 0.02  # rad/s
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
    inv_free: float  # 1 / free_time: low-pass of the torque for free rolling (D32)
    inv_free_speed: float  # 1 / free_speed_time: a free wheel's speed toward r w (D34)
    inv_r: float
    j_over_r: float
    f_tol: float  # consistency_force * Fz: allowed error of a window's mean force, N
    # consistency_window less half a step: a window (or interval) this long is one (a sum of
    # steps is not exact, and the fixed-point twin counts whole steps)
    window: float
    valid_v: float  # STANDSTILL below this v^ ...
    valid_rw: float  # ... and this r w
    jump_w: float  # jump_speed / r: the margin of the jump test, rad/s
    jump_f: float  # 2 r f_max / J: twice the wheel's largest acceleration from the road
    jump_t: float  # 2 / J: ... and from each N m of torque
    jump_v: float  # jump_speed: an undriven wheel's margin above the car's speed, m/s
    jump_a: float  # 2 a_max: twice the car's largest acceleration
    jump_k: float  # 1 - deep_slip: an undriven wheel slower than the car by at most this share
    free_t: float  # r free_roll_force: no more torque than this is no drive
    free_tv: float  # r anchor_error C_softest: |T| v below this rolls free on any road
    f_slew: float  # slew_force Fz, N
    j_unc: float  # inertia_uncertainty J / r: the wheel equation's error per rad/s moved, N s
    m_unc: float  # mass_uncertainty
    v_dispute: float  # speed_dispute, m/s
    v_dispute_max: float  # speed_dispute_max, m/s
    slip_k: float  # slip_deviations
    slip_learn: float  # slip_learn
    slip_floor: float  # r speed_resolution, m/s: the slip's floor times its denominator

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
            inv_free=1.0 / p.free_time,
            inv_free_speed=1.0 / p.free_speed_time,
            inv_r=1.0 / p.radius,
            j_over_r=p.inertia / p.radius,
            f_tol=p.consistency_force * p.normal_load,
            window=p.consistency_window - 0.5 * p.max_step,
            valid_v=max(p.valid_speed, p.standstill_speed),
            valid_rw=max(p.valid_speed, p.lock_speed),
            jump_w=p.jump_speed / p.radius,
            jump_f=2.0 * p.mu_max * p.normal_load * p.radius / p.inertia,
            jump_t=2.0 / p.inertia,
            jump_v=p.jump_speed,
            jump_a=2.0 * p.mu_max * p.normal_load / p.mass,
            free_t=p.radius * p.free_roll_force,
            free_tv=p.radius * p.anchor_error * p.softest_slip_stiffness * p.normal_load,
            jump_k=1.0 - p.deep_slip,
            f_slew=p.slew_force * p.normal_load,
            j_unc=p.inertia_uncertainty * p.inertia / p.radius,
            m_unc=p.mass_uncertainty,
            v_dispute=p.speed_dispute,
            v_dispute_max=p.speed_dispute_max,
            slip_k=p.slip_deviations,
            slip_learn=p.slip_learn,
            slip_floor=p.radius * p.speed_resolution,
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


DEFAULT_BRAKE_GAIN = 25.0  # N m per bar: the brake torque of a wheel per unit pressure


@dataclass(frozen=True)
class FusionParams:
    """The four wheels' fused vehicle speed (core/vehicle.py, fxp_fuse)."""

    outlier_abs: float = 0.5  # m/s: a wheel further than this ...
    outlier_rel: float = 0.03  # ... or this fraction of the speed from the median is rejected
    speed_time: float = 0.02  # s: time constant of a trusted wheel's speed toward the fused one
