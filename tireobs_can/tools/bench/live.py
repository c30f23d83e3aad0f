"""Live runs of the daemon (or the naive loop) fed by the plant emulator, over one of three links:
two processes joined by AF_UNIX sockets, two threads on the virtual bus, or SocketCAN."""

from __future__ import annotations

import math
import multiprocessing as mp
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import can

from firmware_sim.bus_node import PlantNode
from firmware_sim.scenario import load_scenario
from tireobs_can.config import Config, ServiceConfig
from tireobs_can.daemon.bus import open_estimator_bus
from tireobs_can.daemon.service import EstimatorService
from tireobs_can.protocol.network import Network
from tireobs_can.tools.bench.buses import UnixSocketBus
from tireobs_can.tools.bench.measure import figures, rt_context, thread_cpu
from tireobs_can.tools.bench.naive import NaiveEstimator

# the service with its C tick ("project C tick", daemon/ctick.py), with its Python tick
# ("project"), and the naive loop
LIVE_RUNS = {  # transport: the runs, (kind, real-time)
    "processes": (("project C tick", True), ("project C tick", False), ("project", True),
                  ("project", False), ("naive", False)),
    "in-process": (("project", False), ("naive", False)),  # (no socket: the Python tick)
    "socketcan": (("project C tick", True), ("project C tick", False), ("project", True),
                  ("project", False), ("naive", False)),
}
PROJECT = ("project", "project C tick")


def _estimate_live(kind: str, realtime: bool, bus: can.BusABC, net: Network,
                   stop: Any, cpu_clock: Callable[[], float], running: Any = None,
                   clock: str = "monotonic") -> dict[str, Any]:
    """Run the service or the naive loop on ``bus`` until ``stop`` is set; its figures.
    ``running`` (an event) is set once the loop ticks; ``clock`` the service's."""
    with rt_context(realtime) as granted:
        result = _loopfigures(kind, bus, net, stop, cpu_clock, running, clock)
    result["realtime"] = granted
    return result


def _loopfigures(kind: str, bus: can.BusABC, net: Network, stop: Any,
                  cpu_clock: Callable[[], float], running: Any, clock: str = "monotonic"
                  ) -> dict[str, Any]:
    # real time: asked by rt_context
    cfg = Config(service=ServiceConfig(log_interval=3600.0, clock=clock,
                                       c_tick=kind == "project C tick"))
    result: dict[str, Any] = {}
    cpu0 = cpu_clock()
    if kind in PROJECT:
        svc = EstimatorService(cfg, bus, net)
        if kind == "project C tick" and svc.ctick is None:
            raise RuntimeError(f"the C tick does not run here: {svc.tick_why}")
        loop_cpu: list[float] = []

        def first_tick(_svc: EstimatorService) -> None:  # the loop's own figures from here
            if not loop_cpu:
                loop_cpu.append(cpu_clock())
                if running:
                    running.set()

        s = svc.run(stop, on_tick=first_tick)
        cpu = cpu_clock() - (loop_cpu[0] if loop_cpu else cpu0)
        result.update(figures(s.lateness, s.latency, s.ticks, s.elapsed, cpu, svc.period,
                              s.missed))
        result["inputs_accepted"] = sum(s.accepted.values())
        result["inputs_lost"] = s.lost
        # every period a tick or a counted miss: periods == floor((seconds - shift) / period)
        result["periods"] = s.ticks + s.missed
        result["grid_shift_s"] = s.grid_shift
        result["period_s"] = svc.period
        if s.syncs is not None:
            result["syncs"] = s.syncs
        result["kernel"] = svc.kernel_name()
        result["tick"] = svc.tick_name()
    else:
        naive = NaiveEstimator(bus, net)
        if running:
            running.set()
        naive.run(stop)
        cpu = (naive.cpu if math.isfinite(naive.cpu) else cpu_clock()) - cpu0
        result.update(figures(naive.lateness, naive.latency, naive.ticks, naive.wall, cpu,
                               1e-3))
        result["kernel"] = "python float observers, cantools, Notifier, time.sleep"
    return result


def _plant_node(bus: can.BusABC) -> PlantNode:
    node = PlantNode(bus, load_scenario("paper_braking"), loop=True, truth=False,
                     precompute=True, record=False)
    node.prepare()
    return node


def _plant_process(path: str, peer: str, duration: float, ready: Any, go: Any,
                   halt: Any) -> None:
    bus = UnixSocketBus(path, peer)
    node = _plant_node(bus)
    ready.set()
    go.wait()
    try:
        node.run(halt, duration)
    finally:
        bus.shutdown()


def _estimator_process(kind: str, realtime: bool, path: str, peer: str, running: Any,
                       stop: Any, results: Any) -> None:
    bus = UnixSocketBus(path, peer)
    try:
        results.put(_estimate_live(kind, realtime, bus, Network(), stop, time.process_time,
                                   running))
    finally:
        bus.shutdown()


