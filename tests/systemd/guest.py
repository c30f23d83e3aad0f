"""Inside the systemd VM (tests/systemd/systemd_vm.py): the shipped units exercised as a user and
a fault would, everything seen written to results.json for tests/systemd/test_systemd_vm.py.

    python3 guest.py units       the install of docs/deploy.md, start, faults, hardening, stop;
                                 then the networkd files installed for the next boot
    python3 guest.py networkd    the next boot: vcan0 from the shipped networkd files alone

The VM emulates its CPU (about 12 times slower than the host), so the plant and the daemon run
at 100 Hz here, as in the vcan VM; the units themselves are the shipped ones, with two drop-ins
of this test's own: the plant's rate, and a probe of the sandbox run as ExecStartPre=.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

OUT = Path("/opt/tireobs-out")
SRC = Path("/opt/tireobs-src/systemd")
UNIT = "tireobs-estimator"
LAPS = "/opt/tireobs-laps"  # the plant's lap, computed by the host (systemd_vm.py), read-only
PLANT_SCENARIO, PLANT_PERIOD_MS = "abs_cycling", 10
ETC = Path("/etc/systemd/system")
RESULTS: dict = {}

# The probe, in the unit's sandbox (ExecStartPre= shares [Service]): AF_INET must be refused,
# AF_CAN must work; what it finds goes to the journal.
PROBE = (
    "import socket\n"
    "def try_(fam, kind, proto=0):\n"
    "    try:\n"
    "        socket.socket(fam, kind, proto).close(); return 'ok'\n"
    "    except OSError as e:\n"
    "        return f'refused ({e.strerror})'\n"
    "print('probe: AF_INET', try_(socket.AF_INET, socket.SOCK_DGRAM),\n"
    "      '| AF_CAN', try_(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW))\n")


def trace(step: str) -> None:
    """Progress, for a boot that does not finish: read from the shared directory."""
    with open(OUT / "trace", "a") as fh:
        fh.write(f"{Path('/proc/uptime').read_text().split()[0]} {step}\n")


def sh(cmd: str, timeout: float = 120.0) -> tuple[int, str]:
    try:
        r = subprocess.run(cmd, shell=True, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return 124, f"timed out: {cmd}"
    return r.returncode, (r.stdout + r.stderr).strip()


def show(unit: str = UNIT) -> dict[str, str]:
    props = ("ActiveState", "SubState", "MainPID", "NRestarts", "ExecMainStatus", "Result",
             "StatusText", "ExecMainStartTimestampMonotonic")
    _, out = sh(f"systemctl show {unit} " + " ".join(f"-p {p}" for p in props))
    return dict(line.split("=", 1) for line in out.splitlines() if "=" in line)


def mono() -> float:
    return time.clock_gettime(time.CLOCK_MONOTONIC)


def watch(until, timeout: float, step: float = 0.05) -> tuple[list[str], dict[str, str], float]:
    """Poll the unit until ``until(props)``; the states seen (each once, in order), the last
    properties and the time taken."""
    t0, seen = mono(), []
    while True:
        p = show()
        state = f"{p.get('ActiveState')}/{p.get('SubState')}"
        if not seen or seen[-1] != state:
            seen.append(state)
        if until(p) or mono() - t0 > timeout:
            return seen, p, mono() - t0
        time.sleep(step)


def journal(since_usec: int | None = None, unit: str = UNIT) -> list[str]:
    since = f"--since=@{since_usec / 1e6:.6f}" if since_usec else ""
    _, out = sh(f"journalctl -q --no-pager -o short-monotonic -u {unit} {since}")
    return out.splitlines()


def wall_usec() -> int:
    return int(time.time() * 1e6)


def candump(seconds: float, name: str) -> int:
    """Record the bus for ``seconds``; the number of frames."""
    path = OUT / name
    sh(f"timeout {seconds} candump -L vcan0 > {path}", timeout=seconds + 30)
    return sum(1 for _ in path.open())


# the estimator's frames the checks decode (tireobs.dbc: TireForces, VehicleSpeedEst,
# EstimatorStatus), as candump -L prints their identifiers
ESTIMATE_IDS = ("0C0", "0C1", "0C8")


def candump_estimates(seconds: float, name: str, count: int = 5, longest: float = 60.0) -> int:
    """Record the bus for ``seconds``, and on until each of the estimator's frames is in the
    log ``count`` times (or ``longest`` s in all): a starved guest ticks a few times a second,
    and the checks want a few of each whatever the rate; the number of frames."""
    path = OUT / name
    t0 = mono()
    with path.open("w") as out:
        dump = subprocess.Popen(["candump", "-L", "vcan0"], stdout=out)
        try:
            while mono() - t0 < longest:
                time.sleep(0.5)
                if mono() - t0 < seconds:
                    continue
                seen = [line.split()[2].split("#")[0] for line in path.open()
                        if len(line.split()) > 2]
                if all(seen.count(i) >= count for i in ESTIMATE_IDS):
                    break
        finally:
            dump.terminate()
            dump.wait(timeout=30)
    return sum(1 for _ in path.open())


def plant_sending(timeout: float = 180.0) -> float:
    """Seconds until the plant's first WheelSpeeds frame (0x0A0) is on vcan0: the emulated CPU
    takes a while to precompute its run, and the checks below need its frames."""
    t0 = mono()
    rc, _ = sh(f"timeout {timeout} candump -n 1 vcan0,0A0:7FF", timeout=timeout + 10)
    return mono() - t0 if rc == 0 else -1.0


def ready(p: dict[str, str]) -> bool:
    return p.get("ActiveState") in ("active", "failed", "inactive") and \
        p.get("SubState") != "start"


def exposure(args: str) -> str:
    _, out = sh(f"systemd-analyze security {args} 2>&1 | tail -1")
    m = re.search(r"exposure level for \S+: ([0-9.]+)", out)
    return m.group(1) if m else out


def install() -> None:
    """docs/deploy.md, Install and Bench (the oneshot flavour), plus this VM's two drop-ins."""
    # virtme-ng's init mounts a tmpfs of mode 1777 on /var/lib/private (made for a read-only
    # host root); systemd wants that directory 0700 and fails every DynamicUser= unit with a
    # StateDirectory= (status 238/STATE_DIRECTORY). The root here is a writable disk: unmount.
    RESULTS["private_umount"] = sh("umount /var/lib/private")[0]
    cmds = [
        f"install -D -m 0644 {SRC}/estimator.yaml /etc/tireobs/estimator.yaml",
        f"install -m 0644 {SRC}/tireobs-estimator.service {ETC}/",
        f"install -m 0644 {SRC}/tireobs-vcan.service {ETC}/",
        f"install -m 0644 {SRC}/tireobs-plant.service {ETC}/",
    ]
    RESULTS["install"] = [sh(c)[0] for c in cmds]
    # 100 Hz in the emulated CPU (see the docstring): the daemon's and the plant's rate.
    with open("/etc/tireobs/estimator.yaml", "a") as fh:
        fh.write("observer: {stale_after: 0.2}\n")  # the guest stalls: 200 ms budgets
    text = Path("/etc/tireobs/estimator.yaml").read_text()
    text = text.replace("tick_rate: 1000.0", "tick_rate: 100.0\n  stale_cycles: 200")
    Path("/etc/tireobs/estimator.yaml").write_text(text)
    (ETC / "tireobs-plant.service.d").mkdir(exist_ok=True)
    (ETC / "tireobs-plant.service.d" / "vm.conf").write_text(
        "[Service]\nExecStart=\nExecStart=/usr/local/bin/tireobs-plant --channel vcan0 "
        f"--scenario {PLANT_SCENARIO} --loop --sample-period {PLANT_PERIOD_MS} "
        f"--lap-cache {LAPS}\n")
    (ETC / f"{UNIT}.service.d").mkdir(exist_ok=True)
    # The emulated guest starts Python about 12 times slower: at the second boot, beside the
    # plant's own start, the estimator once needed more than the unit's 30 s to READY=1 (and
    # its restarts then met virtme-ng's /var/lib/private, status 238). A vehicle computer
    # starts it in 1-2 s.
    (ETC / f"{UNIT}.service.d" / "vm-start.conf").write_text(
        "[Service]\nTimeoutStartSec=180s\n")
    (ETC / f"{UNIT}.service.d" / "probe.conf").write_text(
        "[Service]\nExecStartPre=/opt/tireobs/bin/python -c " + json.dumps(PROBE) + "\n")
    sh("systemctl daemon-reload")


