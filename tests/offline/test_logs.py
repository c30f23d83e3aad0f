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
    from tireobs_can.protocol.network import Network

    log, truth = demo
    lines = log.read_text().splitlines()
    assert all(CANDUMP_L.match(line) for line in lines)
    # a WheelSpeeds frame for every plant sample sent (each kept its truth), the estimates too
    net = Network()
    ids = [line.split()[2].split("#")[0] for line in lines]
    n = len(read_columns(truth)["t"])
    assert ids.count(f"{net['WheelSpeeds'].frame_id:03X}") == n > 0
    assert ids.count(f"{net['TireForces'].frame_id:03X}") > n / 4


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
    for suffix in (".asc", ".blf"):  # times stored to 1 us (asc: from the start) or 1 ns (blf)
        for key in ("t", "v_hat", "F_hat_fl", "slip_hat_rr", "health_fl"):
            np.testing.assert_array_equal(results[suffix][key], ref[key], err_msg=suffix)
    # the replayed estimates match the plant's truth, like the daemon's own frames did
    cols, _ = input_columns(msgs)
    t = read_columns(truth)
    rows = cols["t_bus"][cols["wheel_speed_row"] == 1.0]
    f_true = np.interp(rows, t["t_bus"], t["F_true_fl"])
    after = ref["t"] > 0.5
    # (a live recording: on a starved machine the plant's frames leave late in bursts, and
    # the estimates of those samples are worse; the bulk is not: 2-4 N median quiet or busy)
    err = np.abs(ref["F_hat_fl"] - f_true)[after]
    assert np.median(err) < 10.0 and np.sqrt(np.mean(err**2)) < 60.0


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


def test_a_log_at_production_rates_replays_each_input_at_its_own_frame_time(scenario_run):
    """Wheel speeds every 10 ms, brake pressures every 10 ms 5 ms later, drive torques 2 ms after
    the wheel speeds: the replay applies each at its own frame's time, as the daemon's 1 kHz tick
    does (before, each pressure waited for the next wheel-speed frame: F RMSE 11.0 N from the log
    against 6.6 N from the same frames on the daemon's 1 ms grid; now 6.6 N)."""
    from tireobs_can.offline.estimation import estimate_columns
    from tireobs_can.protocol.network import Network

    net = Network()
    cols = scenario_run("paper_braking")
    t, n = cols["t"], len(cols["t"])
    wheels = ("FL", "FR", "RL", "RR")
    plan = {"WheelSpeeds": ("omega", 0, "WheelSpeed"), "BrakePressures":
            ("brake_pressure", 5, "BrakePressure"), "DriveTorque": ("drive_torque", 2,
                                                                    "DriveTorque")}
    frames, grid = [], {"t": t, "F_true_fl": cols["F_true_fl"]}
    for name, (column, phase, signal) in plan.items():
        rows = np.arange(phase, n, 10)
        for k, row in enumerate(rows):
            values = {f"{signal}_{w}": float(cols[f"{column}_{w.lower()}"][row]) for w in wheels}
            data = net[name].encode(values, counter=k)
            frames.append(can.Message(timestamp=1.8e9 + t[row], arbitration_id=net[name].frame_id,
                                      is_extended_id=False, data=data))
        for w in wheels:  # the daemon's view: each value at its own frame's 1 ms tick
            col = np.full(n, np.nan)
            col[rows] = [net[name].decode(f.data)[f"{signal}_{w}"] for f in frames[-len(rows):]]
            grid[f"{column}_{w.lower()}"] = col
    frames.sort(key=lambda m: m.timestamp)
    log_cols, inputs = input_columns(frames, net)
    assert inputs.rejected_total == 0 and log_cols["wheel_speed_row"].sum() == len(
        np.arange(0, n, 10))

    def f_rmse(est, truth_rows):
        after = est["t"] > 0.5
        return float(np.sqrt(np.mean((est["F_hat_fl"] - truth_rows)[after] ** 2)))

    est_log = estimate_columns(log_cols)
    ws = log_cols["wheel_speed_row"] == 1.0
    truth_log = np.interp(log_cols["t_bus"] - 1.8e9, t, cols["F_true_fl"])
    on_log = f_rmse({k: v[ws] for k, v in est_log.items()}, truth_log[ws])
    est_grid = estimate_columns(grid)
    at = np.arange(0, n, 10)
    on_grid = f_rmse({k: v[at] for k, v in est_grid.items()}, cols["F_true_fl"][at])
    assert on_log < 1.2 * on_grid + 1.0, (on_log, on_grid)
