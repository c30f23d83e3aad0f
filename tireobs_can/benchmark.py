"""``tireobs-can bench``: the 1 kHz path and the replay, each against the naive path, same run.

Every figure is measured twice on the same machine in the same run: the project's path and the
naive one (Python float observers, cantools ``decode_message``/``encode_message`` with its E2E
helper, a python-can ``Notifier`` feeding a ``time.sleep``-paced loop), so the ratio holds on a
noisy machine even where the absolute figure does not. The live loops are fed by the plant
emulator over one of three links: two processes joined by AF_UNIX sockets (the deployment's
shape where the kernel has no CAN), two threads on python-can's in-process virtual bus, or a
real SocketCAN channel (``--interface socketcan --channel vcan0``) with the plant as a
``tireobs-plant`` process. Bare-loop and cyclictest runs give the machine's own floor.

    tireobs-can bench [--duration 60] [--replay-hours 1] [--json perf.json]
"""

from __future__ import annotations

import contextlib
import ctypes
import math
import multiprocessing as mp
import os
import platform
import select
import shutil
import socket
import statistics
import struct
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import can
import numpy as np
from cantools.autosar import compute_profile2_crc

from firmware_sim.bus_node import PlantNode
from firmware_sim.scenario import load_scenario
from firmware_sim.simulate import run as simulate_run
from tireobs_can import kernel
from tireobs_can.buslog import (
    INPUT_COLUMN,
    input_columns,
    log_input_columns,
    read_log,
    write_input_log,
)
from tireobs_can.config import Config, ServiceConfig
from tireobs_can.csvio import read_columns, write_columns
from tireobs_can.network import Network, wheel_signals
from tireobs_can.observer_fixed import FixedPointObserver
from tireobs_can.replay import estimate_columns
from tireobs_can.service import EstimatorService, open_bus, request_realtime
from tireobs_can.timing import Histogram, Pacer
from tireobs_can.vehicle import WHEELS, VehicleEstimator

TARGETS = {"step_us": 20.0, "cpu_pct": 25.0, "jitter_p99_us": 200.0, "miss_pct": 0.1,
           "latency_p99_us": 1000.0, "replay_wheel_steps_s": 1e6}
SCENARIO = "noisy_dropouts"  # lost samples included: the replay pays for the gaps too


def per_call(fn: Callable[[], object], n: int, repeat: int = 5) -> float:
    """Median over ``repeat`` runs of the mean time of one call, in seconds."""
    runs = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        runs.append((time.perf_counter() - t0) / n)
    return statistics.median(runs)


def thread_cpu(tid: int) -> float:
    """CPU seconds of one thread of this process (Linux), NaN elsewhere."""
    try:
        return int(Path(f"/proc/self/task/{tid}/schedstat").read_text().split()[0]) / 1e9
    except (OSError, ValueError, IndexError):
        return math.nan


# -- pieces: observer step, frame codec ---------------------------------------------------------

def observer_steps(repeat: int) -> dict[str, float]:
    """One 4-wheel step (observers + fused speed), us, for each implementation."""
    ws, bp, dq = [95.0, 95.2, 94.9, 95.1], [8.0] * 4, [0.0] * 4
    out = {}
    for name, make, n in (
            ("python float", lambda: VehicleEstimator(), 2000),
            ("python fixed", lambda: VehicleEstimator(factory=FixedPointObserver), 2000),
            ("compiled float", lambda: kernel.CompiledVehicle(), 20000),
            ("compiled fixed", lambda: kernel.CompiledVehicle(fixed=True), 20000)):
        if name.startswith("compiled") and not kernel.available():
            continue
        veh = make()
        for _ in range(50):  # rolling, settled
            veh.step(0.001, ws, bp, dq)
        out[name] = per_call(lambda veh=veh: veh.step(0.001, ws, bp, dq), n, repeat) * 1e6
    return out


def _naive_crc(data: bytes | bytearray, data_ids: tuple[int, ...]) -> int:
    return compute_profile2_crc(bytes(data), data_ids[data[1] & 0xF]) or 0


