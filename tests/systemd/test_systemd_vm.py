"""The units under a real systemd: a VM with systemd as PID 1 (tests/systemd/systemd_vm.py).

Two boots of one image: the first installs the units as docs/deploy.md says and exercises them
one after the other (start and READY, the watchdog, kill -9, a bad configuration, the sandbox,
the real-time drop-in, SIGTERM and stop), then installs the networkd files; the second boots
with vcan0 from those files alone and the enabled units started by the boot. Each check is its
own test case on what the guest saw. ``TIREOBS_SKIP_VCAN=1`` opts out (CI never sets it); an image
that cannot be built or booted fails with the reason.
"""

from __future__ import annotations

import os
import re
import sys
from pathlib import Path

import numpy as np
import pytest

from tireobs_can.offline.frames import estimate_frames
from tireobs_can.offline.logs import read_log
from tireobs_can.protocol.network import Network
from tireobs_can.tools.bench.rates import SPEED_BOUND

sys.path.insert(0, str(Path(__file__).parent))
import systemd_vm

pytestmark = pytest.mark.vcan  # a VM boot: `pytest -m "not vcan"` skips it
SKIP = os.environ.get("TIREOBS_SKIP_VCAN") == "1"
NET = Network()
WATCHDOG_SEC, RESTART_SEC = 2.0, 1.0  # systemd/tireobs-estimator.service
SLACK = 2.0  # s: systemd's own reaction and a fork under the emulated CPU


@pytest.fixture(scope="module")
def boots() -> dict[str, dict]:
    if SKIP:
        pytest.skip("TIREOBS_SKIP_VCAN=1: the VM tests were opted out")
    try:
        boots = systemd_vm.boot_twice()
    except (RuntimeError, OSError) as err:
        pytest.fail(f"the systemd VM could not be built or booted: {err}")
    for stage, results in boots.items():  # the guest's steps, at its uptime (s)
        print(f"\nsystemd VM, {stage} boot:\n  " + "\n  ".join(results.get("steps", [])))
    return boots


def _stage(boots: dict[str, dict], stage: str) -> dict:
    results = boots[stage]
    assert "error" not in results, (results.get("error"), results.get("journal_tail"))
    assert results["pid1"] == "systemd", results["pid1"]
    return results


@pytest.fixture(scope="module")
def units(boots) -> dict:
    return _stage(boots, "units")


@pytest.fixture(scope="module")
def networkd(boots) -> dict:
    return _stage(boots, "networkd")


def _speed_errors(t: np.ndarray, v: np.ndarray, truth: dict[str, np.ndarray],
                  age: float = 0.3, dense: float = 0.05) -> np.ndarray:
    """Each speed frame against the plant's true speed at the time its inputs were sent (at
    most ``age`` s before the frame: the guest's 200 ms staleness budget and a tick): the
    closest true value in that window. NaN where the truth frames there are further than
    ``dense`` s apart (not known), so a gap in the truth is never read as a truth."""
    tt, vt = truth["t_bus"], truth["VehicleSpeedTrue"]
    out = np.full(len(t), np.nan)
    for k, (tk, vk) in enumerate(zip(t, v)):
        window = (tt >= tk - age) & (tt <= tk)
        times = tt[window]
        if len(times) >= 2 and tk - times[-1] <= dense and np.max(np.diff(times)) <= dense \
                and times[0] - (tk - age) <= dense:
            out[k] = np.min(np.abs(vt[window] - vk))
    return out


def _frames(path: str) -> dict[str, dict[str, np.ndarray]]:
    return estimate_frames(read_log(path), NET)


def test_units_start_and_the_estimator_is_active_only_after_ready(units):
    assert units["install"] == [0, 0, 0, 0]
    assert units["vcan_start"] == 0 and "vcan" in units["vcan_link"]
    assert "qlen 1000" in units["vcan_link"]
    assert units["plant_start"] == 0
    start = units["start"]
    # Type=notify: "activating/start" (after the probe's start-pre) until READY=1, then
    # "active/running"
    assert units["plant_first_frame"] >= 0, "the plant sent nothing"
    states = [s for s in start["states"] if s != "activating/start-pre"]
    assert states == ["activating/start", "active/running"], start
    # the wheel's install (docs/deploy.md) runs the one compiled kernel, not the reference
    assert any("compiled fixed-point kernel" in line for line in units["start_line"]), \
        units["start_line"]
    assert "ticks/s" in units["status_text"] and "deadline misses" in units["status_text"]
    assert "Status: \"" in units["systemctl_status"] and "ticks/s" in units["systemctl_status"]


def test_candump_sees_estimates_that_decode_and_match_the_plant(units):
    """What the running unit sends decodes, and what it sends VALID matches the plant. How
    much of it is VALID is not judged here: on the wall clock that is the CPU the emulated
    guest gets (a busy host's run ticked so slowly that no speed was VALID in 12 s, honestly:
    samples further apart than any design are UNCONVERGED); the vcan VM's lockstep runs hold
    the share VALID to the native bounds."""
    frames = _frames(units["files"]["candump.log"])
    forces, speed, truth = (frames[n] for n in ("TireForces", "VehicleSpeedEst",
                                                "VehicleSpeedRef"))
    _estimates_flow(frames)
    ok = np.isfinite(speed["VehicleSpeed"])
    err = _speed_errors(speed["t_bus"][ok], speed["VehicleSpeed"][ok], truth)
    # Inside the VALID bound (1 m/s), against the plant's speed when the estimate's inputs
    # were sent: in a starved guest an estimate leaves up to a staleness budget after its
    # wheel speed (0.10 m/s on earlier runs at a plain interpolation, 0.48 at 18 ticks a
    # second). A busy host's run had 2 s without truth frames across the lap's restart, where
    # a plain interpolation made a 'truth' of 15 m/s for a car at a standstill.
    print(f"\nsystemd VM: {ok.sum()} of {len(ok)} speed frames VALID, {np.isfinite(err).sum()}"
          f" scored: RMSE {np.sqrt(np.nanmean(err**2)) if np.isfinite(err).any() else 0:.3f}")
    if np.isfinite(err).any():
        assert np.sqrt(np.nanmean(err**2)) < SPEED_BOUND, err
    # a force sent VALID is inside the observer's physical bound (1.3 Fz, Fz 4 kN)
    valid_force = np.concatenate([forces[f"TireForce_{w}"] for w in ("FL", "FR", "RL", "RR")])
    assert np.all(np.abs(valid_force[np.isfinite(valid_force)]) <= 1.3 * 4000 + 4)


