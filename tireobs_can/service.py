"""The estimator daemon's loop: frames in, 1 kHz observer ticks, estimate frames out (adapter).

One thread does everything, in this order every tick:

    sleep to the deadline -> read the queued frames  (Inputs: checks, freshest values)
    -> vehicle.step(dt, wheel speeds or None, pressures, torques)   (the compiled kernel)
    -> TireForces, VehicleSpeedEst frames; EstimatorStatus every 10 ms, EstimatorDiag every 100 ms
    -> move the deadline grid towards the WheelSpeeds arrivals (phase lock)

Deadlines are absolute on the monotonic clock (:class:`~tireobs_can.timing.Pacer`). A tick sees
a wheel speed only if a new frame arrived since the previous tick; otherwise the observers predict
(inputs slower than 1 kHz are fine). The loop's own timing (tick lateness, deadline misses,
frame-to-estimate latency, CPU use) goes into the diag frames and the log.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import gc
import logging
import math
import os
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from enum import IntEnum

import can

from tireobs_can.config import Config
from tireobs_can.estimator import Health
from tireobs_can.inputs import Inputs, Reject
from tireobs_can.kernel import WHY_NOT, CompiledVehicle, make_vehicle
from tireobs_can.network import MessageCodec, Network, wheel_signals
from tireobs_can.sdnotify import SystemdNotifier
from tireobs_can.timing import Histogram, Pacer
from tireobs_can.vehicle import VehicleEstimate

log = logging.getLogger("tireobs_can.service")
STATUS_INTERVAL = 2.0  # s between STATUS= updates to systemd
REOPEN_BACKOFF = (0.05, 2.0)  # s: first and longest wait between attempts to reopen the bus
VALID, STALE = int(Health.VALID), int(Health.STALE)  # plain ints: IntFlag operators are slow
PHASE_GAIN = 0.1  # fraction of the phase error corrected per WheelSpeeds frame
PHASE_STEP = 50e-6  # s: largest grid shift per tick (a tick's dt stays within 5 % of the period)
PHASE_QUANTILE = 0.99  # the margin covers this fraction of the arrivals' lateness
PHASE_QUANTILE_STEP = 5e-6  # s: step of its online estimate (up on a late frame, down else)
PHASE_MEAN_GAIN = 0.05  # smoothing of the arrivals' mean phase, the reference of lateness
PHASE_LOCK_FRAMES = 100  # frames to pull in the lock before the jitter is estimated


class Mode(IntEnum):
    """Values of EstimatorStatus.Mode (the DBC's value table)."""

    STARTING = 0
    RUNNING = 1
    DEGRADED = 2
    STOPPING = 3


class RateLimitedLog:
    """At most one warning per ``interval`` seconds per key; the suppressed ones are counted."""

    def __init__(self, interval: float = 5.0) -> None:
        self.interval = interval
        self.last: dict[str, float] = {}
        self.suppressed: dict[str, int] = {}

    def warning(self, key: str, msg: str, now: float) -> None:
        if now - self.last.get(key, -math.inf) >= self.interval:
            n = self.suppressed.pop(key, 0)
            log.warning("%s%s", msg, f" (+{n} more since last report)" if n else "")
            self.last[key] = now
        else:
            self.suppressed[key] = self.suppressed.get(key, 0) + 1


def request_realtime(priority: int, lock_memory: bool) -> str:
    """Ask for SCHED_FIFO and locked memory; returns what was granted, for the log."""
    granted = []
    if priority > 0 and hasattr(os, "sched_setscheduler"):
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            granted.append(f"SCHED_FIFO priority {priority}")
        except OSError as err:
            granted.append(f"normal scheduling (SCHED_FIFO {priority} refused: {err.strerror})")
    else:
        granted.append("normal scheduling (real-time not requested)")
    if lock_memory:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or None, use_errno=True)
        if libc.mlockall(3) == 0:  # MCL_CURRENT | MCL_FUTURE
            granted.append("memory locked")
        else:
            granted.append(f"memory not locked ({os.strerror(ctypes.get_errno())})")
    return ", ".join(granted)


