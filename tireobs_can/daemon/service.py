"""The estimator daemon's loop: frames in, 1 kHz observer ticks, estimate frames out (adapter).

One thread does everything, in this order every tick:

    sleep to the deadline -> read the queued frames  (Inputs: checks, freshest values)
    -> vehicle.step(dt, wheel speeds or None, pressures, torques)   (the compiled kernel)
    -> TireForces, VehicleSpeedEst frames; EstimatorStatus every 10 ms, EstimatorDiag every 100 ms
    -> move the deadline grid towards the WheelSpeeds arrivals (phase lock)

Deadlines are absolute on the monotonic clock (:class:`~tireobs_can.runtime.timing.Pacer`). A
tick sees a wheel speed only if a new frame arrived since the previous tick; otherwise the
observers predict (inputs slower than 1 kHz are fine). The loop's own timing (tick lateness,
deadline misses, frame-to-estimate latency, CPU use) goes into the diag frames and the log.
"""

from __future__ import annotations

import gc
import logging
import math
import os
import threading
import time
from collections.abc import Callable
from dataclasses import replace

import can

from tireobs_can.config import Config, load_profile, observer_params
from tireobs_can.core.acceleration import accel_params
from tireobs_can.core.calibration import OnlineCalibration, calibration_params
from tireobs_can.core.estimator import (
    Estimator,
    GripEstimator,
    make_aid,
    make_estimator,
    make_grip,
    observer_description,
)
from tireobs_can.core.friction import Grip, friction_params
from tireobs_can.core.reference import ReferenceParams, WheelSpeedReference
from tireobs_can.core.torque_frames import TorqueFrames
from tireobs_can.core.types import Health, VehicleEstimate
from tireobs_can.core.vehicle import wheel_torque
from tireobs_can.daemon.bus import bind
from tireobs_can.daemon.ctick import TX_FD, TX_NONE, CTick, bus_fds, why_not
from tireobs_can.daemon.lockstep import BusClock
from tireobs_can.daemon.phase import PhaseLock
from tireobs_can.daemon.sdnotify import SystemdNotifier
from tireobs_can.daemon.telemetry import TickStats, elapsed, since
from tireobs_can.protocol import payloads
from tireobs_can.protocol.inputs import Inputs, Reject, own_sources
from tireobs_can.protocol.lockstep import LockstepCodec
from tireobs_can.protocol.network import GRIP_MESSAGES, OUTPUT_MESSAGES, MessageCodec, Network
from tireobs_can.protocol.network import SYNC_ACK_MESSAGE as SYNC_ACK
from tireobs_can.protocol.payloads import Mode
from tireobs_can.protocol.vehicle_network import Binding
from tireobs_can.runtime.bus import BusLink, ReopenPolicy
from tireobs_can.runtime.ratelimit import RateLimitedLog
from tireobs_can.runtime.timing import Histogram, Pacer

__all__ = ["EstimatorService", "Mode", "TickStats"]

log = logging.getLogger("tireobs_can.service")
STATUS_INTERVAL = 2.0  # s between STATUS= updates to systemd
REOPEN = (0.05, 2.0)  # s: first and longest wait between attempts to reopen the bus
VALID, STALE = int(Health.VALID), int(Health.STALE)  # plain ints: IntFlag operators are slow
C_TICKS = 50  # ticks the C loop runs at most between two looks of this one (stop, bus, logs)


