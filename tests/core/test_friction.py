"""The road's grip (core/friction.py, its twin friction.c): the same bits, honest states, the
plant's peak inside the interval."""

from __future__ import annotations

import math

import numpy as np
import pytest

from firmware_sim.scenario import load_scenario, shipped_scenarios
from firmware_sim.simulate import run
from tireobs_can.core import kernel
from tireobs_can.core.friction import FrictionEstimator, FrictionParams, MuState, Surface
from tireobs_can.core.tire import SURFACES
from tireobs_can.core.types import Health
from tireobs_can.core.vehicle import WHEELS
from tireobs_can.offline.estimation import estimate_columns
from tireobs_can.tools.bench.grip import grip_score
from tireobs_can.tools.bench.rates import as_on_the_bus

needs_kernel = pytest.mark.skipif(not kernel.available(), reason="compiled kernel not built")
SCENARIOS = {p.stem: p for p in shipped_scenarios()}


def _replay(name: str, period_ms: float) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray],
                                                 dict[str, np.ndarray]]:
    sc = load_scenario(SCENARIOS[name])
    cols = run(sc)
    bus = as_on_the_bus(cols, period_ms * 1e-3, 0.2)
    return cols, bus, estimate_columns(bus, None, sc.brake_gain)


def _inputs(bus: dict[str, np.ndarray], est: dict[str, np.ndarray]) -> tuple[np.ndarray, ...]:
    return (est["t"], np.array([est[f"F_hat_{w}"] for w in WHEELS]),
            np.array([bus[f"omega_{w}"] for w in WHEELS]),
            np.array([est[f"health_{w}"] for w in WHEELS]), est["v_hat"])


@needs_kernel
@pytest.mark.parametrize("name", ["abs_cycling", "traction_low_speed", "wet_abs"])
def test_the_compiled_grip_is_the_reference_on_the_scenarios(name: str) -> None:
    cols, bus, est = _replay(name, 10)
    args = _inputs(bus, est)
    ref = FrictionEstimator().run_columns(*args, cols["accel"])
    c = kernel.CompiledFriction().run_columns(*args, cols["accel"])
    for k in ref:
        assert np.array_equal(ref[k], c[k], equal_nan=True), k
    assert np.any(ref["mu_state"] != MuState.UNKNOWN)  # (a run where the fit has worked)


@needs_kernel
@pytest.mark.parametrize("seed", range(4))
def test_the_compiled_grip_steps_as_the_reference_on_random_ticks(seed: int) -> None:
    rng = np.random.default_rng(seed)
    wheels = 1 if seed == 3 else 4
    p = FrictionParams(cog_height=0.5 if seed % 2 else 0.0)
    ref, c = FrictionEstimator(p, wheels), kernel.CompiledFriction(p, wheels)
    bits = [int(b) for b in Health]
    slip, force = np.zeros(wheels), np.zeros(wheels)
    for k in range(3000):
        # slow sweeps along a dry-like curve with noise, the health mostly VALID, the wheel
        # speed measured on some ticks
        slip = np.clip(slip + rng.normal(0.0, 0.004, wheels), -0.3, 0.3)
        force = 4000.0 * np.tanh(12.0 * slip) + rng.normal(0.0, 80.0, wheels)
        omega = np.where(rng.random(wheels) < 0.3, 20.0 * (1.0 + slip) / 0.3, np.nan)
        health = [1 if rng.random() < 0.9 else int(rng.choice(bits)) for _ in range(wheels)]
        if k % 500 == 7:
            force[0] = math.nan
        v = float(rng.uniform(-1.0, 30.0)) if k % 97 == 0 else 20.0
        a = float(rng.normal(0.0, 3.0)) if k % 3 else math.nan
        dt = float(rng.choice([0.001, 0.001, 0.0, 0.01]))
        g1 = ref.step(dt, force.tolist(), omega.tolist(), health, v, a)
        g2 = c.step(dt, force.tolist(), omega.tolist(), health, v, a)
        for name in ("mu_used", "mu_max", "mu_lo", "mu_hi", "state"):
            assert np.array_equal(np.array(getattr(g1, name)), np.array(getattr(g2, name)),
                                  equal_nan=True), (k, name)
        assert g1.surface == g2.surface and g1.car_surface == g2.car_surface


