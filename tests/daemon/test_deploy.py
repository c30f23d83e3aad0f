"""Deployment: the systemd units (verify, security exposure), the shipped config, and the
sd_notify protocol against a real datagram socket (READY, WATCHDOG at the interval systemd asks
for, none while the loop is stalled, STATUS, STOPPING)."""

from __future__ import annotations

import configparser
import itertools
import re
import shutil
import socket
import subprocess
import threading
import time
from pathlib import Path

import can
import pytest

from tireobs_can.cli import main
from tireobs_can.config import Config, ServiceConfig, load_config
from tireobs_can.daemon.sdnotify import SystemdNotifier
from tireobs_can.daemon.service import EstimatorService

UNITS = Path(__file__).parents[2] / "systemd"
SERVICES = ("tireobs-estimator.service", "tireobs-plant.service", "tireobs-vcan.service")
ANALYZE = shutil.which("systemd-analyze") or "systemd-analyze"  # .ci/run installs systemd


def _installed_copy(tmp_path: Path) -> Path:
    """The units as installed on this machine: /usr/local/bin is where docs/deploy.md puts the
    entry points; here they are wherever pip put them."""
    bindir = Path(shutil.which("tireobs-can") or "").parent
    out = tmp_path / "units"
    out.mkdir()
    for name in SERVICES:
        text = (UNITS / name).read_text().replace("/usr/local/bin/", f"{bindir}/")
        (out / name).write_text(text)
    shutil.copytree(UNITS / "tireobs-estimator.service.d", out / "tireobs-estimator.service.d")
    return out


def test_systemd_analyze_verify_accepts_every_unit(tmp_path):
    units = _installed_copy(tmp_path)
    r = subprocess.run([ANALYZE, "verify", *(str(units / n) for n in SERVICES)],
                       capture_output=True, text=True)
    ours = [line for line in (r.stdout + r.stderr).splitlines() if "tireobs" in line]
    assert r.returncode == 0 and not ours, r.stdout + r.stderr


def _exposure(path: Path) -> float:
    r = subprocess.run([ANALYZE, "security", "--offline=true", str(path)], capture_output=True,
                       text=True, check=True)
    m = re.search(r"Overall exposure level for \S+: (\d+\.\d+)", r.stdout)
    assert m, r.stdout[-500:]
    return float(m.group(1))


def test_hardening_exposure_at_most_2(tmp_path):
    assert _exposure(UNITS / "tireobs-estimator.service") <= 2.0
    assert _exposure(UNITS / "tireobs-plant.service") <= 2.0
    # with the real-time drop-in merged in, still no capability and still <= 2.0
    base = (UNITS / "tireobs-estimator.service").read_text()
    extra = [ln for ln in (UNITS / "tireobs-estimator.service.d" / "realtime.conf").read_text()
             .splitlines() if ln and not ln.startswith(("#", "["))]
    merged = tmp_path / "tireobs-estimator.service"
    merged.write_text(base.replace("[Install]", "\n".join(extra) + "\n\n[Install]"))
    assert _exposure(merged) <= 2.0
    text = merged.read_text()
    assert "CapabilityBoundingSet=\n" in text and "AmbientCapabilities=\n" in text
    assert "RestrictAddressFamilies=AF_CAN AF_UNIX\n" in text


def test_unit_directives_that_matter():
    unit = configparser.ConfigParser(strict=False, interpolation=None)
    unit.read(UNITS / "tireobs-estimator.service")
    svc = unit["Service"]
    assert svc["Type"] == "notify" and svc["Restart"] == "on-failure"
    assert svc["WatchdogSec"] == "2s" and svc["DynamicUser"] == "yes"
    assert svc["ProtectSystem"] == "strict" and svc["NoNewPrivileges"] == "yes"
    assert "/etc/tireobs/estimator.yaml" in svc["ExecStart"]


def test_shipped_config_and_vcan_files_are_valid():
    cfg = load_config(UNITS / "estimator.yaml")
    assert cfg.service.interface == "socketcan" and cfg.service.rt_priority == 50
    net = configparser.ConfigParser(interpolation=None)
    net.read([UNITS / "80-vcan0.netdev", UNITS / "80-vcan0.link"])
    assert net["NetDev"]["Kind"] == "vcan" and net["NetDev"]["Name"] == "vcan0"
    assert int(net["Link"]["TransmitQueueLength"]) >= 1000
    assert "vcan" in (UNITS / "tireobs-vcan.conf").read_text().split()


