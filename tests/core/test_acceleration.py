"""The accelerometer beside the wheel observers (core.acceleration): the speed while every wheel
slips, the forces' balance, and what the car profiles read of it."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from firmware_sim.scenario import load_scenario
from firmware_sim.sensors import AccelerometerConfig
from firmware_sim.simulate import run
from tireobs_can.core.acceleration import AccelerationAid, AccelParams
from tireobs_can.core.types import Health, VehicleEstimate, WheelEstimate
from tireobs_can.core.vehicle import WHEELS
from tireobs_can.offline.estimation import estimate_columns
from tireobs_can.tools.bench.rates import FORCE_BOUND, as_on_the_bus


def _speed_rmse(cols: dict[str, np.ndarray], est: dict[str, np.ndarray]) -> float:
    return float(np.sqrt(np.mean((est["v_hat"] - cols["v_true"]) ** 2)))


def _false_valid(cols, est, load: float = 4000.0) -> float:
    ok = np.array([(est[f"health_{w}"].astype(int) & Health.VALID) != 0 for w in WHEELS])
    err = np.array([np.abs(est[f"F_hat_{w}"] - cols[f"F_true_{w}"]) for w in WHEELS])
    return float(np.mean(ok & (err > FORCE_BOUND * load)))


@pytest.fixture(scope="module")
def wet_lock():
    return run(load_scenario("wet_lock"))


@pytest.mark.parametrize("period", [1, 10, 20])
def test_the_lock_s_speed_comes_from_the_accelerometer(wet_lock, period):
    """Every wheel locked for 1.6 s: the observers dead-reckon the car 0.9-1.4 m/s RMS wrong
    (2.1-2.4 m/s at worst); with the accelerometer the speed stays within 0.3 m/s RMS."""
    bus = as_on_the_bus(wet_lock, period * 1e-3) if period > 1 else wet_lock
    without = estimate_columns({k: v for k, v in bus.items() if k != "accel"})
    aided = estimate_columns(bus)
    assert _speed_rmse(wet_lock, without) > 0.8  # the case is a real one
    assert _speed_rmse(wet_lock, aided) <= 0.3
    assert np.max(np.abs(aided["v_hat"] - wet_lock["v_true"])) <= 0.5
    # the dead-reckoned speed is never called valid, and no force is VALID on it
    locked = wet_lock["t"] > 0.7
    assert not np.any(aided["v_valid"][locked & (wet_lock["t"] < 2.0)])


def test_a_grade_and_a_zero_error_are_learnt_before_the_lock():
    """On a 6 % downhill with a sensor reading 0.2 m/s^2 high, the offset (grade and zero
    error, 0.79 m/s^2) is learnt from the wheels before the brakes go on."""
    sc = load_scenario("wet_lock")
    sc = replace(sc, grade=replace(sc.grade, value=(-6.0,)),
                 accelerometer=AccelerometerConfig(noise=0.1, bias=0.2))
    cols = run(sc)
    est = estimate_columns(cols)
    assert _speed_rmse(cols, est) <= 0.3
    assert np.all(cols["grade_true"] == -6.0)
    # the plant: the reading is v' + g sin(grade) + bias, so the mean gap is the offset
    dv = np.gradient(cols["v_true"], cols["t"])
    offset = float(np.mean(cols["accel"] - dv))
    assert offset == pytest.approx(0.2 - 9.81 * math.sin(math.atan(0.06)), abs=0.02)


def test_no_reading_changes_nothing(wet_lock):
    cols = {**wet_lock, "accel": np.full(len(wet_lock["t"]), np.nan)}
    none = estimate_columns({k: v for k, v in wet_lock.items() if k != "accel"})
    nan = estimate_columns(cols)
    for k in none:
        assert np.array_equal(none[k], nan[k], equal_nan=True), k


def test_a_reading_that_stops_is_not_dead_reckoned_on(wet_lock):
    """The accelerometer's frames stop before the lock: its last reading is stale by then,
    so the speed is the observers' own (not an old acceleration integrated)."""
    cols = dict(wet_lock)
    cols["accel"] = np.where(wet_lock["t"] < 0.3, wet_lock["accel"], np.nan)
    stale = estimate_columns(cols)
    none = estimate_columns({k: v for k, v in wet_lock.items() if k != "accel"})
    late = wet_lock["t"] > 0.5
    assert np.array_equal(stale["v_hat"][late], none["v_hat"][late])