def _omega(slip: float, v: float = 20.0) -> float:
    """The wheel speed of a braking slip at speed ``v`` (r = 0.3 m)."""
    return v * (1.0 + slip) / 0.3


def _ticks(n: int, force: float, slip: float, health: int, v: float = 20.0
           ) -> FrictionEstimator:
    est = FrictionEstimator(wheels=1)
    for _ in range(n):
        g = est.step(0.001, [force], [_omega(slip, v)], [health], v)
    assert g.state[0] == est.state[0]
    return est


def test_no_excitation_no_standstill_no_lock_is_ever_known() -> None:
    # free rolling: every curve fits a zero force
    assert _ticks(3000, 0.0, 0.0, int(Health.VALID)).state[0] == MuState.UNKNOWN
    # a brake at 0.5 mu, then the wheel locks (no peak seen) or the car stops or goes stale
    for health, v in ((Health.LOCKED, 20.0), (Health.STANDSTILL, 0.1), (Health.STALE, 20.0),
                      (Health.VALID, 2.0)):
        est = FrictionEstimator(wheels=1)
        for k in range(2000):
            s = -0.04 * min(1.0, k / 500)
            f = 4000.0 * float(np.interp(-s, [0.0, 0.03, 0.04], [0.0, 0.514, 0.63]))
            g = est.step(0.001, [-f], [_omega(s)], [int(Health.VALID)], 20.0)
        assert g.state[0] == MuState.ESTIMATED  # (known until then)
        for _ in range(5):
            g = est.step(0.001, [-2000.0], [0.0], [int(health)], v)
            assert g.state[0] == MuState.UNKNOWN and math.isnan(g.mu_max[0]), health


@pytest.mark.parametrize(("name", "period"), [("abs_cycling", 1), ("abs_cycling", 10),
                                              ("abs_cycling", 20), ("wet_abs", 10),
                                              ("traction_low_speed", 10), ("paper_braking", 20),
                                              ("noisy_dropouts", 10)])
def test_the_peak_is_inside_where_known_and_measured_through_an_abs(name: str,
                                                                    period: int) -> None:
    cols, _, est = _replay(name, period)
    g = grip_score(est, cols, 4000.0)
    if not math.isnan(g.inside):
        assert g.inside >= 0.95
    if not math.isnan(g.measured_err):
        assert g.measured_err <= 0.05
    if g.classified:
        assert g.misclassified <= 0.05
    if name in ("abs_cycling", "wet_abs") and period >= 10:
        # an ABS takes the tire through its peak every cycle: measured, and classified
        assert g.measured > 0.1 and g.classified > 0.3 * g.samples
    if name == "traction_low_speed":  # the free rear wheels measure the speed: the spinning
        assert g.estimated > 0.03  # front wheels' slips are known, and so is their road
    if name == "paper_braking":  # every wheel brakes, none measures the speed: a mild stop's
        assert g.unknown == 1.0  # slips carry the observers' model error, no road is told
    # the columns say the same: never known at standstill or with a stale wheel
    for w in WHEELS:
        h = est[f"health_{w}"].astype(int)
        blind = (h & int(Health.STANDSTILL | Health.STALE | Health.RESET)) != 0
        assert np.all(est[f"mu_state_{w}"][blind] == MuState.UNKNOWN)
        known = est[f"mu_state_{w}"] != MuState.UNKNOWN
        assert np.all(np.isfinite(est[f"mu_max_{w}"][known]))
        assert np.all(est[f"mu_max_lo_{w}"][known] <= est[f"mu_max_{w}"][known])
        assert np.all(est[f"mu_max_{w}"][known] <= est[f"mu_max_hi_{w}"][known])
    assert set(np.unique(est["surface"])) <= {int(s) for s in Surface}


def test_one_wheel_columns_are_unsuffixed() -> None:
    t = np.arange(0.0, 1.0, 0.001)
    cols = {"t": t, "omega": np.full(len(t), 60.0), "torque": np.zeros(len(t))}
    out = estimate_columns(cols)
    for name in ("mu_used", "mu_max", "mu_max_lo", "mu_max_hi", "mu_state", "surface"):
        assert out[name].shape == t.shape, name
    assert np.all(out["mu_state"] == MuState.UNKNOWN)  # free rolling: nothing known


