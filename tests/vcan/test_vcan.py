"""End to end on a real SocketCAN vcan0: plant emulator, estimator daemon and ``candump -L`` as
separate processes through their installed entry points, checked from the candump log.

Where this kernel has CAN (Ubuntu runners, vehicle computers) the tests run here, on vcan0
(created if missing, which needs root). Where it has none, ``test_vcan_in_vm`` boots a small
QEMU VM with a Debian kernel that has CAN, on this machine's own filesystem, and runs these same
tests inside it (``tests/vcan/vcan_vm.py``). ``TIREOBS_SKIP_VCAN=1`` opts out (CI never sets it).
In the VM, whose emulated CPU gets what the host leaves it, the runs are in lockstep: the plant
(``--lockstep``) and the daemon (``--clock bus``) are paced by the bus, not the wall clock
(docs/can.md#lockstep), so every count, check and estimate is the same as on a fast machine and
is asserted with the native bounds; ``TIREOBS_VCAN_LOCKSTEP=1`` asks for it natively too. The
runs whose fault is time itself (link down and up, the interface deleted, SIGSTOP) stay on the
wall clock, at 100 Hz in the VM, and are judged by what happened, not by how many ticks the
guest managed. Timing figures come from native runs and ``tireobs-can bench``.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from tireobs_can.core.types import Health
from tireobs_can.offline.columns import read_columns
from tireobs_can.offline.frames import estimate_frames
from tireobs_can.offline.logs import read_log
from tireobs_can.offline.scoring import score_frames
from tireobs_can.protocol.network import Network

sys.path.insert(0, str(Path(__file__).parent))
import vcan_vm

IN_VM = os.environ.get("TIREOBS_IN_VM") == "1"
SKIP = os.environ.get("TIREOBS_SKIP_VCAN") == "1"
CHANNEL = os.environ.get("TIREOBS_VCAN", "vcan0")
LOCKSTEP = IN_VM or os.environ.get("TIREOBS_VCAN_LOCKSTEP") == "1"
RATE = 1000.0  # plant and daemon, in lockstep too
WALL_VM_RATE = 100.0  # the wall-clock fault run in the VM: what an emulated guest can hold
LAPS = os.environ.get("TIREOBS_VCAN_LAPS")  # in the VM: the plant's laps, the host's first
LOCKSTEP_SCENARIOS = ("paper_braking", "traction_dry")  # the lockstep runs' (at 1 ms)
WALL_SCENARIO = "abs_cycling"  # the wall-clock fault run's
F_BOUND, V_BOUND, VALID_BOUND = 60.0, 0.3, 0.98  # N, m/s, share of frames sent VALID
NATIVE, WHY_NOT_NATIVE = (False, "opted out") if SKIP else vcan_vm.native_vcan(CHANNEL)
NET = Network()
pytestmark = pytest.mark.vcan  # slow (processes on a bus, or the VM): `pytest -m "not vcan"`
FAULTS = ("crc", "counter", "duplicate", "dlc", "drop", "delay")
# candump is no party to the lockstep: where the guest's CPU starves it, the bus runs on and its
# socket's default 212 kB (some 280 frames) overflowed, 4 frames lost in one CI run. 8 MiB (as
# root, SO_RCVBUFFORCE; else rmem_max, said on stderr) holds some 10 000 frames, 1 s of the bus.
CANDUMP = ("candump", "-L", "-r", str(8 << 20))


@pytest.fixture(scope="module")
def vcan() -> str:
    if SKIP:
        pytest.skip("TIREOBS_SKIP_VCAN=1: the vcan tests were opted out")
    if not NATIVE:
        if IN_VM:
            pytest.fail(f"inside the VM and still no vcan: {WHY_NOT_NATIVE}")
        pytest.skip(f"{WHY_NOT_NATIVE}: these tests run inside the VM (test_vcan_in_vm)")
    return CHANNEL


def entry_point(name: str) -> str:
    """The installed console script (next to this interpreter first, as in a venv)."""
    local = Path(sys.executable).parent / name
    found = str(local) if local.exists() else shutil.which(name)
    assert found, f"{name} is not installed (pip install -e .)"
    return found


def wall_rate() -> float:
    """The rate of the wall-clock runs: 1 kHz natively, 100 Hz in the emulated guest."""
    return WALL_VM_RATE if IN_VM else RATE


def estimator_config(tmp: Path, wall: bool = False) -> Path:
    """The default observer and service (lockstep runs: as natively); a wall-clock run in the
    VM, whose guest stalls for up to 100 ms at times, at 100 Hz with budgets of 200 ms."""
    cfg = tmp / "estimator.yaml"
    slow = wall and IN_VM
    svc = f"{{tick_rate: {wall_rate() if wall else RATE}, log_interval: 2.0" \
        f"{', stale_cycles: 200' if slow else ''}}}"
    cfg.write_text(("observer: {stale_after: 0.2}\n" if slow else "") + f"service: {svc}\n")
    return cfg


def plant_command(channel: str, scenario: str, laps: Path, wall: bool = False) -> list[str]:
    """The plant emulator: in lockstep at 1 kHz, on the wall clock at :func:`wall_rate`; in the
    VM its lap precomputed and kept in ``TIREOBS_VCAN_LAPS`` (else ``laps``): half a minute of
    the emulated guest's CPU for each lap it computes."""
    assert scenario in (WALL_SCENARIO if wall else (*LOCKSTEP_SCENARIOS, VEHICLE_SCENARIO)), \
        "a scenario the VM's laps are computed for"
    cmd = [entry_point("tireobs-plant"), "--channel", channel, "--scenario", scenario]
    rate = wall_rate() if wall else RATE
    if rate < 1000:
        cmd += ["--sample-period", f"{1e3 / rate:g}"]
    if IN_VM:
        cmd += ["--lap-cache", LAPS or str(laps)]
    if LOCKSTEP and not wall:
        cmd += ["--lockstep"]
    return cmd


