"""Every documented exit code, from both programs: one line on stderr, never a traceback."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

import tireobs_can as to
from tireobs_can import errors
from tireobs_can.cli import main
from tireobs_can.cli.plant import main as plant_main
from tireobs_can.config import Config, ServiceConfig

MISSING_DIR = "/nonexistent-dir/out"


def _one_line(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0], err
    return err[0]


def test_the_error_tree_carries_the_documented_codes():
    codes = {errors.UsageError: 2, errors.ConfigError: 3, errors.InputDataError: 3,
             errors.ColumnsError: 3, errors.LogError: 3, errors.ScenarioError: 3,
             errors.OutputError: 3, errors.DbcError: 3, errors.FrameError: 3,
             errors.BusError: 5, errors.TireobsError: 4}
    for cls, code in codes.items():
        assert issubclass(cls, to.TireobsError) and cls.exit_code == code, cls
    err = errors.FrameError(errors.Reject.CRC, "WheelSpeeds: CRC mismatch")
    assert err.reason is to.Reject.CRC and str(err) == "crc: WheelSpeeds: CRC mismatch"


@pytest.mark.parametrize("argv", [["nosuchcommand"], ["replay"], ["run", "--duration", "x"]])
def test_a_bad_command_line_exits_2(argv, capsys):
    assert main(argv) == 2
    assert "usage:" in capsys.readouterr().err
    assert plant_main(["--nosuchoption"]) == 2


def test_help_exits_0(capsys):
    assert main(["--help"]) == 0 and "replay" in capsys.readouterr().out


@pytest.mark.parametrize("argv", [
    ["simulate", "paper_braking", "-o", f"{MISSING_DIR}/x.csv"],
    ["demo", "--duration", "0.1", "--log", f"{MISSING_DIR}/x.log"],
])
def test_an_output_path_that_cannot_be_written_exits_3_naming_it(argv, capsys):
    assert main(argv) == 3
    line = _one_line(capsys)
    assert MISSING_DIR in line and "cannot write" in line


def test_the_plant_says_the_same_of_its_output(capsys):
    assert plant_main(["--scenario", "paper_braking", "-o", f"{MISSING_DIR}/x.csv"]) == 3
    assert MISSING_DIR in _one_line(capsys)


def test_replay_output_and_daemon_stats_that_cannot_be_written_exit_3(tmp_path, capsys,
                                                                      scenario_run):
    from tireobs_can.offline.columns import write_columns

    src = tmp_path / "run.csv"
    write_columns(src, scenario_run("paper_braking"))
    assert main(["replay", str(src), "-o", f"{MISSING_DIR}/e.csv"]) == 3
    assert MISSING_DIR in capsys.readouterr().err
    # in this process: no SCHED_FIFO and no mlockall, which every later child would inherit
    cfg = tmp_path / "plain.yaml"
    cfg.write_text("service: {rt_priority: 0, lock_memory: false}\n")
    run = ["run", "--config", str(cfg), "--interface", "virtual", "--duration", "0.2"]
    rc = main([*run, "--channel", "stats-x", "--stats", f"{MISSING_DIR}/s.json"])
    assert rc == 3 and MISSING_DIR in capsys.readouterr().err
    ok = tmp_path / "s.json"
    assert main([*run, "--channel", "stats-y", "--stats", str(ok)]) == 0
    assert json.loads(ok.read_text())["ticks"] > 50


def test_a_bug_exits_4_with_one_line(tmp_path, capsys, monkeypatch, scenario_run):
    from tireobs_can.offline.columns import write_columns
    from tireobs_can.offline.estimation import StreamEstimator

    def broken(*_args, **_kwargs):
        raise ZeroDivisionError("a bug")

    src = tmp_path / "run.csv"
    write_columns(src, scenario_run("paper_braking"))
    monkeypatch.setattr(StreamEstimator, "feed", broken)
    assert main(["replay", str(src), "-o", str(tmp_path / "e.csv")]) == 4
    line = _one_line(capsys)
    assert "internal error: ZeroDivisionError" in line and "--debug" in line
    with pytest.raises(ZeroDivisionError):
        main(["--debug", "replay", str(src), "-o", str(tmp_path / "e.csv")])


def test_a_bus_that_cannot_be_opened_exits_5_from_both_programs(capsys):
    assert main(["run", "--interface", "no_such_interface", "--channel", "x"]) == 5
    assert "no_such_interface" in _one_line(capsys)
    assert plant_main(["--interface", "no_such_interface", "--channel", "x"]) == 5
    assert "no_such_interface" in _one_line(capsys)


@pytest.mark.parametrize("build, key", [
    (lambda: to.ObserverParams(mass=0), "mass"),
    (lambda: to.ObserverParams(inertia=float("nan")), "inertia"),
    (lambda: to.ObserverParams(q1=-1.0), "q1"),
    (lambda: to.ObserverParams(lambda1="fast"), "lambda1"),
    (lambda: to.ObserverParams(theta2_min=700.0), "theta2_min"),
    (lambda: ServiceConfig(tick_rate=-1), "tick_rate"),
    (lambda: ServiceConfig(rt_priority=100), "rt_priority"),
    (lambda: ServiceConfig(channel=""), "channel"),
    (lambda: Config(brake_gain=0), "brake_gain"),
    (lambda: to.make_estimator(backend="gpu"), "backend"),
])
def test_a_bad_value_built_in_python_is_a_clear_config_error(build, key):
    with pytest.raises(to.ConfigError, match=key):
        build()


def test_yaml_and_python_give_the_same_message(tmp_path):
    cfg = tmp_path / "c.yaml"
    cfg.write_text("observer: {mass: 0}\n")
    with pytest.raises(to.ConfigError) as from_python:
        to.ObserverParams(mass=0)
    with pytest.raises(to.ConfigError) as from_yaml:
        from tireobs_can.config import load_config

        load_config(cfg)
    assert str(from_yaml.value) == f"{cfg}: {from_python.value}"


def test_the_daemon_loads_no_plant_and_no_bench_module():
    # `tireobs-can run` as a vehicle computer starts it: nothing of firmware_sim (nor of the
    # bench and its test buses) may be imported on the way.
    code = ("import sys; from tireobs_can.cli import main; "
            "rc = main(['run', '--interface', 'virtual', '--channel', 'x', '--duration', '0.3']);"
            "print(rc, sorted(m for m in sys.modules if m.startswith('firmware_sim')"
            " or m.startswith('tireobs_can.tools')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=60, check=True).stdout.split(None, 1)
    assert out == ["0", "[]\n"], out