def test_a_road_jump_is_scored_from_its_excitation_and_a_ramp_by_its_interval():
    """grip_score on made-up columns: every wheel's road jumps from 0.3 to 1.0 at 1.0 s, the
    wheel excited from 1.2 s; the estimate holds the old road's interval until 1.3 s, is
    UNKNOWN until 1.5 s, then holds the new road's. The jump is corrected 0.3 s after its
    excitation and the old road was known and wrong for 0.3 s. The same change as a ramp
    over 1 s is no jump: its samples count in the interval's share alone."""
    t = np.round(np.arange(0.0, 2.0005, 0.001), 6)
    state = np.where(t < 1.3, MuState.ESTIMATED, np.where(t < 1.5, MuState.UNKNOWN,
                                                         MuState.ESTIMATED)).astype(float)
    lo = np.where(state == MuState.UNKNOWN, np.nan, np.where(t < 1.3, 0.2, 0.8))
    hi = np.where(state == MuState.UNKNOWN, np.nan, np.where(t < 1.3, 0.4, 1.1))
    est: dict[str, np.ndarray] = {"t": t}
    for w in WHEELS:
        est.update({f"mu_state_{w}": state, f"mu_max_{w}": 0.5 * (lo + hi),
                    f"mu_max_lo_{w}": lo, f"mu_max_hi_{w}": hi,
                    f"surface_{w}": np.zeros_like(t)})
    for peak, jumps in ((np.where(t < 1.0, 0.3, 1.0), 4),
                        (np.clip(0.3 + 0.7 * (t - 1.0), 0.3, 1.0), 0)):
        truth = {"t": t}
        for w in WHEELS:
            truth[f"mu_true_{w}"] = peak
            truth[f"F_true_{w}"] = np.where(t >= 1.2, -1000.0, 0.0)
        g = grip_score(est, truth, 4000.0)
        assert g.jumps == jumps
        assert g.jump_delays == pytest.approx((0.3,) * jumps)
        assert g.jump_wrong == pytest.approx((0.3,) * jumps)
    assert 0.0 < g.inside < 1.0  # the ramp's truth leaves the interval along the way


def _cycled_then_eased(p: FrictionParams) -> list[tuple[float, int, float]]:
    """A wet road's ABS-like slip through its peak at 3 Hz for 2 s, then a mild 2 % for 1 s:
    (t, state, mu_max) a tick."""
    wet = SURFACES["wet"]
    est = FrictionEstimator(p, wheels=1)
    out = []
    for k in range(3000):
        s = -0.088 * (1.0 + 0.6 * math.sin(2.0 * math.pi * 3.0 * k / 1000)) if k < 2000 else -0.02
        g = est.step(0.001, [4000.0 * float(wet.mu(s))], [_omega(s)], [int(Health.VALID)], 20.0)
        out.append(((k + 1) / 1000, int(g.state[0]), float(g.mu_max[0])))
    return out


def test_a_measured_peak_lapses_once_the_wheel_no_longer_reaches_it() -> None:
    # with the friction reached held (no decay), only measured_time ends MEASURED once the
    # brake eases: the peak seen holds that long, then the estimate is the fit's (the road
    # may have changed since)
    p = FrictionParams(normal_load=4000.0, hold_decay=0.0)
    run = _cycled_then_eased(p)
    cycling = [st for t, st, _ in run if 0.5 <= t < 2.0]
    assert cycling.count(MuState.MEASURED) > 0.3 * len(cycling)
    late = [(st, mu) for t, st, mu in run if t > 2.0 + p.measured_time + 2 * p.judge_every]
    assert all(st == MuState.ESTIMATED for st, _ in late)
    assert abs(late[-1][1] - SURFACES["wet"].D) <= 0.1  # the same road, from the fit
    held = _cycled_then_eased(FrictionParams(normal_load=4000.0, hold_decay=0.0,
                                             measured_time=math.inf))
    assert held[-1][1] == MuState.MEASURED  # (without it, held as long as the fit lasts)