def codec_costs(net: Network, repeat: int) -> dict[str, Any]:
    """Decode and encode of one WheelSpeeds frame, us: cantools' own path (decode_message /
    encode_message and its profile 2 helper) against the project's codec; values checked equal."""
    db, ws = net.db, net["WheelSpeeds"]
    values = {s: 88.8 + i for i, s in enumerate(wheel_signals("WheelSpeeds"))}
    frame = bytes(ws.encode(values, counter=5))
    naive = db.decode_message(ws.frame_id, frame, decode_choices=False)
    ours = ws.decode(frame)
    if any(abs(naive[k] - ours[k]) > 1e-9 for k in values):
        raise AssertionError(f"codec paths disagree: {naive} != {ours}")
    raw = {**values, "WheelSpeeds_Crc": 0, "WheelSpeeds_Counter": 5}
    naive_frame = bytearray(db.encode_message(ws.frame_id, raw))
    naive_frame[0] = _naive_crc(naive_frame, ws.data_ids)
    if bytes(naive_frame) != frame:
        raise AssertionError("encoders disagree")

    def naive_decode() -> object:
        if frame[0] != _naive_crc(frame, ws.data_ids):
            raise ValueError
        return db.decode_message(ws.frame_id, frame, decode_choices=False)

    def naive_encode() -> object:
        data = bytearray(db.encode_message(ws.frame_id, raw))
        data[0] = _naive_crc(data, ws.data_ids)
        return data

    n = 20000
    return {
        "cantools decode_message": per_call(
            lambda: db.decode_message(ws.frame_id, frame, decode_choices=False), n, repeat) * 1e6,
        "naive decode (decode_message + cantools E2E)": per_call(naive_decode, n, repeat) * 1e6,
        "project decode (length, CRC, range, invalid)": per_call(
            lambda: ws.decode(frame), n, repeat) * 1e6,
        "cantools encode_message": per_call(
            lambda: db.encode_message(ws.frame_id, raw), n, repeat) * 1e6,
        "naive encode (encode_message + cantools E2E)": per_call(naive_encode, n, repeat) * 1e6,
        "project encode (clamp, invalid, counter, CRC)": per_call(
            lambda: ws.encode(values), n, repeat) * 1e6,
        "checked equal": True,
    }


class NullBus(can.BusABC):
    """A bus that accepts every frame and receives none: a tick without I/O."""

    def __init__(self) -> None:
        super().__init__(channel="null")

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        pass

    def _recv_internal(self, timeout: float | None) -> tuple[None, bool]:
        return None, False


def tick_costs(net: Network, repeat: int) -> dict[str, float]:
    """One whole tick, us, in a tight loop (warm caches: a lower bound of the live cost): one
    WheelSpeeds frame received and checked, four wheels, both 1 ms estimate frames encoded."""
    ws, out = net["WheelSpeeds"], {}
    frames = [ws.encode(dict.fromkeys(wheel_signals("WheelSpeeds"), 88.8), counter=c)
              for c in range(16)]
    for compiled in (False, True):
        if compiled and not kernel.available():
            continue
        for fixed in (False, True):
            cfg = Config(fixed_point=fixed, service=ServiceConfig(compiled_kernel=compiled))
            svc = EstimatorService(cfg, NullBus(), net)
            inp = svc.inputs
            for name in ("BrakePressures", "DriveTorque"):
                codec = net[name]
                inp.receive(codec.frame_id, codec.encode(
                    dict.fromkeys(wheel_signals(name), 5.0)), 0.0)
            state = {"k": 0, "t": 0.0}

            def tick(svc: EstimatorService = svc, inp=inp, state=state) -> None:
                state["k"] += 1
                state["t"] += 1e-3
                inp.receive(ws.frame_id, frames[state["k"] & 15], state["t"])
                svc.tick(state["t"], 1e-3)
            out[f"{'compiled' if compiled else 'python'} {'fixed' if fixed else 'float'}"] = (
                per_call(tick, 3000, repeat) * 1e6)
            svc.bus.shutdown()
    return out


# -- live loops ---------------------------------------------------------------------------------

