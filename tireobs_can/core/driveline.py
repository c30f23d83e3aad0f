"""The drive torque at the wheels from an engine's signals: ratio, efficiency, lag (pure).

A car's bus rarely carries the torque at the wheels; it carries the engine's (crank) torque, or
a percentage of a reference torque, and the engine speed. Through a gearbox whose input turns
with the engine (a locked torque converter, a closed clutch) the torque at the wheels is

    T_in     = T_crank - I_e n_engine'                 the engine's own inertia takes its part
    T_wheels = eta * T_in * n_engine / w_out           pulling (T_in >= 0)
    T_wheels = T_in * n_engine / w_out / eta           coasting (the power flows back)

with w_out the mean of the driven wheels' speeds (an open differential's carrier) and the ratio
measured, not looked up: no gear table is needed, and a continuously variable gearbox works too.
The crank torque a frame reports reaches the wheels ``delay`` s later (the engine's own filter,
the driveline's wind-up; 100 ms on the drive docs/vehicles.md cites), so the torque of the wheel
speed at t is the crank torque reported at t - delay. The engine's acceleration n_engine' is the
engine speed's, low-passed over ``accel_time``: in first gear the engine's inertia seen at the
wheels (I_e ratio^2) is about 20 times the wheel's, and in a shift it moves the torque by a
third.

The ratio is only the torque's ratio when nothing slips between the engine and the gearbox and
the gearbox is not shifting. That is known from one of:

* a turbine (gearbox input) speed: within ``lock_slip`` of the engine speed;
* the gearbox's overall ratios: the measured ratio within ``ratio_tolerance`` of one of them
  (a slipping converter turns the engine faster than any gear);
* a lock-up speed: the driven wheels above ``lock_speed`` (the car's converter is locked there
  in a forward gear);

and always the ratio steady (within ``ratio_tolerance``) for ``steady_time`` s (a shift moves
it), a forward gear where the car sends one, the inputs fresh. Anything else gives NaN: the
torque is unknown and no force is VALID (docs/vehicles.md#drive-torque).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

RPM = 2.0 * math.pi / 60.0  # rad/s per rpm
HISTORY = 64  # crank-torque samples kept for the delay (64 x 10 ms covers 0.6 s)


@dataclass(frozen=True)
class DrivelineParams:
    efficiency: float = 0.9  # of the driveline from the crank to the wheels
    engine_inertia: float = 0.15  # kg m^2: crank, flywheel and the converter's impeller
    accel_time: float = 0.01  # s: time constant of the engine acceleration's low-pass
    delay: float = 0.0  # s from the crank torque's frame to the wheels
    percent: bool = False  # the torque signal is a percentage of a reference torque
    forward: tuple[int, ...] = ()  # raw gear values of a forward gear; (): no gear signal
    gear_ratios: tuple[float, ...] = ()  # overall engine-to-wheel ratios; (): not checked
    turbine: bool = False  # a turbine (gearbox input) speed comes on the bus
    lock_speed: float = 0.0  # m/s of the driven wheels: above it the converter is locked
    lock_slip: float = 0.03  # turbine below the engine by more: the converter slips
    ratio_tolerance: float = 0.01  # relative: a ratio that moves more is a shift
    steady_time: float = 0.15  # s the ratio must hold still before it is the torque's ratio
    min_speed: float = 2.0  # m/s of the driven wheels: slower, the ratio is noise
    stale: float = 0.25  # s: an engine, turbine or gear value older is not used
    radius: float = 0.3  # m, the wheel's: the speeds above in rad/s


class Driveline:
    """The torque at the driven wheels from the latest engine signals (time is an argument)."""

    def __init__(self, p: DrivelineParams) -> None:
        self.p = p
        self._t = [-math.inf] * HISTORY  # ring of (time, crank torque) samples
        self._x = [math.nan] * HISTORY
        self._head = 0
        self.engine = self.turbine = self.gear = self.reference = math.nan
        self.engine_accel = 0.0  # rad/s^2, low-passed
        self.engine_at = self.turbine_at = self.gear_at = self.reference_at = -math.inf
        self._ratio = math.nan  # the ratio the steadiness is measured against ...
        self._steady_since = math.inf  # ... and since when it holds
        self.why = "no engine torque yet"  # why the last torque was unknown ("" when known)

    def torque_sample(self, t: float, crank: float) -> None:
        """A frame's crank torque (N m; percent of the reference with ``percent``)."""
        self._head = (self._head + 1) % HISTORY
        self._t[self._head], self._x[self._head] = t, crank

    def engine_speed(self, t: float, rpm: float) -> None:
        w, dt = rpm * RPM, t - self.engine_at
        if 0.0 < dt <= self.p.stale and math.isfinite(self.engine):
            gain = min(1.0, dt / self.p.accel_time)
            self.engine_accel += gain * ((w - self.engine) / dt - self.engine_accel)
        else:
            self.engine_accel = 0.0
        self.engine, self.engine_at = w, t

    def turbine_speed(self, t: float, rpm: float) -> None:
        self.turbine, self.turbine_at = rpm * RPM, t

    def gear_value(self, t: float, raw: float) -> None:
        self.gear, self.gear_at = raw, t

    def reference_torque(self, t: float, torque: float) -> None:
        self.reference, self.reference_at = torque, t

    def _crank_at(self, t: float) -> float:
        """The crank torque reported at t - delay: the latest sample not after it."""
        when = t - self.p.delay
        for k in range(HISTORY):
            i = (self._head - k) % HISTORY
            if self._t[i] <= when:
                return self._x[i] if when - self._t[i] <= self.p.stale else math.nan
        return math.nan

    def wheel_torque(self, t: float, w_out: float) -> float:
        """The total torque at the driven wheels (N m) at ``t`` with the driven wheels at
        ``w_out`` rad/s (their mean); NaN when it is not known (:attr:`why` says why)."""
        p = self.p
        ratio = self.engine / w_out if w_out > 0.0 else math.nan
        self._track(t, ratio)
        crank = self._crank_at(t)
        if p.percent:
            fresh_ref = t - self.reference_at <= p.stale
            crank = crank * 0.01 * self.reference if fresh_ref else math.nan
        why = ""
        if not math.isfinite(crank):
            why = "no recent engine torque"
        elif not (t - self.engine_at <= p.stale and math.isfinite(ratio)):
            why = "no recent engine speed"
        elif not w_out * p.radius >= p.min_speed:
            why = "the driven wheels too slow for a ratio"
        elif p.forward and not (t - self.gear_at <= p.stale and int(self.gear) in p.forward):
            why = "not in a forward gear"
        elif p.turbine and not (t - self.turbine_at <= p.stale
                                and self.turbine >= (1.0 - p.lock_slip) * self.engine):
            why = "the converter (or clutch) slips"
        elif p.gear_ratios and not any(abs(ratio / g - 1.0) <= p.ratio_tolerance
                                       for g in p.gear_ratios):
            why = "the ratio is no gear's (a converter slips)"
        elif p.lock_speed and not w_out * p.radius >= p.lock_speed:
            why = "below the converter's lock-up speed"
        elif not t - self._steady_since >= p.steady_time:
            why = "the ratio moves (a shift)"
        self.why = why
        if why:
            return math.nan
        t_in = crank - p.engine_inertia * self.engine_accel
        return t_in * ratio * (p.efficiency if t_in >= 0.0 else 1.0 / p.efficiency)

    def _track(self, t: float, ratio: float) -> None:
        """Restart the steadiness clock whenever the ratio leaves its band."""
        if not math.isfinite(ratio):
            self._ratio, self._steady_since = math.nan, math.inf
        elif not abs(ratio / self._ratio - 1.0) <= self.p.ratio_tolerance:
            self._ratio, self._steady_since = ratio, t
