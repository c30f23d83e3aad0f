"""Plant physics: Magic Formula presets, lock, drag-free coasting, tone-wheel sensor; kept laps."""

from __future__ import annotations

from dataclasses import fields, replace

import numpy as np
import pytest

from firmware_sim.lap_cache import load_lap, precomputed_lap
from firmware_sim.scenario import parse_scenario
from firmware_sim.simulate import Simulation, run, run_batch
from tireobs_can.core.tire import SURFACES, peak_slip
from tireobs_can.errors import ScenarioError


def test_magic_formula_presets_are_ordered_and_signed():
    peaks = {k: float(np.max(np.abs(m.mu(np.linspace(-1, 0, 2001))))) for k, m in SURFACES.items()}
    assert peaks["dry"] > peaks["wet"] > peaks["snow"] > peaks["ice"]
    assert abs(peaks["dry"] - 1.0) < 1e-3
    assert SURFACES["dry"].mu(-0.05) < 0 < SURFACES["dry"].mu(0.05)
    assert -0.25 < peak_slip(SURFACES["dry"]) < -0.1


def test_brake_stops_but_never_reverses_the_wheel():
    cols = run(parse_scenario({"duration": 1.5, "initial": {"speed": 10.0},
                               "road": [{"surface": "snow"}],
                               "brake_pressure": {"all": [[0, 0], [0.1, 100]]}}))
    for w in ("fl", "fr", "rl", "rr"):
        assert np.all(cols[f"omega_true_{w}"] >= 0.0)
        assert cols[f"omega_true_{w}"][-1] == 0.0  # locked
        # locked on snow: sliding friction, below the snow peak
        assert -0.3 * 4000 <= cols[f"F_true_{w}"][-1] < -0.15 * 4000
    # the car decelerates at the sliding friction (about 0.25 g on snow)
    decel = (cols["v_true"][500] - cols["v_true"][1400]) / 0.9
    assert 1.8 < decel < 3.0


def test_tone_wheel_reads_speed_and_zero_at_lock():
    cols = run(parse_scenario({"duration": 1.0, "initial": {"speed": 20.0},
                               "brake_pressure": {"all": [[0, 0], [0.3, 0], [0.4, 150]]},
                               "sensors": {"wheel_speed": {"model": "tone_wheel"}}}))
    early = slice(50, 250)
    err = cols["omega_fl"][early] - cols["omega_true_fl"][early]
    assert np.max(np.abs(err)) < 0.5  # rad/s, quantised edge timing at 66 rad/s
    assert cols["omega_true_fl"][-1] == 0.0 and cols["omega_fl"][-1] < 1.0


def test_dropouts_and_noise_are_seeded():
    raw = {"duration": 0.5, "seed": 3, "sensors": {"wheel_speed": {"noise_std": 0.2,
                                                                    "dropout": 0.1}}}
    a, b = run(parse_scenario(raw)), run(parse_scenario(raw))
    np.testing.assert_array_equal(a["omega_fl"], b["omega_fl"])
    lost = np.isnan(a["omega_fl"]).mean()
    assert 0.05 < lost < 0.15
    assert 0.15 < np.nanstd(a["omega_fl"] - a["omega_true_fl"]) < 0.25


def _same_lap(a, b) -> bool:
    return len(a) == len(b) and all(
        np.array_equal(getattr(x, f.name), getattr(y, f.name), equal_nan=True)
        for x, y in zip(a, b) for f in fields(x))


def test_a_kept_lap_is_the_computed_one_and_an_edit_is_a_miss(tmp_path):
    # NaN dropouts and noise: every field of every sample must come back bit for bit
    sc = parse_scenario({"duration": 0.5, "sensors": {"wheel_speed": {
        "noise_std": 0.1, "dropout": 0.05}}, "seed": 3})
    computed = list(Simulation(sc))
    assert any(np.isnan(s.wheel_speed).any() for s in computed)
    assert _same_lap(precomputed_lap(sc, tmp_path), computed)
    assert len(list(tmp_path.glob("*.npy"))) == 1
    assert _same_lap(load_lap(tmp_path, sc), computed)
    other = replace(sc, seed=4)  # another seed: another lap, never the kept one
    assert load_lap(tmp_path, other) is None
    assert not _same_lap(precomputed_lap(other, tmp_path), computed)
    assert len(list(tmp_path.glob("*.npy"))) == 2