class NaiveEstimator(can.Listener):
    """The textbook loop: a python-can Notifier thread decodes each frame with cantools, the main
    loop sleeps one period with ``time.sleep``, steps the Python observers and encodes with
    cantools. Same inputs, same outputs, same checks (CRC) as the service."""

    def __init__(self, bus: can.BusABC, net: Network, brake_gain: float = 25.0) -> None:
        self.bus, self.net, self.db = bus, net, net.db
        self.vehicle = VehicleEstimator(brake_gain=brake_gain)
        self.ids = {net[n].frame_id: net[n] for n in ("WheelSpeeds", "BrakePressures",
                                                       "DriveTorque")}
        self.values = {n: [math.nan] * 4 for n in ("WheelSpeeds", "BrakePressures",
                                                   "DriveTorque")}
        self.new_speed: float | None = None  # driver stamp of a wheel speed not yet used
        self.lateness = Histogram()
        self.latency = Histogram(bin_width=10e-6, span=0.1)
        self.ticks = 0
        self.tids: set[int] = set()

    def on_message_received(self, msg: can.Message) -> None:
        self.tids.add(threading.get_native_id())
        codec = self.ids.get(msg.arbitration_id)
        if codec is None or msg.data[0] != _naive_crc(msg.data, codec.data_ids):
            return
        sig = self.db.decode_message(msg.arbitration_id, bytes(msg.data), decode_choices=False)
        self.values[codec.name] = [float(sig[s]) for s in wheel_signals(codec.name)]
        if codec.name == "WheelSpeeds":
            self.new_speed = msg.timestamp

    def run(self, stop: threading.Event, period: float = 1e-3) -> None:
        self.tids.add(threading.get_native_id())
        notifier = can.Notifier(self.bus, [self], timeout=0.1)
        tf, vs = self.net["TireForces"], self.net["VehicleSpeedEst"]
        msgs = [can.Message(arbitration_id=c.frame_id, is_extended_id=False) for c in (tf, vs)]
        t0 = prev = time.monotonic()
        counter = 0
        try:
            while not stop.is_set():
                time.sleep(period)
                now = time.monotonic()
                self.lateness.add(now - prev - period)  # relative pacing: each overshoot adds
                prev = now
                self.ticks += 1
                stamp, self.new_speed = self.new_speed, None
                speeds = self.values["WheelSpeeds"] if stamp is not None else [None] * 4
                est = self.vehicle.step(period, speeds, self.values["BrakePressures"],
                                        self.values["DriveTorque"])
                sig = [dict(zip(wheel_signals("TireForces"), (e.force for e in est.wheels))),
                       {"VehicleSpeed": est.v,
                        **dict(zip(wheel_signals("VehicleSpeedEst"),
                                   (e.slip for e in est.wheels)))}]
                for codec, msg, values in zip((tf, vs), msgs, sig):
                    data = bytearray(self.db.encode_message(
                        codec.frame_id, {**values, f"{codec.name}_Crc": 0,
                                         f"{codec.name}_Counter": counter}, strict=False))
                    data[0] = _naive_crc(data, codec.data_ids)
                    msg.data = data
                    self.bus.send(msg)
                counter = (counter + 1) & 0xF
                if stamp is not None:
                    self.latency.add(time.time() - stamp)
        finally:
            self.cpu = sum(thread_cpu(t) for t in self.tids)  # before the Notifier's thread ends
            notifier.stop()
        self.wall = time.monotonic() - t0


def _figures(lateness: Histogram, latency: Histogram, ticks: int, wall: float, cpu: float,
             period: float, missed: int | None = None) -> dict[str, float]:
    """``missed``: deadlines skipped (absolute pacing); None: the ticks short of wall/period
    (a sleep-paced loop has no deadlines, it falls behind)."""
    if missed is None:
        missed = max(0, round(wall / period) - ticks)
    return {
        "ticks": ticks, "seconds": wall, "rate_hz": ticks / wall,
        "miss_pct": 100.0 * missed / max(ticks + missed, 1),
        "jitter_p50_us": lateness.percentile(50) * 1e6,
        "jitter_p99_us": lateness.percentile(99) * 1e6,
        "jitter_p999_us": lateness.percentile(99.9) * 1e6, "jitter_max_us": lateness.max * 1e6,
        "latency_p50_us": latency.percentile(50) * 1e6,
        "latency_p99_us": latency.percentile(99) * 1e6,
        "latency_p999_us": latency.percentile(99.9) * 1e6, "latency_max_us": latency.max * 1e6,
        "cpu_pct": 100.0 * cpu / wall,
    }


