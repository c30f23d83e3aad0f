"""A new user's first commands, each run as a user runs it (a subprocess): the exit code, one
line on stderr and never a traceback, and what that line says."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from tireobs_can import __version__

REPO = Path(__file__).resolve().parents[2]
PROGRAMS = {"tireobs-can": "tireobs_can.cli", "tireobs-plant": "tireobs_can.cli.plant"}


def _run(prog: str, *args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    code = f"import sys; from {PROGRAMS[prog]} import main; sys.exit(main())"
    env = {**os.environ, "PYTHONPATH": str(REPO)}  # this checkout, whatever is installed
    return subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True,
                          timeout=300, cwd=cwd, env=env)


def _error_line(r: subprocess.CompletedProcess) -> str:
    assert "Traceback" not in r.stderr, r.stderr
    lines = [ln for ln in r.stderr.strip().splitlines() if "error" in ln]
    assert len(lines) == 1, r.stderr
    return lines[0]


@pytest.mark.parametrize(("argv", "says"), [
    (["demo", "--duration", "-1"], "--duration: '-1': expected a number above 0"),
    (["demo", "--duration", "0"], "expected a number above 0"),
    (["demo", "--input-period", "0"], "--input-period: '0': expected a number above 0"),
    (["demo", "--input-period", "-5"], "expected a number above 0"),
    (["demo", "--duration", "nan"], "expected a number above 0"),
])
def test_a_bad_number_is_refused_before_any_work(argv, says, tmp_path):
    r = _run("tireobs-can", *argv, cwd=tmp_path)
    assert r.returncode == 2 and says in _error_line(r)
    assert r.stdout == "" and not list(tmp_path.iterdir())  # no banner, no log


@pytest.mark.parametrize("argv", [["--duration", "-1"], ["--sample-period", "0"],
                                  ["--input-period", "-2"], ["--ack-timeout", "0"],
                                  ["--lockstep-window", "0"]])
def test_the_plant_refuses_bad_numbers_too(argv):
    r = _run("tireobs-plant", "--channel", "vcan0", *argv)
    assert r.returncode == 2 and "expected" in _error_line(r)


def test_a_misspelled_scenario_names_the_closest_and_the_list(tmp_path):
    r = _run("tireobs-can", "demo", "--scenario", "paper_brakng", cwd=tmp_path)
    line = _error_line(r)
    assert r.returncode == 3 and "did you mean paper_braking?" in line
    assert "abs_cycling" in line and r.stdout == ""


def test_an_unknown_vehicle_fails_before_the_banner(tmp_path):
    r = _run("tireobs-can", "demo", "--vehicle", "toyot", cwd=tmp_path)
    line = _error_line(r)
    assert r.returncode == 3 and "did you mean toyota?" in line and r.stdout == ""


def test_version_and_debug_after_the_subcommand():
    for prog in PROGRAMS:
        r = _run(prog, "--version")
        assert r.returncode == 0 and r.stdout.strip() == f"{prog} {__version__}"
    # --debug where the error's hint tells a user to put it: the traceback, not a usage error
    r = _run("tireobs-can", "replay", "/nonexistent/run.csv", "-o", "est.csv", "--debug")
    assert r.returncode != 2 and "Traceback" in r.stderr and "ColumnsError" in r.stderr
    r = _run("tireobs-can", "--debug", "replay", "/nonexistent/run.csv", "-o", "est.csv")
    assert "Traceback" in r.stderr
    r = _run("tireobs-can", "replay", "/nonexistent/run.csv", "-o", "est.csv")
    assert r.returncode == 3 and "/nonexistent/run.csv" in _error_line(r)


def test_a_short_demo_on_a_network_with_torque_does_not_claim_there_is_none(tmp_path):
    r = _run("tireobs-can", "demo", "--duration", "0.2", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "no wheel torque" not in r.stdout and "no force" not in r.stdout
    assert "no estimate frame after the 0.5 s settle time" in r.stdout
    assert "--duration 1 or more" in r.stdout


def test_every_fault_kind_is_in_the_help():
    from firmware_sim.faults import FaultKind

    for prog, argv in (("tireobs-plant", ["--help"]), ("tireobs-can", ["demo", "--help"])):
        text = " ".join(_run(prog, *argv).stdout.split())
        assert all(k.value in text for k in FaultKind), (prog, text)
