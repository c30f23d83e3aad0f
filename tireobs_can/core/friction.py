"""The road's grip under each wheel: the friction used, the friction potential with an interval
and a state, and a surface class (pure, no I/O, no clock). docs/observer.md#the-roads-grip.

    est = FrictionEstimator(FrictionParams())
    grip = est.step(dt, force, wheel_speed, health, v, accel)   # one tick, the four wheels

**Used**: mu_used = F / Fz, with Fz the static load plus the load transfer of the car's
acceleration (the accelerometer's where there is one, else the fused speed's derivative).

**Potential** mu_max, from a curve family: the Magic Formula shapes of the tabulated surfaces
(core.tire: ice, snow, wet, dry), their B, C, E interpolated along the peak D between them, on a
grid of peaks from ``d_min`` to ``d_max``. Each measured sample whose force is VALID gives a
pair (|slip|, |mu_used|), the slip from the measured wheel speed and the car's speed. The pair
scores every candidate curve by its residual over the sample's variance: the force's and the
speed's noise, the slope, and what moved since the last sample (a lag puts a moving pair off
the static curve). The score takes each curve at its best slip offset and force offset, both
with priors (the speed's and the force's biases over a fit), and forgets over ``fit_time``.

The candidates within ``chi2`` of the best form the interval. The friction reached (a
peak-hold that sinks at ``hold_decay``) less its noise bounds it from below, since a road gives
at least what it gave. The states:
- ESTIMATED where the interval is narrower than ``width_max`` over enough samples; mu_max is
  the best candidate.
- MEASURED where every curve that fits has its peak within ``peak_tol`` of the friction
  reached, and that friction came near the best curve's peak slip: the peak has been seen (an
  ABS cycle, a spin), within ``measured_time`` (a road that changed since is another's).
- UNKNOWN otherwise: no excitation, standstill, a stale or reset wheel, a lock without a peak
  seen, ``stale_time`` without a sample. mu_max and its interval are then NaN, never a guess.

A fit no curve explains, or whose best curve misses the recent samples (a road change), is
forgotten and starts over.

**Class**: dry, wet, snow or ice where the whole interval lies in one class's band; the car's
is the lowest of its wheels' (select-low, an ABS's convention).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from tireobs_can.core.params import ObserverParams
from tireobs_can.core.tire import SURFACES
from tireobs_can.core.types import Health


class MuState(IntEnum):
    UNKNOWN = 0  # not enough excitation, or the wheel's estimate cannot be used
    ESTIMATED = 1  # from the curves that fit the slips and forces seen
    MEASURED = 2  # the peak was reached: the friction seen is the road's, within peak_tol


class Surface(IntEnum):
    UNKNOWN = 0
    DRY = 1
    WET = 2
    SNOW = 3
    ICE = 4


# the classes' bands of mu_max, [edge, next edge): ice, snow, wet, dry
SURFACE_EDGES = (0.0, 0.2, 0.55, 0.9, math.inf)
SURFACE_CLASSES = (Surface.ICE, Surface.SNOW, Surface.WET, Surface.DRY)

# a wheel's columns in a replay's output (suffixed by the wheel), and run_columns' keys
GRIP_COLUMNS = ("mu_used", "mu_max", "mu_max_lo", "mu_max_hi", "mu_state", "surface")
_NO_USE = int(Health.STALE | Health.STANDSTILL | Health.RESET)  # nothing known of the road
_NO_FIT = int(Health.LOCKED | Health.DEAD_RECKONED)  # no new samples; a measured peak holds


@dataclass(frozen=True)
class FrictionParams:
    normal_load: float = 4000.0  # Fz per wheel at rest, N
    mass: float = 1600.0  # the car's, kg (the load transfer)
    cog_height: float = 0.0  # m; 0: no load transfer (our plant's loads are static)
    wheelbase: float = 2.7  # m
    min_speed: float = 3.0  # m/s: slower, no slip is informative
    d_min: float = 0.05  # the candidates' peaks: d_min, d_min + d_step, ... <= d_max
    d_max: float = 1.2
    d_step: float = 0.025
    slip_max: float = 0.4  # |slip| beyond is not fitted (the curves' table ends there)
    slip_step: float = 0.005
    min_mu: float = 0.02  # |mu_used| below carries nothing of the peak
    sigma_mu: float = 0.03  # the force estimate's error, of Fz
    sigma_v: float = 0.05  # the speed's and r w's random error, m/s (the slip's: / v)
    # m/s: the speed's error where no wheel rolls free (every wheel's |mu| above free_mu):
    # the observers' speed then comes from their model (D33), 0.1-0.7 m/s off in the families
    sigma_v_unmeasured: float = 0.5
    free_mu: float = 0.04
    radius: float = 0.3  # m: the slip from the measured wheel speed, r w
    low_speed: float = 0.5  # m/s: the slip's denominator floor (the observers')
    fit_time: float = 1.0  # s: the fit's forgetting
    judge_every: float = 0.0075  # s: the interval is judged again at a sample this much later
    # s: a sample closer than this to the last one taken is skipped: the errors are correlated
    # over sample_time, so five 1 ms samples tell what one does, at a fifth of the work
    take_every: float = 0.0045
    stale_time: float = 0.2  # s without a fitted sample: what is known may be another road's
    sample_time: float = 0.05  # s over which the estimate's errors are correlated
    slip_offset: float = 0.01  # the slip's offset (the speed's error over the speed), its sigma
    force_offset: float = 0.03  # the force's offset over a fit (of Fz: a bias), its sigma
    chi2: float = 4.0  # the interval: candidates within this of the best
    misfit: float = 9.0  # mean r^2 of the best curve above: no curve explains it, start over
    # ... and the best curve's recent residuals (offsets' priors counted in their variance),
    # their mean over recent_time above recent_misfit: the road changed under the wheel
    recent_time: float = 0.1
    recent_misfit: float = 4.0
    forget_weight: float = 1e-9  # a fit whose weight sank below is forgotten (all zero)
    min_weight: float = 2.0  # samples (of sample_time) before a state other than UNKNOWN
    width_max: float = 0.5  # an interval wider is UNKNOWN
    peak_tol: float = 0.05  # MEASURED: every fitting curve's peak within this of the reached
    peak_fraction: float = 0.4  # ... reached at a slip of at least this of the best's peak's
    hold_decay: float = 0.1  # /s: the friction reached sinks this fast as a lower bound
    # s: MEASURED lapses to ESTIMATED this long after a sample last came within peak_tol of
    # the friction reached (the peak seen then; a road that changes since is another's)
    measured_time: float = 0.2
    accel_time: float = 0.05  # s: low-pass of the speed's derivative (no accelerometer)


def friction_params(params: ObserverParams) -> FrictionParams:
    """The grip's parameters for the observers' car (four quarter cars)."""
    return FrictionParams(normal_load=params.normal_load, mass=4.0 * params.mass,
                          radius=params.radius, low_speed=params.low_speed)


@dataclass(frozen=True)
class CurveFamily:
    """The candidates: peaks ``d`` (K,), and each curve's mu and slope on the slip grid (K, S)."""

    d: np.ndarray
    mu: np.ndarray
    slope: np.ndarray  # of the segment from each grid point to the next (the last repeats)
    peak_slip: np.ndarray  # each curve's slip at its peak (K,), on the grid


