"""D30: how far a wheel's torque may have moved since its frames (core/torque_frames.py), a
sample whose torque frame is older than the sample; D31: the estimate's lag behind a torque
still moving (docs/observer.md)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from firmware_sim.family import member
from firmware_sim.simulate import run
from tireobs_can.core import kernel
from tireobs_can.core.torque_frames import DECAY_TIME, LAG_TIME, TorqueFrames
from tireobs_can.tools.bench.families import score_member

NAN = math.nan


def test_a_moving_torque_moves_on_unseen_a_plateau_does_not():
    tf = TorqueFrames(2, 1, lag_time=0.0)
    tf.step(0.001, ([100.0], [NAN]))  # the first frame: nothing to move from
    assert tf.unseen == [0.0]
    for _ in range(9):
        tf.step(0.001, ([NAN], [NAN]))
    tf.step(0.001, ([200.0], [NAN]))  # 100 N m in 10 ms: 10 kN m/s, at its frame none unseen
    assert tf.unseen == [0.0]
    for k in range(1, 6):
        tf.step(0.001, ([NAN], [NAN]))
        assert tf.unseen[0] == pytest.approx(1e4 * math.exp(-k * 1e-3 / DECAY_TIME) * k * 1e-3)
    tf.step(0.001, ([200.0], [NAN]))  # unchanged: the plateau is seen, the rate ends
    tf.step(0.001, ([NAN], [NAN]))
    assert tf.unseen == [0.0]


def test_each_source_its_own_frames_and_the_wheels_apart():
    """A drive frame of 0 N m between two pressure frames says nothing about the brake."""
    tf = TorqueFrames(2, 2, lag_time=0.0)
    tf.step(0.0, ([0.0, 0.0], [0.0, 0.0]))
    tf.step(0.010, ([-100.0, 0.0], [NAN, NAN]))  # wheel 0 brakes, 10 kN m/s
    tf.step(0.005, ([NAN, NAN], [0.0, 0.0]))  # both drive torques come unchanged
    assert tf.unseen[0] == pytest.approx(1e4 * math.exp(-0.005 / DECAY_TIME) * 0.005)
    assert tf.unseen[1] == 0.0
    tf.step(0.005, ([NAN, NAN], [50.0, NAN]))  # and wheel 0's drive moves too: they add
    brake = 1e4 * math.exp(-0.010 / DECAY_TIME) * 0.010
    assert tf.unseen[0] == pytest.approx(brake)  # (the drive frame's own age is 0)
    tf.step(0.002, ([NAN, NAN], [NAN, NAN]))
    drive = 50.0 / 0.005 * math.exp(-0.002 / DECAY_TIME) * 0.002  # (5 ms since its last)
    assert tf.unseen[0] == pytest.approx(1e4 * math.exp(-0.012 / DECAY_TIME) * 0.012 + drive)


def test_the_peak_rate_holds_through_a_chirps_turn():
    """At a sine's turn two frames barely move: the rate held from the flank still counts."""
    tf = TorqueFrames(1, 1, lag_time=0.0)
    for x in (0.0, 100.0, 150.0, 151.0):
        tf.step(0.040, ([x],))
    tf.step(0.039, ([NAN],))
    assert tf.unseen[0] > 0.5 * 100.0 / 0.040 * 0.039


def test_a_ramp_every_tick_lags_a_noisy_plateau_does_not():
    """D31: a brake ramp of 30 kN m/s in 1 ms frames moves 30 N m between two of them, far
    under D20's test, but the estimate follows it LAG_TIME behind: 240 N m. A plateau whose
    frames jump +-10 N m at random (a noisy pressure) has no slope."""
    ramp, noisy = TorqueFrames(1, 1), TorqueFrames(1, 1)
    rng = np.random.default_rng(1)
    for k in range(50):
        ramp.step(0.001, ([-30.0 * k],))
        noisy.step(0.001, ([-500.0 + 10.0 * rng.choice([-1.0, 1.0])],))
    assert ramp.unseen[0] == pytest.approx(3e4 * LAG_TIME, rel=1e-4)  # (low-passed)
    assert noisy.unseen[0] < 0.1 * ramp.unseen[0]


def test_a_steep_release_at_1_ms_is_not_valid_while_the_estimate_lags_it():
    """D31: seed 2 member 152, a brake square on every wheel, dry, tone wheels at 1 ms: each
    release drops the pressure 1.3 bar a millisecond, 107 N a sample, and the estimate ran
    450-620 N behind the force, VALID (5.40 % of the samples before D31). Now none is, and
    the VALID samples are within 60 N RMS (173 N before)."""
    m = member(2, 152)
    s = score_member(m, run(m.scenario))
    assert s.false_valid == 0.0 and s.f_rmse_valid <= 60.0


@pytest.mark.parametrize(("seed", "index", "before"),
                         [(1, 7, 0.79), (1, 61, 8.61), (1, 64, 1.08), (1, 146, 1.53)])
@pytest.mark.parametrize("backend", ["c", "python"])
def test_a_torque_frame_older_than_its_sample_is_not_valid_when_it_moves(seed, index, before,
                                                                         backend):
    """Generated members whose brake pressure or drive torque comes in frames of its own,
    up to an interval before the wheel speed: a chirp's or a sine's torque moves 500-800 N
    since its frame, the wheel equation agrees with the stale torque, and the estimate that
    lags it was VALID (``before``, % of the samples, the kernel's before D30). Now none is."""
    m = member(seed, index)
    assert not m.together and m.period >= 0.015
    s = score_member(m, run(m.scenario), backend)
    assert s.false_valid == 0.0, before
    assert np.isfinite(s.coverage) and s.coverage > 0.0


@pytest.mark.skipif(not kernel.available(), reason=kernel.WHY_NOT)
@pytest.mark.parametrize("wheels", [1, 4])
def test_the_compiled_torque_frames_are_the_reference_bit_for_bit(wheels):
    """torque_frames.c against TorqueFrames on random frames (ramps, plateaus, steps, NaN
    gaps) and random steps (zero, negative, NaN, long), chunk by chunk."""
    rng = np.random.default_rng(wheels)
    n = 6000
    t = np.cumsum(rng.choice([1e-3, 1e-3, 1e-3, 0.0, 0.01, 0.3, -1e-3], n))
    level = np.cumsum(rng.normal(0.0, 20.0, (2, wheels, n)), axis=-1)
    level[..., rng.random(n) < 0.3] = np.round(level[..., rng.random(n) < 0.3].mean())
    frames = np.where(rng.random((2, wheels, n)) < 0.4, level, np.nan)
    py, c = TorqueFrames(2, wheels), kernel.CompiledTorqueFrames(wheels)
    want = np.empty((wheels, n))
    prev = float(t[0])
    for k in range(n):
        want[:, k] = py.step(t[k] - prev, (frames[0, :, k].tolist(), frames[1, :, k].tolist()))
        prev = t[k]
    got = np.concatenate([c.run(t[a:a + 1000], frames[0, :, a:a + 1000],
                                frames[1, :, a:a + 1000], None if a == 0 else t[a - 1])
                          for a in range(0, n, 1000)], axis=1)
    assert np.count_nonzero(want) > n // 2
    assert np.array_equal(got.view(np.int64), want.view(np.int64))