@pytest.mark.parametrize("scenario", ["paper_braking", "abs_cycling", "wet_abs", "mu_jump"])
def test_a_brake_gain_30_percent_high_is_seen_in_the_balance(scenario):
    """The estimator's brake gain 30 % above the car's: every braked force too large by the
    same share. The forces' balance against the accelerometer takes most of those VALIDs
    away (what remains are errors below its gate: the car's mass is known to 15 %). Without
    the balance 4.6-15 % of the samples are VALID and wrong (abs_cycling's 4.6 % since D31:
    the ABS's ramps are no longer VALID while the estimate lags them)."""
    sc = load_scenario(scenario)
    cols = run(sc)
    without = estimate_columns({k: v for k, v in cols.items() if k != "accel"},
                               brake_gain=1.3 * sc.brake_gain)
    aided = estimate_columns(cols, brake_gain=1.3 * sc.brake_gain)
    before, after = _false_valid(cols, without), _false_valid(cols, aided)
    assert before > 0.04
    assert after <= 0.3 * before and after <= 0.025, (before, after)
    # and with the right gain it costs little VALID but where the observers' speed is off
    # (abs_cycling, wet_abs: D33 sees it 0.3-0.8 m/s from the reading's, 22 / 4 % of the
    # samples; docs/observer.md)
    right = estimate_columns(cols)
    plain = estimate_columns({k: v for k, v in cols.items() if k != "accel"})
    ok_right, ok_plain = ([(r[f"health_{w}"].astype(int) & 1) != 0 for w in WHEELS]
                          for r in (right, plain))
    speed_right = np.abs(plain["v_hat"] - cols["v_true"]) <= 0.2
    lost = np.mean([p & ~r & speed_right for p, r in zip(ok_plain, ok_right, strict=True)])
    assert lost <= 0.05, lost


def _estimate(v: float, forces: tuple[float, ...], valid: bool = True) -> VehicleEstimate:
    h = Health.VALID if valid else Health.UNCONVERGED
    wheels = tuple(WheelEstimate(v / 0.3, v, f, 0.0, 0.0, 0.0, h) for f in forces)
    return VehicleEstimate(v, True, 4, wheels)


def test_the_balance_withdraws_valid_and_gives_it_back():
    aid = AccelerationAid(AccelParams(mass=1600.0, drag=0.0))
    right, wrong = (-1600.0,) * 4, (-2600.0,) * 4  # M a = -6400 N at -4 m/s^2
    for _ in range(300):  # 0.3 s: the speed filter learns nothing (not quiet), no matter
        aid.reading(-4.0)
        out = aid.step(0.001, _estimate(20.0, right), [20.0 / 0.3] * 4)
    assert all(e.health & Health.VALID for e in out.wheels) and aid.balance_ok
    aid.reading(-4.0)  # 4 kN off: the residual's low-pass ...
    out = aid.step(0.001, _estimate(20.0, wrong), [20.0 / 0.3] * 4)
    assert all(e.health & Health.VALID for e in out.wheels)
    for _ in range(100):  # ... crosses the gate (1560 N) within 0.1 s, held 30 ms
        aid.reading(-4.0)
        out = aid.step(0.001, _estimate(20.0, wrong), [20.0 / 0.3] * 4)
    assert not aid.balance_ok
    assert not any(e.health & Health.VALID for e in out.wheels)
    assert all(e.health & Health.UNCONVERGED for e in out.wheels)
    for _ in range(400):
        aid.reading(-4.0)
        out = aid.step(0.001, _estimate(20.0, right), [20.0 / 0.3] * 4)
    assert aid.balance_ok and all(e.health & Health.VALID for e in out.wheels)


def test_a_car_profile_reads_its_accelerometer_with_its_sign():
    """Toyota's KINEMATICS ACCEL_X decodes braking positive (the profile's sign -1); the plant
    writes it in that format and the estimator reads the car's deceleration as negative."""
    from tireobs_can.config import load_profile
    from tireobs_can.protocol.inputs import Inputs
    from tireobs_can.protocol.vehicle_network import bind_profile

    for name in ("toyota", "vw_mqb", "honda", "ford", "hyundai"):
        binding = bind_profile(load_profile(name), 0.3, 20.0)
        src = next(s for s in binding.sources
                   if any(t.role == "acceleration" for t in s.taps))
        inputs = Inputs(binding.sources)
        frame = src.encode([math.nan] * 4 if src.slot == "aux" else [0.0] * 4, 0,
                           {"acceleration": -4.2})
        if name == "toyota":  # braking reads positive on the wire
            tap = next(t for t in src.taps if t.role == "acceleration")
            raw = tap.field.get(int.from_bytes(frame, "little"), int.from_bytes(frame, "big"))
            assert raw * 0.03589 - 18.375 == pytest.approx(4.2, abs=0.02)
        inputs.receive(src.frame_id, frame, 1.0)
        assert inputs.fresh_acceleration(1.0) == pytest.approx(-4.2, abs=0.04), name
        assert math.isnan(inputs.fresh_acceleration(5.0))  # stale


