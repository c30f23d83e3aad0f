"""The fixed-point observer tracks the float reference on the shipped scenarios."""

from __future__ import annotations

import ast
import inspect
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tireobs_can.core import observer_fixed
from tireobs_can.core.observer_fixed import FixedPointObserver
from tireobs_can.offline.replay import estimate_columns
from tireobs_can.offline.scoring import score

WHEELS = ("fl", "fr", "rl", "rr")


@pytest.mark.parametrize("name", ["paper_braking", "abs_cycling", "noisy_dropouts", "mu_jump"])
def test_fixed_matches_float(scenario_run, name):
    cols = scenario_run(name)
    a = estimate_columns(cols)
    b = estimate_columns(cols, fixed=True)
    for w in WHEELS:
        assert np.max(np.abs(a[f"F_hat_{w}"] - b[f"F_hat_{w}"])) < 5.0  # N
    assert np.max(np.abs(a["v_hat"] - b["v_hat"])) < 0.01  # m/s


@pytest.mark.parametrize("name", ["wet_lock", "traction_low_speed"])
def test_fixed_close_to_float_through_lock_and_spin(scenario_run, name):
    # Lock and spin switch discrete modes; a rounding difference can switch them a sample
    # apart, so the bound is on accuracy and the bulk of the samples, not every sample.
    cols = scenario_run(name)
    a = estimate_columns(cols)
    b = estimate_columns(cols, fixed=True)
    sa, sb = score(a, cols), score(b, cols)
    assert abs(sa.f_rmse - sb.f_rmse) <= 0.02 * sa.f_rmse + 2.0
    assert np.percentile(np.abs(a["F_hat_fl"] - b["F_hat_fl"]), 95) < 5.0


def test_step_kernel_uses_no_float():
    src = inspect.getsource(observer_fixed.FixedPointObserver._substep)
    tree = ast.parse(src.strip())
    floats = [n for n in ast.walk(tree)
              if isinstance(n, ast.Constant) and isinstance(n.value, float)]
    divs = [n for n in ast.walk(tree) if isinstance(n, ast.BinOp) and isinstance(n.op, ast.Div)]
    assert not floats and not divs


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(st.sampled_from([0.001, 0.002, 0.0]),
                          st.one_of(st.none(), st.floats(allow_nan=True, allow_infinity=True)),
                          st.floats(allow_nan=True, allow_infinity=True)), max_size=60))
def test_fixed_state_stays_int32(inputs):
    obs = FixedPointObserver()
    for dt, w, tq in inputs:
        e = obs.step(dt, w, tq)
        for x in (obs.w, obs.v, obs.f, obs.th1, obs.th2, obs.f_held):
            assert isinstance(x, int) and -(2**31) <= x < 2**31
        assert math.isfinite(e.force) and math.isfinite(e.v)