def _run_processes(kind: str, realtime: bool, duration: float) -> dict[str, Any]:
    """Plant and estimator in two processes, linked by AF_UNIX sockets; this process drains the
    estimator's frames (the rest of the bus)."""
    ctx = mp.get_context("spawn")
    with tempfile.TemporaryDirectory() as tmp:
        est, plant, sink = (f"{tmp}/{n}.sock" for n in ("est", "plant", "sink"))
        drain = UnixSocketBus(sink)
        draining = threading.Event()
        draining.set()

        def consume() -> None:
            while draining.is_set():
                drain.recv(0.05)
        th = threading.Thread(target=consume, daemon=True)
        th.start()
        # Start-up in this order, so that the run is the estimator's steady state: the plant
        # computes its lap, the estimator ticks, then the plant sends; at the end the plant
        # stops first.
        ready, running, go, halt, stop = (ctx.Event() for _ in range(5))
        results = ctx.Queue()
        procs = [ctx.Process(target=_plant_process, args=(plant, est, duration + 60.0,
                                                          ready, go, halt)),
                 ctx.Process(target=_estimator_process, args=(kind, realtime, est, sink,
                                                              running, stop, results))]
        try:
            for p, r in zip(procs, (ready, running)):
                p.start()
                if not r.wait(60):
                    raise RuntimeError(f"{p.name} did not start")
            go.set()
            time.sleep(duration)
            halt.set()
            time.sleep(0.05)
            stop.set()
            result: dict[str, Any] = results.get(timeout=60)
        finally:
            halt.set()
            stop.set()
            for p in procs:
                if p.pid is not None:
                    p.join(timeout=10)
                    if p.is_alive():
                        p.terminate()
            draining.clear()
            th.join()
            drain.shutdown()
    return result


def _run_in_process(kind: str, realtime: bool, duration: float) -> dict[str, Any]:
    """Plant and estimator as two threads of this process on python-can's virtual bus."""
    channel = f"bench-{kind}-{realtime}"
    est_bus = open_estimator_bus("virtual", channel, Network())
    plant_bus = can.Bus(interface="virtual", channel=channel)
    node = _plant_node(plant_bus)
    halt, stop = threading.Event(), threading.Event()
    plant = threading.Thread(target=node.run, args=(halt, duration + 1.0), name="plant")
    out: dict[str, Any] = {}

    def estimator() -> None:
        tid = threading.get_native_id()
        out.update(_estimate_live(kind, realtime, est_bus, Network(), stop,
                                  lambda: thread_cpu(tid)))
    switch = sys.getswitchinterval()
    sys.setswitchinterval(2e-4)  # two threads share the GIL: hand it over often
    try:
        plant.start()
        th = threading.Thread(target=estimator, name="estimator")
        th.start()
        time.sleep(duration)
        stop.set()
        th.join()
    finally:
        sys.setswitchinterval(switch)
        halt.set()
        plant.join()
        for bus in (est_bus, plant_bus):
            bus.shutdown()
    return out


def _run_socketcan(kind: str, realtime: bool, duration: float, channel: str,
                   sample_period_ms: float | None = None, lap_cache: Path | None = None,
                   lockstep: bool = False) -> dict[str, Any]:
    """The estimator in this process on a SocketCAN channel, the plant as ``tireobs-plant``
    (at ``sample_period_ms`` instead of 1 ms on a machine too slow for it; its lap kept in
    ``lap_cache`` for the next run). ``lockstep``: the plant paces the service's ticks
    (``duration`` s of plant time, every sample), the accounting of the path without timing."""
    if lockstep and kind not in PROJECT:
        raise ValueError("only the service has a lockstep mode (the naive loop sleeps)")
    net = Network()
    bus = open_estimator_bus("socketcan", channel, net, lockstep)
    local = Path(sys.executable).parent / "tireobs-plant"  # this venv's first
    exe = str(local) if local.exists() else shutil.which("tireobs-plant")
    cmd = ([exe] if exe else [sys.executable, "-m", "tireobs_can.cli.plant"]) + [
        "--interface", "socketcan", "--channel", channel, "--scenario", "paper_braking",
        "--loop", "--precompute", "--no-truth-frame",
        *(["--lockstep", "--duration", f"{duration:g}"] if lockstep
          else ["--duration", f"{duration + 3.0:g}"])]
    if sample_period_ms:
        cmd += ["--sample-period", f"{sample_period_ms:g}"]
    if lap_cache is not None:
        cmd += ["--lap-cache", str(lap_cache)]
    plant = subprocess.Popen(cmd, stderr=subprocess.DEVNULL)
    try:
        if lockstep:  # the plant's frames wait in this socket; it ends the run
            stop = threading.Event()

            def plant_ended() -> None:
                plant.wait()
                stop.set()
            threading.Thread(target=plant_ended, daemon=True).start()
            return _estimate_live(kind, realtime, bus, net, stop, time.process_time,
                                  clock="bus")
        deadline = time.monotonic() + 120.0
        while bus.recv(1.0) is None:  # the plant computes its lap before it sends
            if time.monotonic() > deadline or plant.poll() is not None:
                raise RuntimeError(f"the plant sent nothing on {channel}")
        stop = threading.Event()
        threading.Timer(duration, stop.set).start()
        return _estimate_live(kind, realtime, bus, net, stop, time.process_time)
    finally:
        plant.terminate()
        try:
            plant.wait(30)
        except subprocess.TimeoutExpired:
            plant.kill()
            plant.wait()
        bus.shutdown()


def live_run(kind: str, realtime: bool, duration: float, transport: str = "processes",
             channel: str = "vcan0", sample_period_ms: float | None = None,
             lap_cache: Path | None = None, lockstep: bool = False) -> dict[str, Any]:
    """One live run of the service (``kind="project"``) or the naive loop, fed by the plant
    emulator, over ``transport``: processes (AF_UNIX), in-process (virtual bus), socketcan."""
    if transport == "processes":
        return _run_processes(kind, realtime, duration)
    if transport == "in-process":
        return _run_in_process(kind, realtime, duration)
    return _run_socketcan(kind, realtime, duration, channel, sample_period_ms, lap_cache,
                          lockstep)