def test_wheels_that_slip_more_than_the_reading_says_lose_valid():
    """D33: every wheel driven (120 N m, none rolls free) from 20 m/s; the reading says the
    car holds its speed, the wheels' valid speed climbs 1 m/s a second (they spin up on a
    road softer than the observers' tire model). Within the gate (free_agree, then 0.45 m/s
    per s since a wheel last rolled free, the offset not learnt) VALID holds; past it, not."""
    aid = AccelerationAid(AccelParams(drag=0.0))
    gate = aid.p.free_agree
    free, driven = [0.0] * 4, [120.0] * 4
    for _ in range(40):  # rolling free: the anchor (too short to learn the offset on)
        aid.reading(0.0)
        aid.step(0.001, _estimate(20.0, (0.0,) * 4), [20.0 / 0.3] * 4, free)
    assert aid.since_free == 0.0 and aid.v_free == pytest.approx(20.0)
    lost = None
    for k in range(1, 3001):
        v = 20.0 + 1e-3 * k
        aid.reading(0.0)
        out = aid.step(0.001, _estimate(v, (100.0,) * 4), [v / 0.3] * 4, driven)  # (D26)
        if not any(e.health & Health.VALID for e in out.wheels):
            lost = 1e-3 * k
            break
    assert lost is not None and lost == pytest.approx(gate / (1.0 - 0.45), abs=0.01)
    assert all(e.health & Health.UNCONVERGED for e in out.wheels)


def test_a_free_wheel_is_the_speed_the_reading_is_checked_from():
    """D33: the rear wheels roll free (no torque) while the front ones drive: the check starts
    over at every step from the free wheels' speed, and a speed that moves with them is VALID
    however far it goes; a torque's mean over free_time counts too (D32)."""
    aid = AccelerationAid(AccelParams(drag=0.0))
    for k in range(2000):
        v = 20.0 + 2e-3 * k  # 2 m/s^2 the reading does not see (a grade it has not learnt)
        aid.reading(0.0)
        out = aid.step(0.001, _estimate(v, (100.0, 100.0, 0.0, 0.0)), [v / 0.3] * 4,
                       [240.0, 240.0, 0.0, 0.0])
        assert all(e.health & Health.VALID for e in out.wheels)
    assert aid.since_free == 0.0 and aid.v_free == pytest.approx(v)
    aid.reading(0.0)  # one sample of no torque after a driven one is not rolling free
    aid.step(0.001, _estimate(v, (100.0,) * 4), [v / 0.3] * 4, [240.0] * 4)
    aid.reading(0.0)
    aid.step(0.001, _estimate(v, (0.0,) * 4), [v / 0.3] * 4, [0.0] * 4)
    assert aid.since_free > 0.0


@pytest.mark.parametrize(("seed", "index", "before", "bound"),
                         [(3, 59, 20.45, 0.07), (1, 238, 12.08, 0.0)])
def test_members_whose_every_wheel_slips_with_the_mass_or_the_road_off(seed, index, before,
                                                                       bound):
    """Generated members that brake or drive every wheel on snow or ice (3/59: the mass 19 %
    low too): the observers' speed moved with their tire model and their mass, 1.1-1.6 m/s
    from the car's, and was VALID on ``before`` % of the samples. The free-rolling test on
    the torque's mean (D32) and the reading's check (D33) bring it to ``bound`` (a share)."""
    from firmware_sim.family import member
    from firmware_sim.simulate import run_batch
    from tireobs_can.tools.bench.families import score_member

    m = member(seed, index)
    assert "flfrrlrr" in m.label  # (every wheel)
    s = score_member(m, run_batch([m.scenario])[0])
    assert s.false_valid <= bound, before


