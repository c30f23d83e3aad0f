"""Production input rates: the observer designs itself for the measured wheel-speed interval and
VALID stays honest at every rate (docs/observer.md, D14 and D15; bench/input_rates.py).

The inputs are the bench's bus model (tireobs_can.tools.bench.rates): every input at the period,
+-20 % timing jitter, the DBC's quantisation; default configuration throughout.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from fixed_oracle import FixedPointObserver

from firmware_sim.scenario import shipped_scenarios
from tireobs_can.config import parse_config
from tireobs_can.core.observer import SlidingModeObserver
from tireobs_can.core.params import DESIGNS, ObserverParams, design_poles
from tireobs_can.core.types import NOT_VALID, Health
from tireobs_can.offline.estimation import estimate_columns
from tireobs_can.tools.bench.rates import (
    FORCE_BOUND,
    SPEED_BOUND,
    as_on_the_bus,
    at_ticks,
    missed_ticks,
)

SCENARIOS = [p.stem for p in shipped_scenarios()]
# no lock, no spin, never past the peak (abs_cycling cycles through it: its own tests)
TRACKED = ("paper_braking", "noisy_dropouts", "traction_dry")
WHEELS = ("fl", "fr", "rl", "rr")
P = ObserverParams()


def _false_valid_episodes(est, cols, t) -> list[float]:
    """Durations (s) of the runs of samples flagged VALID while off by more than the bound."""
    out = []
    dv = np.abs(est["v_hat"] - cols["v_true"])
    for w in WHEELS:
        bad = (est[f"health_{w}"] & Health.VALID != 0) & (t >= 0.5) & (
            (np.abs(est[f"F_hat_{w}"] - cols[f"F_true_{w}"]) > FORCE_BOUND * P.normal_load)
            | (dv > SPEED_BOUND))
        idx = np.flatnonzero(bad)
        for run in np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1) if idx.size else []:
            out.append(float(t[run[-1]] - t[run[0]]) + 1e-3)
    return out


@pytest.mark.parametrize("period", [1, 5, 10, 20, 35, 50])
@pytest.mark.parametrize("name", SCENARIOS)
def test_every_scenario_at_every_interval_is_bounded_and_honest(scenario_run, name, period):
    cols = scenario_run(name)
    t = cols["t"]
    est = estimate_columns(as_on_the_bus(cols, period * 1e-3))
    for w in WHEELS:
        f, h = est[f"F_hat_{w}"], est[f"health_{w}"]
        assert np.all(np.isfinite(f)) and np.max(np.abs(f)) <= P.mu_max * P.normal_load
        assert not np.any((h & Health.VALID != 0) & (h & NOT_VALID != 0))
    assert np.all((est["v_hat"] >= 0.0) & (est["v_hat"] <= 150.0))
    # A sudden change (the road, a lock) is seen at the first samples after it: a false-VALID
    # episode lasts at most one (jittered) interval and 10 ms. An oscillation or a drift that
    # the monitor missed would last far longer (before D14/D15: 87 % of the run at 50 ms).
    longest = max(_false_valid_episodes(est, cols, t), default=0.0)
    assert longest <= 1.2 * period * 1e-3 + 0.010, f"{name} at {period} ms: {longest:.3f} s"
    if name in TRACKED and period in (1, 10, 20):
        # no sustained oscillation: VALID after the start, but below 1.5 m/s at the stop's end
        late = t >= 0.5
        moving = late & (cols["v_true"] > P.valid_speed + 0.5)
        for w in WHEELS:
            # (noisy_dropouts at 1 ms 96.4 %: a window the wheel speed's noise fails holds
            # until the next passes, 20 ms, D20; the inertia's uncertainty narrows them, D15;
            # at 10 ms 94.5 %: its 0.2 rad/s of noise is 120 N on a 10 ms interval's mean
            # force, which D28 holds to 200 N)
            least = 0.93 if (name, period) == ("noisy_dropouts", 10) else 0.96
            assert np.mean(est[f"health_{w}"][moving] & Health.VALID != 0) >= least, (name, w)


@pytest.mark.parametrize("name", ["paper_braking", "abs_cycling", "traction_dry"])
def test_accuracy_at_10_and_20_ms_meets_the_targets(scenario_run, name):
    """docs/accuracy.md, Input rates: F RMSE at 10 and 20 ms within the targets (paper 8 / 15 N,
    measured 7.5 / 14.9 N since D22; traction 20 / 30 N), but where this design falls short and
    the bound is the measured figure and a tenth (abs_cycling, an ABS cycling through the peak
    at 4 Hz, 120 / 117 N above 3 m/s, where the ABS works: below, it locks the wheels to the
    stop)."""
    cols = scenario_run(name)
    after = (cols["t"] >= 0.5) & ((cols["v_true"] > 3.0) if name == "abs_cycling" else True)
    target = {"paper_braking": (8.0, 15.0), "abs_cycling": (130.0, 130.0),
              "traction_dry": (20.0, 30.0)}[name]
    for period, bound in zip((10, 20), target):
        est = estimate_columns(as_on_the_bus(cols, period * 1e-3))
        err = np.stack([est[f"F_hat_{w}"] - cols[f"F_true_{w}"] for w in WHEELS])[:, after]
        assert math.sqrt(float(np.mean(err**2))) <= bound, (name, period)
        assert math.sqrt(float(np.mean((est["v_hat"] - cols["v_true"])[after] ** 2))) <= 0.2


@pytest.mark.parametrize("name", TRACKED)
def test_a_daemon_missing_a_third_of_its_deadlines_stays_honest(scenario_run, name):
    """docs/accuracy.md, tick misses: on a 1 ms bus a third of the ticks come 1-9 ms late, each
    with the latest frames. A false-VALID episode lasts at most the longest interval and 10 ms,
    as at every bus rate, and the force above 3 m/s stays within 4 times its figure without
    misses (measured 1.4-3 times; the stop's end below is flagged, as without misses)."""
    cols = scenario_run(name)
    bus = as_on_the_bus(cols, 1e-3)
    ticks = missed_ticks(len(cols["t"]), 1 / 3, 10, np.random.default_rng(3))
    truth = at_ticks(cols, ticks)
    est = estimate_columns(at_ticks(bus, ticks))
    longest = max(_false_valid_episodes(est, truth, truth["t"]), default=0.0)
    assert longest <= 0.010 + 0.010, longest

    def f_rmse(e, c) -> float:
        moving = (c["t"] >= 0.5) & (c["v_true"] > 3.0)
        err = np.stack([e[f"F_hat_{w}"] - c[f"F_true_{w}"] for w in WHEELS])[:, moving]
        return math.sqrt(float(np.mean(err**2)))

    nominal = f_rmse(estimate_columns(bus), cols)
    assert f_rmse(est, truth) <= 4.0 * nominal, (f_rmse(est, truth), nominal)


def _feed(obs, period: float, n: int, omega: float = 80.0, torque: float = 0.0,
          drop_every: int = 0, jitter: float = 0.0, seed: int = 0, decel: float = 0.0):
    """``n`` samples of a steady wheel every ``period`` s (1 kHz ticks in between), slowing by
    ``decel`` rad/s^2 (a braked wheel of a car that slows as its force says)."""
    rng = np.random.default_rng(seed)
    e = None
    elapsed = 0.0
    for k in range(n):
        gap = period * (1.0 + jitter * rng.uniform(-1.0, 1.0))
        ticks = max(1, round(gap / 1e-3))
        for _ in range(ticks - 1):
            e = obs.step(1e-3, None, torque)
        elapsed += ticks * 1e-3
        lost = drop_every and k % drop_every == drop_every - 1
        e = obs.step(1e-3, None if lost else omega - decel * elapsed, torque)
    return e


# the quarter car braked by -200 N m slows its wheel by this (J w' = T - r F, F = m r w')
DECEL_200 = 200.0 / (P.inertia + P.mass * P.radius**2)


@pytest.mark.parametrize("kind", [SlidingModeObserver, FixedPointObserver])
def test_the_interval_is_learned_through_jitter_drops_and_a_change_of_rate(kind):
    obs = kind(P)
    _feed(obs, 0.010, 60, jitter=0.3, seed=1)
    assert obs.design + 1 in range(10, 14)  # 10 ms, +-30 % jitter: the median and the mean
    _feed(obs, 0.010, 60, drop_every=7)  # one frame in seven lost
    assert obs.design + 1 in range(10, 13)
    _feed(obs, 0.025, 20)  # the bus slows down: followed within a few frames
    assert obs.design + 1 == 25
    e = _feed(obs, 0.002, 40)  # and speeds up again
    assert obs.design + 1 == 2 and e is not None and e.health & Health.VALID


@pytest.mark.parametrize("kind", [SlidingModeObserver, FixedPointObserver])
def test_frames_far_slower_than_any_design_are_never_valid(kind):
    obs = kind(P)
    e = _feed(obs, 0.010, 50)
    assert e.health & Health.VALID
    for period in (0.1, 0.3, 0.45):  # slower than DESIGNS steps; the last below max_gap
        e = _feed(obs, period, 8)
        assert DESIGNS * P.max_step < period
        assert not e.health & Health.VALID and e.health & Health.UNCONVERGED
        assert math.isfinite(e.force) and math.isfinite(e.v)
    e = _feed(obs, 0.010, 50)  # and it recovers when the frames come at a rate again
    assert e.health & Health.VALID


@pytest.mark.parametrize("kind", [SlidingModeObserver, FixedPointObserver])
def test_bursts_and_timestamps_that_go_backwards_are_survived(kind):
    obs = kind(P)
    _feed(obs, 0.010, 30)
    for _ in range(20):  # a burst: twenty frames in one tick
        e = obs.step(0.0, 80.0, 0.0)
    for dt in (-0.005, -1.0, float("nan"), float("inf"), 0.0):  # backwards, absurd
        e = obs.step(dt, 80.0, 0.0)
        assert math.isfinite(e.force) and math.isfinite(e.v) and math.isfinite(e.slip)
    e = _feed(obs, 0.010, 40)
    assert e.health & Health.VALID and abs(e.force) < 200.0  # a steady wheel: no force


def test_each_health_state_is_entered_and_left_as_documented(scenario_run):
    """docs/can.md, Health bits: the entry and exit of UNCONVERGED, DEAD_RECKONED, LOCKED,
    STANDSTILL and STALE on shipped runs at 10 ms."""
    cols = scenario_run("wet_lock")
    t = cols["t"]
    bus = as_on_the_bus(cols, 10e-3)
    h = estimate_columns(bus)["health_fl"]

    def spans(bit: Health) -> list[tuple[float, float]]:
        idx = np.flatnonzero(h & bit)
        return [(float(t[r[0]]), float(t[r[-1]]))
                for r in np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1)] if idx.size else []

    # UNCONVERGED from the start until the first consistency window passes (>= 20 ms)
    first = spans(Health.UNCONVERGED)[0]
    assert first[0] == 0.0 and 0.015 <= first[1] <= 0.1
    # LOCKED while the wheel stands and the car moves, with the speed DEAD_RECKONED and the
    # force UNCONVERGED, which outlasts the release until the force has proved itself again;
    # then VALID to the end
    locked = spans(Health.LOCKED)
    assert locked and all(any(a <= s and e <= b for a, b in spans(Health.DEAD_RECKONED))
                          for s, e in locked)
    release = locked[-1][1]
    assert any(a <= release < b for a, b in spans(Health.UNCONVERGED))
    assert np.all(h[t > release + 0.5] & Health.VALID)
    # STALE when the wheel speeds stop (an outage of 0.2 s), left at the next frame
    cut = {**bus, "omega_fl": bus["omega_fl"].copy()}
    gap = (t > 2.6) & (t < 2.8)
    cut["omega_fl"][gap] = np.nan
    hs = estimate_columns(cut)["health_fl"]
    stale = np.flatnonzero(hs & Health.STALE)
    assert stale.size and t[stale[0]] > 2.6 + 0.03 - 1e-9 and t[stale[-1]] < 2.81
    # STANDSTILL below valid_speed at the end of a stop
    paper = scenario_run("abs_cycling")
    hp = estimate_columns(as_on_the_bus(paper, 10e-3))["health_fl"]
    slow = paper["v_true"] < P.valid_speed - 0.3
    assert np.all(hp[slow] & Health.STANDSTILL) and not np.any(hp[slow] & Health.VALID)


