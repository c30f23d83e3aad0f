"""Command line, configuration and CSV replay: results and clear errors."""

from __future__ import annotations

import numpy as np
import pytest

from firmware_sim.scenario import ScenarioError, parse_scenario
from tireobs_can.cli import main
from tireobs_can.config import ConfigError, parse_config
from tireobs_can.csvio import read_columns, write_columns


def test_simulate_then_replay_scores_the_run(tmp_path, capsys):
    run_csv, est_csv = tmp_path / "run.csv", tmp_path / "est.csv"
    assert main(["simulate", "paper_braking", "-o", str(run_csv)]) == 0
    assert main(["replay", str(run_csv), "-o", str(est_csv)]) == 0
    est, truth = read_columns(est_csv), read_columns(run_csv)
    assert {"t", "v_hat", "F_hat_fl", "slip_hat_rr", "health_fr"} <= set(est)
    after = est["t"] >= 0.5
    assert np.sqrt(np.mean((est["F_hat_fl"] - truth["F_true_fl"])[after] ** 2)) < 10.0
    assert "F RMSE" in capsys.readouterr().out


def test_single_wheel_replay_with_gaps(tmp_path, scenario_run):
    cols = scenario_run("paper_braking")
    keep = np.ones(len(cols["t"]), bool)
    keep[1000:1040] = False  # a 40 ms hole in the log
    one = {"t": cols["t"][keep], "omega": cols["omega_fl"][keep],
           "torque": (cols["drive_torque_fl"] - 25.0 * cols["brake_pressure_fl"])[keep],
           "v_true": cols["v_true"][keep], "F_true": cols["F_true_fl"][keep]}
    write_columns(tmp_path / "one.csv", one)
    assert main(["replay", str(tmp_path / "one.csv"), "-o", str(tmp_path / "o.csv")]) == 0
    est = read_columns(tmp_path / "o.csv")
    assert set(est) == {"t", "v_hat", "F_hat", "slip_hat", "health"}
    after = est["t"] >= 0.5
    assert np.sqrt(np.mean((est["F_hat"] - one["F_true"])[after] ** 2)) < 15.0


@pytest.mark.parametrize(("text", "key"), [
    ("lambda1: fast", "lambda1"),
    ("mass: -3", "mass"),
    ("gains: 1", "gains"),
    ("observer: {p9: 1}", "p9"),
    ("brake_gain: 0", "brake_gain"),
    ("fixed_point: 2", "fixed_point"),
])
def test_bad_config_is_one_line_naming_the_key(tmp_path, capsys, text, key):
    cfg = tmp_path / "c.yaml"
    cfg.write_text(text)
    main(["simulate", "paper_braking", "-o", str(tmp_path / "r.csv")])
    rc = main(["replay", str(tmp_path / "r.csv"), "-o", str(tmp_path / "e.csv"),
               "--config", str(cfg)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 3 and len(err) == 1 and key in err[0] and "Traceback" not in err[0]


def test_config_overrides_reach_the_observer():
    cfg = parse_config({"lambda1": 200, "observer": {"p1": 400}, "fixed_point": True})
    assert cfg.observer.lambda1 == 200 and cfg.observer.p1 == 400 and cfg.fixed_point
    with pytest.raises(ConfigError, match="theta2_min"):
        parse_config({"theta2_min": 700})


@pytest.mark.parametrize(("args", "needle"), [
    (["replay", "/nonexistent.csv", "-o", "x.csv"], "cannot read"),
    (["simulate", "no_such_scenario", "-o", "x.csv"], "cannot read scenario"),
])
def test_missing_files(capsys, args, needle):
    assert main(args) == 3
    assert needle in capsys.readouterr().err


def test_bad_csv_rows(tmp_path, capsys):
    p = tmp_path / "bad.csv"
    p.write_text("t,omega,torque\n0,90,-10\n0.001,fast,-10\n")
    assert main(["replay", str(p), "-o", str(tmp_path / "e.csv")]) == 3
    assert "bad.csv:3" in capsys.readouterr().err
    p.write_text("t,torque\n0,1\n")
    assert main(["replay", str(p), "-o", str(tmp_path / "e.csv")]) == 3
    assert "omega" in capsys.readouterr().err


def test_scenario_validation_names_the_key():
    base = {"duration": 1.0}
    parse_scenario(base)
    for raw, key in [({"duration": "x"}, "duration"),
                     ({**base, "road": [{"surface": "lava"}]}, "road[0].surface"),
                     ({**base, "brake_pressure": {"fl": [[1, 2], [0, 3]]}}, "brake_pressure.fl"),
                     ({**base, "vehicle": {"radius": 0}}, "vehicle.radius"),
                     ({**base, "abs": {"dump": 1}}, "abs.dump")]:
        with pytest.raises(ScenarioError, match=key.replace("[", r"\[").replace("]", r"\]")):
            parse_scenario(raw)


def test_plot_is_written(tmp_path, scenario_run):
    pytest.importorskip("matplotlib")
    write_columns(tmp_path / "r.csv", scenario_run("paper_braking"))
    assert main(["replay", str(tmp_path / "r.csv"), "-o", str(tmp_path / "e.csv"),
                 "--plot", str(tmp_path / "p.png")]) == 0
    assert (tmp_path / "p.png").stat().st_size > 10_000