def _shape(d: float) -> tuple[float, float, float]:
    """B, C, E along the peak D: the tabulated surfaces', linearly between them, the nearest's
    beyond them."""
    anchors = sorted(SURFACES.values(), key=lambda m: m.D)
    if d <= anchors[0].D:
        m = anchors[0]
        return m.B, m.C, m.E
    for lo, hi in itertools.pairwise(anchors):
        if d <= hi.D:
            u = (d - lo.D) / (hi.D - lo.D)
            return (lo.B + u * (hi.B - lo.B), lo.C + u * (hi.C - lo.C), lo.E + u * (hi.E - lo.E))
    m = anchors[-1]
    return m.B, m.C, m.E


def curve_family(p: FrictionParams) -> CurveFamily:
    n = round((p.d_max - p.d_min) / p.d_step) + 1
    d = p.d_min + p.d_step * np.arange(n)
    s = p.slip_step * np.arange(round(p.slip_max / p.slip_step) + 1)
    mu = np.empty((n, len(s)))
    for k, dk in enumerate(d):
        b, c, e = _shape(float(dk))
        bs = b * s
        mu[k] = dk * np.sin(c * np.arctan(bs - e * (bs - np.arctan(bs))))
    slope = np.diff(mu, axis=1) / p.slip_step
    return CurveFamily(d, mu, np.concatenate([slope, slope[:, -1:]], axis=1),
                       s[np.argmax(mu, axis=1)])


