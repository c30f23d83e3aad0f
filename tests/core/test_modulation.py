"""A brake torque that modulates (tireobs_can.tools.bench.square, bench/torque_square.py): the
torque a sample brings ramps the interval it ends (D22), and VALID sits on the right samples
(D20); generated members whose speed no wheel measures (D24), and whose estimate swings past
the tolerance within a window (D35; docs/observer.md)."""

from __future__ import annotations

import numpy as np
import pytest

from firmware_sim.family import member
from firmware_sim.simulate import run
from tireobs_can.core.params import ObserverParams
from tireobs_can.core.types import Health
from tireobs_can.offline.estimation import estimate_columns
from tireobs_can.tools.bench.families import WRONG_CLASSES, score_member, wrong_by_class
from tireobs_can.tools.bench.square import sampled, score_square, square_run


@pytest.fixture(scope="module")
def square() -> dict[str, np.ndarray]:
    return square_run()


@pytest.mark.parametrize(("period", "jitter", "bound"),
                         [(0.010, 0.0, 60.0), (0.012, 0.2, 90.0), (0.020, 0.0, 120.0)])
def test_the_step_sample_is_not_one_interval_late(square, period, jitter, bound):
    """F RMSE over every sample within the issue's targets (measured 49 / 61 / 103 N; 92 / 151
    / 363 N when the step reached the estimate an interval late), over the VALID ones within
    40 N (13 / 16 / 31 N), nothing VALID and wrong, and most of the samples VALID (81 / 79 /
    80 %)."""
    s = score_square(square, period, jitter)
    assert s.f_rmse <= bound and s.f_rmse_valid <= 40.0
    assert s.false_valid == 0.0 and s.valid >= 0.75


@pytest.mark.parametrize("model", [1.25, 0.75])
def test_mass_and_inertia_off_are_never_valid_and_wrong(square, model):
    assert score_square(square, 0.010, 0.0, model).false_valid <= 0.002


@pytest.mark.parametrize(("period", "bound"), [(0.010, 55.0), (0.020, 110.0), (0.050, 130.0)])
@pytest.mark.parametrize("backend", ["c", "python"])
def test_the_ramp_as_the_wheel_bears_it_out_beats_the_torque_interpolated(square, period, bound,
                                                                        backend):
    """D22 takes the ramp's effect to first order, as far as the sample's wheel speed bears it
    out, instead of integrating the interval again: at the samples its force from torque
    samples every ``period`` is closer to the truth than the one from the same torque
    interpolated at every 1 ms tick (measured 49 / 103 / 119 N against 52 / 117 / 162 N)."""
    t = square["t"]
    rows, omega, frames = sampled(square, period)
    held = np.full(len(t), np.nan)
    held[rows] = frames
    at = rows[t[rows] >= 0.5]
    rmse = []
    for torque in (held, np.interp(t, t[rows], frames)):
        est = estimate_columns({"t": t, "omega": omega, "torque": torque}, backend=backend)
        rmse.append(np.sqrt(np.mean((est["F_hat"][at] - square["F_true_fl"][at]) ** 2)))
    assert rmse[0] <= bound and rmse[0] <= rmse[1]


@pytest.mark.parametrize(("seed", "index"), [(1, 108), (2, 1), (2, 133), (2, 167)])
def test_gentle_torque_on_every_wheel_on_ice_is_no_free_rolling_anchor(seed, index):
    """D24: generated members (firmware_sim.family) that brake or drive every wheel gently on
    ice (12-133 N m). At 120 N ice slips 4 %, a metre a second at 25 m/s: the wheels counted
    as rolling free and anchored the speed that far off, VALID (3.2 / 61 / 79 / 64 % of the
    samples VALID and wrong). A free-rolling anchor now needs a torque small enough for the
    softest road: the speed is disputed instead of VALID and wrong."""
    m = member(seed, index)
    assert score_member(m, run(m.scenario)).false_valid == 0.0


def test_a_free_wheel_measures_the_car_speed():
    """D34: seed 1 member 224 drives three wheels up a ramp to 1.2 kN m on a dry road, the
    observer's mass 18 % low; the fourth wheel rolls free. Each wheel's speed moved with its
    own force over a quarter of the mass, and the driven three, trusted, carried the car's
    speed 1.3 m/s over the truth within 2 s while the free wheel measured it: 16.5 % of the
    samples VALID and wrong, the speed 0.71 m/s RMS off. The speed now moves with the car's
    force, and the free wheel's r w is the car's speed."""
    m = member(1, 224)
    s = score_member(m, run(m.scenario))
    assert s.false_valid == 0.0 and s.v_rmse < 0.1