def stage_units() -> None:
    install()
    trace("1 start: vcan0, the plant")
    # 1. vcan0 by the oneshot, the plant, the estimator: active only once READY=1 came.
    RESULTS["vcan_start"] = sh("systemctl start tireobs-vcan")[0]
    RESULTS["vcan_link"] = sh("ip -details link show vcan0")[1]
    RESULTS["plant_start"] = sh("systemctl start tireobs-plant")[0]
    RESULTS["plant_first_frame"] = plant_sending()
    trace("1 start: the plant sends; the estimator")
    t0 = wall_usec()
    sh(f"systemctl start --no-block {UNIT}")
    states, p, took = watch(ready, 180)
    trace("1 start: the estimator ready; STATUS= and candump")
    RESULTS["start"] = {"states": states, "props": p, "seconds": took}
    RESULTS["start_line"] = [line for line in journal(t0) if "estimating on" in line]
    time.sleep(3.0)  # STATUS= is refreshed every 2 s
    RESULTS["status_text"] = show()["StatusText"]
    RESULTS["systemctl_status"] = sh(f"systemctl status --no-pager {UNIT}")[1]
    RESULTS["frames"] = candump(12, "candump.log")  # 8-18 ticks a second on slow days
    trace("5 hardening")
    # 5. Runtime hardening, on the running process.
    pid = show()["MainPID"]
    if pid == "0":
        raise RuntimeError(f"{UNIT} is not running: {RESULTS['systemctl_status'][-1500:]}")
    st = Path(f"/proc/{pid}/status").read_text()
    RESULTS["hardening"] = {
        "user": sh(f"ps -o user= -p {pid}")[1],
        "uid": int(re.search(r"^Uid:\s+(\d+)", st, re.M).group(1)),
        "cap_eff": re.search(r"^CapEff:\s+(\S+)", st, re.M).group(1),
        "sched": sh(f"chrt -p {pid}")[1],
        "probe": [line for line in journal(t0) if "probe:" in line],
        "exposure_running": exposure(UNIT),
        "exposure_offline": exposure(f"--offline=true {ETC}/{UNIT}.service"),
    }
    # The probe has spoken; the restarts below time systemd and the daemon, not a second Python
    # interpreter starting first in this slow guest (3.7 s from kill -9 to the new main process
    # with it, once, against RestartSec=1 s)
    (ETC / f"{UNIT}.service.d" / "probe.conf").unlink()
    sh("systemctl daemon-reload")
    trace("2a watchdog")
    # 2a. SIGSTOP: the watchdog (WatchdogSec=2s) kills it, Restart= starts it again (1 s).
    before = show()
    t_stop, t0 = mono(), wall_usec()
    sh(f"kill -STOP {before['MainPID']}")
    states, p, took = watch(lambda q: q["MainPID"] not in ("0", before["MainPID"])
                            and q["ActiveState"] == "active" and q["SubState"] == "running",
                            240)
    restarted_at = int(p["ExecMainStartTimestampMonotonic"]) / 1e6
    RESULTS["watchdog"] = {
        "states": states, "seconds_to_ready": took, "restarts_before": before["NRestarts"],
        "restarts_after": p["NRestarts"], "seconds_to_restart": restarted_at - t_stop,
        "journal": [line for line in journal(t0) if "atchdog" in line or "ABRT" in line]}
    RESULTS["frames_after_watchdog"] = candump(8, "candump-watchdog.log")
    trace("2b kill -9")
    # 2b. SIGKILL: Restart=on-failure starts it again.
    before = show()
    t_kill = mono()
    sh(f"kill -KILL {before['MainPID']}")
    states, p, took = watch(lambda q: q["MainPID"] not in ("0", before["MainPID"])
                            and q["ActiveState"] == "active" and q["SubState"] == "running",
                            240)
    RESULTS["kill9"] = {"states": states, "seconds_to_ready": took,
                        "restarts_before": before["NRestarts"], "restarts_after": p["NRestarts"],
                        "seconds_to_restart":
                            int(p["ExecMainStartTimestampMonotonic"]) / 1e6 - t_kill}
    trace("3 bad config")
    # 3. A configuration with a bad key: exit 3, not restarted, the journal names the key.
    cfg = Path("/etc/tireobs/estimator.yaml")
    good = cfg.read_text()
    cfg.write_text(good + "bogus_key_for_the_test: 1\n")
    before, t0 = show(), wall_usec()
    sh(f"systemctl restart {UNIT}")
    time.sleep(6.0)  # longer than RestartSec: a restart would have happened by now
    p = show()
    RESULTS["bad_config"] = {"props": p, "restarts_before": before["NRestarts"],
                             "journal": [ln for ln in journal(t0) if "bogus_key" in ln]}
    cfg.write_text(good)
    sh(f"systemctl reset-failed {UNIT}")
    sh(f"systemctl start {UNIT}")
    RESULTS["after_bad_config"] = show()
    trace("5b realtime drop-in")
    # 5b. The realtime drop-in: SCHED_FIFO 50 and locked memory, exposure unchanged.
    (ETC / f"{UNIT}.service.d" / "realtime.conf").write_text(
        (SRC / f"{UNIT}.service.d" / "realtime.conf").read_text())
    sh("systemctl daemon-reload")
    t0 = wall_usec()
    sh(f"systemctl restart {UNIT}")
    watch(lambda q: q["ActiveState"] == "active" and q["SubState"] == "running", 180)
    pid = show()["MainPID"]
    st = Path(f"/proc/{pid}/status").read_text()
    RESULTS["realtime"] = {
        "sched": sh(f"chrt -p {pid}")[1],
        "vmlck_kb": int(re.search(r"^VmLck:\s+(\d+)", st, re.M).group(1)),
        "start_line": [ln for ln in journal(t0) if "estimating on" in ln],
        "exposure_running": exposure(UNIT),
        "cap_eff": re.search(r"^CapEff:\s+(\S+)", st, re.M).group(1)}
    trace("4 SIGTERM")
    # 4. SIGTERM from outside systemd: STOPPING=1 makes the unit deactivating before the
    # process ends (only the notification can), then a clean exit 0, no restart.
    # The emulated guest polls too slowly to see the short "deactivating" state every time:
    # systemd's debug log names the notification it got.
    t0 = wall_usec()
    sh("systemd-analyze log-level debug")
    sh(f"systemctl kill -s SIGTERM {UNIT}")
    states, p, took = watch(lambda q: q["ActiveState"] in ("inactive", "failed"), 60, 0.02)
    sh("systemd-analyze log-level info")
    lines = journal(t0)
    RESULTS["sigterm"] = {"states": states, "props": p, "seconds": took,
                          "summary": [ln for ln in lines if "stopped: ticks" in ln],
                          "stopping": [ln for ln in lines if "STOPPING=1" in ln][:3],
                          "left": sh("pgrep -af '[t]ireobs-can run'")[1]}
    trace("4b stop")
    # 4b. systemctl stop, the usual way.
    sh(f"systemctl start {UNIT}")
    t0 = wall_usec()
    rc = sh(f"systemctl stop {UNIT}")[0]
    RESULTS["stop"] = {"rc": rc, "props": show(),
                       "summary": [ln for ln in journal(t0) if "stopped: ticks" in ln],
                       "left": sh("pgrep -af '[t]ireobs-can run'")[1]}
    RESULTS["stats_file"] = sh("cat /var/lib/private/tireobs-estimator/last-run.json")[1][:2000]
    # For the next boot: vcan0 from systemd-networkd, as docs/deploy.md's Bench section says,
    # and the oneshot gone.
    cmds = [f"systemctl disable --now tireobs-plant {UNIT} tireobs-vcan",
            f"rm -f {ETC}/tireobs-vcan.service",
            f"install -m 0644 {SRC}/80-vcan0.netdev {SRC}/80-vcan0.network {SRC}/80-vcan0.link "
            "/etc/systemd/network/",
            f"install -m 0644 {SRC}/tireobs-vcan.conf /etc/modules-load.d/",
            "systemctl enable systemd-networkd", f"systemctl enable {UNIT} tireobs-plant",
            # The next boot starts the enabled units before this script runs, with virtme-ng's
            # tmpfs on /var/lib/private again: leave no state directory (nor its symlink, which
            # would dangle into the empty tmpfs: "Failed at step STATE_DIRECTORY ... File
            # exists", seen once in four boots), and systemd makes both afresh
            f"rm -rf /var/lib/private/{UNIT} /var/lib/{UNIT}"]
    RESULTS["networkd_install"] = [sh(c)[0] for c in cmds]
    trace("networkd files installed")


