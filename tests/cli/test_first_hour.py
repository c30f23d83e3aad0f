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
        # the version, and which observer this install runs (the kernel where it was built)
        assert r.returncode == 0 and r.stdout.strip() == \
            f"{prog} {__version__}; compiled fixed-point kernel (fxp.c)", r.stdout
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


def test_a_replay_into_a_place_it_cannot_write_names_the_output(tmp_path):
    r = _run("tireobs-can", "simulate", "paper_braking", "-o", str(tmp_path / "run.csv"))
    assert r.returncode == 0, r.stderr
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    out = ro / "est.csv" if os.geteuid() else Path("/sys/est.csv")  # root writes anywhere else
    r = _run("tireobs-can", "replay", str(tmp_path / "run.csv"), "-o", str(out))
    line = _error_line(r)
    assert r.returncode == 3 and f"{out}: cannot write" in line and ".part" not in line
    r = _run("tireobs-can", "replay", str(tmp_path / "run.csv"), "-o", str(tmp_path / "est.txt"))
    line = _error_line(r)
    assert r.returncode == 2 and f"{tmp_path / 'est.txt'}: unknown output format .txt" in line


def _cut_log(tmp_path: Path, suffix: str, extra: int = 0) -> tuple[Path, Path]:
    """The paper run's bus log (``suffix``'s format) and a copy of its first half."""
    log = tmp_path / f"drive{suffix}"
    r = _run("tireobs-plant", "--scenario", "paper_braking", "--log", str(log))
    assert r.returncode == 0, r.stderr
    whole = log.read_bytes()
    cut = tmp_path / f"cut{suffix}"
    cut.write_bytes(whole[: len(whole) // 2 + extra])
    return log, cut


def test_a_truncated_blf_is_partial_never_ok(tmp_path):
    import pyarrow.parquet as pq

    log, cut = _cut_log(tmp_path, ".blf")
    r = _run("tireobs-can", "replay", str(cut), "-o", str(tmp_path / "est.csv"))
    line = _error_line(r)
    assert r.returncode == 3 and f"{cut}: partial: truncated" in line, line
    assert "frames before the cut were replayed" in line
    assert (tmp_path / "est.csv").is_file()  # the estimates of what was read
    r = _run("tireobs-can", "replay", str(log), "-o", str(tmp_path / "whole.csv"))
    assert r.returncode == 0 and "partial" not in r.stderr, r.stderr
    # in a campaign: its row says partial and why, the whole log's says ok; exit 3
    (tmp_path / "logs").mkdir()
    for f in (log, cut):
        f.rename(tmp_path / "logs" / f.name)
    r = _run("tireobs-can", "replay", str(tmp_path / "logs"), "-o", str(tmp_path / "out"),
             "--workers", "1", "--quiet")
    assert r.returncode == 3 and "Traceback" not in r.stderr, r.stderr
    rows = {Path(x["log"]).name: x
            for x in pq.read_table(tmp_path / "out" / "campaign.parquet").to_pylist()}
    assert rows["cut.blf"]["status"] == "partial" and "truncated" in rows["cut.blf"]["error"]
    assert rows["drive.blf"]["status"] == "ok"
    assert 0 < rows["cut.blf"]["samples"] < rows["drive.blf"]["samples"]


def _interrupted(argv: list[str], ready, sig: int, cwd: Path, after: float = 0.5
                 ) -> subprocess.CompletedProcess:
    """Run a command, wait until ``ready()`` and ``after`` s more, send ``sig``; what it
    left."""
    import signal  # noqa: F401  (the caller's signal numbers)
    import time

    code = f"import sys; from {PROGRAMS['tireobs-can']} import main; sys.exit(main())"
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.Popen([sys.executable, "-c", code, *argv], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=cwd, env=env)
    end = time.monotonic() + 120
    while not ready() and proc.poll() is None and time.monotonic() < end:
        time.sleep(0.05)
    time.sleep(after)
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=120)
    return subprocess.CompletedProcess(argv, proc.returncode, out, err)


@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_an_interrupted_demo_says_so_in_one_line_and_leaves_no_partial_log(sig, tmp_path):
    import signal

    log = tmp_path / "demo.log"
    r = _interrupted(["demo", "--duration", "20", "--log", str(log)],
                     lambda: log.exists() and log.stat().st_size > 0, getattr(signal, sig),
                     tmp_path)
    assert r.returncode == 130, (r.returncode, r.stderr)
    line = _error_line(r) if "error" in r.stderr else r.stderr.strip()
    assert r.stderr.strip().count("\n") == 0 and "interrupted" in line, r.stderr
    assert "Traceback" not in r.stderr and not log.exists()


@pytest.fixture(scope="module")
def minute_log(tmp_path_factory) -> bytes:
    """The paper run, a minute long (each log of a campaign takes a while), simulated once."""
    tmp = tmp_path_factory.mktemp("minute")
    long_run = tmp / "long.yaml"
    long_run.write_text((REPO / "firmware_sim" / "scenarios" / "paper_braking.yaml").read_text()
                        .replace("duration: 5", "duration: 60"))
    r = _run("tireobs-can", "simulate", str(long_run), "-o", str(tmp / "a.csv"))
    assert r.returncode == 0, r.stderr
    return (tmp / "a.csv").read_bytes()


@pytest.mark.parametrize("after", [0.2, 1.5])  # the cluster starting; running
def test_an_interrupted_campaign_says_what_is_kept_and_a_rerun_finishes(after, tmp_path,
                                                                        minute_log):
    import signal

    import pyarrow.parquet as pq

    logs, out = tmp_path / "logs", tmp_path / "out"
    logs.mkdir()
    (logs / "a.csv").write_bytes(minute_log)
    for k in range(1, 12):
        (logs / f"log{k:02d}.csv").write_bytes(minute_log)
    argv = ["replay", str(logs), "-o", str(out), "--workers", "1", "--quiet"]
    r = _interrupted(argv, lambda: out.exists(), signal.SIGINT, tmp_path, after)
    assert r.returncode == 130, (r.returncode, r.stderr)
    assert "Traceback" not in r.stderr and "still alive" not in r.stderr, r.stderr
    said = [ln for ln in r.stderr.splitlines() if ln.startswith("tireobs-can: interrupted")]
    assert "WARNING" not in r.stderr and "Cancelled" not in r.stderr, r.stderr
    assert len(said) == 1 and "logs done and kept; re-run to finish" in said[0], r.stderr
    done = int(said[0].split("interrupted: ")[1].split(" of ")[0])
    # nothing under a final name that is not whole: every estimate file there reads whole
    finals = [p for p in out.glob("*.est.parquet")]
    for p in finals:
        assert pq.read_table(p).num_rows == 60001, p
    r = _run("tireobs-can", *argv)
    assert r.returncode == 0, r.stderr
    rows = pq.read_table(out / "campaign.parquet").to_pylist()
    assert len(rows) == 12 and all(x["status"] in ("ok", "skipped") for x in rows)
    # what was done is kept (a log finished as the signal came may not have been counted)
    assert done <= sum(x["status"] == "skipped" for x in rows) <= len(finals)


def test_simulate_takes_the_scenario_as_everywhere_and_lists_them(tmp_path):
    r = _run("tireobs-can", "simulate", "--list")
    assert r.returncode == 0 and "paper_braking" in r.stdout and "abs_cycling" in r.stdout
    r = _run("tireobs-can", "simulate", "--scenario", "paper_braking", "-o",
             str(tmp_path / "a.csv"))
    assert r.returncode == 0 and (tmp_path / "a.csv").is_file(), r.stderr
    r = _run("tireobs-can", "simulate")
    assert r.returncode == 2 and "--list" in _error_line(r)


def test_errors_name_the_file_and_the_line_or_key(tmp_path):
    run = tmp_path / "run.csv"
    run.write_text("t,omega\n0,1\n0.001,1\n")
    r = _run("tireobs-can", "replay", str(run), "-o", str(tmp_path / "e.csv"))
    assert r.returncode == 3 and f"{run}: missing column torque" in _error_line(r)
    bad = tmp_path / "bad.yaml"
    bad.write_text("observer:\n  radius: [1\n")
    r = _run("tireobs-can", "replay", str(run), "-o", str(tmp_path / "e.csv"), "--config",
             str(bad))
    assert r.returncode == 3 and f"{bad}:3: not valid YAML" in _error_line(r)
    sc = tmp_path / "mine.yaml"
    sc.write_text("duraton: 3\n")
    r = _run("tireobs-can", "simulate", str(sc), "-o", str(tmp_path / "s.csv"))
    assert r.returncode == 3 and f"{sc}: scenario.duraton: unknown key" in _error_line(r)


def test_a_cars_log_without_its_profile_gets_a_hint(tmp_path):
    for suffix in (".log", ".blf"):  # the vectorised candump reader and python-can's
        log = tmp_path / f"honda{suffix}"
        r = _run("tireobs-plant", "--scenario", "traction_dry", "--vehicle", "honda",
                 "--log", str(log))
        assert r.returncode == 0, r.stderr
        r = _run("tireobs-can", "replay", str(log), "-o", str(tmp_path / "e.csv"))
        line = _error_line(r)
        assert r.returncode == 3 and "--vehicle NAME" in line and "other IDs" in line, line


def test_plot_without_matplotlib_is_said_before_the_replay(tmp_path):
    r = _run("tireobs-can", "simulate", "paper_braking", "-o", str(tmp_path / "run.csv"))
    assert r.returncode == 0, r.stderr
    code = ("import sys; sys.modules['matplotlib'] = None\n"
            "from tireobs_can.cli import main; sys.exit(main())")
    p = subprocess.run([sys.executable, "-c", code, "replay", str(tmp_path / "run.csv"), "-o",
                        str(tmp_path / "e.csv"), "--plot"], capture_output=True, text=True,
                       env={**os.environ, "PYTHONPATH": str(REPO)}, timeout=120)
    line = _error_line(p)
    assert p.returncode == 2 and "--plot needs matplotlib" in line
    assert "pip install -e '.[plot]'" in line and not (tmp_path / "e.csv").exists()


def test_help_gives_units_and_defaults():
    text = " ".join(_run("tireobs-can", "bench", "--help").stdout.split())
    assert "seconds of each live run (default 60)" in text
    assert "hours of driving in the replayed run (default 1)" in text
    text = " ".join(_run("tireobs-can", "demo", "--help").stdout.split())
    assert "default paper_braking" in text and "--config FILE.yaml" in text
    assert "``" not in _run("tireobs-plant", "--help").stdout


def test_each_rmse_says_over_which_samples(tmp_path):
    import re

    import pyarrow.parquet as pq

    r = _run("tireobs-can", "simulate", "wet_lock", "-o", str(tmp_path / "run.csv"))
    assert r.returncode == 0, r.stderr
    r = _run("tireobs-can", "replay", str(tmp_path / "run.csv"), "-o", str(tmp_path / "e.csv"))
    m = re.search(r"F RMSE \(all samples\) ([0-9.]+) N .*\(VALID samples\) ([0-9.]+) N", r.stdout)
    assert r.returncode == 0 and m, r.stdout
    every, valid = map(float, m.groups())
    assert valid < every  # the lock: not observable, flagged, and far off
    (tmp_path / "logs").mkdir()
    (tmp_path / "run.csv").rename(tmp_path / "logs" / "run.csv")
    r = _run("tireobs-can", "replay", str(tmp_path / "logs"), "-o", str(tmp_path / "out"),
             "--workers", "1", "--quiet")
    assert r.returncode == 0 and "F RMSE all/VALID" in r.stdout, r.stdout
    row = pq.read_table(tmp_path / "out" / "campaign.parquet").to_pylist()[0]
    assert row["f_rmse"] == pytest.approx(every, abs=0.1)
    assert row["f_rmse_valid"] == pytest.approx(valid, abs=0.1)
    r = _run("tireobs-can", "demo", "--duration", "1", cwd=tmp_path)
    assert r.returncode == 0 and "F RMSE (VALID samples" in r.stdout, r.stdout


def test_the_demo_reads_as_prose_with_a_verdict(tmp_path):
    r = _run("tireobs-can", "demo", "--duration", "1.5", "--fault", "crc:0.01", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    out = r.stdout
    assert "health_fl VALID" in out and "health_fl 1 " not in out  # bits by name
    assert "verdict: PASS (F RMSE (VALID samples)" in out
    assert "{" not in out and "}" not in out  # no Python reprs
    assert "faults injected: crc " in out
    r = _run("tireobs-can", "demo", "--duration", "1.5", "--vehicle", "toyota", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    # paper_braking on a RAV4's bus: the pedal is pressed throughout and its pressure has no
    # scale, so the brake torque is unknown: every force goes out STALE, the health as sent
    assert "health_fl STALE" in r.stdout and "health_fl VALID" not in r.stdout
    assert "{" not in r.stdout and "verdict: " in r.stdout


def test_a_candump_log_cut_mid_line_is_partial_too(tmp_path):
    _, cut = _cut_log(tmp_path, ".log", extra=7)  # into a line
    r = _run("tireobs-can", "replay", str(cut), "-o", str(tmp_path / "est.csv"))
    line = _error_line(r)
    assert r.returncode == 3 and "partial: truncated: its last line is cut short" in line
    assert (tmp_path / "est.csv").is_file()


def test_the_readme_names_every_health_bit_and_the_interrupt_code():
    from tireobs_can.core.types import Health

    text = " ".join((REPO / "README.md").read_text().split())
    bits = text.split("`health` (bits: ")[1].split(";")[0]
    for h in Health:
        assert f"{int(h)} " in bits, (h, bits)
    assert "130 interrupted" in text


def test_a_replay_says_its_estimation_time_and_its_whole_time(tmp_path):
    import re

    r = _run("tireobs-can", "simulate", "paper_braking", "-o", str(tmp_path / "run.csv"))
    assert r.returncode == 0, r.stderr
    r = _run("tireobs-can", "replay", str(tmp_path / "run.csv"), "-o", str(tmp_path / "e.csv"))
    m = re.search(r"estimated by the compiled fixed-point kernel \(fxp.c\) in ([0-9.]+) s of "
                  r"([0-9.]+) s in all", r.stdout)
    assert r.returncode == 0 and m and float(m.group(1)) <= float(m.group(2)), r.stdout