def laps_for_the_guest(directory: Path) -> None:
    vcan_vm.plant_laps(directory, LOCKSTEP_SCENARIOS, 1.0 / RATE)
    vcan_vm.plant_laps(directory, (WALL_SCENARIO,), 1.0 / WALL_VM_RATE)
    vcan_vm.plant_laps(directory, (VEHICLE_SCENARIO,), 1.0 / RATE, VEHICLES)  # on each car


def daemon_command(channel: str, cfg: Path, stats: Path, wall: bool = False) -> list[str]:
    return [entry_point("tireobs-can"), "run", "--channel", channel, "--config", str(cfg),
            "--stats", str(stats), *(["--clock", "bus"] if LOCKSTEP and not wall else [])]


class Run:
    """candump, the daemon and the plant on the bus, stopped the way a user stops them; in
    lockstep the plant ends after ``duration`` s of its own time, every sample sent."""

    def __init__(self, tmp: Path, channel: str, duration: float, faults: tuple[str, ...] = (),
                 vehicle: str | None = None, scenario: str = "paper_braking",
                 plant_args: tuple[str, ...] = ()):
        """``faults``: fault specs (a bare kind: at 0.02 per frame); ``vehicle``: plant and
        daemon in that car's format."""
        self.tmp, self.channel = tmp, channel
        self.log, self.truth = tmp / "candump.log", tmp / "truth.csv"
        self.stats, self.report = tmp / "stats.json", tmp / "report.json"
        cfg = estimator_config(tmp)
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        daemon_log = tmp / "daemon.log"
        car = ("--vehicle", vehicle) if vehicle else ()
        with open(self.log, "w") as dump, open(daemon_log, "w") as daemon_err:
            self.candump = subprocess.Popen([*CANDUMP, channel], stdout=dump)
            # on a car's own bus the daemon is listen-only unless asked: this bench asks
            send = ("--transmit-on-car-bus",) if vehicle else ()
            self.daemon = subprocess.Popen([*daemon_command(channel, cfg, self.stats), *car,
                                            *send], stderr=daemon_err, env=env)
            self._wait_for(daemon_log, "estimating on", 120.0)
            plant = [*plant_command(channel, scenario, tmp.parent / "laps"),
                     "--truth", str(self.truth), "--report", str(self.report), "--seed", "5",
                     *car, *plant_args]
            for f in faults:
                plant += ["--fault", f if ":" in f else f"{f}:0.02"]
            if faults or LOCKSTEP:  # a fixed length (with faults: none in the last frames,
                # so that each one is observable); in lockstep the plant's own time
                looped = ["--loop"] if not faults else []
                self.plant = subprocess.run([*plant, *looped, "--duration", str(duration)],
                                            capture_output=True, text=True,
                                            timeout=duration * 400 + 300, env=env)
            else:  # looping, stopped by SIGTERM once it has run for `duration` s
                self.plant = self._run_until_stopped([*plant, "--loop"], duration, env)
            time.sleep(0.5)  # the estimates of the last frames (in lockstep: acked already)
            self.daemon.send_signal(signal.SIGTERM)
            self.daemon_rc = self.daemon.wait(timeout=60)
            time.sleep(0.3)
            self.candump.send_signal(signal.SIGTERM)
            self.candump.wait(timeout=10)
        self.daemon_log = daemon_log.read_text()

    def _run_until_stopped(self, cmd: list[str], duration: float, env: dict
                           ) -> subprocess.CompletedProcess:
        with open(self.tmp / "plant.log", "w+") as err:
            proc = subprocess.Popen(cmd, stderr=err, env=env)
            end = time.monotonic() + 180.0
            while " 0A0#" not in self.log.read_text():  # its first frame on the bus
                assert proc.poll() is None and time.monotonic() < end, "the plant did not start"
                time.sleep(0.05)
            time.sleep(duration)
            proc.send_signal(signal.SIGTERM)
            rc = proc.wait(timeout=60)
            err.seek(0)
            return subprocess.CompletedProcess(cmd, rc, "", err.read())

    def _wait_for(self, path: Path, text: str, timeout: float) -> None:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if text in path.read_text():
                return
            if self.daemon.poll() is not None:
                break
            time.sleep(0.05)
        pytest.fail(f"the daemon did not start: {path.read_text()[-2000:]}")

    def frames(self, network: Network = NET):
        return estimate_frames(read_log(self.log), network, lockstep=LOCKSTEP)

    def lockstep_counts(self) -> None:
        """In lockstep: every sample synced, one tick a sync, nothing missed on either side."""
        if not LOCKSTEP:
            return
        report, stats = json.loads(self.report.read_text()), json.loads(self.stats.read_text())
        assert report["syncs"] == report["samples"] == stats["syncs"] == stats["ticks"], \
            (report, stats)
        assert report["deadline_misses"] == stats["deadline_misses"] == 0
        assert report["tx_errors"] == stats["tx_errors"] == 0
        assert stats["sent"]["BenchSyncAck"] == stats["syncs"]