def surface_of(lo: float, hi: float) -> Surface:
    """The class whose band holds the whole interval, else UNKNOWN."""
    for b, surface in enumerate(SURFACE_CLASSES):
        if SURFACE_EDGES[b] <= lo and hi < SURFACE_EDGES[b + 1]:
            return surface
    return Surface.UNKNOWN


def grip_of(mu_used: Sequence[float], mu_max: Sequence[float], mu_lo: Sequence[float],
            mu_hi: Sequence[float], state: Sequence[int]) -> Grip:
    """The wheels' grip with their classes and the car's (either backend's state, read out)."""
    surface = tuple(int(surface_of(lo, hi)) if st != MuState.UNKNOWN else 0
                    for lo, hi, st in zip(mu_lo, mu_hi, state))
    known = [c for c in surface if c]
    return Grip(tuple(mu_used), tuple(mu_max), tuple(mu_lo), tuple(mu_hi),
                tuple(int(x) for x in state), surface,
                max(known) if known else 0)  # (the classes count up as grip falls)


@dataclass(frozen=True, slots=True)
class Grip:
    """The four wheels' grip after a tick (NaN where not known) and the car's surface."""

    mu_used: tuple[float, ...]
    mu_max: tuple[float, ...]
    mu_lo: tuple[float, ...]
    mu_hi: tuple[float, ...]
    state: tuple[int, ...]
    surface: tuple[int, ...]
    car_surface: int