def test_a_damaged_or_unwritable_lap_cache_is_only_a_miss(tmp_path, monkeypatch):
    sc = parse_scenario({"duration": 0.2})
    computed = list(Simulation(sc))
    precomputed_lap(sc, tmp_path)
    (kept,) = tmp_path.glob("*.npy")
    kept.write_bytes(kept.read_bytes()[:100])  # a lap cut short (a full disk)
    assert load_lap(tmp_path, sc) is None
    assert _same_lap(precomputed_lap(sc, tmp_path), computed)  # computed, kept again
    assert _same_lap(load_lap(tmp_path, sc), computed)
    blocked = tmp_path / "file"
    blocked.write_text("")  # a directory path that cannot be created
    assert _same_lap(precomputed_lap(sc, blocked / "laps"), computed)

    def read_only(*_args, **_kw):  # a sandboxed unit's read-only view: a hit all the same
        raise OSError(30, "Read-only file system")

    monkeypatch.setattr("os.utime", read_only)
    monkeypatch.setattr("firmware_sim.lap_cache.Simulation", None)  # computing would fail
    assert _same_lap(precomputed_lap(sc, tmp_path), computed)


def test_a_resampled_scenario_keeps_its_physics_step():
    sc = parse_scenario({"duration": 1.0})  # 1 ms samples of 10 substeps
    slow = sc.resampled(0.01)
    assert slow.sample_period == 0.01 and slow.substeps == 100
    assert slow.sample_period / slow.substeps == sc.sample_period / sc.substeps
    assert len(list(Simulation(slow))) == 101


def test_a_batch_of_cars_runs_as_each_car_alone():
    base = {"duration": 0.6, "sensors": {"wheel_speed": {"noise_std": 0.2, "dropout": 0.05}}}
    scs = [parse_scenario({**base, "seed": 1, "brake_pressure": {"fl": [[0, 0], [0.2, 80]]}}),
           parse_scenario({**base, "seed": 2, "initial": {"speed": 12.0},
                           "road": [{"surface": "wet"}, {"t": 0.3, "surface": "ice"}],
                           "drive_torque": {"rl": [[0, 0], [0.1, 300]]}})]
    for alone, together in zip([run(s) for s in scs], run_batch(scs), strict=True):
        assert alone.keys() == together.keys()
        for k in alone:
            np.testing.assert_array_equal(alone[k], together[k], err_msg=k)
    with pytest.raises(ScenarioError, match="sample_period"):
        run_batch([scs[0], parse_scenario({**base, "sample_period": 0.002})])


def test_a_road_drying_raises_the_peak_over_its_ramp_and_the_force_follows_it():
    """road[].ramp: wet turning dry over 1 s from 0.5 s under a steady brake. The peak under
    each wheel moves linearly from wet's 0.82 to dry's 1.0 (the tire's coefficients blended),
    and the force moves with it in steps far below the same change made at once. A batch runs
    the ramp as each car alone; a negative ramp is refused by its key."""
    base = {"duration": 2.0, "initial": {"speed": 20.0},
            "brake_pressure": {"all": [[0, 0], [0.2, 30]]}}
    dry = {"t": 0.5, "surface": "dry"}
    ramp = parse_scenario({**base, "road": [{"surface": "wet"}, {**dry, "ramp": 1.0}]})
    jump = parse_scenario({**base, "road": [{"surface": "wet"}, dry]})
    slow, fast = run(ramp), run(jump)
    t, mu = slow["t"], slow["mu_true_fl"]
    wet, top = SURFACES["wet"].D, SURFACES["dry"].D
    assert np.all(mu[t < 0.5 - 1e-9] == wet) and np.all(mu[t >= 1.5 - 1e-9] == top)
    mid = (t >= 0.5) & (t <= 1.5)
    np.testing.assert_allclose(mu[mid], wet + (top - wet) * (t[mid] - 0.5), atol=1e-12)
    step = {name: float(np.max(np.abs(np.diff(c["F_true_fl"][(t > 0.45) & (t < 0.7)]))))
            for name, c in (("ramp", slow), ("jump", fast))}
    assert step["ramp"] < 0.1 * step["jump"], step
    other = parse_scenario({**base, "seed": 2, "road": [{"surface": "snow"}]})
    for alone, together in zip((slow, run(other)), run_batch([ramp, other]), strict=True):
        for k in alone:
            np.testing.assert_array_equal(alone[k], together[k], err_msg=k)
    with pytest.raises(ScenarioError, match=r"road\[1\]\.ramp"):
        parse_scenario({**base, "road": [{"surface": "wet"}, {**dry, "ramp": -1.0}]})
