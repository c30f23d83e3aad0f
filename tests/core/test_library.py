"""The library surface: the README's "As a library" example runs, and one type answers for
every backend."""

from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path

import numpy as np
import pytest

import tireobs_can as to
from tireobs_can.core import kernel

README = Path(__file__).parents[2] / "README.md"


def _example() -> str:
    section = README.read_text().split("## As a library", 1)[1]
    match = re.search(r"```python\n(.*?)```", section, re.S)
    assert match, "README: no python block under 'As a library'"
    return match.group(1)


def test_readme_library_example_runs_and_tracks_the_plant():
    ns: dict = {}
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(_example(), "README.md", "exec"), ns)
    cols, est, e = ns["cols"], ns["est"], ns["e"]
    after = cols["t"] >= 0.5
    assert np.sqrt(np.mean((est["F_hat_fl"] - cols["F_true_fl"])[after] ** 2)) < 10.0
    assert abs(e.v - cols["v_true"][-1]) < 0.3  # the tick-by-tick run ends on the truth
    assert "mass" in out.getvalue()  # the bad parameter's message was printed


def test_the_surface_is_declared():
    assert to.__version__ and set(to.__all__) <= set(dir(to))
    assert (Path(to.__file__).parent / "py.typed").is_file()


def test_one_type_one_interface_for_every_backend():
    backends = ["python"] + (["c"] if kernel.available() else [])
    ests = [to.make_estimator(backend=b) for b in backends]
    assert {type(e) for e in ests} == {to.Estimator}
    for est in ests:
        assert est.fixed == (est.backend == "c")  # the kernel's arithmetic is the integer one
        for _ in range(200):
            last = est.step(0.001, [66.0] * 4, [0.0] * 4, [0.0] * 4)
        assert isinstance(last, to.VehicleEstimate) and last.v == pytest.approx(19.8, abs=0.1)
        est.reset()  # back to waiting for a first wheel speed
        first = est.step(0.001, [None] * 4, [0.0] * 4, [0.0] * 4)
        assert not any(w.health & to.Health.VALID for w in first.wheels)
    with pytest.raises(ValueError, match="wheels"):
        ests[0].run(np.zeros(3), np.zeros((2, 3)), np.zeros((2, 3)))


def test_the_front_page_example_runs():
    # the README's first example (an indented block): a car rolling at 19.8 m/s, VALID
    lines = README.read_text().split("    import tireobs_can as to\n", 1)[1].split("\n\n")[0]
    code = "import tireobs_can as to\n" + "\n".join(x[4:] for x in lines.splitlines())
    ns: dict = {}
    with contextlib.redirect_stdout(io.StringIO()):
        exec(compile(code, "README.md", "exec"), ns)
    assert ns["e"].v == pytest.approx(19.8, abs=0.05) and ns["e"].wheels[0].health & to.Health.VALID


def test_without_the_kernel_the_reference_runs_and_says_so(monkeypatch):
    # an install whose C did not build (or was built from other sources): the float
    # reference runs, with a warning that says why; asking for the integer arithmetic fails
    monkeypatch.setattr(kernel, "_LIB", None)
    monkeypatch.setattr(kernel, "WHY_NOT", "not built (no C compiler at install?)")
    with pytest.warns(RuntimeWarning, match="no C compiler"):
        est = to.make_estimator()
    assert est.backend == "python" and not est.fixed and "slow" in est.description
    with pytest.raises(to.ConfigError, match="compiled kernel is unavailable"):
        to.make_estimator(fixed=True)
