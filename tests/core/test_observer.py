"""Float observer against the plant's truth, and its behaviour where the paper's breaks."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tireobs_can.core.observer import SlidingModeObserver
from tireobs_can.core.params import DEFAULT_BRAKE_GAIN, ObserverParams
from tireobs_can.core.types import Health
from tireobs_can.offline.estimation import estimate_columns
from tireobs_can.offline.scoring import score
from tireobs_can.tools.bench.rates import LSB

F_BOUND = ObserverParams().mu_max * ObserverParams().normal_load


@pytest.mark.parametrize(("name", "f_rmse", "v_rmse", "t_band"), [
    ("paper_braking", 10.0, 0.3, 0.3),
    ("abs_cycling", 120.0, 0.66, None),  # (where its ABS works, above 3 m/s: see below)
    ("noisy_dropouts", 100.0, 0.3, None),
])
def test_accuracy_targets(scenario_run, name, f_rmse, v_rmse, t_band):
    """abs_cycling is scored above 3 m/s: below, its ABS cuts out and locks the wheels to the
    stop (the force held, flagged LOCKED), as docs/accuracy.md says; it cycles through the
    peak at 4 Hz: 102 N and 0.60 m/s are its measured F and v RMSE there at 1 ms (a tenth on
    top: the bounds); near the peak the speed drifts from its dynamics up to D21's 0.8 m/s."""
    cols = scenario_run(name)
    if name == "abs_cycling":
        cols = {k: v[cols["v_true"] > 3.0] for k, v in cols.items()}
    a = score(estimate_columns(cols), cols)
    assert a.f_rmse <= f_rmse
    assert a.v_rmse <= v_rmse
    if t_band is not None:
        assert a.t_band <= t_band


@pytest.mark.parametrize("factor", [0.75, 1.25])
def test_robust_to_mass_inertia_drag_errors(scenario_run, factor):
    p = ObserverParams()
    p = dataclasses.replace(p, mass=p.mass * factor, inertia=p.inertia * factor,
                            drag=p.drag * factor)
    cols = scenario_run("paper_braking")
    assert score(estimate_columns(cols, p), cols).f_rmse <= 25.0


def test_lock_is_flagged_bounded_and_recovers(scenario_run):
    cols = scenario_run("wet_lock")
    est = estimate_columns(cols)
    t = est["t"]
    locked = (t > 0.8) & (t < 2.0)  # all wheels stand still in the plant here
    assert np.all(cols["omega_true_fl"][locked] == 0.0)
    for w in ("fl", "fr", "rl", "rr"):
        assert np.all(est[f"health_{w}"][locked] & Health.LOCKED)
        assert np.all(np.abs(est[f"F_hat_{w}"]) <= F_BOUND)
    # the speed estimate stays physical through the lock: never faster than the car was
    assert np.max(np.abs(est["v_hat"][locked] - cols["v_true"][locked])) < 3.0
    after = t > 2.5  # brake released, wheels rolling again
    assert np.all(est["health_fl"][after] & Health.VALID)
    assert np.sqrt(np.mean((est["v_hat"][after] - cols["v_true"][after]) ** 2)) < 0.3
    assert np.sqrt(np.mean((est["F_hat_fl"][after] - cols["F_true_fl"][after]) ** 2)) < 50.0


def test_spinning_drive_wheels_do_not_drag_the_speed(scenario_run):
    cols = scenario_run("traction_low_speed")
    est = estimate_columns(cols)
    assert np.max(np.abs(est["v_hat"] - cols["v_true"])) < 1.0
    assert np.max(np.abs(est["F_hat_rl"] - cols["F_true_rl"])[est["t"] > 0.5]) < 300.0


def test_wrong_initial_estimates_converge(scenario_run):
    cols = scenario_run("paper_braking")
    obs = SlidingModeObserver()
    # 3 m/s and 4 kN off. (An initial speed off by more than the deep-slip threshold, 25 %,
    # is only corrected once the wheel rolls freely: docs/observer.md, limitations.)
    obs.reset(float(cols["omega_fl"][0]), v=27.0, force=3000.0)
    t = cols["t"]
    f = np.empty(len(t))
    v = np.empty(len(t))
    for k in range(len(t)):
        e = obs.step(0.001 if k else 0.0, float(cols["omega_fl"][k]),
                     float(cols["drive_torque_fl"][k]) - 25.0 * float(cols["brake_pressure_fl"][k]))
        f[k], v[k] = e.force, e.v
    late = t > 2.0
    assert np.sqrt(np.mean((f - cols["F_true_fl"])[late] ** 2)) < 30.0
    assert np.max(np.abs(v - cols["v_true"])[late]) < 0.5


def test_standstill_is_flagged_and_force_zero():
    obs = SlidingModeObserver()
    obs.reset(0.5, v=0.2)
    for _ in range(200):
        e = obs.step(0.001, 0.0, -500.0)  # parked with the brake on
    assert e.health & Health.STANDSTILL
    assert e.force == 0.0 and e.v < 0.3
    for _ in range(500):  # pulling away again
        e = obs.step(0.001, 5.0, 20.0)
    assert e.health & Health.VALID and not e.health & Health.STANDSTILL


