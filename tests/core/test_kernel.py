"""The one compiled kernel (fxp.c behind _kernel.c): its integers are the oracle's bit for bit,
its estimates track the float reference, and it loads in every install that built it."""

from __future__ import annotations

import dataclasses
import math
import shutil
import subprocess
import venv
from pathlib import Path

import numpy as np
import pytest
from fixed_oracle import OracleVehicle
from hypothesis import given, settings
from hypothesis import strategies as st

from tireobs_can import build_id
from tireobs_can.core import kernel
from tireobs_can.core.estimator import make_estimator
from tireobs_can.core.fixed import I32_MAX, FixedGains
from tireobs_can.core.params import ObserverParams
from tireobs_can.core.types import NOT_VALID, Health
from tireobs_can.core.vehicle import VehicleEstimator
from tireobs_can.errors import ConfigError
from tireobs_can.offline.estimation import estimate_columns
from tireobs_can.offline.scoring import score

pytestmark = pytest.mark.skipif(not kernel.available(), reason="compiled kernel not built")
ROOT = Path(__file__).parents[2]
WHEELS = ("fl", "fr", "rl", "rr")


def test_kernel_is_built_where_a_compiler_is():
    # The CI machine has gcc: a kernel that silently failed to build would pass every other
    # test on the slow reference, so say it here.
    assert kernel.available(), kernel.WHY_NOT