@pytest.fixture(scope="module")
def nominal(vcan, tmp_path_factory) -> Run:
    return Run(tmp_path_factory.mktemp("vcan"), vcan, 4.0)


@pytest.fixture(scope="module")
def faulty(vcan, tmp_path_factory) -> Run:
    return Run(tmp_path_factory.mktemp("vcan-faults"), vcan, 3.0, FAULTS)


def test_vcan_processes_ran_and_stopped_cleanly(nominal):
    assert nominal.plant.returncode == 0, nominal.plant.stderr
    assert nominal.daemon_rc == 0, nominal.daemon_log
    assert "stopped:" in nominal.daemon_log
    nominal.lockstep_counts()


def test_vcan_every_message_at_its_cycle_time_with_valid_e2e(nominal):
    frames = nominal.frames()
    stats = json.loads(nominal.stats.read_text())
    report = json.loads(nominal.report.read_text())
    tick = 1.0 / RATE
    # Plant and daemon skip the periods they were late for (and count them): a message sent
    # every period comes that much less often; a slower one keeps its cycle in wall time (the
    # next period sends it), up to the same stretch where a stall outlasts the cycle.
    plant = (report["samples"] + report["deadline_misses"]) / report["samples"]
    daemon = (stats["ticks"] + stats["deadline_misses"]) / stats["ticks"]
    stretch = {"WheelSpeeds": plant, "BrakePressures": plant, "DriveTorque": plant,
               "VehicleSpeedRef": plant, "TireForces": daemon, "VehicleSpeedEst": daemon,
               "EstimatorStatus": daemon}
    for name, k in stretch.items():
        f = frames[name]
        cycle = max(tick, NET[name].cycle_time)
        lo, hi = (tick * k,) * 2 if abs(cycle - tick) < 1e-9 else (cycle, cycle * k)
        t = f["t_bus"]
        assert len(t) > 2.0 / hi, name
        steady = t[(t > t[0] + 0.2) & (t < t[-1] - 0.2)]
        assert 0.97 * lo <= np.mean(np.diff(steady)) <= 1.03 * hi, (name, lo, hi)
        assert np.all(f["crc_ok"] == 1), f"{name}: CRC"
        assert np.all(np.diff(f["counter"]) % 16 == 1), f"{name}: alive counter"
    diag = frames["EstimatorDiag"]
    assert set(diag["DiagPage"].astype(int)) == {0, 1, 2, 3, 4}