def _estimates_flow(frames: dict[str, dict[str, np.ndarray]]) -> None:
    """The estimator's frames are on the bus and pass their CRC (a few, whatever the rate)."""
    for name in ("TireForces", "VehicleSpeedEst", "EstimatorStatus"):
        f = frames[name]
        assert len(f.get("t_bus", ())) >= 5 and np.all(f["crc_ok"] == 1), name


def test_a_stalled_daemon_is_killed_by_the_watchdog_and_restarted(units):
    w = units["watchdog"]
    assert int(w["restarts_after"]) == int(w["restarts_before"]) + 1, w
    assert any("atchdog timeout" in line for line in w["journal"]), w["journal"]
    # SIGSTOP at 0: killed after WatchdogSec, started again RestartSec later
    assert w["seconds_to_restart"] <= WATCHDOG_SEC + RESTART_SEC + SLACK, w
    assert w["seconds_to_restart"] >= WATCHDOG_SEC, w
    _estimates_flow(_frames(units["files"]["candump-watchdog.log"]))  # resumed


def test_a_killed_daemon_is_restarted(units):
    k = units["kill9"]
    assert int(k["restarts_after"]) == int(k["restarts_before"]) + 1, k
    assert k["seconds_to_restart"] <= RESTART_SEC + SLACK, k
    assert k["states"][-1] == "active/running"


def test_a_bad_config_exits_3_stays_stopped_and_the_journal_names_the_key(units):
    b = units["bad_config"]
    assert b["props"]["ActiveState"] == "failed", b
    assert b["props"]["ExecMainStatus"] == "3", b
    # RestartPreventExitStatus=2 3: no automatic restart (a manual restart resets the count)
    assert int(b["props"]["NRestarts"]) in (0, int(b["restarts_before"])), b
    assert any("bogus_key_for_the_test" in line for line in b["journal"]), b
    assert units["after_bad_config"]["ActiveState"] == "active"  # the good config runs again


def test_stop_sends_stopping_logs_the_summary_exits_0_and_leaves_nothing(units):
    term = units["sigterm"]
    # only STOPPING=1 turns a running service "deactivating" before its process has ended;
    # when the guest polls too slowly to see that, systemd's debug log names the notification
    assert any(s.startswith("deactivating") for s in term["states"]) or term["stopping"], term
    assert term["props"]["ActiveState"] == "inactive" and term["props"]["Result"] == "success"
    assert term["props"]["ExecMainStatus"] == "0" and term["summary"], term
    assert term["left"] == ""
    stop = units["stop"]
    assert stop["rc"] == 0 and stop["props"]["ActiveState"] == "inactive", stop
    assert stop["props"]["Result"] == "success" and stop["props"]["MainPID"] == "0"
    assert stop["summary"] and stop["left"] == "", stop
    assert '"ticks"' in units["stats_file"]  # last-run.json in the state directory


def test_the_running_daemon_is_sandboxed_as_the_unit_says(units):
    h = units["hardening"]
    assert 61184 <= h["uid"] <= 65519, h  # DynamicUser's range
    assert h["user"] not in ("root", "") and int(h["cap_eff"], 16) == 0, h
    probe = " ".join(h["probe"])
    assert "AF_INET refused" in probe and "AF_CAN ok" in probe, h["probe"]
    assert "SCHED_OTHER" in h["sched"]
    # the running unit (with the probe's drop-in) against the file alone: measured 1.0 and 1.1
    assert abs(float(h["exposure_running"]) - float(h["exposure_offline"])) <= 0.15, h
    assert float(h["exposure_running"]) <= 2
    rt = units["realtime"]
    assert re.search(r"SCHED_FIFO\b", rt["sched"]) and "priority: 50" in rt["sched"], rt
    assert rt["vmlck_kb"] > 0 and int(rt["cap_eff"], 16) == 0, rt
    assert any("SCHED_FIFO priority 50, memory locked" in ln for ln in rt["start_line"]), rt
    assert abs(float(rt["exposure_running"]) - float(h["exposure_offline"])) <= 0.15, rt


def test_a_boot_with_the_shipped_networkd_files_alone_has_vcan0(networkd):
    link = networkd["vcan_link"]
    assert "vcan" in link and "qlen 1000" in link and ",UP" in link, link
    assert networkd["networkd"] == "active"
    assert re.search(r"^vcan\b", networkd["module"], re.M)  # modules-load.d
    assert networkd["oneshot"] != 0  # the oneshot is not there
    assert networkd["start"]["states"][-1] == "active/running", networkd["start"]
    _estimates_flow(_frames(networkd["files"]["candump.log"]))