@dataclass
class TickStats:
    """Figures of a run, for the log, the diag frames and the tests."""

    ticks: int
    missed: int
    lateness: Histogram
    latency: Histogram
    rejected: dict[str, int]
    accepted: dict[str, int]
    lost: int
    superseded: int
    sent: dict[str, int]
    tx_errors: int
    bus_errors: int
    reopens: int
    cpu_load: float  # percent of one core over the whole run


class EstimatorService:
    """The estimator node on a python-can bus."""

    def __init__(self, cfg: Config, bus: can.BusABC, network: Network | None = None,
                 clock: Callable[[], float] = time.monotonic,
                 opener: Callable[[], can.BusABC] | None = None) -> None:
        self.cfg = cfg
        self.bus = bus
        self.opener = opener  # opens the bus again after a bus fault (None: never reopen)
        self.bus_down_since: float | None = None
        self.next_reopen = 0.0
        self.backoff = REOPEN_BACKOFF[0]
        self.bus_errors = 0
        self.reopens = 0
        self.net = network or Network()
        self.clock = clock
        self.period = 1.0 / cfg.service.tick_rate
        self.inputs = Inputs(self.net, cfg.service.stale_cycles, cfg.observer.stale_after)
        # The observers flag a wheel stale on the same budget as the receiver: derived from the
        # WheelSpeeds cycle time (service.stale_cycles of them), never below stale_after.
        params = replace(cfg.observer, stale_after=self.inputs.budget["WheelSpeeds"])
        self.vehicle = make_vehicle(params, cfg.brake_gain, cfg.fixed_point,
                                    cfg.service.compiled_kernel)
        self.estimate: VehicleEstimate | None = None
        self.mode = Mode.STARTING
        self.latency = Histogram(bin_width=10e-6, span=0.1)
        self.window_late = 0.0  # largest tick lateness since the last status frame
        self.tx_errors = 0
        self.sent = {}
        self.warn = RateLimitedLog()
        # Transmit schedule: (codec, message object reused every send, period in ticks, phase)
        self.schedule = []
        for i, name in enumerate(("TireForces", "VehicleSpeedEst", "EstimatorStatus",
                                  "EstimatorDiag")):
            codec = self.net[name]
            every = max(1, round(codec.cycle_time / self.period)) if codec.cycle_time else 1
            msg = can.Message(arbitration_id=codec.frame_id, is_extended_id=False,
                              data=bytearray(codec.length))
            self.schedule.append((codec, msg, every, (i * 3) % every))
            self.sent[name] = 0
        self.pacer: Pacer | None = None
        self.phase_target = cfg.service.phase_margin  # s from a WheelSpeeds arrival to its tick
        self.phase_jitter = 0.0  # s, 99th percentile of the arrivals' lateness
        self.phase_mean = self.phase_target  # s, the arrivals' recent mean wait for their tick
        self.phase_frames = 0
        self.tick_wall: float | None = None  # wall-clock time of the running tick's start
        self._cpu0 = time.process_time()
        self._wall0 = clock()
        self._diag_cpu = (self._cpu0, self._wall0)
        self.cpu_load_window = math.nan
        self._status_mark = (clock(), 0)  # (time, ticks) of the last status line

    # -- receive -------------------------------------------------------------------------------

    def on_frame(self, msg: can.Message, now: float) -> None:
        try:
            reason = self.inputs.receive(msg.arbitration_id, msg.data, now,
                                         is_remote=msg.is_remote_frame,
                                         is_error=msg.is_error_frame, is_fd=msg.is_fd,
                                         stamp=msg.timestamp or None)
        except Exception as err:  # a frame must never stop the loop: count it, say it
            self.inputs.last_error = f"frame 0x{msg.arbitration_id:03X}: {err!r}"
            reason = self.inputs.reject(Reject.OTHER)
        if reason is not None:
            self.warn.warning(f"reject-{reason.name}",
                              f"rejected input frame ({self.inputs.last_error})", now)

    def idle(self, timeout: float) -> None:
        """Receive frames for at most ``timeout`` seconds (the Pacer's wait)."""
        if self.bus_down_since is not None:  # no bus until the next reopen attempt
            time.sleep(max(timeout, 0.0))
            return
        try:
            msg = self.bus.recv(timeout)
            if msg is not None:
                self.backoff = REOPEN_BACKOFF[0]  # the bus works: the next fault starts over
            for _ in range(64):  # bounded: a flood cannot starve the tick
                if msg is None:
                    return
                self.on_frame(msg, self.clock())
                msg = self.bus.recv(0.0)
        except (can.CanError, OSError) as err:  # link down, interface gone, driver error
            self._bus_failed(err)

    # -- bus faults: report, retry with backoff, resume; give up only after bus_give_up s ------

    def _bus_failed(self, err: Exception) -> None:
        now = self.clock()
        self.bus_errors += 1
        self.warn.warning("bus", f"bus error on {self.cfg.service.channel}: {err}", now)
        if self.opener is None:
            time.sleep(0.001)  # nothing to reopen with: keep trying to receive
            return
        with contextlib.suppress(Exception):  # a broken bus may fail to close: dropped anyway
            self.bus.shutdown()
        if self.bus_down_since is None:
            self.bus_down_since = now
        self.next_reopen = now + self.backoff

    def _try_reopen(self, now: float) -> None:
        if self.bus_down_since is None or now < self.next_reopen or self.opener is None:
            return
        try:
            self.bus = self.opener()
        except Exception as err:
            if now - self.bus_down_since > self.cfg.service.bus_give_up:
                raise BusError(f"{self.cfg.service.channel}: no bus for "
                               f"{now - self.bus_down_since:.0f} s ({err}); giving up") from err
            self.backoff = min(self.backoff * 2.0, REOPEN_BACKOFF[1])
            self.next_reopen = now + self.backoff
            self.warn.warning("reopen", f"reopening {self.cfg.service.channel} failed: {err}; "
                              f"next try in {self.backoff:.2f} s", now)
            return
        log.warning("bus %s reopened after %.2f s down", self.cfg.service.channel,
                    now - self.bus_down_since)
        self.reopens += 1
        self.bus_down_since = None
        # Longer waits until a frame arrives again: a link that is still down makes the new
        # socket fail at once, and must not be reopened every 50 ms.
        self.backoff = min(self.backoff * 2.0, REOPEN_BACKOFF[1])

    # -- tick ----------------------------------------------------------------------------------

    def tick(self, now: float, dt: float) -> None:
        inp = self.inputs
        got_wheel_speed = inp.new_wheel_speed
        arrival, stamp = inp.wheel_speed_time, inp.wheel_speed_stamp
        speeds = inp.take_wheel_speed()
        est = self.vehicle.step(dt, speeds if speeds is not None else (None,) * 4,
                                inp.brake_pressure, inp.drive_torque)
        self.estimate = est
        torque_ok = inp.fresh("BrakePressures", now) and inp.fresh("DriveTorque", now)
        health = [self._health(int(e.health), i, torque_ok) for i, e in enumerate(est.wheels)]
        valid = [h & VALID != 0 for h in health]
        if not inp.started():
            self.mode = Mode.STARTING
        elif self.mode != Mode.STOPPING:
            self.mode = Mode.RUNNING if all(valid) else Mode.DEGRADED
        k = self.pacer.ticks if self.pacer else 0
        for codec, msg, every, phase in self.schedule:
            if k % every != phase:
                continue
            self._emit(codec, msg, est, health, valid, now)
            if codec.name == "TireForces" and got_wheel_speed:
                self._add_latency(arrival, stamp)
        if got_wheel_speed and self.pacer is not None and self.cfg.service.phase_lock:
            # how long the frame waited for this tick to start (not for its work to end)
            age = _since(stamp, self.tick_wall if self.tick_wall is not None else time.time())
            if age is not None:  # arrival at the interface, from the driver's stamp
                self._lock_phase(age)
            elif not self.cfg.service.receive_at_tick:  # no stamp: the socket read is close
                self._lock_phase(now - arrival)

    def _add_latency(self, arrival: float, stamp: float | None) -> None:
        """From the frame's driver timestamp (its arrival at the interface; the sender's clock
        on the virtual bus) to now, when the estimate frame is sent; from the socket read
        when there is no stamp or the wall clock jumped."""
        lat = _since(stamp, time.time())
        self.latency.add(lat if lat is not None else self.clock() - arrival)

    def _lock_phase(self, wait: float) -> None:
        """Phase-locked tick: a wheel speed that arrives just after a tick would wait a whole
        period for the next one, so the grid is moved, a little each frame, until the frames
        arrive a margin before a tick. The margin is ``phase_margin`` plus the 99th percentile
        of the arrivals' lateness against their recent mean (the sender's jitter; estimated
        online once the lock is in, one step up for a later frame, 1/99 of a step down for any
        other), so that all but about one frame in a hundred of a jittery sender make their
        tick; a frame that missed its tick (its wait wraps round) counts as late. Errors are
        wrapped into half a period: the grid moves the short way."""
        if not 0.0 <= wait < self.period:
            return  # a late tick or a backlog: no phase information
        period = self.period
        err = wait - self.phase_target
        err -= period * round(err / period)
        dev = wait - self.phase_mean  # this frame against the recent ones (wrapped alike)
        dev -= period * round(dev / period)
        self.phase_mean += PHASE_MEAN_GAIN * dev
        self.phase_frames += 1
        if self.phase_frames > PHASE_LOCK_FRAMES:
            if -dev > self.phase_jitter:  # later than the 99th percentile so far
                self.phase_jitter += PHASE_QUANTILE_STEP * PHASE_QUANTILE
            else:
                self.phase_jitter = max(self.phase_jitter
                                        - PHASE_QUANTILE_STEP * (1.0 - PHASE_QUANTILE), 0.0)
            self.phase_target = min(self.cfg.service.phase_margin + self.phase_jitter,
                                    0.8 * period)
        step = min(max(PHASE_GAIN * err, -PHASE_STEP), PHASE_STEP)
        self.pacer.shift(-step)  # type: ignore[union-attr]

    def _emit(self, codec: MessageCodec, msg: can.Message, est: VehicleEstimate,
              health: list[int], valid: list[bool], now: float) -> None:
        """Encode and send a message: every page of a multiplexed one (one frame each)."""
        for page in codec.pages:
            msg.data = codec.encode(self._values(codec.name, est, health, valid, now, page))
            self._send(codec.name, msg, now)

    def _health(self, h: int, i: int, torque_ok: bool) -> int:
        p, d = self.inputs.brake_pressure[i], self.inputs.drive_torque[i]
        if not (torque_ok and math.isfinite(p) and math.isfinite(d)):
            h = (h & ~VALID) | STALE  # an unknown torque makes the force unknown
        return h

    def _values(self, name: str, est: VehicleEstimate, health: list[int], valid: list[bool],
                now: float, page: int | None = None) -> dict[str, float | None]:
        if name == "TireForces":
            return {sig: (e.force if ok else None)
                    for sig, e, ok in zip(wheel_signals(name), est.wheels, valid)}
        if name == "VehicleSpeedEst":
            v_ok = est.v_valid and self.inputs.fresh("WheelSpeeds", now)
            out: dict[str, float | None] = {"VehicleSpeed": est.v if v_ok else None}
            for sig, e, ok in zip(wheel_signals(name), est.wheels, valid):
                out[sig] = e.slip if ok else None
            return out
        pacer = self.pacer
        missed = pacer.missed if pacer else 0
        if name == "EstimatorStatus":
            out = {sig: float(h) for sig, h in zip(wheel_signals(name), health)}
            out.update(SpeedValid=float(est.v_valid), Mode=float(self.mode),
                       DeadlineMisses=float(missed % 256),
                       RejectedFrames=float(self.inputs.rejected_total % 256),
                       TickJitterMax=min(self.window_late * 1e6, 2540.0))
            self.window_late = 0.0
            return out
        return self._diag_page(page)

    def _diag_page(self, page: int | None) -> dict[str, float | None]:
        def us(x: float) -> float | None:
            return min(x * 1e6, 65534.0) if math.isfinite(x) else None

        rej = self.inputs.rejected
        if page == 0:
            lat = self.latency
            return {"DiagPage": 0.0, "LatencyP50": us(lat.percentile(50)),
                    "LatencyP99": us(lat.percentile(99)),
                    "LatencyMax": us(lat.max) if lat.count else None}
        if page == 1:
            late = self.pacer.lateness if self.pacer else Histogram()
            cpu, wall = time.process_time(), self.clock()
            c0, w0 = self._diag_cpu
            self._diag_cpu = (cpu, wall)
            self.cpu_load_window = 100.0 * (cpu - c0) / max(wall - w0, 1e-9)
            return {"DiagPage": 1.0, "TickJitterP99": us(late.percentile(99)),
                    "TickJitterMaxLong": us(late.max) if late.count else None,
                    "CpuLoad": min(self.cpu_load_window, 6553.4)}
        if page == 2:
            return {"DiagPage": 2.0, "RejectedCrc": float(rej[Reject.CRC] % 65536),
                    "RejectedCounter": float(rej[Reject.COUNTER] % 65536),
                    "RejectedLength": float(rej[Reject.LENGTH] % 65536)}
        return {"DiagPage": 3.0, "RejectedRange": float(rej[Reject.RANGE] % 65536),
                "RejectedOther": float(rej[Reject.OTHER] % 65536),
                "InputFramesLost": float(self.inputs.lost % 65536)}

    def _send(self, name: str, msg: can.Message, now: float) -> None:
        if self.bus_down_since is not None:
            self.tx_errors += 1
            return
        try:
            self.bus.send(msg, timeout=0.0005)
            self.sent[name] += 1
        except (can.CanError, OSError) as err:  # ENOBUFS, interface down: count, report, go on
            self.tx_errors += 1
            self.warn.warning("tx", f"transmit of {name} failed: {err}", now)

    # -- loop ----------------------------------------------------------------------------------

    def run(self, stop: threading.Event, on_tick: Callable[[EstimatorService], None] | None = None,
            notifier: SystemdNotifier | None = None, status_interval: float = STATUS_INTERVAL
            ) -> TickStats:
        """Tick until ``stop`` is set; then send a last status frame (Mode Stopping).

        With a ``notifier`` (systemd): READY=1 after the first tick, WATCHDOG=1 from the loop,
        STATUS= with live figures every ``status_interval`` s, STOPPING=1 at the end.
        """
        scfg = self.cfg.service
        gc.collect()
        gc.freeze()  # everything built so far is permanent: the collector skips it
        # Receiving at the tick costs one wake-up a period; receiving while waiting costs one
        # more per frame (about 50 us of CPU each on a virtual machine), for no gain in latency
        # once the tick is phase-locked to the frames' driver timestamps.
        self.pacer = pacer = Pacer(self.period, time.sleep if scfg.receive_at_tick else self.idle,
                                   scfg.spin, self.clock)
        next_log = self.clock() + scfg.log_interval
        next_status = 0.0
        while not stop.is_set():
            now, dt = pacer.wait()
            self.tick_wall = time.time()  # the tick's start on the frames' timestamp clock
            late = now - pacer.last_tick
            if late > self.window_late:
                self.window_late = late
            self._try_reopen(now)
            self.idle(0.0)
            self.tick(now, dt)
            if on_tick is not None:
                on_tick(self)
            if notifier is not None:
                if now >= next_status:  # READY=1 with the first tick, then live figures
                    if not next_status:
                        notifier.ready(self.status_line())
                    else:
                        notifier.status(self.status_line())
                    next_status = now + status_interval
                notifier.watchdog_due()  # from the loop: a stalled loop stops pinging
            if now >= next_log:
                log.info("%s", self.summary())
                next_log += scfg.log_interval
        if notifier is not None:
            notifier.stopping()
        self.mode = Mode.STOPPING
        if self.estimate is not None:  # last word: status Stopping and the final diag counts
            for codec, msg, _every, _phase in self.schedule:
                if codec.name in ("EstimatorStatus", "EstimatorDiag"):
                    self._emit(codec, msg, self.estimate, [0] * 4, [False] * 4, self.clock())
        return self.stats()

    def stats(self) -> TickStats:
        pacer = self.pacer
        wall = self.clock() - self._wall0
        return TickStats(
            ticks=pacer.ticks if pacer else 0,
            missed=pacer.missed if pacer else 0,
            lateness=pacer.lateness if pacer else Histogram(),
            latency=self.latency,
            rejected={r.name: self.inputs.rejected[r] for r in Reject},
            accepted=dict(self.inputs.accepted),
            lost=self.inputs.lost,
            superseded=self.inputs.superseded,
            sent=dict(self.sent),
            tx_errors=self.tx_errors,
            bus_errors=self.bus_errors,
            reopens=self.reopens,
            cpu_load=100.0 * (time.process_time() - self._cpu0) / max(wall, 1e-9),
        )

    def status_line(self) -> str:
        """One line for ``systemctl status``: rate, misses, rejections, latency."""
        pacer = self.pacer
        ticks, now = (pacer.ticks if pacer else 0), self.clock()
        t0, n0 = self._status_mark
        self._status_mark = (now, ticks)
        rate = (ticks - n0) / (now - t0) if now > t0 else 0.0
        return (f"{self.mode_name()}; {rate:.0f} ticks/s, "
                f"{pacer.missed if pacer else 0} deadline misses, "
                f"{self.inputs.rejected_total} frames rejected, {self.inputs.lost} lost, "
                f"latency p99 {self.latency.percentile(99) * 1e6:.0f} us")

    def kernel_name(self) -> str:
        """Which observers tick, for the start-up log line."""
        kind = "fixed-point" if self.cfg.fixed_point else "float"
        if isinstance(self.vehicle, CompiledVehicle):
            return f"compiled {kind} observers"
        why = "" if not self.cfg.service.compiled_kernel else f"; compiled kernel {WHY_NOT}"
        return f"Python {kind} observers{why}"

    def mode_name(self) -> str:
        return self.mode.name.lower()

    def summary(self) -> str:
        s = self.stats()
        rej = ", ".join(f"{k.lower()} {v}" for k, v in s.rejected.items() if v) or "none"
        return (f"ticks {s.ticks}, deadline misses {s.missed}, tick lateness us "
                f"[{s.lateness.summary()}], frame-to-estimate latency us [{s.latency.summary()}], "
                f"inputs accepted {sum(s.accepted.values())}, rejected: {rej}, lost {s.lost}, "
                f"sent {sum(s.sent.values())}, tx errors {s.tx_errors}, bus errors {s.bus_errors} "
                f"(reopened {s.reopens}), "
                f"CPU {s.cpu_load:.0f} %")


