"""Command line, configuration and CSV replay: results and clear errors."""

from __future__ import annotations

import numpy as np
import pytest

from firmware_sim.scenario import ScenarioError, parse_scenario
from tireobs_can.cli import main
from tireobs_can.config import ConfigError, parse_config
from tireobs_can.offline.columns import read_columns, write_columns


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
    assert set(est) == {"t", "v_hat", "F_hat", "slip_hat", "health", "mu_used", "mu_max",
                        "mu_max_lo", "mu_max_hi", "mu_state", "surface"}
    after = est["t"] >= 0.5
    assert np.sqrt(np.mean((est["F_hat"] - one["F_true"])[after] ** 2)) < 15.0


@pytest.fixture(scope="module")
def paper_log(tmp_path_factory):
    """The paper run as a log, simulated once for the tests that only need some log."""
    log = tmp_path_factory.mktemp("paper") / "r.csv"
    assert main(["simulate", "paper_braking", "-o", str(log)]) == 0
    return log


@pytest.mark.parametrize(("text", "key"), [
    ("lambda1: fast", "lambda1"),
    ("mass: -3", "mass"),
    ("gains: 1", "gains"),
    ("observer: {p9: 1}", "p9"),
    ("brake_gain: 0", "brake_gain"),
    ("fixed_point: 2", "fixed_point"),
    ("service: {tick_rate: -1}", "service.tick_rate"),
    ("service: {rt_priority: 200}", "service.rt_priority"),
    ("service: {lock_memory: 1}", "service.lock_memory"),
    ("service: {chanel: vcan0}", "service.chanel"),
    ("service: 3", "service"),
])
def test_bad_config_is_one_line_naming_the_key(tmp_path, capsys, paper_log, text, key):
    cfg = tmp_path / "c.yaml"
    cfg.write_text(text)
    capsys.readouterr()
    rc = main(["replay", str(paper_log), "-o", str(tmp_path / "e.csv"), "--config", str(cfg)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 3 and len(err) == 1 and key in err[0] and "Traceback" not in err[0]


def test_config_overrides_reach_the_observer():
    cfg = parse_config({"lambda1": 200, "observer": {"p1": 400}, "fixed_point": True})
    assert cfg.observer.lambda1 == 200 and cfg.observer.p1 == 400 and cfg.fixed_point
    with pytest.raises(ConfigError, match="theta2_min"):
        parse_config({"theta2_min": 700})


@pytest.mark.parametrize(("args", "needle"), [
    (["replay", "/nonexistent.csv", "-o", "x.csv"], "cannot read"),
    (["simulate", "no_such_scenario", "-o", "x.csv"], "no shipped scenario of that name"),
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


def test_service_config_is_parsed():
    cfg = parse_config({"service": {"channel": "can1", "interface": "virtual", "tick_rate": 500,
                                    "rt_priority": 0, "spin": 0, "dbc": None}})
    s = cfg.service
    assert (s.channel, s.interface, s.tick_rate, s.rt_priority, s.dbc) == (
        "can1", "virtual", 500.0, 0, None)


def test_daemon_runs_against_the_plant_and_its_counters_agree(tmp_path):
    """``tireobs-can run`` in the main thread (it owns the signal handlers), the plant node in a
    thread, on one in-process virtual channel."""
    import json
    import threading

    import can

    from firmware_sim.bus_node import PlantNode
    from firmware_sim.scenario import load_scenario

    cfg = tmp_path / "svc.yaml"
    cfg.write_text("service: {rt_priority: 0, lock_memory: false, log_interval: 0.5}\n")
    bus = can.Bus(interface="virtual", channel="cli-run")
    plant = PlantNode(bus, load_scenario("paper_braking"), precompute=True)
    plant.prepare()
    th = threading.Timer(0.3, plant.run, args=(threading.Event(), 1.0))  # once the daemon is up
    th.start()
    stats = tmp_path / "stats.json"
    try:
        rc = main(["run", "--interface", "virtual", "--channel", "cli-run", "--config", str(cfg),
                   "--duration", "1.6", "--stats", str(stats)])
    finally:
        th.join()
        bus.shutdown()
    assert rc == 0
    s = json.loads(stats.read_text())
    # every frame the plant sent was taken; its 1 s is a frame or a counted miss a period
    assert s["accepted"]["WheelSpeeds"] == plant.sent["WheelSpeeds"] > 0
    assert plant.sent["WheelSpeeds"] + plant.missed == pytest.approx(1000, abs=3)
    assert s["lost"] == 0 and sum(s["rejected"].values()) == 0
    # every period of the tick loop is a tick or a counted miss, in a run of about 1.6 s
    assert abs(s["ticks"] + s["deadline_misses"] - (s["elapsed_s"] - s["grid_shift_s"]) / 1e-3) <= 1
    assert 1.0 < s["elapsed_s"] < 1.6
    assert s["sent"]["TireForces"] == s["ticks"]


def test_daemon_bus_errors_exit_5_with_one_line(capsys):
    rc = main(["run", "--interface", "no_such_interface", "--channel", "x", "--duration", "0.1"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 5 and len(err) == 1 and "cannot open" in err[0]
    rc = main(["run", "--channel", "nosuchcan0", "--duration", "0.1"])  # socketcan
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 5 and len(err) == 1 and "nosuchcan0" in err[0]


def test_plant_cli_on_a_bus_reports_frames_and_faults(tmp_path):
    import json

    from tireobs_can.cli.plant import main as plant_main

    report, truth = tmp_path / "r.json", tmp_path / "t.csv"
    rc = plant_main(["--interface", "virtual", "--channel", "plant-cli", "--duration", "0.5",
                     "--fault", "drop:0.2", "--report", str(report), "--truth", str(truth)])
    assert rc == 0
    r = json.loads(report.read_text())
    # 501 samples in 0.5 s: each sent, or skipped as its time passed (a deadline missed)
    n, skipped = r["samples"], r["deadline_misses"]
    assert n + skipped == 501 and r["sent"]["WheelSpeeds"] == n
    # one DriveTorque per 10 ms, carried by the next sample sent when its own was skipped
    assert 51 - skipped // 10 <= r["sent"]["DriveTorque"] <= 51
    # a starved machine sends few samples: with n of them, none dropped has odds 0.8^n
    dropped = r["faults"].get("WheelSpeeds", {}).get("drop", 0)
    assert r["frames_on_bus"]["WheelSpeeds"] == n - dropped and (dropped > 0 or n < 40)
    cols = read_columns(truth)
    assert len(cols["t"]) == n and np.all(np.diff(cols["t_bus"]) > 0)
    assert plant_main(["--interface", "virtual", "--channel", "x", "--fault", "lava:1"]) == 3


def test_plant_cli_keeps_its_lap_and_sends_the_same_frames_from_it(tmp_path):
    import json

    from tireobs_can.cli.plant import main as plant_main

    laps = tmp_path / "laps"
    sent = []
    for run in range(2):  # computed and kept, then read back: the same lap on the bus
        report, truth = tmp_path / f"r{run}.json", tmp_path / f"t{run}.csv"
        assert plant_main(["--interface", "virtual", "--channel", "plant-laps", "--scenario",
                           "noisy_dropouts", "--duration", "0.3", "--lap-cache", str(laps),
                           "--report", str(report), "--truth", str(truth)]) == 0
        assert len(list(laps.glob("noisy_dropouts-*.npy"))) == 1
        cols = read_columns(truth)
        sent.append((json.loads(report.read_text())["samples"], cols))
    (n0, a), (n1, b) = sent
    assert n0 > 0 and n1 > 0
    for k in ("v_true", "omega_fl", "F_true_rr"):  # sample by sample, where both sent one
        common, ia, ib = np.intersect1d(np.round(a["t"], 6), np.round(b["t"], 6),
                                        return_indices=True)
        assert len(common) > 0.5 * min(n0, n1)
        assert np.array_equal(a[k][ia], b[k][ib], equal_nan=True), k


def test_a_run_longer_than_its_lap_keeps_the_lap_s_last_frames_fault_free():
    # `--duration` past the end of a lap that does not loop: the quiet end (no new fault, so
    # that each one is seen by the next frame) is the lap's, or a dropped last frame would go
    # uncounted by the receiver
    import threading

    import can

    from firmware_sim.bus_node import QUIET_END, PlantNode
    from firmware_sim.faults import FaultInjector, parse_fault
    from firmware_sim.scenario import parse_scenario
    from tireobs_can.offline.frames import estimate_frames

    sc = parse_scenario({"duration": 0.4})
    rx = can.Bus(interface="virtual", channel="plant-lap-end")
    tx = can.Bus(interface="virtual", channel="plant-lap-end")
    plant = PlantNode(tx, sc, faults=FaultInjector([parse_fault("drop:0.5")], seed=2),
                      precompute=True)
    try:
        plant.run(threading.Event(), duration=1.0)
        msgs = list(iter(lambda: rx.recv(0.0), None))
    finally:
        rx.shutdown()
        tx.shutdown()
    wheel = estimate_frames(msgs)["WheelSpeeds"]
    gaps = np.flatnonzero(np.diff(wheel["counter"]) % 16 != 1)
    assert plant.faults is not None and plant.faults.injected["WheelSpeeds"]["drop"] == len(gaps)
    assert len(gaps) > 0
    # the last gap opens before the quiet end: samples are 1 ms apart, counted from the last
    quiet = round(QUIET_END / sc.sample_period)
    assert len(wheel["counter"]) - 1 - gaps[-1] >= quiet - plant.missed - 1


@pytest.mark.parametrize("text", ["this is not a DBC", "", 'VERSION ""\n\nBU_: X\n'])
def test_broken_or_foreign_dbc_is_one_clear_error(tmp_path, capsys, text):
    dbc = tmp_path / "bad.dbc"
    dbc.write_text(text)
    rc = main(["run", "--interface", "virtual", "--channel", "x", "--dbc", str(dbc)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 3 and len(err) == 1 and "DBC" in err[0] and "Traceback" not in err[0], err
    assert main(["run", "--dbc", str(tmp_path / "missing.dbc")]) == 3
    assert "cannot read DBC" in capsys.readouterr().err