class Listener:
    """A datagram socket standing in for systemd's notification socket."""

    def __init__(self, address: str) -> None:
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(address.replace("@", "\0", 1) if address.startswith("@") else address)
        self.sock.settimeout(0.05)
        self.messages: list[tuple[float, str]] = []
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run)
        self.thread.start()

    def _run(self) -> None:
        while not self.stop.is_set():
            try:
                data = self.sock.recv(4096)
            except TimeoutError:
                continue
            self.messages.append((time.monotonic(), data.decode()))

    def close(self) -> list[tuple[float, str]]:
        time.sleep(0.1)
        self.stop.set()
        self.thread.join()
        self.sock.close()
        return self.messages


@pytest.mark.parametrize("abstract", [False, True])
def test_notifier_speaks_to_a_real_socket(tmp_path, abstract):
    address = f"@tireobs-test-{id(tmp_path)}" if abstract else str(tmp_path / "notify")
    listener = Listener(address)
    n = SystemdNotifier({"NOTIFY_SOCKET": address, "WATCHDOG_USEC": "200000"})
    assert n.enabled and n.watchdog_interval == pytest.approx(0.2)
    assert n.ready("up") and n.status("fine") and n.watchdog_due() and n.stopping()
    assert not n.watchdog_due()  # half the interval has not passed
    got = [m for _, m in listener.close()]
    assert got == ["READY=1\nSTATUS=up", "STATUS=fine", "WATCHDOG=1", "STOPPING=1"]


def test_notifier_is_a_noop_without_systemd_and_never_raises(tmp_path):
    n = SystemdNotifier({})
    assert not n.enabled and not n.ready() and not n.watchdog_due()
    gone = SystemdNotifier({"NOTIFY_SOCKET": str(tmp_path / "nobody-listens")})
    assert not gone.ready() and gone.errors == 1
    other = SystemdNotifier({"NOTIFY_SOCKET": "/x", "WATCHDOG_USEC": "1000",
                             "WATCHDOG_PID": "1"})
    assert other.watchdog_interval is None  # the watchdog is some other process's


def test_service_readies_pings_from_the_loop_and_not_while_stalled(tmp_path):
    address = str(tmp_path / "notify")
    listener = Listener(address)
    cfg = Config(service=ServiceConfig(interface="virtual", rt_priority=0, lock_memory=False))
    bus = can.Bus(interface="virtual", channel="notify-test")
    svc = EstimatorService(cfg, bus)
    n = SystemdNotifier({"NOTIFY_SOCKET": address, "WATCHDOG_USEC": "100000"})
    stop = threading.Event()
    stalled = {}

    def on_tick(s: EstimatorService) -> None:
        ticks = s.pacer.ticks if s.pacer else 0
        if ticks == 600 and not stalled:  # the loop hangs for 0.5 s
            stalled["from"] = time.monotonic()
            time.sleep(0.5)
            stalled["to"] = time.monotonic()
        if ticks >= 1500:
            stop.set()

    ready_at = []  # the loop's ticks when READY=1 went out
    send_ready = n.ready

    def ready(status: str) -> None:
        ready_at.append(svc.pacer.ticks if svc.pacer else 0)
        send_ready(status)

    n.ready = ready  # (spies on the notifier)
    svc.run(stop, on_tick=on_tick, notifier=n, status_interval=0.5)
    bus.shutdown()
    msgs = listener.close()
    kinds = [m.split("\n")[0].split("=")[0] for _, m in msgs]
    assert kinds[0] == "READY" and kinds[-1] == "STOPPING"
    assert ready_at == [1]  # ready as soon as the first tick ran, once
    assert "STATUS=" in msgs[0][1] and any(k == "STATUS" for k in kinds[1:])
    pings = [t for t, m in msgs if m == "WATCHDOG=1"]
    gaps = [b - a for a, b in itertools.pairwise(pings)]
    assert len(pings) >= 15  # every 50 ms over about 2 s of loop
    assert max(gaps) >= 0.45  # none while the loop was stalled
    inside = [t for t in pings if stalled["from"] + 0.01 < t < stalled["to"] - 0.01]
    assert not inside


def test_daemon_cli_notifies_systemd(tmp_path, monkeypatch):
    address = str(tmp_path / "notify")
    listener = Listener(address)
    monkeypatch.setenv("NOTIFY_SOCKET", address)
    cfg = tmp_path / "c.yaml"
    cfg.write_text("service: {rt_priority: 0, lock_memory: false}\n")
    assert main(["run", "--interface", "virtual", "--channel", "cli-notify", "--config",
                 str(cfg), "--duration", "0.5"]) == 0
    kinds = [m.split("=")[0] for _, m in listener.close()]
    assert kinds[0] == "READY" and kinds[-1] == "STOPPING"