class UnixSocketBus(can.BusABC):
    """A CAN link between two processes over AF_UNIX sequenced packets (stamp, ID, DLC, data).

    The bench's stand-in for vcan0 on a kernel without CAN: like a SocketCAN raw socket it
    costs one system call per frame and one poll per wait, keeps sender and estimator in
    separate processes, as they are deployed (no shared interpreter lock), and buffers frames
    by the byte (no datagram-count limit, as SocketCAN's receive buffer). The stamp is the
    sender's wall clock, as the kernel stamps a SocketCAN frame on arrival. Each bus listens on
    ``channel`` for one sender and sends to the bus listening on ``peer``.
    """

    FRAME = struct.Struct("<dIB8s")

    def __init__(self, channel: str, peer: str | None = None, **kwargs: Any) -> None:
        self.listener = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        self.listener.bind(channel)
        self.listener.listen(1)
        self.listener.setblocking(False)
        self.rx: socket.socket | None = None  # the sender's connection, once it connects
        self.tx: socket.socket | None = None
        self.path, self.peer = channel, peer
        super().__init__(channel=channel, **kwargs)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        data = self.FRAME.pack(time.time(), msg.arbitration_id, msg.dlc, bytes(msg.data))
        try:
            if self.tx is None:
                tx = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
                tx.connect(self.peer)  # type: ignore[arg-type]
                tx.setblocking(False)
                self.tx = tx
            if not select.select([], [self.tx], [], 0.005 if timeout is None else timeout)[1]:
                raise can.CanOperationError("send: the receiver's buffer stays full")
            self.tx.send(data)
        except OSError as err:  # no receiver (yet, or any more)
            raise can.CanOperationError(f"send: {err}") from err

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        # select, as python-can's socketcan does: its timeout has microseconds, where a socket
        # timeout is rounded up to whole milliseconds (poll)
        sock = self.rx if self.rx is not None else self.listener
        if not select.select([sock], [], [], timeout)[0]:
            return None, False
        if self.rx is None:
            self.rx = self.listener.accept()[0]
            self.rx.setblocking(False)
            return None, False
        try:
            raw = self.rx.recv(64)
        except BlockingIOError:
            return None, False
        if not raw:  # the sender went away; wait for the next one
            self.rx.close()
            self.rx = None
            return None, False
        stamp, can_id, dlc, data = self.FRAME.unpack(raw)
        return can.Message(timestamp=stamp, arbitration_id=can_id, is_extended_id=False,
                           dlc=dlc, data=data[:dlc], is_rx=True), False

    def shutdown(self) -> None:
        super().shutdown()
        for sock in (self.rx, self.tx, self.listener):
            if sock is not None:
                sock.close()
        with contextlib.suppress(OSError):
            os.unlink(self.path)


def _estimate_live(kind: str, realtime: bool, bus: can.BusABC, net: Network,
                   stop: Any, cpu_clock: Callable[[], float], running: Any = None
                   ) -> dict[str, Any]:
    """Run the service or the naive loop on ``bus`` until ``stop`` is set; its figures.
    ``running`` (an event) is set once the loop ticks."""
    with _realtime(realtime) as granted:
        result = _loop_figures(kind, bus, net, stop, cpu_clock, running)
    result["realtime"] = granted
    return result


def _loop_figures(kind: str, bus: can.BusABC, net: Network, stop: Any,
                  cpu_clock: Callable[[], float], running: Any) -> dict[str, Any]:
    cfg = Config(service=ServiceConfig(log_interval=3600.0))  # real time: asked by _realtime
    result: dict[str, Any] = {}
    cpu0 = cpu_clock()
    if kind == "project":
        svc = EstimatorService(cfg, bus, net)
        s = svc.run(stop, on_tick=(lambda _svc: running.set()) if running else None)
        wall = time.monotonic() - svc._wall0
        result.update(_figures(s.lateness, s.latency, s.ticks, wall, cpu_clock() - cpu0,
                               svc.period, s.missed))
        result["inputs_accepted"] = sum(s.accepted.values())
        result["kernel"] = svc.kernel_name()
    else:
        naive = NaiveEstimator(bus, net)
        if running:
            running.set()
        naive.run(stop)
        cpu = (naive.cpu if math.isfinite(naive.cpu) else cpu_clock()) - cpu0
        result.update(_figures(naive.lateness, naive.latency, naive.ticks, naive.wall, cpu,
                               1e-3))
        result["kernel"] = "python float observers, cantools, Notifier, time.sleep"
    return result