def test_with_a_learnt_offset_the_reading_s_speed_is_sent():
    """D33 with the offset learnt where the wheels rolled free: past the gate the speed sent
    is the reading's (dead-reckoned, not valid), not the wheels' that ran away."""
    aid = AccelerationAid(AccelParams(drag=0.0))
    for _ in range(200):  # 0.2 s rolling free on a level road: the offset is learnt, 0
        aid.reading(0.0)
        aid.step(0.001, _estimate(20.0, (0.0,) * 4), [20.0 / 0.3] * 4, [0.0] * 4)
    assert aid.offset_known and aid.offset == pytest.approx(0.0, abs=1e-9)
    for k in range(1, 2001):
        v = 20.0 + 1e-3 * k
        aid.reading(0.0)
        out = aid.step(0.001, _estimate(v, (100.0,) * 4), [v / 0.3] * 4, [120.0] * 4)
        if not out.v_valid:
            break
    assert not out.v_valid and out.v == pytest.approx(20.0, abs=1e-6)
    assert all(e.health & Health.DEAD_RECKONED and not e.health & Health.VALID
               for e in out.wheels)
    # (the fit's sigma 0, the doubt's floor 2 x 1 cm/s over the 0.2 s learnt: the gate's rate)
    floor = 2.0 * aid.p.learn_speed_error / aid.learnt
    assert 1e-3 * k == pytest.approx(aid.p.free_agree / (1.0 - 0.15 - floor), abs=0.01)


@pytest.mark.parametrize("first", [0.0, 0.02, -0.05])
def test_the_offset_is_a_slope_not_the_first_speed_s_error(first):
    """D25: the offset is the slope of r(t) = int (a dt - dv) with an intercept: a first
    speed ``first`` m/s off (a tooth's step, an observer still settling) moves r once, which
    through the origin read as a slope of about 1.5 first / T (0.15 m/s^2 for 2 cm over
    0.2 s); with the intercept it is none, and its standard error says what it is worth."""
    aid = AccelerationAid(AccelParams(drag=0.0))
    for k in range(200):  # a level road, 20 m/s
        v = 20.0 + (first if k == 0 else 0.0)
        aid.reading(0.0)
        aid.step(0.001, _estimate(v, (0.0,) * 4), [v / 0.3] * 4, [0.0] * 4)
    assert aid.offset_known
    assert abs(aid.offset) <= 1e-3 + aid.offset_sigma


@pytest.mark.parametrize("learnt", [False, True])
@pytest.mark.parametrize("drift", [0.0, 0.1])
def test_a_speed_the_reading_cannot_vouch_for_is_not_valid(learnt, drift):
    """D33: every wheel driven from 20 m/s, the wheels' speed moving ``drift`` m/s^2 from the
    reading's, slower than v_f's doubt grows (0.15 m/s^2 and the offset's error a second), so
    the gap never passes the gate. Once the gap is past free_agree (0.2 m/s) and the gap and
    the doubt add up to more than speed_bound (1 m/s), the reading cannot vouch for the
    speed, and no force is VALID: at 2 s where no offset was learnt (the prior's 0.3 m/s^2),
    2.9 s where one was over 0.2 s (4 s without the doubt's floor). A speed that does not
    drift the reading neither confirms nor denies: VALID holds, as without a reading."""
    aid = AccelerationAid(AccelParams(drag=0.0))
    for _ in range(200 if learnt else 40):  # rolling free; long enough to learn, or not
        aid.reading(0.0)
        aid.step(0.001, _estimate(20.0, (0.0,) * 4), [20.0 / 0.3] * 4, [0.0] * 4)
    assert aid.offset_known == learnt
    lost = None
    for k in range(1, 8001):
        v = 20.0 + drift * 1e-3 * k
        aid.reading(0.0)
        out = aid.step(0.001, _estimate(v, (100.0,) * 4), [v / 0.3] * 4, [120.0] * 4)
        if not any(e.health & Health.VALID for e in out.wheels):
            lost = 1e-3 * k
            break
    if drift == 0.0:
        assert lost is None
        return
    # (a learnt offset's doubt: its fit's standard error, and at least 2 x learn_speed_error
    # over the time learnt, here 0.1 m/s^2: the observers' speed settles slower than its noise)
    rate = 0.15 + (max(aid.offset_sigma, 2.0 * aid.p.learn_speed_error / aid.learnt)
                   if learnt else 0.3)
    expected = max(aid.p.free_agree / drift, aid.p.speed_bound / (rate + drift))
    assert lost is not None and lost == pytest.approx(expected, abs=0.01)