def test_hand_set_poles_are_used_at_every_interval():
    cfg = parse_config({"observer": {"p1": 200, "p2": 120}})
    for interval in (0.001, 0.01, 0.05):
        assert design_poles(cfg.observer, interval) == (200.0, 120.0)
    default = ObserverParams()
    assert design_poles(default, 0.001) == (500.0, 300.0)  # 1 kHz: the paper's poles
    p1, p2 = design_poles(default, 0.01)
    assert p1 + p2 == pytest.approx(default.pole_floor)  # 10 ms: scaled to the floor


def _looped(cols: dict[str, np.ndarray], times: int) -> dict[str, np.ndarray]:
    """The run ``times`` over, end to start, as the plant's --loop sends it: from standstill
    straight back to the start's speed (a restarted sensor or plant, D18). Without the
    accelerometer: no car jumps from standstill to speed (the aid would rightly hold the
    forces' VALID while its speed and the wheels' disagree)."""
    out = {k: np.concatenate([v] * times) for k, v in cols.items() if k != "accel"}
    out["t"] = np.arange(len(out["t"])) * (cols["t"][1] - cols["t"][0])
    return out


@pytest.mark.parametrize("period", [10, 20, 50])
def test_a_restart_from_standstill_to_speed_is_a_jump_and_the_speed_stays_right(
        scenario_run, period):
    """The looped ABS stop: at each restart the wheel speeds go from 0 to 100 rad/s between two
    samples. Before D18 the fused speed came out 1-3 m/s high and VALID for the whole stop
    after (23 % of the samples false-valid at 10 ms; 1.6-3 m/s on the systemd VM's bus)."""
    one = scenario_run("abs_cycling")
    cols = _looped(one, 3)
    t = cols["t"]
    est = estimate_columns(as_on_the_bus(cols, period * 1e-3))
    restarts = [float(one["t"][-1] + one["t"][1]) * k for k in (1, 2)]
    for r in restarts:  # every wheel re-initialised at the jump, not VALID across it
        near = (t >= r) & (t < r + 2 * period * 1e-3 + 0.002)
        for w in WHEELS:
            assert np.any(est[f"health_{w}"][near] & Health.RESET), (w, r)
    valid = np.all([est[f"health_{w}"] & Health.VALID != 0 for w in WHEELS], axis=0)
    dv = np.abs(est["v_hat"] - cols["v_true"])
    assert np.max(dv[valid & (t > 0.5)]) < SPEED_BOUND / 2, np.max(dv[valid])
    episodes = _false_valid_episodes(est, cols, t)
    assert max(episodes, default=0.0) <= 1.2 * period * 1e-3 + 0.010, episodes
    # (only the brake ramps' first intervals, seen at the next sample: at 20 ms 0.18 % of the
    # wheel samples, at 50 ms 0.70 %; D19, D20)
    assert sum(episodes) / (4 * t[-1]) < (2e-3 if period < 50 else 8e-3), sum(episodes)
    if period < 50:  # and VALID again once the stop's brakes are on (0.4 s in), as in the first:
        # over 1.5 s of its ABS cycles (at 20 ms, D28's samples near the peak fall on other
        # cycles' phases in each stop: 0.5-1.0 s gave 89 / 72 / 89 %, 0.5-2.0 s 70 / 63 / 68 %)
        first = valid[(t > 0.5) & (t < 2.0)].mean()
        for r in restarts:
            assert valid[(t > r + 0.5) & (t < r + 2.0)].mean() >= 0.85 * first, r