@contextlib.contextmanager
def _realtime(realtime: bool) -> Iterator[str]:
    """SCHED_FIFO 50 and locked memory for the calling thread while inside (what the daemon
    asks for), then memory unlocked again, so that the next run starts as it would alone;
    yields what was granted."""
    try:
        yield request_realtime(50 if realtime else 0, realtime)
    finally:
        if realtime:
            with contextlib.suppress(OSError, AttributeError):
                ctypes.CDLL(None).munlockall()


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
            result = results.get(timeout=60)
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
    est_bus = open_bus("virtual", channel, Network())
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
                   sample_period_ms: float | None = None) -> dict[str, Any]:
    """The estimator in this process on a SocketCAN channel, the plant as ``tireobs-plant``
    (at ``sample_period_ms`` instead of 1 ms on a machine too slow for it)."""
    net = Network()
    bus = open_bus("socketcan", channel, net)
    local = Path(sys.executable).parent / "tireobs-plant"  # this venv's first
    exe = str(local) if local.exists() else shutil.which("tireobs-plant")
    cmd = ([exe] if exe else [sys.executable, "-m", "firmware_sim.cli"]) + [
        "--interface", "socketcan", "--channel", channel, "--scenario", "paper_braking",
        "--loop", "--precompute", "--no-truth-frame", "--duration", f"{duration + 3.0:g}"]
    if sample_period_ms:
        cmd += ["--sample-period", f"{sample_period_ms:g}"]
    plant = subprocess.Popen(cmd, stderr=subprocess.DEVNULL)
    try:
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
             channel: str = "vcan0", sample_period_ms: float | None = None) -> dict[str, Any]:
    """One live run of the service (``kind="project"``) or the naive loop, fed by the plant
    emulator, over ``transport``: processes (AF_UNIX), in-process (virtual bus), socketcan."""
    if transport == "processes":
        return _run_processes(kind, realtime, duration)
    if transport == "in-process":
        return _run_in_process(kind, realtime, duration)
    return _run_socketcan(kind, realtime, duration, channel, sample_period_ms)


# -- replay -------------------------------------------------------------------------------------

def _long_run(seconds: float) -> dict[str, np.ndarray]:
    """A run of ``seconds`` at 1 kHz: the scenario's lap, again and again, on one time base."""
    base = simulate_run(load_scenario(SCENARIO))
    keys = ["t"] + [f"{n}_{w}" for n in INPUT_COLUMN.values() for w in WHEELS]
    n = len(base["t"])
    reps = max(1, math.ceil(seconds * 1000 / n))
    cols = {k: np.tile(base[k], reps)[: int(seconds * 1000)] for k in keys}
    cols["t"] = np.arange(len(cols["t"])) * 1e-3
    return cols


def replay_figures(hours: float, tmp: Path, naive_seconds: float = 30.0) -> dict[str, Any]:
    """Wheel-steps per second: Python loop (naive) and compiled kernel on columns in memory,
    then whole files (CSV and .npz in, estimates out) and a candump log, as a user runs them."""
    cols = _long_run(hours * 3600)
    steps = 4 * len(cols["t"])
    out: dict[str, Any] = {"rows": len(cols["t"]), "wheel_steps": steps}
    short = {k: v[: int(naive_seconds * 1000)] for k, v in cols.items()}
    t0 = time.perf_counter()
    estimate_columns(short, compiled=False)
    out["python loop (columns in memory)"] = 4 * len(short["t"]) / (time.perf_counter() - t0)
    if kernel.available():
        t0 = time.perf_counter()
        estimate_columns(cols)
        out["compiled kernel (columns in memory)"] = steps / (time.perf_counter() - t0)
    for suffix in (".npz", ".csv"):
        src, dst = tmp / f"long{suffix}", tmp / f"est{suffix}"
        write_columns(src, cols)
        t0 = time.perf_counter()
        write_columns(dst, estimate_columns(read_columns(src)))
        out[f"file to file, {suffix} (read, estimate, write)"] = steps / (
            time.perf_counter() - t0)
        src.unlink()
        dst.unlink()
    log_seconds = min(hours * 3600, 60.0)
    log = tmp / "long.log"
    write_input_log(log, {k: v[: int(log_seconds * 1000)] for k, v in cols.items()})
    for label, read in (("python-can reader", lambda: input_columns(read_log(log))),
                        ("vectorised reader", lambda: log_input_columns(log))):
        t0 = time.perf_counter()
        est = estimate_columns(read()[0])
        out[f"candump log, {log_seconds:g} s, {label} (parse, check, estimate)"] = 4 * len(
            est["t"]) / (time.perf_counter() - t0)
    log.unlink()
    return out