def test_missing_samples_flag_stale_then_recover():
    obs = SlidingModeObserver()
    obs.reset(60.0)
    for _ in range(100):
        obs.step(0.001, 60.0, 0.0)
    for _ in range(60):
        e = obs.step(0.001, None, 0.0)
    assert e.health & Health.STALE and not e.health & Health.VALID
    e = obs.step(0.001, 60.0, 0.0)
    assert e.health & Health.VALID
    e = obs.step(0.2, 60.0, 0.0)  # a 200 ms gap is integrated in 1 ms sub-steps
    assert abs(e.v - 18.0) < 0.5
    # but an interval longer than any design is not known to be right: VALID again only once
    # the samples come at a rate again
    assert e.health & Health.UNCONVERGED and not e.health & Health.VALID
    for _ in range(30):
        e = obs.step(0.001, 60.0, 0.0)
    assert e.health & Health.VALID and abs(e.v - 18.0) < 0.5


finite_or_not = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                          st.floats(-1e4, 1e4), st.none())


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.one_of(st.floats(-1.0, 2.0), st.just(float("nan"))), finite_or_not,
                          st.floats(allow_nan=True, allow_infinity=True)),
                min_size=1, max_size=60))
def test_never_nan_or_unbounded(inputs):
    for obs in (SlidingModeObserver(),):
        for dt, w, tq in inputs:
            e = obs.step(dt, w, tq)
            for x in (e.omega, e.v, e.force, e.slip, e.theta1, e.theta2):
                assert math.isfinite(x)
            assert abs(e.force) <= F_BOUND
            assert 0.0 <= e.v <= 150.0


@pytest.mark.parametrize("fixed", [False, True], ids=["float", "fixed"])
def test_a_locked_wheel_is_never_valid(fixed):
    """wet_lock locks every wheel for about 1.5 s: the force is then not observable (the brake
    torque is static friction), so LOCKED, like STANDSTILL and SATURATED, clears VALID."""
    from firmware_sim.scenario import load_scenario
    from firmware_sim.simulate import run
    from tireobs_can.core.types import NOT_VALID, Health
    from tireobs_can.offline.estimation import estimate_columns

    cols = run(load_scenario("wet_lock"))
    est = estimate_columns(cols, fixed=fixed)
    for w in ("fl", "fr", "rl", "rr"):
        h = est[f"health_{w}"]
        assert np.mean(h & Health.LOCKED != 0) > 0.3  # the lock is seen
        assert not np.any((h & Health.VALID != 0) & (h & NOT_VALID != 0))
        # After the release the speed is dead-reckoned and the force re-acquired: UNCONVERGED
        # until a consistency window passes, then VALID to the end (within 0.5 s).
        release = cols["t"][np.nonzero(h & Health.LOCKED)[0][-1]]
        after = cols["t"] > release
        assert np.any(h[after] & Health.UNCONVERGED)
        assert np.all(h[cols["t"] > release + 0.5] & Health.VALID)


@pytest.mark.parametrize("backend", ["c", "python"])
def test_a_brake_between_two_torque_frames_is_not_valid_and_wrong(backend):
    """A car's brake torque in its own frames, every 20 ms, its wheel speed every 10 ms: a brake
    that comes on between two torque frames reaches the wheel speed first, with the torque held
    at the last frame's (D28). At every phase of the torque's frames, no sample is VALID with
    the force off by 10 % of Fz; a gentle brake stays VALID on most samples (84 % at the worst
    phase: D31 takes its ramp's samples while the estimate lags it; 87 % before)."""
    from firmware_sim.scenario import parse_scenario
    from firmware_sim.simulate import run

    p = ObserverParams()
    for top, valid_at_least in ((30.0, 0.8), (60.0, 0.1)):
        cols = run(parse_scenario({"duration": 0.8, "initial": {"speed": 25.0},
                                   "brake_pressure": {"all": [[0.0, 0.0], [0.2, 0.0],
                                                              [0.3, top]]}}))
        t = cols["t"]
        k = np.arange(len(t))
        lsb = LSB["omega"]  # the bus's resolution, as tools.bench.rates quantises it
        omega = np.where(k % 10 == 0, np.round(cols["omega_true_fl"] / lsb) * lsb, np.nan)
        for phase in range(0, 20, 2):
            torque = np.where(k % 20 == phase, -DEFAULT_BRAKE_GAIN * cols["brake_pressure_fl"],
                              np.nan)
            est = estimate_columns({"t": t, "omega": omega, "torque": torque}, p,
                                   backend=backend)
            ok = (est["health"].astype(np.int64) & Health.VALID) != 0
            s = np.isfinite(omega) & (t > 0.1)
            wrong = ok & s & (np.abs(est["F_hat"] - cols["F_true_fl"]) > 0.1 * p.normal_load)
            assert not wrong.any(), (top, phase, t[wrong])
            assert ok[s].mean() >= valid_at_least, (top, phase)
