"""The compiled accelerometer aid (aid.c) against its reference (core/acceleration.py): the
same bits on shipped scenarios at the bus's rates, on generated family members and on random
ticks that visit every branch (lost readings, stale gaps, NaN wheel speeds, zero steps)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from firmware_sim.family import batches, family
from firmware_sim.scenario import load_scenario
from firmware_sim.simulate import run, run_batch
from tireobs_can.core import kernel
from tireobs_can.core.acceleration import AccelerationAid, AccelParams, accel_params
from tireobs_can.core.estimator import make_aid
from tireobs_can.core.params import ObserverParams
from tireobs_can.core.types import Health, VehicleEstimate, WheelEstimate
from tireobs_can.offline.estimation import StreamEstimator
from tireobs_can.tools.bench.families import observer_params
from tireobs_can.tools.bench.rates import as_on_the_bus

pytestmark = pytest.mark.skipif(not kernel.available(), reason=kernel.WHY_NOT)


def _both(bus: dict[str, np.ndarray], params: ObserverParams | None = None
          ) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """The estimates with the compiled aid and with the reference, the kernel's observers."""
    compiled = StreamEstimator(params, backend="c")
    assert isinstance(compiled._aid, kernel.CompiledAid)
    reference = StreamEstimator(params, backend="c")
    reference._aid = AccelerationAid(accel_params(params or ObserverParams()))
    return compiled.feed(bus), reference.feed(bus)


def _assert_same(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> None:
    assert a.keys() == b.keys()
    for k in a:
        x, y = np.asarray(a[k], dtype=np.float64), np.asarray(b[k], dtype=np.float64)
        assert np.array_equal(x.view(np.int64), y.view(np.int64)), \
            f"{k}: {np.count_nonzero(x != y)} rows differ"


@pytest.mark.parametrize("name", ["wet_lock", "abs_cycling", "wet_abs", "mu_jump"])
@pytest.mark.parametrize("period", [1, 10, 20])
def test_the_compiled_aid_is_the_reference_on_the_scenarios(name, period):
    cols = run(load_scenario(name))
    bus = as_on_the_bus(cols, period * 1e-3) if period > 1 else cols
    with_c, with_py = _both(bus)
    _assert_same(with_c, with_py)
    # the aid did act here: some estimate lost VALID or was dead-reckoned by it
    plain = StreamEstimator(backend="c").feed({k: v for k, v in bus.items() if k != "accel"})
    changed = sum(np.count_nonzero(with_c[f"health_{w}"] != plain[f"health_{w}"])
                  for w in ("fl", "fr", "rl", "rr"))
    assert changed > 0 or np.any(with_c["v_hat"] != plain["v_hat"])


def test_the_compiled_aid_is_the_reference_on_family_members():
    for batch in batches(family(5, 24)):
        for m, cols in zip(batch, run_batch([m.scenario for m in batch])):
            bus = as_on_the_bus(cols, m.period, m.jitter, m.scenario.seed, m.together)
            with_c, with_py = _both(bus, observer_params(m))
            _assert_same(with_c, with_py)


def _bits(est: VehicleEstimate) -> list[int]:
    """Every number of an estimate as its bits (NaN equal to NaN)."""
    xs = [est.v, est.v_valid, est.wheels_used]
    for e in est.wheels:
        xs += [e.omega, e.v, e.force, e.slip, e.theta1, e.theta2, int(e.health)]
    return np.array(xs, dtype=np.float64).view(np.int64).tolist()


REGIMES = ("cruise", "abs", "lock", "silent", "random")


def _tick(rng: np.random.Generator, regime: str, v: float
          ) -> tuple[float, float, list[float], list[float] | None, VehicleEstimate]:
    """One tick of a regime: (dt, reading, wheel speeds, torques, estimate). cruise: every
    wheel rolls free and agrees (the offset is learnt); abs: slips and forces large, VALID
    on and off; lock: no valid speed (dead reckoning); silent: no reading (stale); random:
    anything, lost samples and odd steps too."""
    noisy = regime == "random"
    dt = float(rng.choice([0.001, 0.01, 0.0, 0.3])) if noisy else 0.001
    a = math.nan if regime == "silent" or (noisy and rng.random() < 0.3) else \
        float(rng.normal(0.1, 0.02 if regime == "cruise" else 2.0))
    spread = 0.02 if regime == "cruise" else 0.5
    ws = [float(x) for x in v / 0.3 + rng.normal(0.0, spread, 4)]
    if noisy and rng.random() < 0.05:
        ws[int(rng.integers(4))] = math.nan
    torque = None if noisy and rng.random() < 0.2 else [
        float(x) if not noisy or rng.random() < 0.9 else math.nan
        for x in rng.normal(0.0, 2.0 if regime == "cruise" else 300.0, 4)]
    slip = 0.005 if regime == "cruise" else 0.15
    bits = {"cruise": (int(Health.VALID),), "abs": (0, int(Health.VALID)),
            "lock": (int(Health.LOCKED | Health.DEAD_RECKONED),), "silent": (1, 64),
            "random": (0, 1, 64, 132)}[regime]
    wheels = tuple(WheelEstimate(w, v + rng.normal(0.0, 0.01 if regime == "cruise" else 0.3),
                                 float(rng.normal(0.0, 2000.0)), float(rng.normal(0.0, slip)),
                                 0.0, 0.0, Health(int(rng.choice(bits)))) for w in ws)
    valid = regime == "cruise" or (regime != "lock" and bool(rng.random() < 0.8))
    return dt, a, ws, torque, VehicleEstimate(v, valid, 4, wheels)


@pytest.mark.parametrize("seed", range(6))
def test_the_compiled_aid_steps_as_the_reference_on_random_ticks(seed):
    """Regimes of random ticks: every output and the state the next tick sees are the same
    bits, and each of the aid's branches ran."""
    rng = np.random.default_rng(seed)
    params = AccelParams(learn_window=0.3)  # (the filter's branch within the run)
    py, c = AccelerationAid(params), make_aid(params, "c")
    assert isinstance(c, kernel.CompiledAid)
    v, seen = 15.0, {"learnt": 0.0, "dead_reckoned": 0.0, "slipped": 0, "unbalanced": 0}
    for k in range(8000):
        regime = REGIMES[(k // 400 + seed) % len(REGIMES)] if k >= 800 else "cruise"
        v = max(v + rng.normal(0.0, 0.002), 0.0)
        dt, a, ws, torque, est = _tick(rng, regime, v)
        py.reading(a)
        c.reading(a)
        want, got = py.step(dt, est, ws, torque), c.step(dt, est, ws, torque)
        assert _bits(got) == _bits(want), f"tick {k} ({regime})"
        seen["learnt"] = max(seen["learnt"], py.learnt)
        seen["dead_reckoned"] = max(seen["dead_reckoned"], py.dead_reckoned)
        seen["unbalanced"] += not py.balance_ok
        seen["slipped"] += py.since_free > 0.0 and math.isfinite(py.since_free)
        s = c.state
        for name in ("v", "offset", "learnt", "offset_sigma", "v_free", "since_free",
                     "lp_force", "lp_ma", "a_lp", "dead_reckoned"):
            x, y = getattr(s, name), getattr(py, name)
            assert x == y or (math.isnan(x) and math.isnan(y)), f"tick {k}: {name}"
    assert seen["learnt"] >= params.learn_window and seen["dead_reckoned"] > 0.0
    assert seen["unbalanced"] > 0 and seen["slipped"] > 0
