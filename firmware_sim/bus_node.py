"""The plant emulator on a CAN bus: the sensor nodes of the car, in real time (adapter).

Every sample period (the scenario's, 1 ms by default) on absolute deadlines: read the sensors,
advance the plant, and send the frames that are due at their cycle times (``WheelSpeeds``,
``BrakePressures`` 1 ms; ``DriveTorque`` and the test-only truth ``VehicleSpeedRef`` 10 ms),
encoded with the network's DBC and E2E protected, optionally through the fault injector. The
truth of each sample is kept with the bus time of its frames, to score the estimator later.

The plant is open loop (nothing on the bus acts back on it), so a lap can also be computed before
the real-time part starts (``precompute``): the loop then only encodes and sends, which is what an
in-process demo needs when plant and estimator share one interpreter lock.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any

import can
import numpy as np

from firmware_sim.car import CarSignals, car_scenario
from firmware_sim.faults import CarProtection, FaultInjector
from firmware_sim.lap_cache import precomputed_lap
from firmware_sim.scenario import WHEELS, Scenario
from firmware_sim.simulate import Sample, Simulation
from tireobs_can.errors import BusError, ConfigError, FrameError
from tireobs_can.protocol.lockstep import LockstepCodec, to_us
from tireobs_can.protocol.network import (
    ACCEL_MESSAGE,
    ACCEL_SIGNAL,
    TRUTH_MESSAGE,
    Network,
    wheel_signals,
)
from tireobs_can.protocol.vehicle_network import Binding, MappedInput, VehicleNetwork
from tireobs_can.runtime.bus import BusLink, ReopenPolicy
from tireobs_can.runtime.timing import Histogram, Pacer

log = logging.getLogger("firmware_sim.bus")

PLANT_MESSAGES = ("WheelSpeeds", "BrakePressures", "DriveTorque", TRUTH_MESSAGE)
QUIET_END = 0.2  # s before the end of a run without new faults (a burst of 10 at 10 ms ends)
# A socket bound to a deleted interface never sends again: a new one is opened every 0.2 s
# until the interface is back; the old one sends meanwhile (a full queue, a link only down).
REOPEN = ReopenPolicy(first=0.2, longest=0.2, close_on_failure=False)


class PlantNode:
    """Runs a scenario in real time and broadcasts its frames."""

    def __init__(self, bus: can.BusABC, scenario: Scenario, network: Network | None = None,
                 faults: FaultInjector | None = None, periods: Mapping[str, float] | None = None,
                 loop: bool = False, truth: bool = True, precompute: bool = False,
                 record: bool = True, opener: Callable[[], can.BusABC] | None = None,
                 vehicle: Binding | None = None, all_traffic: bool = False,
                 lap_cache: Path | None = None, lockstep: bool = False,
                 ack_timeout: float = 120.0, lockstep_window: int = 8) -> None:
        # opener: reopens the bus when sending fails (interface deleted and back)
        # lap_cache: a directory where a precomputed lap is kept and found again
        # lockstep: each sample waits for the estimator's BenchSyncAck (at most ack_timeout s),
        # the plant's time runs with the samples, not the wall clock (a test bench's mode)
        # vehicle: a car's profile: its input messages instead of the project's (the truth
        # frame stays the project's)
        self.link = BusLink(bus, opener, REOPEN, "plant bus")
        self.net = vehicle.network if vehicle is not None else network or Network()
        self.mapped: dict[str, MappedInput] = {
            m.name: m for m in (vehicle.vehicle.inputs.values()
                                if vehicle is not None and vehicle.vehicle else ())}
        # a car's format: the scenario on that car (its wheel, brake balance, drive split),
        # its powertrain and flags from the lap (so the lap is computed first)
        self.car = vehicle.profile if self.mapped and vehicle is not None else None
        self.sc = car_scenario(scenario, self.car) if self.car is not None else scenario
        if self.car is not None and vehicle is not None and vehicle.vehicle is not None and \
                self.sc.vehicle.radius != scenario.vehicle.radius:  # signals of the car's wheel
            cars = VehicleNetwork(self.car, self.sc.vehicle.radius, self.sc.brake_gain,
                                  vehicle.vehicle.db)
            self.mapped = {m.name: m for m in cars.inputs.values()}
        scenario = self.sc
        self.signals: CarSignals | None = None
        if self.car is not None and any(m.taps or m.driveline for m in self.mapped.values()):
            precompute = True
        self.faults = faults
        self.loop = loop
        self.precompute = precompute or lap_cache is not None
        self.lap_cache = lap_cache
        self.record = record  # keep every sample's truth (off for endless runs without --truth)
        self.samples = 0
        self._lap: list[Sample] | None = None
        inputs = tuple(self.mapped) or (*PLANT_MESSAGES[:-1], *(
            (ACCEL_MESSAGE,) if ACCEL_MESSAGE in self.net.codecs
            and scenario.accelerometer.available else ()))
        self.messages = (*inputs, TRUTH_MESSAGE) if truth else inputs
        h = scenario.sample_period
        periods = dict(periods or {})
        unknown = set(periods) - set(self.messages)
        if unknown:
            raise ConfigError(f"no plant message named {', '.join(sorted(unknown))}")
        # Send every n-th sample: the message's cycle time, never faster than the plant samples.
        self.every = {n: max(1, round(periods.get(n, self._cycle(n)) / h))
                      for n in self.messages}
        self.counters = dict.fromkeys(self.mapped, 0)
        # The rest of the car's bus: every other message of its DBC at its cycle time (100 ms
        # when the DBC has none), zero payload, to load the receiver as a real bus does.
        self.lockstep = LockstepCodec(self.net) if lockstep else None
        self.ack_timeout = ack_timeout
        self.lockstep_window = max(1, lockstep_window)
        self.traffic: list[tuple[can.Message, int]] = []
        if all_traffic and vehicle is not None and vehicle.vehicle is not None:
            mapped_ids = {m.frame_id for m in self.mapped.values()}
            if self.lockstep is not None:  # the car's own frames never pose as the handshake
                mapped_ids |= {self.lockstep.sync.frame_id, self.lockstep.ack.frame_id}
            for m in vehicle.vehicle.db.messages:
                if m.frame_id in mapped_ids or m.is_extended_frame or m.length > 8:
                    continue
                every = max(1, round((m.cycle_time or 100) / 1e3 / h))
                self.traffic.append((can.Message(arbitration_id=m.frame_id, is_extended_id=False,
                                                 data=bytearray(m.length)), every))
        self.traffic_sent = 0
        self.sent = dict.fromkeys(self.messages, 0)
        self.frames_on_bus = dict.fromkeys(self.messages, 0)  # including duplicates and bursts
        self.tx_errors = 0
        self.rows: list[tuple[float, ...]] = []  # truth and measurements of every sample
        self.t_offset = 0.0
        self.latest: Sample | None = None  # the last Sample, for live displays
        self._k = 0  # its index in the lap
        self._msgs = {n: can.Message(arbitration_id=self._frame_id(n), is_extended_id=False)
                      for n in self.messages}

    def _cycle(self, name: str) -> float:
        if name in self.mapped:  # a car's message without a cycle time: a typical 10 ms
            return self.mapped[name].cycle_time or 0.01
        return self.net[name].cycle_time

    def _frame_id(self, name: str) -> int:
        return self.mapped[name].frame_id if name in self.mapped else self.net[name].frame_id

    def prepare(self) -> None:
        """Compute the precomputed lap now (else the first ``run`` step does)."""
        if self.precompute and self._lap is None:
            self._lap = precomputed_lap(self.sc, self.lap_cache)
        if self.car is not None and self.signals is None and self._lap is not None:
            self.signals = CarSignals(self.car, self._lap, self.sc.vehicle.radius)

    def _samples(self) -> Iterator[tuple[int, Sample]]:
        """(sample index in the lap, sample), lap after lap when looping."""
        self.prepare()
        lap = self._lap
        while True:
            yield from enumerate(lap) if lap is not None else enumerate(Simulation(self.sc))
            if not self.loop:
                return
            self.t_offset += self.sc.duration + self.sc.sample_period

    def run(self, stop: threading.Event, duration: float | None = None) -> None:
        """Run until the scenario ends (or ``duration`` s with ``loop``), or ``stop`` is set.

        Sim time stays locked to the wall clock: a late sample period skips the samples whose
        time has passed (``missed``) and sends the current one, carrying every frame that fell
        due meanwhile. A backlog sent in a burst would hand the estimator stale physics at the
        wrong times, which no car does.
        """
        samples = self._samples()
        # the run ends with the lap unless looping: the last frames' quiet time (no new fault,
        # each one observable) is counted back from there, not from a longer `duration`
        lap_end = math.inf if self.loop else self.sc.duration
        end = lap_end if duration is None else min(duration, lap_end)

        def fetch() -> tuple[int, Sample, float] | None:  # the next sample inside the run
            got = next(samples, None)
            if got is None or self.t_offset + got[1].t > end + 1e-9:
                return None
            return got[0], got[1], self.t_offset + got[1].t

        pending = fetch()  # a precomputed lap is ready before the clock starts
        if self.lockstep is not None:
            self._run_lockstep(stop, pending, fetch, end)
            return
        period = self.sc.sample_period
        pacer = Pacer(period)
        self.missed = 0  # samples skipped because their time had passed
        while pending is not None and not stop.is_set():
            now, dt = pacer.wait()
            item, skipped = pending, 0
            for _ in range(round(dt / period) - 1):  # the periods this one was late by
                pending = fetch()
                if pending is None:
                    break
                item, skipped = pending, skipped + 1
            k, sample, t = item
            self.missed += skipped
            self.link.try_reopen(now)
            self._emit_sample(k, t, sample, end - t < QUIET_END, time.time(), skipped)
            pending = fetch() if pending is not None else None
        self.lateness = pacer.lateness

    def _run_lockstep(self, stop: threading.Event, pending: tuple[int, Sample, float] | None,
                      fetch: Callable[[], tuple[int, Sample, float] | None], end: float) -> None:
        """Every sample, none skipped: its frames, then BenchSync with its time; at most
        ``lockstep_window`` samples ahead of the estimator's last BenchSyncAck (the two
        processes work at once; the estimator still sees each sample's frames before its sync
        and nothing after, so its run is the same for any window). The truth's ``t_bus`` is the
        plant time, which is what the sync gives every frame of its step (docs/can.md#lockstep).
        """
        self.missed = 0
        self.syncs = 0
        self.lateness = Histogram()
        in_flight: deque[int] = deque()
        while pending is not None and not stop.is_set():
            k, sample, t = pending
            self._emit_sample(k, t, sample, end - t < QUIET_END, t)
            in_flight.append(self._send_sync(to_us(t)))
            while len(in_flight) >= self.lockstep_window and not stop.is_set():
                self._await_ack(in_flight, stop)
            pending = fetch()
        while in_flight and not stop.is_set():
            self._await_ack(in_flight, stop)

    def _send_sync(self, t_us: int) -> int:
        assert self.lockstep is not None
        msg = self._msgs.setdefault("BenchSync", can.Message(
            arbitration_id=self.lockstep.sync.frame_id, is_extended_id=False))
        msg.data = self.lockstep.sync_frame(t_us)
        msg.dlc = len(msg.data)
        try:
            self.link.bus.send(msg, timeout=1.0)
        except (can.CanError, OSError) as err:
            raise BusError(f"lockstep: cannot send BenchSync ({err})") from err
        return t_us

    def _await_ack(self, in_flight: deque[int], stop: threading.Event) -> None:
        """Wait for the next BenchSyncAck: the syncs it answers (it and those before it) are
        done. BusError after ``ack_timeout`` s without one."""
        assert self.lockstep is not None
        give_up = time.monotonic() + self.ack_timeout
        while not stop.is_set():
            left = give_up - time.monotonic()
            if left <= 0:
                raise BusError(f"lockstep: no BenchSyncAck for the sample at "
                               f"{in_flight[0] / 1e6:.6f} s within {self.ack_timeout:g} s: is "
                               "the estimator running with --clock bus on this channel?")
            try:
                got = self.link.bus.recv(min(left, 0.1))
            except (can.CanError, OSError) as err:
                raise BusError(f"lockstep: cannot receive BenchSyncAck ({err})") from err
            if got is None or got.arbitration_id != self.lockstep.ack.frame_id:
                continue
            try:
                t_us = self.lockstep.ack_time(got.data)
            except FrameError:
                continue  # not ours to judge: the next one
            if t_us in in_flight:
                while in_flight.popleft() != t_us:
                    self.syncs += 1
                self.syncs += 1
                return

    def _emit_sample(self, k: int, t: float, sample: Sample, quiet: bool, t_bus: float,
                     skipped: int = 0) -> None:
        """Send the frames due at sample ``k`` or at the ``skipped`` samples before it
        (``quiet``: no new fault) and keep its truth."""
        self.latest = sample
        self._k = k
        for name in self.messages:
            if k % self.every[name] <= skipped:
                self._send(name, self._values(name, sample), quiet)
        for j, (msg, every) in enumerate(self.traffic):
            if (k + j) % every <= skipped and self.link.up:  # spread over the period
                try:
                    self.link.bus.send(msg, timeout=0.001)
                    self.traffic_sent += 1
                except (can.CanError, OSError):
                    self.tx_errors += 1
        self.samples += 1
        if self.record:
            self.rows.append((t, t_bus, float(sample.v), *sample.omega, *sample.force,
                              *sample.slip, *sample.mu, *sample.wheel_speed,
                              *sample.brake_pressure, *sample.drive_torque))

    def record_offline(self, t0: float = 1.7e9) -> list[can.Message]:
        """The frames of a whole run without the clock (bus time ``t0`` + sample time), as
        the bus would carry them: a log to replay, in the car's format with ``vehicle``."""
        capture = _Capture()
        self.link = BusLink(capture, None, REOPEN, "offline")  # type: ignore[arg-type]
        end = self.sc.duration
        for k, sample in self._samples():
            capture.t = t0 + self.t_offset + sample.t
            self._emit_sample(k, self.t_offset + sample.t, sample,
                              end - sample.t < QUIET_END, capture.t)
        self.missed = 0
        return capture.frames

    def record_log(self, path: str | Path, t0: float = 1.7e9) -> Path:
        """:meth:`record_offline` written to a log (any format python-can writes, by suffix)."""
        writer = can.Logger(str(path))
        try:
            for msg in self.record_offline(t0):
                writer.on_message_received(msg)
        finally:
            writer.stop()
        return Path(path)


    def _values(self, name: str, sample: Sample) -> dict[str, float | None]:
        if name == TRUTH_MESSAGE:
            return {"VehicleSpeedTrue": float(sample.v)}
        if name == ACCEL_MESSAGE:
            return {ACCEL_SIGNAL: _na(float(sample.accel))}
        if name in self.mapped:
            m = self.mapped[name]
            car = self.signals
            if m.slot == "aux":
                return {}
            vals: Any
            if m.slot == "wheel_speed" or car is None:
                vals = {"wheel_speed": sample.wheel_speed, "brake_pressure":
                        sample.brake_pressure, "drive_torque": sample.drive_torque}[m.slot]
            elif m.slot == "brake_pressure":
                vals = car.brake_values(m.spec, sample)
            else:
                vals = car.drive_values(self._k, sample)
            return dict(zip(("FL", "FR", "RL", "RR"), vals))
        vals = {"WheelSpeeds": sample.wheel_speed, "BrakePressures": sample.brake_pressure,
                "DriveTorque": sample.drive_torque}[name]
        return {sig: _na(x) for sig, x in zip(wheel_signals(name), vals)}

    def _send(self, name: str, values: dict[str, float | None], quiet: bool = False) -> None:
        mapped = self.mapped.get(name)
        if mapped is not None:  # the car's format: its layout, units, counter and checksum
            counter = self.counters[name]
            self.counters[name] = (counter + 1) % (1 << max(mapped.counter_bits, 1))
            xs = [math.nan if v is None else v for v in values.values()]
            if not mapped.invalid_raw and not all(math.isfinite(x) for x in xs):
                self.sent[name] += 1  # a dropped sensor sample: the frame is lost on the bus
                return
            taps = (self.signals.taps(self._k, self.latest)  # type: ignore[arg-type]
                    if mapped.taps and self.signals is not None else None)
            frame = bytes(mapped.encode(xs, counter, taps))
            protection: Any = CarProtection(mapped)
        else:
            codec = self.net[name]
            frame = bytes(codec.encode(values))
            protection = codec.data_ids
        self.sent[name] += 1
        frames = (self.faults.process(name, frame, protection, quiet, time.time())
                  if self.faults else [frame])
        msg = self._msgs[name]
        link = self.link
        for data in frames:
            if not link.up:  # the bus is being reopened: the frame is not sent
                self.tx_errors += 1
                return
            msg.data = bytearray(data)
            msg.dlc = len(data)
            try:
                link.bus.send(msg, timeout=0.001)
                self.frames_on_bus[name] += 1
                link.delivered()
            except (can.CanError, OSError) as err:
                self.tx_errors += 1
                link.failed(err, time.monotonic())  # warned there, rate-limited
                return

    def truth_columns(self) -> dict[str, np.ndarray]:
        """Columns of every sample: ``t``, ``t_bus`` (epoch s, as bus timestamps), truth with
        ``_true`` and the measurements as sent (a CSV the offline replay also reads)."""
        names = ["t", "t_bus", "v_true"]
        for q in ("omega_true", "F_true", "slip_true", "mu_true", "omega", "brake_pressure",
                  "drive_torque"):
            names += [f"{q}_{w}" for w in WHEELS]
        data = np.array(self.rows, dtype=float).reshape(-1, len(names))
        return {n: data[:, i] for i, n in enumerate(names)}


def _na(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


class _Capture:
    """Stands for the bus in :meth:`PlantNode.record_offline`: keeps each frame, stamped."""

    def __init__(self) -> None:
        self.t = 0.0
        self.frames: list[can.Message] = []

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.frames.append(can.Message(timestamp=self.t, arbitration_id=msg.arbitration_id,
                                       is_extended_id=False, data=bytes(msg.data),
                                       channel="vcan0"))

    def shutdown(self) -> None:
        pass