def test_vcan_estimates_match_the_plant_and_no_frame_is_lost(nominal):
    frames = nominal.frames()
    acc, valid = score_frames(frames, read_columns(nominal.truth))
    stats = json.loads(nominal.stats.read_text())
    timing = "" if LOCKSTEP else (
        f", {stats['deadline_misses']} deadline misses, tick lateness us "
        f"{stats['tick_lateness_us']}, latency us {stats['latency_us']}")
    print(f"\nvcan at {RATE:g} Hz{' in lockstep' if LOCKSTEP else ''}"
          f"{' in the VM' if IN_VM else ''}: F RMSE {acc.f_rmse:.1f} N, "
          f"v RMSE {acc.v_rmse:.3f} m/s, {valid:.1%} valid, {stats['ticks']} ticks{timing}")
    assert acc.f_rmse < F_BOUND and acc.v_rmse < V_BOUND, acc
    assert valid > VALID_BOUND, valid
    report = json.loads(nominal.report.read_text())
    for name in ("WheelSpeeds", "BrakePressures", "DriveTorque", "VehicleAccel"):
        on_bus = len(frames[name]["t_bus"])
        assert report["sent"][name] == on_bus == stats["accepted"][name], name
    assert stats["lost"] == 0 and sum(stats["rejected"].values()) == 0
    assert stats["sent"]["TireForces"] == len(frames["TireForces"]["t_bus"])
    status = frames["EstimatorStatus"]
    running = status["t_bus"] > frames["WheelSpeeds"]["t_bus"][0] + 0.5
    running &= status["t_bus"] < frames["WheelSpeeds"]["t_bus"][-1]
    healthy = np.all([status[f"Health_{w}"][running].astype(int) & Health.VALID
                      for w in ("FL", "FR", "RL", "RR")], axis=0)
    assert np.all(healthy) and np.all(status["Mode"][running] == 1)
    assert status["Mode"][-1] == 3


def test_vcan_injected_faults_are_rejected_and_reported_exactly(faulty):
    assert faulty.plant.returncode == 0 and faulty.daemon_rc == 0, faulty.plant.stderr[-2000:]
    faulty.lockstep_counts()
    report = json.loads(faulty.report.read_text())
    stats = json.loads(faulty.stats.read_text())
    # a frame the plant could not send (a full queue) would be lost without a fault: none here
    assert report["tx_errors"] == 0, report
    got = {k: 0 for k in FAULTS}
    for counts in report["faults"].values():
        for k, n in counts.items():
            got[k] += n
    assert all(got[k] > 0 for k in FAULTS), got
    rej = stats["rejected"]
    assert rej["CRC"] == got["crc"] and rej["LENGTH"] == got["dlc"]
    assert rej["COUNTER"] == got["counter"] + got["duplicate"] + got["delay"]
    assert rej["RANGE"] == 0 and rej["OTHER"] == 0
    assert stats["lost"] == got["drop"] + got["crc"] + got["counter"] + got["dlc"] + got["delay"]
    frames = faulty.frames()
    # what candump saw: the corrupted frames themselves
    inputs = [frames[n] for n in ("WheelSpeeds", "BrakePressures")]
    assert sum(int(np.sum(f["crc_ok"] == 0)) for f in inputs) == got["crc"]
    assert sum(len(f["t_bus"]) for f in inputs) == sum(
        report["frames_on_bus"][n] for n in ("WheelSpeeds", "BrakePressures"))
    diag = frames["EstimatorDiag"]
    last = {p: np.flatnonzero(diag["DiagPage"] == p)[-1] for p in (2, 3)}
    assert diag["RejectedCrc"][last[2]] == rej["CRC"]
    assert diag["RejectedCounter"][last[2]] == rej["COUNTER"]
    assert diag["RejectedLength"][last[2]] == rej["LENGTH"]
    assert diag["InputFramesLost"][last[3]] == stats["lost"]
    acc, valid = score_frames(frames, read_columns(faulty.truth))
    assert acc.f_rmse < F_BOUND, acc
    assert valid > VALID_BOUND, valid


