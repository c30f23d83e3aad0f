"""The online calibration (core.calibration): the profile's torque scales and rolling resistance
learnt from the wheel equation against the accelerometer, on drives whose truth is known."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tireobs_can.core.calibration import (
    BOUNDS,
    CalibrationParams,
    OnlineCalibration,
)

P = CalibrationParams(rolling=150.0)


def _drive(cal: OnlineCalibration, k_drive: float, k_brake: float, rolling: float,
           seconds: float = 40.0, brake: bool = True, noise: float = 0.05,
           seed: int = 0) -> None:
    """A car that pulls, coasts and brakes in turn at 1 kHz, its true torques k_d and k_b
    times the profile's, its wheels rolling with it; the accelerometer with white noise."""
    rng = np.random.default_rng(seed)
    p, dt = cal.p, 1e-3
    v = 15.0
    for k in range(int(seconds / dt)):
        phase = math.sin(0.7 * k * dt)
        drive = max(0.0, 900.0 * phase) - 60.0 * (phase < 0.0)  # the engine drags
        brake_torque = max(0.0, -1200.0 * phase) if brake else 0.0
        force = (k_drive * max(drive, 0.0) + min(drive, 0.0) - k_brake * brake_torque) / p.radius
        a = (force - p.drag * v * v - rolling) / p.mass  # (wheel inertia: a rolling car's)
        v += dt * a
        w_dot = a / p.radius  # each wheel's; the wheels' torque share J w' of it
        force -= 4.0 * p.inertia * w_dot / p.radius
        a = (force - p.drag * v * v - rolling) / p.mass
        cal.add(dt, a + rng.normal(0.0, noise), v, True, 4.0 * v / p.radius, drive,
                brake_torque, True)


def test_the_scales_and_the_rolling_resistance_are_learnt_within_their_errors():
    cal = OnlineCalibration(P)
    _drive(cal, 1.2, 0.8, 250.0)
    c = cal.calibration
    assert c.known == (True, True, True)
    for got, want, sigma in zip(c.value, (1.2, 0.8, 250.0), c.sigma):
        assert abs(got - want) < max(4.0 * sigma, 0.01 * want), (got, want, sigma)
    assert c.sigma[0] < 0.02 and c.sigma[2] < 50.0
    assert c.seconds == pytest.approx(40.0, rel=0.01)
    assert c.rms < 60.0  # N: a sample's noise, 0.05 m/s^2 x 6400 kg over 100 ticks


def test_what_the_drive_does_not_excite_stays_the_profile_s_and_is_not_known():
    cal = OnlineCalibration(P)
    _drive(cal, 1.1, 0.7, 150.0, brake=False)
    c = cal.calibration
    assert c.known[0] and c.value[0] == pytest.approx(1.1, abs=0.02)
    assert not c.known[1] and c.value[1] == pytest.approx(1.0, abs=1e-9)
    assert c.get("brake") is None and c.sigma[1] == pytest.approx(P.prior[1], rel=1e-6)


def test_a_value_beyond_its_bounds_is_reported_at_the_bound_and_not_known():
    cal = OnlineCalibration(P)
    _drive(cal, 2.0, 1.0, 150.0)  # a drive torque twice the profile's: no scale fixes that
    c = cal.calibration
    assert c.value[0] == BOUNDS["drive"][1] and c.bounded[0] and not c.known[0]
    assert c.get("drive") is None


def test_nothing_is_learnt_where_a_sample_may_not_enter():
    cal = OnlineCalibration(P)
    for _ in range(5000):  # slow, then hard braking, the torque unknown, a lost reading
        cal.add(1e-3, 0.5, 2.0, True, 20.0, 500.0, 0.0, True)
        cal.add(1e-3, -6.0, 20.0, True, 200.0, 0.0, 3000.0, True)
        cal.add(1e-3, 0.5, 20.0, True, 200.0, 500.0, 0.0, False)
        cal.add(1e-3, math.nan, 20.0, True, 200.0, 500.0, 0.0, True)
        cal.add(1e-3, 0.5, 20.0, False, 200.0, 500.0, 0.0, True)
    c = cal.calibration
    assert c.seconds == 0.0 and math.isnan(c.rms) and c.known == (False,) * 3
    assert c.value == (1.0, 1.0, 150.0)


def test_the_values_stay_finite_on_garbage():
    cal = OnlineCalibration(P)
    rng = np.random.default_rng(3)
    for _ in range(20000):  # every sample enters: noise, and wheel speeds all over
        cal.add(1e-3, float(rng.uniform(-4, 4)), float(rng.uniform(3, 60)), True,
                float(rng.uniform(0, 800)), float(rng.normal(0, 3000)),
                float(abs(rng.normal(0, 3000))), True)
    c = cal.calibration
    assert c.seconds == pytest.approx(20.0, rel=0.01)
    assert all(math.isfinite(x) for x in (*c.value, *c.sigma, c.rms))
    for name, x in zip(("drive", "brake", "rolling"), c.value):
        lo, hi = BOUNDS[name]
        assert lo <= x <= hi
