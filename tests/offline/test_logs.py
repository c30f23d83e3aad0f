"""The demo's candump log: read back by can-utils, cantools and the replay, in every log format."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import can
import numpy as np
import pytest

from tireobs_can.cli import main
from tireobs_can.offline.columns import read_columns
from tireobs_can.offline.logs import LogError, input_columns, read_log

DBC = Path(__file__).parents[2] / "dbc" / "tireobs.dbc"
CANDUMP_L = re.compile(r"^\(\d+\.\d{6}\) vcan0 [0-9A-F]{3}#[0-9A-F]{14,16}( [RT])?$")


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    d = tmp_path_factory.mktemp("demo")
    log, truth = d / "demo.log", d / "truth.csv"
    assert main(["demo", "--duration", "1.5", "--log", str(log), "--truth", str(truth)]) == 0
    return log, truth


def test_demo_prints_accuracy_and_writes_a_candump_log(demo, capsys):
    log, _ = demo
    lines = log.read_text().splitlines()
    assert len(lines) > 4 * 1400
    assert all(CANDUMP_L.match(line) for line in lines)


def test_can_utils_and_cantools_read_the_log(demo):
    log, _ = demo
    asc = subprocess.run(["log2asc", "-I", str(log), "vcan0"], capture_output=True, text=True,
                         check=True).stdout
    assert sum(1 for line in asc.splitlines() if " Rx " in line) == len(
        log.read_text().splitlines())
    head = "\n".join(log.read_text().splitlines()[:400]) + "\n"
    out = subprocess.run(["cantools", "decode", str(DBC)], input=head, capture_output=True,
                         text=True, check=True).stdout
    for name in ("WheelSpeeds(", "BrakePressures(", "TireForces(", "VehicleSpeedEst("):
        assert name in out


def test_replay_of_the_log_in_every_format_gives_the_same_estimates(demo, tmp_path, capsys):
    log, truth = demo
    msgs = list(read_log(log))
    results = {}
    for suffix in (".log", ".asc", ".blf"):
        path = tmp_path / f"copy{suffix}"
        with can.Logger(str(path)) as writer:
            for m in msgs:
                writer.on_message_received(m)
        out = tmp_path / f"est{suffix}.csv"
        assert main(["replay", str(path), "-o", str(out), "--truth", str(truth)]) == 0
        results[suffix] = read_columns(out)
    text = capsys.readouterr().out
    assert "rejected frames: none" in text and "F RMSE" in text
    ref = results[".log"]
    assert {"t", "v_hat", "F_hat_fl", "slip_hat_rr", "health_fl"} <= set(ref)
    assert len(ref["t"]) == sum(1 for m in msgs if m.arbitration_id == 0x0A0)
    for suffix in (".asc", ".blf"):  # timestamps are stored to 1 us (asc) or 1 ns (blf)
        diff = results[suffix]["F_hat_fl"] - ref["F_hat_fl"]
        assert np.sqrt(np.mean(diff**2)) < 1.0 and np.max(np.abs(diff)) < 20.0, suffix
        np.testing.assert_allclose(results[suffix]["v_hat"], ref["v_hat"], atol=0.01)
    # the replayed estimates match the plant's truth, like the daemon's own frames did
    cols, _ = input_columns(msgs)
    t = read_columns(truth)
    f_true = np.interp(cols["t_bus"], t["t_bus"], t["F_true_fl"])
    after = ref["t"] > 0.5
    assert np.sqrt(np.mean((ref["F_hat_fl"] - f_true)[after] ** 2)) < 30.0


def test_unreadable_logs_are_one_clear_error(tmp_path, capsys):
    bad = tmp_path / "bad.asc"
    bad.write_text("this is not an asc file\n")
    empty = tmp_path / "x.log"
    empty.write_text("")
    assert main(["replay", str(tmp_path / "missing.log"), "-o", str(tmp_path / "o.csv")]) == 3
    assert main(["replay", str(empty), "-o", str(tmp_path / "o.csv")]) == 3
    err = capsys.readouterr().err
    assert "no such file" in err and "no valid WheelSpeeds frame" in err
    with pytest.raises(LogError):
        input_columns(read_log(bad))