def stage_networkd() -> None:
    # The second boot: vcan0 from 80-vcan0.netdev/.network/.link and modules-load.d alone; the
    # plant and the estimator enabled, so started by the boot itself.
    for _ in range(150):
        if Path("/sys/class/net/vcan0").exists():
            break
        time.sleep(0.2)
    RESULTS["vcan_link"] = sh("ip -details link show vcan0")[1]
    RESULTS["networkd"] = sh("systemctl is-active systemd-networkd")[1]
    RESULTS["module"] = sh("lsmod")[1]
    RESULTS["oneshot"] = sh("systemctl cat tireobs-vcan")[0]  # not installed: non-zero
    RESULTS["private_mounted"] = sh("findmnt /var/lib/private")[0] == 0
    trace("vcan0 from networkd; the units")
    states, p, took = watch(lambda q: (q["ActiveState"] == "active" and q["SubState"] == "running")
                            or q["ActiveState"] == "failed", 180)
    RESULTS["start"] = {"states": states, "props": p, "seconds": took}
    RESULTS["plant_first_frame"] = plant_sending()
    trace("the plant sends: candump")
    time.sleep(2.0)  # the observers converge on the first frames
    RESULTS["frames"] = candump_estimates(8, "candump.log")
    RESULTS["stop_rc"] = sh(f"systemctl stop {UNIT} tireobs-plant")[0]


def main() -> None:
    stage = sys.argv[1]
    trace(f"start {stage}")
    RESULTS["stage"] = stage
    RESULTS["pid1"] = Path("/proc/1/comm").read_text().strip()
    RESULTS["system"] = sh("systemctl is-system-running")[1]
    # Under virtme-ng's init, journald starts before the guest is set up and keeps nothing
    # ("No journal files were found"); restarted with a persistent journal it records.
    sh("mkdir -p /var/log/journal && systemd-tmpfiles --create --prefix /var/log/journal")
    RESULTS["journald_restart"] = sh("systemctl restart systemd-journald")[0]
    try:
        {"units": stage_units, "networkd": stage_networkd}[stage]()
    except Exception as err:  # what happened so far still goes back, with the error
        RESULTS["error"] = f"{type(err).__name__}: {err}"
    trace("done")
    RESULTS["journal_tail"] = journal()[-60:]
    (OUT / "results.json").write_text(json.dumps(RESULTS, indent=1))
    os.sync()


if __name__ == "__main__":
    main()