def _since(stamp: float | None, wall: float) -> float | None:
    """Seconds from a frame's driver timestamp (wall clock) to ``wall``; None without a stamp
    or when the difference is not plausible (the wall clock jumped)."""
    if stamp is None:
        return None
    age = wall - stamp
    return age if 0.0 <= age < 1.0 else None


class BusError(RuntimeError):
    """The CAN interface cannot be opened (missing channel, no permission, no driver)."""


def open_bus(interface: str, channel: str, network: Network) -> can.BusABC:
    """The estimator's bus with receive filters for its input IDs (in the kernel for
    socketcan, so other traffic never wakes the daemon)."""
    filters = [{"can_id": i, "can_mask": 0x7FF, "extended": False} for i in network.input_ids()]
    try:
        bus = can.Bus(interface=interface, channel=channel, can_filters=filters)
    except (can.CanError, OSError, ValueError, ImportError) as err:
        raise BusError(f"cannot open {interface} channel {channel!r}: {err}") from err
    _grow_receive_buffer(bus)
    return bus


RECEIVE_BUFFER = 1 << 20  # bytes: a few thousand frames, so a stalled tick loses none


def _grow_receive_buffer(bus: can.BusABC) -> None:
    """The kernel's default socket buffer holds about 200 frames; a sender catching up after a
    stall can burst more than that at once."""
    sock = getattr(bus, "socket", None)
    if sock is None:
        return
    for opt in (getattr(socket, "SO_RCVBUFFORCE", None), socket.SO_RCVBUF):  # force: as root
        if opt is None:
            continue
        try:
            sock.setsockopt(socket.SOL_SOCKET, opt, RECEIVE_BUFFER)
            return
        except OSError:
            continue