def test_the_wrong_samples_are_sorted_once_each_by_where_they_fall():
    """``--why``'s classes: every sample VALID and wrong in exactly one, so they add up to the
    member's false-valid share; seed 1 member 121 (every wheel braking gently, dry then ice,
    the radius 3 % short at 26 m/s) is wrong in its speed (docs/accuracy.md#generated-families).
    """
    m = member(1, 121)
    cols = run(m.scenario)
    s = score_member(m, cols)
    counts = wrong_by_class(m, cols)
    assert set(counts) == set(WRONG_CLASSES)
    assert sum(counts.values()) == round(s.false_valid * s.samples) > 0
    assert max(counts, key=lambda k: counts[k]) == "speed"


@pytest.mark.parametrize(("seed", "index", "before"),
                         [(1, 294, 0.60), (1, 159, 0.77), (2, 150, 0.47)])
@pytest.mark.parametrize("backend", ["c", "python"])
def test_a_force_estimate_that_swings_past_the_tolerance_fails_its_window(seed, index, before,
                                                                          backend):
    """Generated members at 3-5 ms on wheels below 10 m/s, a square's release or a noisy
    sensor ringing the lightly damped wheel-tire mode: the estimate swung +-400-600 N about
    the force within a 20 ms window that D15 passed (its swing allowed up to sqrt 2 x 5 % of
    Fz, the deviation of a sine whose peaks reach the false-valid bound), and was VALID and
    wrong on ``before`` % of the samples (the kernel's before D35). Now none is."""
    m = member(seed, index)
    s = score_member(m, run(m.scenario), backend)
    assert s.false_valid == 0.0, before
    assert np.isfinite(s.coverage) and s.coverage > 0.1


@pytest.mark.parametrize("backend", ["c", "python"])
def test_a_wheel_read_slower_than_the_valid_speed_while_the_car_is_faster_is_not_valid(
        backend):
    """Seed 1 member 204: a step brake locks the wet wheels at 8 m/s. The tone wheel's reading
    then decays as pitch / (time since its last tooth), a wheel seemingly turning at 1 rad/s
    and slowing gently, and the force the wheel equation gives with that deceleration was
    VALID and 550 N (14 % of Fz) off on 0.40 % of the samples (the kernel's before D36). A
    reading below valid_speed while the car is faster is no check of the wheel equation: none
    of those samples is VALID now, and none of the member's is VALID and wrong."""
    m = member(1, 204)
    cols = run(m.scenario)
    s = score_member(m, cols, backend)
    assert s.false_valid == 0.0, "0.40 % before D36"
    assert s.coverage > 0.9
    est = estimate_columns(cols, backend=backend)
    p = ObserverParams()
    slow = ((p.radius * cols["omega_fr"] < p.valid_speed) & (est["v_hat"] > p.valid_speed)
            & (cols["t"] > 1.0))
    assert slow.sum() > 100  # (the wet wheels' tone-wheel decay after their lock)
    assert not np.any(est["health_fr"][slow].astype(np.int64) & Health.VALID)


@pytest.mark.parametrize(("seed", "index", "before"),
                         [(3, 34, 1.60), (3, 68, 1.23), (2, 41, 0.80), (2, 98, 0.30)])
@pytest.mark.parametrize("backend", ["c", "python"])
def test_a_slip_that_moved_further_than_the_estimate_is_not_valid(seed, index, before, backend):
    """Generated members whose force moved under a steady torque between two samples: a road
    that changes grip under the brake (snow to wet, wet to ice or dry), the tire ringing
    after it, a drive step seen late on a noisy 47 ms bus. The wheel equation over the
    interval sees only the mean of such a change, and its samples were VALID and wrong on
    ``before`` % of each member (the kernel's before D37). The slip moved there by what,
    through the tire's stiffness, is 1 kN or more against an estimate that moved by tens of
    N: now none of their samples is VALID and wrong."""
    m = member(seed, index)
    s = score_member(m, run(m.scenario), backend)
    assert s.false_valid == 0.0, f"{before} % before D37"
    assert np.isfinite(s.coverage) and s.coverage > 0.3