def test_vcan_bench_live_run(vcan, tmp_path_factory):
    # `tireobs-can bench --interface socketcan` on the real bus: the plant as a process, the
    # daemon's loop here, latency from the kernel's receive timestamps. The accounting of the
    # path only: in lockstep (the VM) every sample is a tick and every input frame is taken;
    # on the wall clock every period is a tick or a counted miss, exactly.
    from tireobs_can.tools import bench as benchmark

    laps = (Path(LAPS) if LAPS else tmp_path_factory.getbasetemp() / "laps") if IN_VM else None
    for kind in ("project",) if LOCKSTEP else ("project C tick", "project", "naive"):
        r = benchmark.live_run(kind, False, 2.0 if LOCKSTEP else 4.0, "socketcan", vcan,
                               lap_cache=laps, lockstep=LOCKSTEP)
        assert r["ticks"] > 0 and 0.0 < r["latency_p50_us"] < 1e6, (kind, r)
        if kind == "naive":
            continue
        assert r["kernel"].startswith("compiled"), r
        assert r["tick"].startswith("C tick" if kind.endswith("C tick") else "Python tick"), r
        if LOCKSTEP:  # 2 s of plant time: 2001 samples, DriveTorque and VehicleAccel every 10th
            n = r["syncs"]
            assert n == r["ticks"] == 2001 and r["miss_pct"] == 0, r
            assert r["inputs_accepted"] == 2 * n + 2 * ((n + 9) // 10) and r["inputs_lost"] == 0, r
        else:
            covered = (r["seconds"] - r["grid_shift_s"]) / r["period_s"]
            assert abs(r["periods"] - covered) <= 1.0, r  # floor, and a float's rounding
            assert r["inputs_accepted"] > 50, r


def test_vcan_in_vm():
    """Where the kernel has no CAN: the tests above, inside a VM that has it."""
    if SKIP:
        pytest.skip("TIREOBS_SKIP_VCAN=1: the vcan tests were opted out")
    if NATIVE or IN_VM:
        pytest.skip("this kernel has CAN: the vcan tests ran natively")
    try:
        # the guest's budget: about 5 min at the last landing, 14 on a slow day here (then cut)
        result = vcan_vm.run_tests([str(Path(__file__).resolve())], timeout=1800,
                                   laps=laps_for_the_guest)
    except (RuntimeError, OSError) as err:
        pytest.fail(f"{WHY_NOT_NATIVE}, and the VM could not be set up: {err}")
    sys.stdout.write(result.output)
    assert result.returncode == 0, f"vcan tests failed inside the VM:\n{result.output[-6000:]}"
    assert " passed" in result.output and " failed" not in result.output


def _ip(*args: str) -> None:
    r = subprocess.run(vcan_vm._root_cmd(["ip", "link", *args]), capture_output=True, text=True)
    assert r.returncode == 0, r.stderr


def test_vcan_bus_faults_and_a_stalled_daemon_are_survived(vcan, tmp_path):
    """Link down and up, interface deleted and created again, the daemon stopped (SIGSTOP) and
    continued: it reports, retries and resumes by itself, without a restart. Faults of time
    itself: on the wall clock (100 Hz in the VM), judged by what happened, not by a rate."""
    cfg = estimator_config(tmp_path, wall=True)
    plant_cmd = [*plant_command(vcan, WALL_SCENARIO, tmp_path / "laps", wall=True), "--loop"]
    stats = tmp_path / "stats.json"
    pause = 2.0 if IN_VM else 0.5
    with open(tmp_path / "daemon.log", "w") as d_err, open(tmp_path / "plant.log", "w") as p_err:
        daemon = subprocess.Popen(daemon_command(vcan, cfg, stats, wall=True), stderr=d_err)
        plant = subprocess.Popen(plant_cmd, stderr=p_err)
        try:
            # The plant's first wheel speeds (a plant in the emulated guest takes a while to
            # start), then the observers' convergence.
            wheel_speeds = f"{vcan},{NET['WheelSpeeds'].frame_id:03X}:7FF"
            wait = subprocess.run(["candump", "-n", "1", wheel_speeds], capture_output=True,
                                  timeout=180)
            assert wait.returncode == 0, wait.stderr
            time.sleep(3.0)
            before = _status(_candump(vcan, tmp_path / "before.log", 2 * pause))
            _ip("set", vcan, "down")
            time.sleep(pause)
            _ip("set", vcan, "up")
            time.sleep(pause)
            _ip("delete", vcan)
            time.sleep(pause)
            _ip("add", "dev", vcan, "type", "vcan")
            _ip("set", vcan, "txqueuelen", "1000", "up")
            time.sleep(2 * pause)
            daemon.send_signal(signal.SIGSTOP)
            time.sleep(pause)
            daemon.send_signal(signal.SIGCONT)
            assert daemon.poll() is None, "the daemon exited on a bus fault"
            # What is on the bus now, window after window, until every wheel is VALID again
            # (a minute at most): the inputs come back fresh, then the observers re-converge.
            logs, recovery = [], None
            for attempt in range(30 if IN_VM else 6):
                # each window decoded once (a starved guest decodes slowly)
                logs.append(estimate_frames(read_log(_candump(
                    vcan, tmp_path / f"after-{attempt}.log", 2 * pause)), NET))
                recovery = _recovery(logs)
                if recovery["valid_after_fresh"] is not None:
                    break
        finally:
            plant.send_signal(signal.SIGTERM)
            plant.wait(timeout=60)
            daemon.send_signal(signal.SIGTERM)
            rc = daemon.wait(timeout=60)
    text = (tmp_path / "daemon.log").read_text()
    assert rc == 0, text[-3000:]
    assert "C tick (daemon/_tick.c)" in text  # (the wall-clock run on SocketCAN: recvmmsg)
    s = json.loads(stats.read_text())
    print(f"\nbus faults on {vcan}: bus errors {s['bus_errors']}, reopens {s['reopens']}, "
          f"tx errors {s['tx_errors']}, deadline misses {s['deadline_misses']} of {s['ticks']}; "
          f"before the faults {_valid_share(before):.0%} of the status frames all VALID; "
          f"after: {recovery}")
    assert s["bus_errors"] >= 1 and s["reopens"] >= 1, s
    assert "reopened" in text
    assert recovery is not None and recovery["estimates"] > 0, "no estimates after the faults"
    assert recovery["crc_ok"], "an estimate frame with a bad CRC"
    assert recovery["fresh"] is not None, "the inputs never came back fresh"
    # VALID again once the inputs are fresh (each stop's end and restart clear it for a while
    # by design). How many samples that takes is the CPU the guest gets on the wall clock (a
    # lap, 500, natively; 526 in a busy host's guest that ran 13 % of its ticks), not judged.
    # A guest starved so that its daemon never reached VALID before the faults (3 % of its
    # ticks on a host running three jobs on two cores) shows nothing of the recovery's VALID:
    # judged where it did.
    if not IN_VM or _valid_share(before) > 0.0:
        assert recovery["valid_after_fresh"] is not None, "never VALID again after the faults"
    if not IN_VM:
        assert recovery["valid_after_fresh"] <= 5.0 * wall_rate(), recovery


def _recovery(frames: list[dict[str, dict[str, np.ndarray]]]) -> dict:
    """From the candump windows after the faults (their frames), in order: the estimate
    frames seen, whether all passed their CRC, the first status frame with every input fresh
    and no reset, and how many wheel-speed samples were on the bus from then to the first
    status with every wheel VALID (None: not yet)."""
    t_status = np.concatenate([f["EstimatorStatus"].get("t_bus", np.empty(0)) for f in frames])
    health = np.stack([np.concatenate([f["EstimatorStatus"].get(f"Health_{w}", np.empty(0))
                                       for f in frames]).astype(int)
                       for w in ("FL", "FR", "RL", "RR")])
    t_speed = np.concatenate([f["WheelSpeeds"].get("t_bus", np.empty(0)) for f in frames])
    forces = [f["TireForces"] for f in frames]
    fresh_i = np.flatnonzero(np.all((health & (Health.STALE | Health.RESET)) == 0, axis=0))
    out: dict = {"estimates": sum(len(f.get("t_bus", ())) for f in forces),
                 "crc_ok": all(np.all(f.get("crc_ok", np.ones(0)) == 1) for f in forces),
                 "fresh": None, "valid_after_fresh": None, "windows": len(frames)}
    if fresh_i.size:
        t_fresh = t_status[fresh_i[0]]
        out["fresh"] = float(t_fresh - t_status[0]) if t_status.size else None
        valid_i = np.flatnonzero(np.all((health & Health.VALID) != 0, axis=0)
                                 & (t_status >= t_fresh))
        if valid_i.size:
            out["valid_after_fresh"] = int(np.sum((t_speed >= t_fresh)
                                                  & (t_speed <= t_status[valid_i[0]])))
    return out


def _candump(vcan: str, log: Path, seconds: float) -> Path:
    with open(log, "w") as out:
        dump = subprocess.Popen([*CANDUMP, vcan], stdout=out)
        time.sleep(seconds)
        dump.send_signal(signal.SIGTERM)
        dump.wait(timeout=10)
    return log


def _status(log: Path) -> dict[str, np.ndarray]:
    return estimate_frames(read_log(log), NET)["EstimatorStatus"]


def _valid_share(status: dict[str, np.ndarray]) -> float:
    if not len(status.get("t_bus", ())):
        return 0.0
    ok = [(status[f"Health_{w}"].astype(int) & Health.VALID) != 0 for w in ("FL", "FR", "RL", "RR")]
    return float(np.all(ok, axis=0).mean())


# -- a car's own network: the plant and the daemon in that car's format --------------------------

VEHICLE_FAULTS = {  # what each format can detect: VW's ESP_05 has a checksum and a counter
    "vw_mqb": ("crc:0.03:ESP_05", "counter:0.03:ESP_05", "dlc:0.02:ESP_19"),
    "toyota": ("dlc:0.02:WHEEL_SPEEDS",),  # WHEEL_SPEEDS has neither: only its length
}


VEHICLES = ("vw_mqb", "toyota")
# cruising at 22 m/s: above both cars' lock-up speeds, the torque known from the start, until
# the ESC brakes at 2.0 s; the runs end there
VEHICLE_SCENARIO, VEHICLE_SECONDS = "cruise_brake", 2.0


@pytest.fixture(scope="module", params=VEHICLES)
def vehicle_runs(request, vcan, tmp_path_factory) -> tuple[str, list[Run]]:
    """The car's frames with the rest of its DBC's traffic; for VW also the same run without
    it, to compare the daemon's figures (each run costs about a minute in the VM)."""
    car = request.param
    # VW without the other traffic too, for the daemon's figures: a native run's only (an
    # emulated guest's timing says nothing, and each run costs it minutes on a busy host)
    kinds = (("quiet", ()), ("loaded", ("--all-traffic",))) if car == "vw_mqb" and not IN_VM \
        else (("loaded", ("--all-traffic",)),)
    return car, [Run(tmp_path_factory.mktemp(f"{car}-{kind}"), vcan, VEHICLE_SECONDS,
                     VEHICLE_FAULTS[car],
                     vehicle=car, scenario=VEHICLE_SCENARIO, plant_args=extra)
                 for kind, extra in kinds]


def test_vcan_in_a_cars_format_checks_estimates_and_load(vehicle_runs):
    from opendbc.can.dbc import DBC
    from opendbc.can.parser import get_raw_value

    from tireobs_can.config import load_profile
    from tireobs_can.protocol.vehicle_network import bind_profile

    car, runs = vehicle_runs
    binding = bind_profile(load_profile(car), 0.3, 25.0)
    mapped = {m.frame_id: m for m in binding.sources}
    od = DBC(binding.profile.dbc)
    figures = []
    for run in runs:
        assert run.plant.returncode == 0, run.plant.stderr[-2000:]
        assert run.daemon_rc == 0, run.daemon_log[-2000:]
        run.lockstep_counts()
        report, stats = json.loads(run.report.read_text()), json.loads(run.stats.read_text())
        injected: dict[str, int] = {}
        for counts in report["faults"].values():
            for k, n in counts.items():
                injected[k] = injected.get(k, 0) + n
        # every frame of the car's format on the bus passes opendbc's own checksum, except
        # exactly the ones the plant corrupted
        bad_checksum, on_bus, other = 0, dict.fromkeys(mapped, 0), 0
        for msg in read_log(run.log):
            m = mapped.get(msg.arbitration_id)
            if m is None:
                other += 1
                continue
            on_bus[m.frame_id] += 1
            data = bytearray(msg.data)
            if len(data) != m.length:
                continue
            for sig in od.addr_to_msg[m.frame_id].sigs.values():
                if sig.calc_checksum is not None and \
                        get_raw_value(data, sig) != sig.calc_checksum(m.frame_id, sig, data):
                    bad_checksum += 1
        assert bad_checksum == injected.get("crc", 0)
        rej = stats["rejected"]
        assert rej["CRC"] == injected.get("crc", 0) and rej["LENGTH"] == injected.get("dlc", 0)
        assert rej["COUNTER"] == injected.get("counter", 0)
        assert rej["RANGE"] == 0 and rej["OTHER"] == 0  # the kernel filter kept the rest out
        # no mapped frame lost: every one on the bus was taken or rejected for its fault
        for fid, m in mapped.items():
            assert stats["accepted"][m.name] + sum(
                report["faults"].get(m.name, {}).get(k, 0) for k in ("crc", "counter", "dlc")
            ) == on_bus[fid] == report["frames_on_bus"][m.name], m.name
        loaded = "--all-traffic" in " ".join(map(str, run.plant.args))
        if loaded:
            assert report["other_traffic_sent"] > 0 and other >= report["other_traffic_sent"]
        frames = run.frames(binding.network)
        acc, valid = score_frames(frames, read_columns(run.truth))
        forces = any(np.isfinite(frames["TireForces"][f"TireForce_{w}"]).any()
                     for w in ("FL", "FR", "RL", "RR"))
        # the crank torque through the measured ratio: forces sent valid once converged
        assert forces and acc.f_rmse < 60.0 and valid > 0.5, (acc, valid)
        assert acc.v_rmse < 0.1 and acc.v_max < 0.3, (acc, valid)
        timing = "" if LOCKSTEP else (  # an emulated guest's timing says nothing
            f", CPU {stats['cpu_load_percent']:.1f} %, misses {stats['deadline_misses']} of "
            f"{stats['ticks']}, lateness us {stats['tick_lateness_us']}, latency us "
            f"{stats['latency_us']}")
        figures.append(f"{'with' if loaded else 'without'} the car's other traffic "
                       f"({report['other_traffic_sent']} frames): v RMSE {acc.v_rmse:.3f} m/s, "
                       f"F RMSE {acc.f_rmse:.0f} N on {100 * valid:.0f} % valid{timing}")
    print(f"\n{car} on {CHANNEL} at {RATE:g} Hz{' in lockstep' if LOCKSTEP else ''}"
          f"{' in the VM' if IN_VM else ''}:\n  "
          + "\n  ".join(figures))