# -- report -------------------------------------------------------------------------------------

def machine() -> dict[str, Any]:
    cpu = "unknown"
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    return {"cpu": cpu, "cores": os.cpu_count(), "kernel": platform.release(),
            "python": platform.python_version(), "compiled_kernel": kernel.available(),
            "date": time.strftime("%Y-%m-%d %H:%M")}


def bare_loop(realtime: bool, duration: float) -> dict[str, Any]:
    """The floor of any Python loop here: the same Pacer with no work at all."""
    out: dict[str, Any] = {}

    def target() -> None:
        tid = threading.get_native_id()
        with _realtime(realtime) as granted:
            pacer = Pacer(1e-3)
            cpu0, t0 = thread_cpu(tid), time.monotonic()
            while time.monotonic() - t0 < duration:
                pacer.wait()
            wall = time.monotonic() - t0
            out.update(_figures(pacer.lateness, Histogram(), pacer.ticks, wall,
                                thread_cpu(tid) - cpu0, 1e-3, pacer.missed))
        out["realtime"] = granted
    th = threading.Thread(target=target, name="bare-loop")
    th.start()
    th.join()
    return out


def cyclictest(realtime: bool, duration: float) -> dict[str, Any] | None:
    """The kernel's own timer wake-up latency at 1 kHz (rt-tests' cyclictest, C), if installed:
    what no program on this machine can beat."""
    exe = shutil.which("cyclictest")
    if exe is None:
        return None
    loops = int(duration * 1000)
    cmd = [exe, "-q", "-m", "-i", "1000", "-l", str(loops), "-h", "10000"] + (
        ["-p", "50"] if realtime else [])
    try:
        text = subprocess.run(cmd, capture_output=True, text=True, timeout=duration + 30).stdout
    except (OSError, subprocess.SubprocessError):
        return None
    hist = Histogram(bin_width=1e-6, span=0.01)
    worst = 0.0
    for line in text.splitlines():
        parts = line.split()
        if line.startswith("# Max Latencies"):
            worst = float(parts[-1]) * 1e-6
        elif len(parts) == 2 and parts[0].isdigit():
            for _ in range(int(parts[1])):
                hist.add(int(parts[0]) * 1e-6)
    if not hist.count:
        return None
    late = int(sum(hist.bins[1000:]))  # woke a whole period late or later
    return {"jitter_p50_us": hist.percentile(50) * 1e6, "jitter_p99_us": hist.percentile(99) * 1e6,
            "jitter_p999_us": hist.percentile(99.9) * 1e6, "jitter_max_us": worst * 1e6,
            "miss_pct": 100.0 * late / hist.count, "ticks": hist.count}


LIVE_RUNS = {  # transport: the runs, (kind, real-time)
    "processes": (("project", True), ("project", False), ("naive", False)),
    "in-process": (("project", False), ("naive", False)),
    "socketcan": (("project", True), ("project", False), ("naive", False)),
}


def run_all(duration: float = 60.0, replay_hours: float = 1.0, repeat: int = 5,
            transports: tuple[str, ...] = ("processes", "in-process"), channel: str = "vcan0",
            echo: Callable[[str], None] = print) -> dict[str, Any]:
    res: dict[str, Any] = {"machine": machine(), "targets": TARGETS}
    echo(f"machine: {res['machine']}")
    res["observer_step_us"] = observer_steps(repeat)
    echo(f"observer step: {res['observer_step_us']}")
    res["codec_us"] = codec_costs(Network(), repeat)
    echo(f"codec: {res['codec_us']}")
    res["tick_us"] = tick_costs(Network(), repeat)
    echo(f"tick: {res['tick_us']}")
    res["baseline"] = {}
    if transports:
        for rt in (True, False):
            sched = "SCHED_FIFO" if rt else "normal scheduling"
            echo(f"baselines, {sched}: {duration:g} s each ...")
            res["baseline"][f"bare Python loop, {sched}"] = bare_loop(rt, duration)
            cyc = cyclictest(rt, duration)
            if cyc is not None:
                res["baseline"][f"cyclictest (C), {sched}"] = cyc
            echo(f"  {res['baseline']}")
    res["live"] = {}
    for transport in transports:
        for kind, rt in LIVE_RUNS[transport]:
            key = f"{kind}, {transport}, {'SCHED_FIFO' if rt else 'normal scheduling'}"
            echo(f"live run {key}: {duration:g} s ...")
            res["live"][key] = live_run(kind, rt, duration, transport, channel)
            echo(f"  {res['live'][key]}")
    with tempfile.TemporaryDirectory() as tmp:
        echo(f"replay of {replay_hours:g} h at 1 kHz ...")
        res["replay_wheel_steps_s"] = replay_figures(replay_hours, Path(tmp))
    return res


