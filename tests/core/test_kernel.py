"""The compiled kernel (_smo.c) gives the Python observers' numbers bit for bit."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tireobs_can.core import kernel
from tireobs_can.core.estimator import make_estimator
from tireobs_can.core.observer_fixed import FixedPointObserver
from tireobs_can.core.types import NOT_VALID, Health
from tireobs_can.core.vehicle import VehicleEstimator
from tireobs_can.offline.replay import estimate_columns

pytestmark = pytest.mark.skipif(not kernel.available(), reason="compiled kernel not built")
SCENARIOS = ["paper_braking", "abs_cycling", "noisy_dropouts", "mu_jump", "wet_lock",
             "traction_low_speed"]


def test_kernel_is_built_where_a_compiler_is():
    # The CI machine has gcc: a kernel that silently failed to build would pass every other
    # test on the slow Python path, so say it here.
    assert kernel.available(), kernel.WHY_NOT


@pytest.mark.parametrize("fixed", [False, True], ids=["float", "fixed"])
@pytest.mark.parametrize("name", SCENARIOS)
def test_replay_bit_exact(scenario_run, name, fixed):
    cols = scenario_run(name)
    ref = estimate_columns(cols, fixed=fixed, backend="python")
    out = estimate_columns(cols, fixed=fixed, backend="c")
    assert ref.keys() == out.keys()
    for key in ref:
        assert np.array_equal(ref[key], out[key]), key
    # a run the observer tracks: mostly valid, or flagged for a reason that clears VALID
    h = ref["health_fl"]
    assert np.mean(h & (Health.VALID | NOT_VALID) != 0) == 1.0
    assert np.mean(h & Health.VALID != 0) > 0.25  # wet_lock: locked, then dead-reckoned, 70 %


def test_one_wheel_replay_bit_exact(scenario_run):
    full = scenario_run("noisy_dropouts")
    cols = {"t": full["t"], "omega": full["omega_fl"],
            "brake_pressure": full["brake_pressure_fl"], "drive_torque": full["drive_torque_fl"]}
    ref = estimate_columns(cols, backend="python")
    out = estimate_columns(cols, backend="c")
    for key in ref:
        assert np.array_equal(ref[key], out[key]), key


sample = st.one_of(st.none(), st.just(math.nan), st.just(math.inf),
                   st.floats(-10.0, 400.0), st.floats(-1e30, 1e30))
tick = st.tuples(
    st.one_of(st.just(0.001), st.just(0.0), st.floats(-0.01, 0.03), st.just(0.7),
              st.just(math.nan), st.just(1e300)),
    st.lists(sample, min_size=4, max_size=4),
    st.lists(st.one_of(st.floats(-50.0, 200.0), st.just(math.nan)), min_size=4, max_size=4),
    st.lists(st.one_of(st.floats(-3000.0, 3000.0), st.just(math.nan), st.just(-math.inf)),
             min_size=4, max_size=4),
)


@pytest.mark.parametrize("fixed", [False, True], ids=["float", "fixed"])
@settings(max_examples=60, derandomize=True, deadline=None)
@given(ticks=st.lists(tick, min_size=1, max_size=60))
def test_tick_bit_exact_on_any_input(fixed, ticks):
    # Rolling start at 30 m/s, then anything: lost samples, NaN, absurd speeds, bad dt.
    ref = make_estimator(fixed=fixed, backend="python")
    comp = make_estimator(fixed=fixed, backend="c")
    warm = [(0.001, [100.0] * 4, [0.0] * 4, [0.0] * 4)] * 20
    for dt, ws, bp, dq in warm + ticks:
        a = ref.step(dt, ws, bp, dq)
        b = comp.step(dt, ws, bp, dq)
        assert a == b
        assert all(math.isfinite(x) for e in b.wheels for x in (e.v, e.force, e.slip))


@pytest.mark.parametrize("fixed", [False, True])
def test_make_estimator_picks_the_kernel(fixed):
    auto = make_estimator(fixed=fixed)
    assert isinstance(auto._impl, kernel.CompiledVehicle) and auto.backend == "c"
    py = make_estimator(fixed=fixed, backend="python")
    assert isinstance(py._impl, VehicleEstimator) and py.backend == "python"
    assert isinstance(py._impl.observers[0], FixedPointObserver) == fixed
    assert type(auto) is type(py)  # one type, whatever runs underneath