class FrictionEstimator:
    """Every wheel's grip, one tick at a time (``step``), from the estimator's output."""

    def __init__(self, params: FrictionParams | None = None, wheels: int = 4) -> None:
        self.p = params or FrictionParams()
        self.family = curve_family(self.p)
        self.wheels = wheels
        self.reset()

    def reset(self) -> None:
        k = len(self.family.d)
        # each candidate's sums over the samples, each weighed by w / var: of r^2, r g, r,
        # g^2, g and 1 (the residual r's fit with the slip's offset and the force's, r -
        # g delta - eps, linearised)
        self.sums = np.zeros((self.wheels, 6, k))
        self.weight = np.zeros(self.wheels)  # sum of w
        self.reached = np.zeros(self.wheels)  # |mu_used| held, sinking at hold_decay
        self.reached_slip = np.zeros(self.wheels)  # the |slip| it was reached at
        self.since = np.zeros(self.wheels)  # s since each wheel's last speed sample
        self.pending = np.zeros(self.wheels)  # s of forgetting not yet applied to the sums
        self.since_judged = np.full(self.wheels, math.inf)  # s since the interval was judged
        self.since_fitted = np.full(self.wheels, math.inf)  # s since a sample entered the fit
        self.since_peak = np.full(self.wheels, math.inf)  # s since a sample at the reached
        self.best = np.full(self.wheels, -1, dtype=np.int64)  # the last judgement's curve
        self.recent = np.zeros((2, self.wheels))  # its recent z sum and weight
        self.last = np.full((2, self.wheels), math.nan)  # |slip| and |mu| at that sample
        self.state = np.zeros(self.wheels, dtype=np.int64)
        self.out = np.full((4, self.wheels), math.nan)  # mu_max, lo, hi, and mu_used
        self.v_prev = math.nan
        self.a_est = 0.0  # the speed's derivative, low-passed

    def _accel(self, dt: float, v: float, accel: float) -> float:
        if not math.isnan(self.v_prev) and dt > 0.0:
            self.a_est += ((v - self.v_prev) / dt - self.a_est) * min(1.0, dt / self.p.accel_time)
        self.v_prev = v
        return accel if math.isfinite(accel) else self.a_est

    def step(self, dt: float, force: Sequence[float], wheel_speed: Sequence[float],
             health: Sequence[int], v: float, accel: float = math.nan) -> Grip:
        """One tick: the estimated forces (N), the wheel speeds measured at this tick (rad/s;
        NaN: none came, the tick predicts), the health as sent, the car's speed (m/s) and the
        accelerometer's reading (NaN: none). Only measured samples enter the fit, their slip
        from the measured wheel speed and the car's speed."""
        p = self.p
        a = self._accel(dt, v, accel)
        # braking (a < 0) loads the front axle: dFz = -M a h / (2 L) a front wheel
        transfer = -p.mass * a * p.cog_height / (2.0 * p.wheelbase)
        measured = self.wheels == 1
        for i in range(self.wheels):  # a wheel rolling free measures the car's speed (D34)
            f = abs(force[i]) / p.normal_load
            measured = measured or (f < p.free_mu and not int(health[i]) & (_NO_USE | _NO_FIT))
        sigma_s = (p.sigma_v if measured else p.sigma_v_unmeasured) / max(v, p.min_speed)
        for i in range(self.wheels):
            fz = p.normal_load + (transfer if i < 2 or self.wheels == 1 else -transfer)
            fz = max(fz, 0.1 * p.normal_load)
            mu = force[i] / fz
            self.out[3, i] = mu
            h = int(health[i])
            # the sums forget exp(-t / fit_time) of their weight in t; applied when they are
            # next used (a sample, a judgement), the per-tick work stays a few operations
            self.pending[i] += dt
            self.since_judged[i] += dt
            self.since_fitted[i] += dt
            self.since_peak[i] += dt
            self.reached[i] = max(0.0, self.reached[i] - p.hold_decay * dt)
            usable = not (h & _NO_USE) and v >= p.min_speed and math.isfinite(mu)
            self.since[i] += dt
            rw = p.radius * wheel_speed[i]
            sampled = math.isfinite(rw) and self.since[i] >= p.take_every
            if sampled:  # a sample taken: it stands for the time since the last one
                interval = self.since[i]
                w = min(interval, p.sample_time) / p.sample_time
                self.since[i] = 0.0
                slip = (rw - v) / max(v, rw, p.low_speed)
                if usable and not (h & _NO_FIT) and h & int(Health.VALID):
                    self._sample(i, abs(mu), abs(slip), mu * slip > 0.0, w, interval, sigma_s)
                self.last[0, i], self.last[1, i] = abs(slip), abs(mu)
            if not usable or (h & _NO_FIT and self.state[i] != MuState.MEASURED) \
                    or self.since_fitted[i] > p.stale_time:
                self._unknown(i)
            elif not h & _NO_FIT and sampled and self.since_judged[i] >= p.judge_every:
                self.since_judged[i] = 0.0
                self._age(i)
                if self.weight[i] == 0.0:
                    self._unknown(i)  # (nothing fitted: every curve fits)
                else:
                    self._judge(i)
        return self._grip()

    def _sample(self, i: int, m: float, s: float, same_sign: bool, w: float, interval: float,
                sigma_s: float) -> None:
        p, fam = self.p, self.family
        if m < p.min_mu or not same_sign or s >= p.slip_max:
            return
        # what moved since the last sample is how far a lag (the tire's relaxation, the
        # observer's) can have put the pair off the curve: counted in the variance
        ds = abs(s - self.last[0, i]) if math.isfinite(self.last[0, i]) else 0.0
        dm = abs(m - self.last[1, i]) if math.isfinite(self.last[1, i]) else 0.0
        x = s / p.slip_step
        j = min(int(x), fam.mu.shape[1] - 2)
        fr = x - j
        f = fam.mu[:, j] + fr * (fam.mu[:, j + 1] - fam.mu[:, j])
        g = fam.slope[:, j]
        r = m - f
        ss = sigma_s * sigma_s + ds * ds
        wv = w / (p.sigma_mu * p.sigma_mu + dm * dm + (g * g) * ss)
        a = self._forgetting(i)
        sums = self.sums[i]
        sums[0] = sums[0] * a + wv * (r * r)
        sums[1] = sums[1] * a + wv * (r * g)
        sums[2] = sums[2] * a + wv * r
        sums[3] = sums[3] * a + wv * (g * g)
        sums[4] = sums[4] * a + wv * g
        sums[5] = sums[5] * a + wv
        self.weight[i] += w
        self.since_fitted[i] = 0.0
        k = int(self.best[i])
        if k >= 0:  # the last judgement's curve against this sample, offsets as variance
            gk = float(g[k])
            z = float(r[k]) * float(r[k]) / (p.sigma_mu * p.sigma_mu + dm * dm + (gk * gk) * ss
                                             + p.force_offset * p.force_offset
                                             + (gk * gk) * (p.slip_offset * p.slip_offset))
            b = math.exp(-interval / p.recent_time)
            self.recent[0, i] = self.recent[0, i] * b + w * z
            self.recent[1, i] = self.recent[1, i] * b + w
            if self.recent[1, i] >= 1.0 and self.recent[0, i] > p.recent_misfit * self.recent[1, i]:
                self._forget(i)  # the road changed under the wheel: start over
                self.reached[i] = 0.0
        if m > self.reached[i]:
            self.reached[i], self.reached_slip[i] = m, s
        if m >= self.reached[i] - p.peak_tol:
            self.since_peak[i] = 0.0  # (at the friction reached: the peak seen again)

    def _judge(self, i: int) -> None:
        p, fam = self.p, self.family
        rr, rg, r1, gg, g1, n1 = self.sums[i]
        # each curve at its best offsets (delta, eps), their priors counted: the least squares
        # of r - g delta - eps, S_rr - b' M^-1 b with M = [[gg + 1/sd^2, g], [g, n + 1/se^2]]
        m00 = gg + 1.0 / (p.slip_offset * p.slip_offset)
        m11 = n1 + 1.0 / (p.force_offset * p.force_offset)
        det = m00 * m11 - g1 * g1
        score = rr - (m11 * (rg * rg) - 2.0 * (g1 * (rg * r1)) + m00 * (r1 * r1)) / det
        best = int(np.argmin(score))
        fits = np.nonzero(score <= score[best] + p.chi2)[0]
        half = 0.5 * p.d_step
        lo = max(float(fam.d[fits[0]]) - half,
                 self.reached[i] - 2.0 * (p.sigma_mu + p.force_offset))
        hi = float(fam.d[fits[-1]]) + half
        if score[best] > p.misfit * self.weight[i] + p.chi2 or lo > hi:
            self._forget(i)  # no curve explains what was seen: the road changed
            self.reached[i] = 0.0
            self._unknown(i)
            return
        if self.weight[i] < p.min_weight or hi - lo > p.width_max:
            self._unknown(i)
            return
        self.best[i] = best
        d_best = min(max(float(fam.d[best]), lo), hi)
        if hi - self.reached[i] <= p.peak_tol and self.since_peak[i] <= p.measured_time and \
                self.reached_slip[i] >= p.peak_fraction * float(fam.peak_slip[best]):
            self.state[i] = MuState.MEASURED
        else:
            self.state[i] = MuState.ESTIMATED
        self.out[0, i], self.out[1, i], self.out[2, i] = d_best, lo, hi

    def _forgetting(self, i: int) -> float:
        """The factor the sums forget by since they were last aged (the weight aged with it;
        0 where the fit is forgotten altogether)."""
        t, self.pending[i] = self.pending[i], 0.0
        if self.weight[i] == 0.0:
            return 0.0
        a = math.exp(-t / self.p.fit_time)
        self.weight[i] *= a
        if self.weight[i] < self.p.forget_weight:
            self.weight[i] = 0.0
            return 0.0
        return a

    def _age(self, i: int) -> None:
        a = self._forgetting(i)
        if a != 1.0:
            self.sums[i] *= a

    def _forget(self, i: int) -> None:
        self.sums[i] = 0.0
        self.weight[i] = 0.0
        self.best[i] = -1
        self.recent[:, i] = 0.0

    def _unknown(self, i: int) -> None:
        self.state[i] = MuState.UNKNOWN
        self.out[0:3, i] = math.nan

    def run_columns(self, t: np.ndarray, force: np.ndarray, wheel_speed: np.ndarray,
                    health: np.ndarray, v: np.ndarray, accel: np.ndarray | None = None,
                    t_prev: float | None = None) -> dict[str, np.ndarray]:
        """A run's rows (per wheel (wheels, rows); the wheel speed NaN between its samples),
        ``step`` row by row, the accelerometer's reading held from its last finite row:
        GRIP_COLUMNS (wheels, rows) and ``car_surface`` (rows)."""
        n = len(t)
        out: dict[str, np.ndarray] = {k: np.empty((self.wheels, n)) for k in GRIP_COLUMNS}
        out["car_surface"] = np.empty(n)
        held, prev = math.nan, t_prev
        for k in range(n):
            if accel is not None and math.isfinite(accel[k]):
                held = float(accel[k])
            tk = float(t[k])
            g = self.step(0.0 if prev is None else tk - prev, force[:, k].tolist(),
                          wheel_speed[:, k].tolist(), health[:, k].tolist(), float(v[k]), held)
            prev = tk
            for name, values in zip(GRIP_COLUMNS, (g.mu_used, g.mu_max, g.mu_lo, g.mu_hi,
                                                   g.state, g.surface)):
                out[name][:, k] = values
            out["car_surface"][k] = g.car_surface
        return out

    def _grip(self) -> Grip:
        return grip_of(self.out[3].tolist(), self.out[0].tolist(), self.out[1].tolist(),
                       self.out[2].tolist(), [int(x) for x in self.state])