class EstimatorService:
    """The estimator node on a python-can bus."""

    def __init__(self, cfg: Config, bus: can.BusABC, network: Network | Binding | None = None,
                 clock: Callable[[], float] = time.monotonic,
                 opener: Callable[[], can.BusABC] | None = None,
                 output: can.BusABC | None = None,
                 output_opener: Callable[[], can.BusABC] | None = None) -> None:
        self.cfg = cfg
        self.warn = RateLimitedLog(log)
        # opener: opens the bus again after a bus fault (None: never reopen)
        self.link = BusLink(bus, opener, ReopenPolicy(*REOPEN, cfg.service.bus_give_up),
                            cfg.service.channel, self.warn)
        if isinstance(network, Binding):
            self.binding = network
        elif network is not None:
            self.binding = Binding(load_profile(None), own_sources(network), network, None)
        else:
            self.binding = bind(cfg)
        self.net = self.binding.network
        # the estimates' bus: a second one (output), the input's, or none (listen-only: the
        # default on a car's own bus, docs/vehicles.md#where-the-estimates-go)
        out = cfg.service.output_channel
        car = self.binding.vehicle is not None
        self.transmit = out != "none" and (output is not None or not car
                                           or cfg.service.transmit_on_car_bus)
        self.out_link = self.link if output is None else BusLink(
            output, output_opener, ReopenPolicy(*REOPEN, cfg.service.bus_give_up),
            str(out), self.warn)
        self.withheld = 0  # estimate frames not sent: listen-only
        self.clock = clock
        self.period = 1.0 / cfg.service.tick_rate
        self.inputs = Inputs(self.binding.sources, cfg.service.stale_cycles,
                             cfg.observer.stale_after)
        # The observers flag a wheel stale on the same budget as the receiver: derived from the
        # wheel-speed message's cycle time (service.stale_cycles of them), never below
        # stale_after.
        params = replace(observer_params(cfg.observer, self.binding.profile),
                         stale_after=self.inputs.budget[self.inputs.name_of["wheel_speed"]])
        # Without the wheel torque on the bus the observers have nothing to work with: the
        # speed comes from the wheel speeds alone and no force is estimated (docs/vehicles.md).
        self.has_torque = self.binding.has_torque
        self.vehicle: Estimator | WheelSpeedReference = make_estimator(
            params, fixed=cfg.fixed_point, brake_gain=cfg.brake_gain,
            backend="auto" if cfg.service.compiled_kernel else "python") if self.has_torque \
            else WheelSpeedReference(ReferenceParams(radius=params.radius))
        # A car's torque is not always known (braking unseen, a shift): the speed then comes
        # from the wheel speeds alone, as on a car without torque (docs/vehicles.md)
        self.reference = WheelSpeedReference(ReferenceParams(radius=params.radius)) \
            if self.has_torque and self.binding.vehicle is not None else None
        self.ref_estimate: VehicleEstimate | None = None
        # how far each wheel's torque may have moved since its frames (D30); the frames of a
        # tick, N m (NaN: none this tick), made once
        self.torque_frames = TorqueFrames(2, 4)
        self._frames = ([math.nan] * 4, [math.nan] * 4)
        self._wheel_torque = [0.0] * 4  # N m, the aid's (D33)
        # the accelerometer, where the bus has one: the speed while every wheel slips, the
        # forces' balance with the car's acceleration (core.acceleration)
        self.aid = make_aid(accel_params(
            params, self.binding.profile.vehicle.rolling_resistance),
            "auto" if cfg.service.compiled_kernel else "python") \
            if self.inputs.has_acceleration else None
        # the road's grip (core.friction), where the DBC has its messages and the bus a torque
        self.grip: GripEstimator | None = make_grip(
            friction_params(params), 4, "auto" if cfg.service.compiled_kernel else "python") \
            if self.has_torque and all(n in self.net.codecs for n in GRIP_MESSAGES) else None
        self.grip_estimate: Grip | None = None
        self._no_speeds = (math.nan,) * 4  # a tick without a wheel-speed frame
        # ... and the profile's torque scales and rolling resistance learnt from that balance
        # (core.calibration): reported on the diag page, never applied to the estimates
        self.calibration = OnlineCalibration(calibration_params(
            params, self.binding.profile.vehicle.rolling_resistance)) \
            if self.aid is not None and self.has_torque else None
        self.torque_ok = False  # the last tick's: the wheel torque known
        self._speed_name = self.inputs.name_of["wheel_speed"]
        self._torque_was_defined = True  # a start waits for its first wheel speed anyway
        self.estimate: VehicleEstimate | None = None
        self.health: list[int] = [0] * 4
        self.mode = Mode.STARTING
        self.latency = Histogram(bin_width=10e-6, span=0.1)
        self.tx_errors = 0
        self.sent: dict[str, int] = {}
        # Transmit schedule: (codec, message object reused every send, period in ticks, phase)
        self.schedule: list[tuple[MessageCodec, can.Message, int, int]] = []
        cycles = dict(self.binding.profile.estimate_cycles)  # a car's bus: 10-20 ms
        for i, name in enumerate(OUTPUT_MESSAGES + (GRIP_MESSAGES if self.grip else ())):
            codec = self.net[name]
            cycle = cycles.get(name, codec.cycle_time)
            every = max(1, round(cycle / self.period)) if cycle else 1
            msg = can.Message(arbitration_id=codec.frame_id, is_extended_id=False,
                              data=bytearray(codec.length))
            self.schedule.append((codec, msg, every, (i * 3) % every))
            self.sent[name] = 0
        # clock "bus": a lockstep run, the plant's BenchSync frames pace the ticks (tests only)
        self.lockstep = LockstepCodec(self.net) if cfg.service.clock == "bus" else None
        self._ack = None if self.lockstep is None else can.Message(
            arbitration_id=self.lockstep.ack.frame_id, is_extended_id=False,
            data=bytearray(self.lockstep.ack.length))
        if self.lockstep is not None:
            self.sent[SYNC_ACK] = 0
            self.inputs.gaps_on_stamps = False  # plant time times the gaps, not a starved guest
        self.pacer: Pacer | BusClock | None = None
        self._slot = -1  # grid slot of the last tick (ticks + deadlines missed)
        self.phase = PhaseLock(self.period, cfg.service.phase_margin)
        self.tick_wall: float | None = None  # wall-clock time of the running tick's start
        self._cpu0 = time.process_time()
        self._wall0 = clock()
        self._loop = (math.nan, math.nan)  # when the tick loop started and ended
        self._diag_cpu = (self._cpu0, self._wall0)
        self.cpu_load_window = math.nan
        self._status_mark = (clock(), 0)  # (time, ticks) of the last status line
        # the tick in C (daemon/ctick.py) where it can run, else this module's, and why
        self.ctick: CTick | None = None
        self.tick_why = why_not(self)
        if not self.tick_why:
            fds = bus_fds(self.link.bus)
            out_fds = fds if self.out_link is self.link else bus_fds(self.out_link.bus)
            if fds is None or out_fds is None or fds[2] != out_fds[2]:
                self.tick_why = f"{type(self.link.bus).__name__} has no socket it reads"
            else:
                self.ctick = CTick(self, fds[2])
        self._rejected_seen = 0  # the C tick's rejected frames already warned of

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

    @property
    def bus(self) -> can.BusABC:
        """The bus in use (it may have been reopened since the start)."""
        return self.link.bus

    def idle(self, timeout: float) -> None:
        """Receive frames for at most ``timeout`` seconds (the Pacer's wait)."""
        msg = self._recv(timeout)
        for _ in range(64):  # bounded: a flood cannot starve the tick
            if msg is None:
                return
            self.on_frame(msg, self.clock())
            msg = self._recv(0.0)

    # -- tick ----------------------------------------------------------------------------------

    def _unseen(self, dt: float) -> list[float]:
        """The tick's torque frames (the brake as the torque it makes) into TorqueFrames."""
        inp = self.inputs
        brake_new, drive_new = inp.take_torque_frames()
        brake, drive = self._frames
        gain = self.cfg.brake_gain
        for i in range(4):
            p = inp.brake_pressure[i]
            brake[i] = gain * (p if p > 0.0 else 0.0) if brake_new and p == p else math.nan
            drive[i] = inp.drive_torque[i] if drive_new else math.nan
        return self.torque_frames.step(dt, self._frames)

    def tick(self, now: float, dt: float) -> None:
        inp = self.inputs
        got_wheel_speed = inp.new_wheel_speed
        arrival, stamp = inp.wheel_speed_time, inp.wheel_speed_stamp
        speeds = inp.take_wheel_speed()
        torque_ok = inp.torque_known(now)  # fresh, at the wheels, no ESC flag against it
        self.torque_ok = torque_ok
        defined = inp.torque_defined(now)
        if defined and not self._torque_was_defined and self.has_torque:
            self.vehicle.reset()  # what the observers made of a torque not the wheels': over
        self._torque_was_defined = defined
        unseen = self._unseen(dt) if self.has_torque else None  # (the reference takes none)
        est = self.vehicle.step(dt, speeds if speeds is not None else (None,) * 4,
                                inp.brake_pressure, inp.drive_torque, unseen)
        self.estimate = est
        if self.reference is not None:
            self.ref_estimate = self.reference.step(dt, speeds if speeds is not None
                                                    else (None,) * 4)
        # the accelerometer's reading, where the bus has one: the aid's, the calibration's and
        # the grip's load transfer (NaN: none, or not fresh)
        accel = inp.fresh_acceleration(now) if self.aid is not None else math.nan
        if self.aid is not None:
            self.aid.reading(accel)
            if self.ref_estimate is None or torque_ok:
                torques = None
                if self.has_torque:  # (the wheels' torques: D33)
                    torques, gain = self._wheel_torque, self.cfg.brake_gain
                    for i, (d, b) in enumerate(zip(inp.drive_torque, inp.brake_pressure)):
                        torques[i] = wheel_torque(d, b if b == b else 0.0, gain)  # (NaN: none)
                est = self.estimate = self.aid.step(dt, est, inp.wheel_speed, torques)
            else:  # the speed is the reference's while the torque is unknown
                self.ref_estimate = self.aid.step(dt, self.ref_estimate, inp.wheel_speed)
            if self.calibration is not None:
                drive = brake = 0.0
                for d, b in zip(inp.drive_torque, inp.brake_pressure):
                    drive += d
                    brake += b if b > 0.0 else 0.0
                self.calibration.step(dt, accel, est, inp.wheel_speed, drive,
                                      self.cfg.brake_gain * brake, torque_ok)
        health = [self._health(int(e.health), i, torque_ok) for i, e in enumerate(est.wheels)]
        if inp.reverse:  # the car reverses: nothing here holds backwards (docs/vehicles.md)
            health = [(h & ~VALID) | STALE for h in health]
        self.health = health  # as sent (the estimator's, with the inputs' verdict)
        valid = [h & VALID != 0 for h in health]
        if self.grip is not None:  # on what is sent: no grip from a force not stood behind
            self.grip_estimate = self.grip.step(
                dt, [e.force for e in est.wheels],
                speeds if speeds is not None else self._no_speeds, health, est.v, accel)
        if not inp.started():
            self.mode = Mode.STARTING
        elif self.mode != Mode.STOPPING:
            # Running: everything this car's bus allows is valid (without torque: the speed)
            full = all(valid) if self.has_torque else self.speed_valid(est, now)
            self.mode = Mode.RUNNING if full else Mode.DEGRADED
        # A message is due when its cycle's slot on the tick grid passed since the last tick:
        # a late tick sends what fell due meanwhile, so a cycle time holds in wall time.
        pacer = self.pacer
        slot = pacer.ticks + pacer.missed if pacer is not None else 0
        last = self._slot if pacer is not None else slot - 1
        self._slot = slot
        for codec, msg, every, phase in self.schedule:
            if (slot - phase) // every == (last - phase) // every:
                continue
            self._emit(codec, msg, est, health, valid, now)
            if codec.name == "TireForces" and got_wheel_speed:
                self._add_latency(arrival, stamp)
        if got_wheel_speed and isinstance(pacer, Pacer) and self.cfg.service.phase_lock:
            # how long the frame waited for this tick to start (not for its work to end)
            age = since(stamp, self.tick_wall if self.tick_wall is not None else time.time())
            if age is not None:  # arrival at the interface, from the driver's stamp
                self._lock_phase(age)
            elif not self.cfg.service.receive_at_tick:  # no stamp: the socket read is close
                self._lock_phase(now - arrival)

    def _c_ticks(self, max_ticks: int) -> None:
        """Up to ``max_ticks`` ticks in C (daemon/ctick.py: paced, read, stepped and sent
        there), then what is not per tick: the bus's faults, warnings, the diag pages. The
        service's counters and estimate are current after ``ctick.sync()``."""
        ct, pacer, link, out = self.ctick, self.pacer, self.link, self.out_link
        assert ct is not None and isinstance(pacer, Pacer)
        fds = bus_fds(link.bus) if link.up else None
        out_fds = fds if out is link else (bus_fds(out.bus) if out.up else None)
        read = ct.s.frames_read
        if not fds or fds[0] < 0:  # nothing to read yet (the bench's link: not connected)
            max_ticks = 1
        n = ct.loop(pacer, self.phase if self.cfg.service.phase_lock else None, max_ticks,
                    fds[0] if fds else -1, TX_FD if out_fds and out_fds[1] >= 0 else TX_NONE,
                    out_fds[1] if out_fds else -1, pacer.lateness, self.latency)
        now = self.clock()
        if n < 0:  # link down, interface gone, driver error
            link.failed(OSError(-n, os.strerror(-n)), now)
        elif ct.s.frames_read != read:
            link.delivered()
        if ct.closed:  # the sender went away (the bench's link): wait for the next one
            link.bus.c_tick_closed()  # type: ignore[attr-defined]
        s = ct.s
        if ct.rejected_total != self._rejected_seen:
            before = list(self.inputs.rejected)
            ct.sync()
            self._rejected_seen = ct.rejected_total
            self.warn.warning("reject-c", "rejected input frame ("
                              f"{ct.reason(before, self.inputs.rejected)})", now)
        self.mode = Mode(s.mode)
        if s.diag_due:  # the diag pages are this module's
            ct.sync()
            codec, msg, _every, _phase = self.schedule[3]
            assert self.estimate is not None
            self._emit(codec, msg, self.estimate, self.health,
                       [h & VALID != 0 for h in self.health], now)

    def _add_latency(self, arrival: float, stamp: float | None) -> None:
        """From the frame's driver timestamp (its arrival at the interface; the sender's clock
        on the virtual bus) to now, when the estimate frame is sent; from the socket read
        when there is no stamp or the wall clock jumped."""
        lat = since(stamp, time.time())
        self.latency.add(lat if lat is not None else self.clock() - arrival)

    def _lock_phase(self, wait: float) -> None:
        """Move the tick grid towards the WheelSpeeds arrivals (:class:`PhaseLock`)."""
        self.pacer.shift(self.phase.update(wait))  # type: ignore[union-attr]

    def _recv(self, timeout: float) -> can.Message | None:
        """One frame within ``timeout`` s, None if none came or the bus failed (counted)."""
        link = self.link
        if not link.up:
            time.sleep(max(timeout, 0.0))
            return None
        try:
            msg = link.bus.recv(timeout)
        except (can.CanError, OSError) as err:  # link down, interface gone, driver error
            link.failed(err, self.clock())
            if link.opener is None:
                time.sleep(0.001)  # nothing to reopen with: keep trying to receive
            return None
        if msg is not None:
            link.delivered()
        return msg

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
                now: float, page: int | None = None) -> payloads.Values:
        if name == "TireForces":
            return payloads.tire_forces(est, valid)
        if name == "VehicleSpeedEst":
            speed_ok = self.speed_valid(est, now)
            # without torque the slips are against the reference speed: valid with it
            src = self.speed_source(est, now)
            return payloads.vehicle_speed(src, valid, speed_ok,
                                          None if src is est and self.has_torque
                                          else [speed_ok] * 4)
        if name in GRIP_MESSAGES:
            assert self.grip_estimate is not None
            return payloads.road_grip(self.grip_estimate, valid) if name == "RoadGrip" \
                else payloads.grip_axle(self.grip_estimate, name)
        if name == "EstimatorStatus":
            return payloads.status(health, self.speed_valid(est, now), self.mode,
                                   self.pacer.missed if self.pacer else 0,
                                   self.inputs.rejected_total)
        return self._diag_page(page)

    def speed_source(self, est: VehicleEstimate, now: float) -> VehicleEstimate:
        """The observers' speed, or while a car's wheel torque is not known (a wrong torque
        moves the observers' speed too) the wheel-speed reference's."""
        if self.reference is not None and self.ref_estimate is not None and \
                not self.torque_ok:  # (this tick's)
            return self.ref_estimate
        return est

    def speed_valid(self, est: VehicleEstimate, now: float) -> bool:
        """The fused speed may be used: trusted, fresh wheel speeds, the car not reversing."""
        return self.speed_source(est, now).v_valid and \
            self.inputs.fresh(self._speed_name, now) and not self.inputs.reverse

    def _diag_page(self, page: int | None) -> payloads.Values:
        if page == 0:
            lat = self.latency
            return payloads.diag_latency(lat.percentile(50), lat.percentile(99),
                                         lat.max if lat.count else None)
        if page == 1:
            late = self.pacer.lateness if self.pacer else Histogram()
            cpu, wall = time.process_time(), self.clock()
            c0, w0 = self._diag_cpu
            self._diag_cpu = (cpu, wall)
            self.cpu_load_window = 100.0 * (cpu - c0) / max(wall - w0, 1e-9)
            return payloads.diag_timing(late.percentile(99), late.max if late.count else None,
                                        self.cpu_load_window)
        if page == 4:
            return payloads.diag_calibration(
                self.calibration.calibration if self.calibration is not None else None)
        return payloads.diag_rejections(page or 0, self.inputs.rejected, self.inputs.lost)

    def _send(self, name: str, msg: can.Message, now: float) -> None:
        link = self.link if name == SYNC_ACK else self.out_link  # (the bench's ack: its bus)
        if name != SYNC_ACK and not self.transmit:
            self.withheld += 1
            return
        if not link.up:
            self.tx_errors += 1
            return
        try:
            link.bus.send(msg, timeout=0.0005)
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
        pacer: Pacer | BusClock
        if self.lockstep is not None:
            pacer = BusClock(self.period, self.lockstep, self._recv, self.on_frame)
        else:  # (the C tick reads the socket at the tick)
            pacer = Pacer(self.period, time.sleep if scfg.receive_at_tick or self.ctick
                          else self.idle, scfg.spin, self.clock)
        self.pacer = pacer
        self._loop = (pacer.start if isinstance(pacer, Pacer) else self.clock(), math.nan)
        next_log = self.clock() + scfg.log_interval
        next_status = 0.0
        while not stop.is_set():
            if self.ctick is not None:  # ticks in C, paced there; the rest here between them
                self._c_ticks(C_TICKS)
                now = self.clock()
                self.link.try_reopen(now)
                if self.out_link is not self.link:
                    self.out_link.try_reopen(now)
            else:
                got = pacer.wait()
                self.link.try_reopen(self.clock())
                if self.out_link is not self.link:
                    self.out_link.try_reopen(self.clock())
                if got is None:  # lockstep: no sync yet, or one to answer again
                    if isinstance(pacer, BusClock) and pacer.answer is not None:
                        self._answer(pacer.answer, self.clock())
                    continue
                now, dt = got
                self.tick_wall = time.time()  # the tick's start on the frames' timestamp clock
                if self.lockstep is None:
                    self.idle(0.0)
                self.tick(now, dt)
                if isinstance(pacer, BusClock) and pacer.answer is not None:
                    self._answer(pacer.answer, now)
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
                log.info("%s", self.stats().summary())
                next_log += scfg.log_interval
        end = self.clock()
        if isinstance(pacer, Pacer):
            pacer.close(end)  # the periods since the last tick are missed too
        self._loop = (self._loop[0], end)
        if notifier is not None:
            notifier.stopping()
        if self.ctick is not None:  # the last word's counters go on from the C tick's
            self.ctick.sync()
            for k, (codec, *_rest) in enumerate(self.schedule):
                if codec.name != "EstimatorDiag":  # (its pages are this module's)
                    codec.counter = int(self.ctick.s.counter[k])
        self.mode = Mode.STOPPING
        if self.estimate is not None:  # last word: status Stopping and the final diag counts
            for codec, msg, _every, _phase in self.schedule:
                if codec.name in ("EstimatorStatus", "EstimatorDiag"):
                    self._emit(codec, msg, self.estimate, [0] * 4, [False] * 4, self.clock())
        return self.stats()

    def _answer(self, t_us: int, now: float) -> None:
        """Lockstep: every frame of the ticks up to the plant's sync is out."""
        assert self.lockstep is not None and self._ack is not None
        self._ack.data = self.lockstep.ack_frame(t_us)
        self._send(SYNC_ACK, self._ack, now)

    def destination(self) -> str:
        """Where the estimates go, for the start line."""
        out = self.cfg.service.output_channel
        if not self.transmit:
            why = "listen-only" if out == "none" else (
                "a car's own bus: set service.output_channel or transmit_on_car_bus")
            return f"estimates not sent ({why})"
        if self.out_link is not self.link:
            return f"estimates on {out}"
        return f"estimates on {self.cfg.service.channel}"

    def stats(self) -> TickStats:
        if self.ctick is not None:
            self.ctick.sync()
        pacer = self.pacer
        wall = self.clock() - self._wall0
        return TickStats(
            ticks=pacer.ticks if pacer else 0,
            missed=pacer.missed if pacer else 0,
            elapsed=elapsed(self._loop, self.clock()),
            grid_shift=pacer.shifted if isinstance(pacer, Pacer) else 0.0,
            syncs=pacer.syncs if isinstance(pacer, BusClock) else None,
            lateness=pacer.lateness if pacer else Histogram(),
            latency=self.latency,
            rejected={r.name: self.inputs.rejected[r] for r in Reject},
            accepted=dict(self.inputs.accepted),
            lost=self.inputs.lost,
            superseded=self.inputs.superseded,
            sent=dict(self.sent),
            tx_errors=self.tx_errors,
            bus_errors=self.link.errors,
            reopens=self.link.reopens,
            cpu_load=100.0 * (time.process_time() - self._cpu0) / max(wall, 1e-9),
            calibration=self.calibration.calibration if self.calibration is not None else None,
        )

    def status_line(self) -> str:
        """One line for ``systemctl status``: rate, misses, rejections, latency."""
        if self.ctick is not None:
            self.ctick.sync()
        pacer = self.pacer
        ticks, now = (pacer.ticks if pacer else 0), self.clock()
        t0, n0 = self._status_mark
        self._status_mark = (now, ticks)
        rate = (ticks - n0) / (now - t0) if now > t0 else 0.0
        return (f"{self.mode_name()}; {rate:.0f} ticks/s, "
                f"{pacer.missed if pacer else 0} deadline misses, "
                f"{self.inputs.rejected_total} frames rejected, {self.inputs.lost} lost, "
                f"latency p99 {self.latency.percentile(99) * 1e6:.0f} us")

    def tick_name(self) -> str:
        """Which tick runs, for the start-up log line."""
        return "C tick (daemon/_tick.c)" if self.ctick is not None else \
            f"Python tick ({self.tick_why})"

    def kernel_name(self) -> str:
        """Which observers tick, for the start-up log line."""
        if not self.has_torque:
            return f"{self.binding.profile.name}: {self.vehicle.description}"
        if self.vehicle.backend == "c" or not self.cfg.service.compiled_kernel:
            return self.vehicle.description
        return observer_description()  # the reference, and why the kernel is not loaded

    def mode_name(self) -> str:
        return self.mode.name.lower()
