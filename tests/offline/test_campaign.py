"""Campaigns: many logs replayed on Dask (a local cluster, or a scheduler and workers started as
separate processes), one estimate file and one summary row each, bad logs named in their rows."""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("distributed")
pq = pytest.importorskip("pyarrow.parquet")

from tireobs_can.cli import main  # noqa: E402
from tireobs_can.core.types import Health  # noqa: E402
from tireobs_can.offline.campaign import discover, output_paths  # noqa: E402
from tireobs_can.offline.candump import write_input_log  # noqa: E402
from tireobs_can.offline.columns import write_columns  # noqa: E402
from tireobs_can.offline.estimation import estimate_columns  # noqa: E402
from tireobs_can.offline.formats import read_table  # noqa: E402
from tireobs_can.offline.replay import ReplayOptions  # noqa: E402
from tireobs_can.offline.scoring import score  # noqa: E402
from tireobs_can.offline.writers import write_estimates  # noqa: E402

RUNS = ("paper_braking", "abs_cycling", "noisy_dropouts")


@pytest.fixture(scope="module")
def logs(tmp_path_factory, scenario_run):
    """A campaign's directory: CSV and Parquet runs with truth, a candump log, and three bad
    files (not a log, empty, truncated Parquet) and a file of an unknown format."""
    d = tmp_path_factory.mktemp("logs")
    for name in RUNS[:2]:
        write_columns(d / f"{name}.csv", scenario_run(name))
    write_estimates(d / f"{RUNS[2]}.parquet", scenario_run(RUNS[2]))
    sub = d / "car2"
    sub.mkdir()
    write_input_log(sub / "paper_braking.log", scenario_run("paper_braking"))
    (d / "garbage.log").write_text("this is not a candump log\n")
    (d / "empty.csv").write_text("")
    good = (d / f"{RUNS[2]}.parquet").read_bytes()
    (d / "truncated.parquet").write_bytes(good[: len(good) // 2])
    (sub / "notes.txt").write_text("not an input: left out of the directory's logs")
    return d


def _summary(outdir: Path) -> dict[str, dict]:
    rows = pq.read_table(outdir / "campaign.parquet").to_pylist()
    return {Path(r["log"]).name if "car2" not in r["log"] else "car2/" + Path(r["log"]).name: r
            for r in rows}


def test_campaign_on_a_local_cluster_of_two_workers(logs, tmp_path, capsys, scenario_run,
                                                    monkeypatch):
    out = tmp_path / "out"
    rc = main(["replay", str(logs), "-o", str(out), "--workers", "2", "--quiet"])
    assert rc == 3  # three logs failed; every other one was written
    rows = _summary(out)
    assert len(rows) == 7
    for name in ("garbage.log", "empty.csv", "truncated.parquet"):
        assert rows[name]["status"] == "failed" and rows[name]["error"]
    assert "empty file" in rows["empty.csv"]["error"]
    assert "Parquet" in rows["truncated.parquet"]["error"]
    # the estimates are the in-process replay's, and scored against the truth they carry
    for name in RUNS:
        row = rows[f"{name}.csv" if name != RUNS[2] else f"{name}.parquet"]
        assert row["status"] == "ok", row
        est = read_table(row["output"])
        cols = read_table(row["log"])  # as written: a CSV keeps 6 significant digits
        ref = estimate_columns(cols)
        np.testing.assert_array_equal(est["F_hat_fl"], ref["F_hat_fl"])
        assert row["f_rmse"] == pytest.approx(score(ref, cols).f_rmse)
        valid = np.mean(ref["health_fl"].astype(np.int64) & Health.VALID != 0)
        assert row["valid_fl"] == pytest.approx(valid) and row["samples"] == len(ref["t"])
    # the candump log: frames counted, none rejected, and the speed as good as the columns'
    bus = rows["car2/paper_braking.log"]
    assert bus["status"] == "ok" and bus["frames"] > bus["samples"] > 4000
    assert sum(bus[f"rejected_{r}"] for r in ("crc", "counter", "length", "range")) == 0
    outputs = {bus["output"], rows["paper_braking.csv"]["output"]}  # two logs of one name
    assert len(outputs) == 2 and all(Path(o).is_file() for o in outputs)
    text = capsys.readouterr()
    assert "paper_braking.csv" in text.out and "3 failed" in text.out
    assert sum(1 for line in text.err.splitlines() if ": ok: " in line) == 4  # a line a log
    csv_rows = (out / "campaign.csv").read_text().splitlines()
    assert len(csv_rows) == 8 and csv_rows[0].startswith('"log","status"')

    # again: every output is newer than its log, nothing is redone, the results are kept,
    # and no cluster is started for logs that are all up to date (but the failed ones)
    t0 = {p.name: p.stat().st_mtime for p in out.glob("*.est.parquet")}
    import tireobs_can.offline.fleet as fleet

    real = fleet.run_campaign
    asked: list[int] = []

    def counting(logs_, *a, **k):
        asked.append(len(logs_))
        return real(logs_, *a, **k)
    monkeypatch.setattr(fleet, "run_campaign", counting)
    main(["replay", str(logs), "-o", str(out), "--workers", "1", "--quiet"])
    assert asked == [3], asked  # the three failed logs only
    again = _summary(out)
    assert again["abs_cycling.csv"]["status"] == "skipped"
    assert again["abs_cycling.csv"]["f_rmse"] == rows["abs_cycling.csv"]["f_rmse"]
    assert {p.name: p.stat().st_mtime for p in out.glob("*.est.parquet")} == t0
    # a log that changed is redone; --force redoes them all
    time.sleep(0.01)
    os.utime(logs / "abs_cycling.csv")
    main(["replay", str(logs), "-o", str(out), "--workers", "1", "--quiet"])
    assert _summary(out)["abs_cycling.csv"]["status"] == "ok"
    assert _summary(out)["paper_braking.csv"]["status"] == "skipped"
    main(["replay", str(logs), "-o", str(out), "--workers", "1", "--quiet", "--force"])
    assert _summary(out)["paper_braking.csv"]["status"] == "ok"
    # other parameters, the fixed-point observer: other estimates, so every log is redone
    cfg = tmp_path / "r33.yaml"
    cfg.write_text("observer: {radius: 0.33}\n")
    main(["replay", str(logs), "-o", str(out), "--workers", "1", "--quiet", "--config", str(cfg)])
    other = _summary(out)["paper_braking.csv"]
    assert other["status"] == "ok" and other["f_rmse"] > 10 * rows["paper_braking.csv"]["f_rmse"]
    main(["replay", str(logs), "-o", str(out), "--workers", "1", "--quiet", "--config", str(cfg)])
    assert _summary(out)["paper_braking.csv"]["status"] == "skipped"
    main(["replay", str(logs), "-o", str(out), "--workers", "1", "--quiet", "--fixed"])
    fixed = _summary(out)["paper_braking.csv"]
    assert fixed["status"] == "ok" and fixed["f_rmse"] == pytest.approx(
        rows["paper_braking.csv"]["f_rmse"], abs=0.5)


def test_campaign_on_a_scheduler_and_workers_started_apart(logs, tmp_path):
    dask = shutil.which("dask") or str(Path(sys.executable).with_name("dask"))
    sched_file = tmp_path / "scheduler.json"
    procs = [subprocess.Popen([dask, "scheduler", "--no-dashboard", "--port", "0",
                               "--scheduler-file", str(sched_file)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        for _ in range(200):
            if sched_file.is_file() and sched_file.stat().st_size:
                break
            time.sleep(0.1)
        address = json.loads(sched_file.read_text())["address"]
        procs += [subprocess.Popen([dask, "worker", "--nthreads", "1", "--no-dashboard",
                                    "--scheduler-file", str(sched_file)],
                                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
                  for _ in range(2)]
        out = tmp_path / "out"
        inputs = [str(logs / "paper_braking.csv"), str(logs / "abs_cycling.csv")]
        assert main(["replay", *inputs, "-o", str(out), "--scheduler", address,
                     "--format", "csv", "--quiet"]) == 0
        rows = _summary(out)
        assert [r["status"] for r in rows.values()] == ["ok", "ok"]
        est = read_table(out / "paper_braking.est.csv")
        assert len(est["t"]) == 5001 and np.isfinite(est["v_hat"]).all()
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            p.wait(timeout=30)


def test_unreachable_scheduler_and_unwritable_outdir_are_one_line_each(logs, tmp_path, capsys):
    rc = main(["replay", str(logs / "abs_cycling.csv"), "-o", str(tmp_path / "o"),
               "--scheduler", "tcp://127.0.0.1:9"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 5 and len(err) == 1 and "cannot reach the Dask scheduler" in err[0]
    blocker = tmp_path / "file"
    blocker.write_text("")
    rc = main(["replay", str(logs / "abs_cycling.csv"), "-o", str(blocker / "out")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 3 and len(err) == 1 and "cannot write" in err[0]
    rc = main(["replay", str(tmp_path / "nothing-*.log"), "-o", str(tmp_path / "o2")])
    assert rc == 2 and "no logs" in capsys.readouterr().err
    rc = main(["replay", str(logs / "abs_cycling.csv"), "-o", str(tmp_path / "est.txt")])
    assert rc == 2 and "unknown output format .txt" in capsys.readouterr().err
    assert not (tmp_path / "est.txt").exists()


def test_discover_and_name_the_outputs(logs, tmp_path):
    found = discover([str(logs), str(logs / "*.csv")])
    names = [p.name for p in found]
    assert "notes.txt" not in names and len(found) == len(set(found)) == 7
    outs = output_paths(found, tmp_path, "mf4")
    assert len({p.name for p in outs}) == 7 and all(p.suffix == ".mf4" for p in outs)


def test_mf4_estimates_read_back_in_asammdf(tmp_path, scenario_run):
    asammdf = pytest.importorskip("asammdf")
    est = estimate_columns(scenario_run("paper_braking"))
    write_estimates(tmp_path / "e.mf4", est)
    mdf = asammdf.MDF(str(tmp_path / "e.mf4"))
    sig = mdf.get("F_hat_fl")
    np.testing.assert_allclose(sig.samples, est["F_hat_fl"])
    np.testing.assert_allclose(sig.timestamps, est["t"])
    assert sig.unit == "N" and mdf.get("v_hat").unit == "m/s"
    health = mdf.get("health_fl")  # the byte of bits, its bits named
    assert health.samples.dtype == np.uint8 and "64 UNCONVERGED" in health.comment
    np.testing.assert_array_equal(health.samples, est["health_fl"])
    mdf.close()


def test_parquet_estimates_carry_units_and_the_health_bits(tmp_path, scenario_run):
    pq = pytest.importorskip("pyarrow.parquet")
    est = estimate_columns(scenario_run("paper_braking"))
    write_estimates(tmp_path / "e.parquet", est)
    schema = pq.read_schema(tmp_path / "e.parquet")
    units = {f.name: (f.metadata or {}).get(b"unit", b"").decode() for f in schema}
    assert units["F_hat_fl"] == "N" and units["v_hat"] == "m/s" and units["t"] == "s"
    assert b"128 DEAD_RECKONED" in schema.metadata[b"health_bits"]
    assert str(schema.field("health_fl").type) == "uint8"


def test_campaign_figures_and_no_progress_left_behind(logs, tmp_path):
    pytest.importorskip("matplotlib")
    out = tmp_path / "out"
    main(["replay", str(logs / "paper_braking.csv"), str(logs / "garbage.log"), "-o", str(out),
          "--workers", "1", "--plot", "--quiet"])
    rows = _summary(out)
    figure = Path(rows["paper_braking.csv"]["figure"])
    assert figure.is_file() and figure.stat().st_size > 10_000
    assert (out / "campaign.png").stat().st_size > 10_000
    assert rows["garbage.log"]["figure"] == "" and not (out / ".progress").exists()


def test_options_reach_the_workers(logs, tmp_path, scenario_run):
    """--fixed runs the fixed-point observers in the workers too."""
    out = tmp_path / "out"
    main(["replay", str(logs / "paper_braking.csv"), str(logs / "abs_cycling.csv"),
          "-o", str(out), "--workers", "1", "--fixed", "--quiet"])
    est = read_table(out / "paper_braking.est.parquet")
    ref = estimate_columns(read_table(logs / "paper_braking.csv"), fixed=True)
    np.testing.assert_array_equal(est["F_hat_fl"], ref["F_hat_fl"])
    assert ReplayOptions(fixed=True) != ReplayOptions()


def test_progress_bars_follow_the_workers_marks(tmp_path, monkeypatch, capsys):
    """On a terminal: a bar over the logs, and one for each mark a worker leaves."""
    pytest.importorskip("tqdm")
    from tireobs_can.cli import replay

    monkeypatch.setattr(sys.stderr, "isatty", lambda: True)
    marks = tmp_path / ".progress"
    marks.mkdir()
    show = replay.Progress(2, quiet=False, outdir=tmp_path)
    (marks / "a.est.parquet").write_text("0.5000 3.0")
    time.sleep(1.2)
    assert set(show.logs) == {"a.est.parquet"} and show.logs["a.est.parquet"].bar.n == 50.0
    (marks / "a.est.parquet").unlink()
    show.row({"log": "a.log", "status": "ok"})
    time.sleep(1.2)
    assert not show.logs and show.bar.n == 1
    show.close()
    quiet = replay.Progress(1, quiet=True, outdir=tmp_path)
    quiet.row({"log": "b.log", "status": "failed", "error": "empty file"})
    quiet.close()
    assert "b.log: failed: empty file" in capsys.readouterr().err


def test_figures_an_engineer_reads(tmp_path, scenario_run):
    """Every wheel's force, not-VALID shading on every panel, no legend entry for an empty
    series, the vehicle in the title; the campaign's RMSE on log axes across decades, logs
    without truth said, failed ones marked."""
    pytest.importorskip("matplotlib")
    import matplotlib.pyplot as plt

    from tireobs_can.offline import plot

    saved: list = []
    real = plt.Figure.savefig

    def keep(fig, *a, **k):
        saved.append(fig)
        return real(fig, *a, **k)
    plt.Figure.savefig = keep
    try:
        cols = scenario_run("wet_lock")
        est = {**estimate_columns(cols), **{k: v for k, v in cols.items() if "_true" in k}}
        est["F_hat_rr"] = np.full_like(est["F_hat_rr"], np.nan)  # one wheel without a force
        plot.plot_run(est, est, tmp_path / "run.png", title="wet_lock, vehicle tireobs")
        rows = [{"log": "a.csv", "status": "ok", "v_valid": 0.9, "f_rmse": 1.6,
                 "v_rmse": 0.04, **{f"valid_{w}": 0.9 for w in plot.WHEELS}},
                {"log": "b.csv", "status": "ok", "v_valid": 0.3, "f_rmse": 756.0,
                 "v_rmse": 1.8, **{f"valid_{w}": 0.3 for w in plot.WHEELS}},
                {"log": "c.log", "status": "ok", "v_valid": 0.8, "f_rmse": math.nan,
                 "v_rmse": math.nan, **{f"valid_{w}": 0.8 for w in plot.WHEELS}},
                {"log": "d.log", "status": "failed", "v_valid": math.nan, "f_rmse": math.nan,
                 "v_rmse": math.nan, **{f"valid_{w}": math.nan for w in plot.WHEELS}}]
        plot.plot_campaign(rows, tmp_path / "campaign.png")
    finally:
        plt.Figure.savefig = real
    run_fig, camp_fig = saved
    assert run_fig._suptitle.get_text() == "wet_lock, vehicle tireobs"
    forces = [ax for ax in run_fig.axes if ax.get_ylabel().startswith("force")]
    assert [ax.get_ylabel() for ax in forces] == [f"force {w} (N)" for w in plot.WHEELS]
    for ax in [*forces, run_fig.axes[1]]:  # each force panel and the speed: shaded
        labels = ax.get_legend_handles_labels()[1]
        assert "not VALID" in labels, (ax.get_ylabel(), labels)
    assert "estimated" not in forces[3].get_legend_handles_labels()[1]  # the empty series
    assert "estimated" in forces[0].get_legend_handles_labels()[1]
    f_ax, v_ax = camp_fig.axes[1], camp_fig.axes[2]
    assert f_ax.get_xscale() == "log" and v_ax.get_xscale() == "log"
    assert f_ax.get_xlabel() == "F RMSE, all samples (N)"
    texts = [t.get_text() for t in f_ax.texts]
    assert "no truth" in texts and " 1.6" in texts and " 756" in texts
    names = [t.get_text() for t in camp_fig.axes[0].get_yticklabels()]
    assert "d.log  [failed]" in names and "a.csv" in names
