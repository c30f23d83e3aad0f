"""``tireobs-can bench`` measures what it says: short runs, counts and finite figures only (the
timings themselves are benchmark figures, never asserted)."""

from __future__ import annotations

import json
import math

import pytest

from tireobs_can.cli import main
from tireobs_can.protocol.network import Network
from tireobs_can.tools import bench as benchmark


@pytest.mark.parametrize("kind", ["project C tick", "project", "naive"])
def test_live_run_across_processes_receives_and_ticks(kind):
    r = benchmark.live_run(kind, False, 2.0, "processes")
    _ticks_account_for_the_run(r, 2.0)
    for key in ("jitter_p99_us", "latency_p50_us", "latency_p99_us", "cpu_pct"):
        assert math.isfinite(r[key]) and r[key] >= 0, key
    if kind != "naive":  # WheelSpeeds and BrakePressures every ms, fewer if the plant lags
        assert r["inputs_accepted"] > 100
        assert r["tick"].startswith("C tick" if kind == "project C tick" else "Python tick")


def _ticks_account_for_the_run(r: dict, duration: float) -> None:
    """Each period of the run is a tick or a counted miss (how many are misses is the machine's
    load: a benchmark figure, not asserted)."""
    # the loop runs from its start-up to the stop: how late it starts is the machine's load
    assert r["ticks"] > 0 and 0.0 < r["seconds"] < 1.1 * duration
    periods = r["ticks"] / (1.0 - r["miss_pct"] / 100.0)
    tick = r["seconds"] / r["ticks"] / 1e-3  # the last tick's own length is not a period yet
    assert periods == pytest.approx(r["seconds"] / 1e-3, rel=0.02, abs=3 * tick + 5)


def test_live_run_in_process():
    r = benchmark.live_run("project", False, 1.5, "in-process")
    _ticks_account_for_the_run(r, 1.5)
    assert r["inputs_accepted"] > 100
    assert r["latency_p99_us"] < 100_000  # a latency was measured from real frames


def test_codec_paths_checked_equal():
    c = benchmark.codec_costs(Network(), repeat=1)
    assert c["checked equal"] is True
    assert all(v > 0 for k, v in c.items() if k != "checked equal")


def test_bench_command_writes_table_and_json(tmp_path, capsys):
    out = tmp_path / "perf.json"
    assert main(["bench", "--no-live", "--replay-hours", "0.01", "--repeat", "1",
                 "--json", str(out)]) == 0
    res = json.loads(out.read_text())
    rp = res["replay_wheel_steps_s"]
    assert rp["rows"] == 36000 and rp["wheel_steps"] == 4 * 36000
    assert all(v > 0 for v in rp.values())
    assert set(res["observer_step_us"]) == {"python float reference", "compiled kernel"}
    text = capsys.readouterr().out
    assert "| 4-wheel observer step, python float reference (us) |" in text
    assert "replay compiled kernel" in text