@pytest.mark.parametrize("kind", [SlidingModeObserver, FixedPointObserver])
def test_a_one_sample_spike_resets_that_wheel_only_and_its_speed_is_kept(kind):
    obs = kind(P)
    e = _feed(obs, 0.010, 50)
    v0 = e.v
    e = _feed(obs, 0.010, 1, omega=160.0)  # 80 rad/s more in 10 ms: no torque, no road does it
    assert e.health & Health.RESET and not e.health & Health.VALID
    e = _feed(obs, 0.010, 1)  # and back: a jump again
    assert e.health & Health.RESET
    e = _feed(obs, 0.010, 40)
    assert e.health & Health.VALID and abs(e.v - v0) < 0.1 and abs(e.force) < 200.0


@pytest.mark.parametrize("kind", [SlidingModeObserver, FixedPointObserver])
def test_a_speed_not_integrated_through_a_gap_is_dead_reckoned_until_free_rolling(kind):
    """One step longer than max_gap while braking: the car moved on unobserved, so its speed is
    not known (DEAD_RECKONED, not VALID, not trusted for the fusion) until the wheel rolls
    freely again (or the car's trusted speed is handed to it: align_speed)."""
    obs = kind(P)
    e = _feed(obs, 0.010, 100, torque=-200.0, decel=DECEL_200)  # braking
    assert e.health & Health.VALID and obs.speed_trusted
    obs.step(0.8, 76.0, -200.0)  # the daemon stalled for 0.8 s
    e = _feed(obs, 0.010, 100, omega=76.0, torque=-200.0)
    assert e.health & Health.DEAD_RECKONED and not e.health & Health.VALID
    assert not obs.speed_trusted
    e = _feed(obs, 0.010, 100, omega=76.0, torque=0.0)  # brakes off: free rolling
    assert e.health & Health.VALID and abs(e.v - P.radius * 76.0) < 0.1
    obs.step(0.8, 76.0, -200.0)
    _feed(obs, 0.010, 10, omega=76.0, torque=-200.0)
    assert not obs.speed_trusted
    obs.align_speed(22.9)  # the fused speed of the wheels that kept theirs
    e = _feed(obs, 0.010, 100, omega=76.0, torque=-200.0, decel=DECEL_200)
    assert obs.speed_trusted and e.health & Health.VALID