def table(res: dict[str, Any]) -> str:
    """The figures as a Markdown table: project, naive, ratio, target."""
    rows = ["| figure | project | naive | ratio | target |", "|---|---|---|---|---|"]
    step = res["observer_step_us"]
    naive_step = step["python float"]
    for name, us in step.items():
        rows.append(f"| 4-wheel observer step, {name} (us) | {us:.1f} | {naive_step:.1f} | "
                    f"{naive_step / us:.1f}x | <= {TARGETS['step_us']:g} |")
    c = res["codec_us"]
    for what in ("decode", "encode"):
        ours = next(v for k, v in c.items() if k.startswith(f"project {what}"))
        naive = next(v for k, v in c.items() if k.startswith(f"naive {what}"))
        bare = c[f"cantools {what}_message"]
        rows.append(f"| {what} one frame, with E2E (us) | {ours:.1f} | {naive:.1f} | "
                    f"{naive / ours:.1f}x | (cantools alone, no E2E: {bare:.1f}) |")
    ticks = res.get("tick_us", {})
    for name, us in ticks.items():
        base = ticks.get("python float", us)
        rows.append(f"| tick without I/O, {name} observers (us) | {us:.1f} | {base:.1f} | "
                    f"{base / us:.1f}x | |")
    live = res.get("live", {})
    for key, r in live.items():
        transport = key.split(", ")[1]
        naive_live = next((v for k, v in live.items()
                           if k.startswith(f"naive, {transport},")), None)
        if naive_live is None or r is naive_live:
            continue
        for fig, label, target in (
                ("cpu_pct", "CPU at 1 kHz (% of a core)", "cpu_pct"),
                ("jitter_p99_us", "tick lateness p99 (us)", "jitter_p99_us"),
                ("miss_pct", "deadline misses (%)", "miss_pct"),
                ("latency_p99_us", "input-to-estimate latency p99 (us)", "latency_p99_us")):
            ours, naive = r[fig], naive_live[fig]
            ratio = f"{naive / ours:.1f}x" if ours > 0 else "-"
            rows.append(f"| {label}, {key} | {ours:.2f} | {naive:.2f} | {ratio} | "
                        f"<= {TARGETS[target]:g} |")
        rows.append(f"| latency p50 / p99.9 / max (us), {key} | {r['latency_p50_us']:.0f} / "
                    f"{r['latency_p999_us']:.0f} / {r['latency_max_us']:.0f} | "
                    f"{naive_live['latency_p50_us']:.0f} / {naive_live['latency_p999_us']:.0f} "
                    f"/ {naive_live['latency_max_us']:.0f} | | |")
    for key, r in res.get("baseline", {}).items():
        rows.append(f"| baseline {key}: lateness p50 / p99 / p99.9 / max (us), misses (%) | "
                    f"{r['jitter_p50_us']:.0f} / {r['jitter_p99_us']:.0f} / "
                    f"{r['jitter_p999_us']:.0f} / {r['jitter_max_us']:.0f}, "
                    f"{r['miss_pct']:.2f} | | | |")
    rp = res["replay_wheel_steps_s"]
    base = rp["python loop (columns in memory)"]
    for name, rate in rp.items():
        if name in ("rows", "wheel_steps"):
            continue
        rows.append(f"| replay {name} (wheel-steps/s) | {rate:,.0f} | {base:,.0f} | "
                    f"{rate / base:.1f}x | >= {TARGETS['replay_wheel_steps_s']:,.0f} |")
    return "\n".join(rows)
