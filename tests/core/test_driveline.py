"""The drive torque at the wheels from the engine's signals (core.driveline): the ratio is
measured, the torque is the crank's of ``delay`` ago, and anything that breaks the ratio (a
shift, a slipping converter, neutral, stale signals) makes it unknown, never a guess."""

from __future__ import annotations

import math

import pytest

from tireobs_can.core.driveline import RPM, Driveline, DrivelineParams

R = 0.3


def _fed(p: DrivelineParams, ratio: float, crank: float, seconds: float = 1.0,
         gear: int | None = None, turbine_slip: float | None = None, v: float = 15.0,
         period: float = 0.01) -> tuple[Driveline, float, float]:
    """A driveline fed steady signals for ``seconds``: (it, the last time, wheel speed)."""
    d = Driveline(p)
    w = v / R
    t = 0.0
    for k in range(round(seconds / period)):
        t = k * period
        d.torque_sample(t, crank)
        d.engine_speed(t, ratio * w / RPM)
        if gear is not None:
            d.gear_value(t, gear)
        if turbine_slip is not None:
            d.turbine_speed(t, (1.0 - turbine_slip) * ratio * w / RPM)
        d.wheel_torque(t, w)
    return d, t, w


def test_the_torque_at_the_wheels_is_the_crank_torque_through_the_measured_ratio() -> None:
    p = DrivelineParams(efficiency=0.9, lock_speed=5.0, radius=R)
    d, t, w = _fed(p, ratio=8.0, crank=100.0)
    assert d.wheel_torque(t, w) == pytest.approx(0.9 * 100.0 * 8.0, rel=1e-9)
    assert d.why == ""
    # coasting: the engine's drag comes back through the driveline's losses the other way
    d, t, w = _fed(p, ratio=4.0, crank=-30.0)
    assert d.wheel_torque(t, w) == pytest.approx(-30.0 * 4.0 / 0.9, rel=1e-9)


def test_the_crank_torque_is_the_one_reported_delay_ago() -> None:
    p = DrivelineParams(efficiency=1.0, delay=0.1, lock_speed=5.0, radius=R)
    d = Driveline(p)
    w = 15.0 / R
    seen = {}
    for k in range(100):
        t = k * 0.01
        d.torque_sample(t, 10.0 * k)  # a ramp: the crank torque of each frame differs
        d.engine_speed(t, 5.0 * w / RPM)
        seen[k] = d.wheel_torque(t, w)
    assert seen[99] == pytest.approx(5.0 * 10.0 * 89, rel=1e-9)  # the frame of 100 ms before


@pytest.mark.parametrize(("case", "why"), [
    ("neutral", "not in a forward gear"),
    ("slipping converter", "the converter (or clutch) slips"),
    ("slow", "the driven wheels too slow for a ratio"),
    ("below lock-up", "below the converter's lock-up speed"),
    ("no gear's ratio", "the ratio is no gear's (a converter slips)"),
])
def test_what_breaks_the_ratio_makes_the_torque_unknown(case: str, why: str) -> None:
    if case == "neutral":
        d, t, w = _fed(DrivelineParams(forward=(1, 2, 3), lock_speed=5.0, radius=R), 8.0,
                       100.0, gear=0)
    elif case == "slipping converter":
        d, t, w = _fed(DrivelineParams(turbine=True, radius=R), 8.0, 100.0,
                       turbine_slip=0.08)
    elif case == "slow":
        d, t, w = _fed(DrivelineParams(lock_speed=0.5, radius=R), 8.0, 100.0, v=1.0)
    elif case == "below lock-up":
        d, t, w = _fed(DrivelineParams(lock_speed=20.0, radius=R), 8.0, 100.0)
    else:
        d, t, w = _fed(DrivelineParams(gear_ratios=(12.0, 7.0, 5.0), radius=R), 8.0, 100.0)
    assert math.isnan(d.wheel_torque(t, w)) and d.why == why
    # and each of them passes once its condition holds
    ok = {"neutral": dict(gear=2), "slipping converter": dict(turbine_slip=0.01),
          "slow": dict(v=3.0), "below lock-up": dict(v=25.0),
          "no gear's ratio": dict()}[case]
    p = d.p if case != "no gear's ratio" else DrivelineParams(gear_ratios=(12.0, 8.05, 5.0),
                                                               radius=R)
    d, t, w = _fed(p, 8.0, 100.0, **ok)  # type: ignore[arg-type]
    assert math.isfinite(d.wheel_torque(t, w)), d.why


def test_a_shift_is_unknown_until_the_new_ratio_held_its_steady_time() -> None:
    p = DrivelineParams(lock_speed=5.0, steady_time=0.15, radius=R)
    d = Driveline(p)
    w = 15.0 / R
    known = []
    for k in range(150):
        t = k * 0.01
        ratio = 8.0 if t < 0.5 else 8.0 - 2.6 * min((t - 0.5) / 0.35, 1.0)  # 0.35 s shift
        d.torque_sample(t, 100.0)
        d.engine_speed(t, ratio * w / RPM)
        known.append(math.isfinite(d.wheel_torque(t, w)))
    assert all(known[16:50])  # steady from the start: known after 0.15 s
    # shifting (0.50-0.85 s), then 0.15 s settling; the shift's first 2 % of ratio passes
    # within the tolerance (20 ms here)
    assert known[51] and not any(known[53:100])
    assert all(known[101:])


def test_stale_signals_and_a_percent_without_its_reference_are_unknown() -> None:
    p = DrivelineParams(lock_speed=5.0, stale=0.25, radius=R)
    d, t, w = _fed(p, 8.0, 100.0)
    assert math.isnan(d.wheel_torque(t + 0.3, w)) and d.why == "no recent engine torque"
    d.torque_sample(t + 0.3, 100.0)
    assert math.isnan(d.wheel_torque(t + 0.3, w)) and d.why == "no recent engine speed"
    pct = DrivelineParams(percent=True, lock_speed=5.0, efficiency=1.0, radius=R)
    d, t, w = _fed(pct, 8.0, 40.0)
    assert math.isnan(d.wheel_torque(t, w))
    d.reference_torque(t, 250.0)
    assert d.wheel_torque(t, w) == pytest.approx(0.4 * 250.0 * 8.0, rel=1e-9)