def _inputs(cols: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    omega = np.array([cols[f"omega_{w}"] for w in WHEELS])
    torque = np.array([cols[f"drive_torque_{w}"]
                       - 25.0 * np.maximum(cols[f"brake_pressure_{w}"], 0.0) for w in WHEELS])
    return omega, torque


@pytest.mark.parametrize("name", ["paper_braking", "noisy_dropouts", "wet_lock"])
def test_run_bit_exact_against_the_oracle(scenario_run, name):
    cols = scenario_run(name)
    omega, torque = _inputs(cols)
    # jittered stamps: steps that are not whole milliseconds, the time left over carried
    t = cols["t"] + np.random.default_rng(3).uniform(0, 4e-4, len(cols["t"]))
    t = np.maximum.accumulate(t)
    # and the wheel speed every 20 ms: the intervals' own tests (D19, D20, D28) judge there
    slow = np.where(np.arange(omega.shape[1]) % 20 == 0, omega, np.nan)
    for wheels, w in ((4, omega), (1, omega), (4, slow)):
        ref = OracleVehicle().run(t, w[:wheels], torque[:wheels])
        out = kernel.CompiledVehicle().run(t, w[:wheels], torque[:wheels])
        for key in ref:
            assert np.array_equal(ref[key], out[key]), (wheels, key)


sample = st.one_of(st.none(), st.just(math.nan), st.just(math.inf),
                   st.floats(-10.0, 400.0), st.floats(-1e30, 1e30))
tick = st.tuples(
    st.one_of(st.just(0.001), st.just(0.0), st.floats(-0.01, 0.03), st.just(0.7),
              st.just(math.nan), st.just(1e300), st.floats(0.0, 0.0025)),
    st.lists(sample, min_size=4, max_size=4),
    st.lists(st.one_of(st.floats(-50.0, 200.0), st.just(math.nan)), min_size=4, max_size=4),
    st.lists(st.one_of(st.floats(-3000.0, 3000.0), st.just(math.nan), st.just(-math.inf)),
             min_size=4, max_size=4),
)


@settings(max_examples=80, derandomize=True, deadline=None)
@given(ticks=st.lists(tick, min_size=1, max_size=60))
def test_tick_bit_exact_on_any_input(ticks):
    # Rolling start at 30 m/s, then anything: lost samples, NaN, absurd speeds, bad dt.
    ref, comp = OracleVehicle(), make_estimator(backend="c")
    warm = [(0.001, [100.0] * 4, [0.0] * 4, [0.0] * 4)] * 20
    for dt, ws, bp, dq in warm + ticks:
        a = ref.step(dt, ws, bp, dq)
        b = comp.step(dt, ws, bp, dq)
        assert a == b
        assert all(math.isfinite(x) for e in b.wheels for x in (e.v, e.force, e.slip))


def test_time_is_counted_whole_at_any_rate():
    # 1.5 ms inputs: rounding each step alone would count 2 ms each, a third too much time.
    oracle = OracleVehicle()
    assert sum(oracle.steps(0.0015) for _ in range(1000)) == 1500
    est = make_estimator(backend="c")
    for _ in range(1000):
        est.step(0.0015, [100.0] * 4, [0.0] * 4, [0.0] * 4)
    assert est._impl.state.t_rem == oracle.t_rem  # type: ignore[attr-defined]


@pytest.mark.parametrize("name", ["paper_braking", "abs_cycling", "mu_jump"])
def test_kernel_tracks_the_float_reference(scenario_run, name):
    cols = scenario_run(name)
    a = estimate_columns(cols, backend="python")
    b = estimate_columns(cols, backend="c")
    for w in WHEELS:
        assert np.max(np.abs(a[f"F_hat_{w}"] - b[f"F_hat_{w}"])) < 5.0  # N
    # a wheel's mode may switch a sample apart (a threshold a rounding crosses: mu_jump's
    # right wheels past their peak at 3.855 s, abs_cycling's speed re-anchored at 2.208 s by
    # 0.6 m/s, and its six switches between the wheels' speed and the reading's, D33): the
    # fused speed differs for that sample, never by the false-VALID bound
    dv = np.abs(a["v_hat"] - b["v_hat"])
    assert np.mean(dv < 0.01) > 0.998 and dv.max() < 1.0  # m/s
    h = b["health_fl"]  # a run the observer tracks, or flags for a reason that clears VALID
    assert np.mean(h & (Health.VALID | NOT_VALID) != 0) == 1.0


@pytest.mark.parametrize("name", ["wet_lock", "traction_low_speed", "noisy_dropouts"])
def test_kernel_close_to_float_through_lock_and_spin(scenario_run, name):
    # Lock and spin switch discrete modes; a rounding difference can switch them a sample
    # apart, so the bound is on accuracy and the bulk of the samples, not every sample. So
    # does a speed dispute at its allowance (D21): noisy_dropouts' rear right wheel, 0.36 s,
    # 0.517 m/s against 0.517, trusted a sample apart, 17 N apart after.
    cols = scenario_run(name)
    a = estimate_columns(cols, backend="python")
    b = estimate_columns(cols, backend="c")
    sa, sb = score(a, cols), score(b, cols)
    assert abs(sa.f_rmse - sb.f_rmse) <= 0.02 * sa.f_rmse + 2.0
    assert np.percentile(np.abs(a["F_hat_fl"] - b["F_hat_fl"]), 95) < 5.0


def test_make_estimator_picks_the_kernel():
    auto = make_estimator()
    assert isinstance(auto._impl, kernel.CompiledVehicle) and auto.backend == "c" and auto.fixed
    assert make_estimator(fixed=True).backend == "c"
    py = make_estimator(backend="python")
    assert isinstance(py._impl, VehicleEstimator) and py.backend == "python" and not py.fixed
    assert type(auto) is type(py)  # one type, whatever runs underneath
    with pytest.raises(ConfigError, match="compiled kernel"):
        make_estimator(fixed=True, backend="python")


def test_a_library_from_other_sources_is_refused(tmp_path):
    # What was compiled decides, not file times: the same library beside changed sources is
    # refused; beside its own sources (copied, so with new times) it loads.
    origin = kernel._LIB._name  # type: ignore[union-attr]
    for name in build_id.SOURCES["core/_kernel"]:
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(ROOT / "tireobs_can" / name, tmp_path / name)
    lib, why = build_id.load("core/_kernel", origin, tmp_path)
    assert lib is not None and why == ""
    fxp = tmp_path / "core" / "fxp.c"
    fxp.write_text(fxp.read_text().replace("saturated", "saturated!", 1))
    lib, why = build_id.load("core/_kernel", origin, tmp_path)
    assert lib is None and "built from other sources" in why and "pip install -e ." in why


def test_a_non_editable_install_runs_the_kernel(tmp_path):
    # docs/deploy.md's install, `pip install .` into a fresh venv: the daemon and the replay
    # get the kernel there, not the reference (the system's packages give the dependencies).
    env_dir = tmp_path / "venv"
    venv.create(env_dir, system_site_packages=True, with_pip=True)
    py, cli = str(env_dir / "bin" / "python"), str(env_dir / "bin" / "tireobs-can")
    src = tmp_path / "src"
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(
        ".git", "build", "*.so", "*.egg-info", "__pycache__", ".*cache", "tests"))
    subprocess.run([py, "-m", "pip", "install", "-q", "--no-deps", "--disable-pip-version-check",
                    str(src)], check=True, cwd=tmp_path)
    shutil.rmtree(src)  # nothing of the checkout may be needed any more
    probe = ("import tireobs_can as t, tireobs_can.offline.columns as c;"
             "print(t.__file__, t.make_estimator().backend, "
             "t.make_estimator(fixed=True).backend, c._CSVFMT is not None)")
    out = subprocess.run([py, "-c", probe], check=True, cwd=tmp_path, capture_output=True,
                         text=True).stdout.split()
    assert out[0].startswith(str(env_dir)), out  # the installed copy, not the checkout
    assert out[1:] == ["c", "c", "True"], out
    version = subprocess.run([cli, "--version"], check=True, capture_output=True, text=True,
                             cwd=tmp_path).stdout
    assert "compiled fixed-point kernel" in version, version


def test_a_slip_allowance_past_the_integers_saturates_and_never_fires(scenario_run):
    """D37's allowance kappa x slip_deviations is an int32 gain: a huge one saturates (the
    test never fires, as in the float reference) rather than wrapping round to a negative
    allowance that fires at every sample (the forces' VALID 9 % instead of 57 % on a noisy
    run before it was saturated)."""
    p = dataclasses.replace(ObserverParams(), slip_deviations=1e6)
    assert FixedGains.from_params(p).slip_kk == I32_MAX
    cols = scenario_run("noisy_dropouts")
    valid = [np.mean((estimate_columns(cols, p, backend=b)["health_fl"].astype(np.int64)
                      & Health.VALID) != 0) for b in ("c", "python")]
    assert valid[0] > 0.8 and abs(valid[0] - valid[1]) < 0.02, valid
