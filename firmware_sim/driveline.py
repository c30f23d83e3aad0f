"""The engine side of the emulated car: a stepped automatic gearbox behind a torque converter.

What a car's powertrain bus says about the drive (pure, no I/O): the crank torque, the engine
and turbine speeds and the gear, for a lap whose torque at the driven wheels is known. The
wheels' torque is the plant's truth (the scenario's); this model runs backwards from it:

    gear       upshift at the speeds ``upshift`` (m/s), downshift ``downshift_gap`` below;
               a shift takes ``shift_time`` s, the turbine's ratio sliding between the two
    turbine    w_t = ratio(gear) * w_out          w_out: the driven wheels' mean speed
    converter  below ``lock_speed`` it slips: speed ratio sr = w_t / w_e = sr_lock at the
               lock speed down to sr_stall at standstill, the engine at least at idle;
               torque ratio TR = 1 + k_tr (1 - sr) (a converter's multiplication)
    crank      T_crank(t) = T_wheels(t + delay) / (eta_or_1/eta * ratio * TR)
                            + I_e w_e'(t + delay)    the engine's inertia takes its part

The crank torque the bus reports at t reaches the wheels ``delay`` s later, so it is the
wheels' torque of then, brought back through the gearbox. A real car's figures differ; the
estimator measures the ratio (core.driveline), so these only need to be plausible.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

RPM = 2.0 * math.pi / 60.0


@dataclass(frozen=True)
class GearboxParams:
    ratios: tuple[float, ...] = (14.0, 8.6, 5.9, 4.4, 3.4, 2.8)  # overall, engine to wheel
    upshift: tuple[float, ...] = (5.5, 9.5, 13.5, 18.0, 24.0)  # m/s, gear i to i + 1
    downshift_gap: float = 2.0  # m/s
    shift_time: float = 0.35  # s
    lock_speed: float = 7.0  # m/s of the driven wheels: the converter locks above
    sr_lock: float = 0.95  # the converter's speed ratio just below the lock speed ...
    sr_stall: float = 0.6  # ... and pulling away
    k_tr: float = 1.2  # torque multiplication per unit of converter slip
    idle_rpm: float = 750.0
    efficiency: float = 0.9
    delay: float = 0.1  # s from the crank torque's report to the wheels
    engine_inertia: float = 0.15  # kg m^2


@dataclass
class DrivelineSeries:
    """Per sample of a lap: what the powertrain's messages carry."""

    gear: np.ndarray  # 1 .. len(ratios), the gear the box is in or shifting to
    engine_rpm: np.ndarray
    turbine_rpm: np.ndarray
    crank_torque: np.ndarray  # N m
    shifting: np.ndarray  # bool


def driveline_series(p: GearboxParams, t: np.ndarray, w_out: np.ndarray,
                     wheel_torque: np.ndarray, radius: float) -> DrivelineSeries:
    """The series for samples at ``t`` with the driven wheels at ``w_out`` rad/s (their mean)
    and ``wheel_torque`` N m at the driven wheels in all."""
    n = len(t)
    dt = float(t[1] - t[0]) if n > 1 else 0.001
    gear = np.zeros(n, dtype=int)
    ratio = np.zeros(n)
    shifting = np.zeros(n, dtype=bool)
    g, frm, since = 0, 0, math.inf  # gear index, the one shifted from, time in the shift
    for k in range(n):
        v = w_out[k] * radius
        if g + 1 < len(p.ratios) and v > p.upshift[g]:
            frm, g, since = g, g + 1, 0.0
        elif g > 0 and v < p.upshift[g - 1] - p.downshift_gap:
            frm, g, since = g, g - 1, 0.0
        x = min(since / p.shift_time, 1.0)
        ratio[k] = p.ratios[frm] + x * (p.ratios[g] - p.ratios[frm])
        shifting[k] = x < 1.0
        gear[k] = g + 1
        since += dt
    turbine = ratio * w_out
    v = w_out * radius
    slipping = v < p.lock_speed
    sr = np.where(slipping, p.sr_stall + (p.sr_lock - p.sr_stall) * np.clip(v / p.lock_speed,
                                                                           0.0, 1.0), 1.0)
    engine = np.maximum(turbine / sr, np.where(slipping, p.idle_rpm * RPM, 0.0))
    sr = np.where(engine > 0.0, turbine / np.maximum(engine, 1e-9), 1.0)
    tr = 1.0 + p.k_tr * (1.0 - sr)
    # the wheels' torque delay s on, brought back through the ratio and the converter of then
    ahead = min(n - 1, round(p.delay / dt)) if n else 0
    later = np.concatenate([wheel_torque[ahead:], np.repeat(wheel_torque[-1:], ahead)])
    ratio_later = np.concatenate([ratio[ahead:], np.repeat(ratio[-1:], ahead)])
    tr_later = np.concatenate([tr[ahead:], np.repeat(tr[-1:], ahead)])
    accel = np.gradient(engine, dt) if n > 1 else np.zeros(n)
    accel_later = np.concatenate([accel[ahead:], np.repeat(accel[-1:], ahead)])
    eta = np.where(later >= 0.0, p.efficiency, 1.0 / p.efficiency)
    crank = later / (eta * ratio_later * tr_later) + p.engine_inertia * accel_later
    return DrivelineSeries(gear, engine / RPM, turbine / RPM, crank, shifting)
