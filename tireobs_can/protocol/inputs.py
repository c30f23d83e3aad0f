"""The estimator's inputs from the bus: frame checks, rejection counts, freshest values (pure).

Data path: frame -> checks (kind, length, CRC, range, alive counter) -> latest signals. A frame
that fails any check is counted under one :class:`Reject` reason and nothing of it is used (no
partial update). Time is an argument (the service's monotonic clock), never read here.

The inputs come from :class:`InputSource` objects, one per message: the project's own network
(:class:`OwnInput`, AUTOSAR E2E profile 2) or a car's messages mapped by a vehicle profile
(:class:`~tireobs_can.protocol.vehicle_network.MappedInput`). Each fills one of the estimator's
three slots (``wheel_speed``, ``brake_pressure``, ``drive_torque``); a slot no source fills is
an input this car does not have (:meth:`Inputs.fresh_slot` is then False).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any, Protocol

from tireobs_can.core.driveline import Driveline
from tireobs_can.errors import FrameError, Reject
from tireobs_can.protocol.e2e import CounterMonitor, CounterStatus
from tireobs_can.protocol.network import (
    MessageCodec,
    Network,
    wheel_signals,
)

__all__ = [
    "ACCEL_SLOT",
    "MIN_STALE_BUDGET",
    "SLOTS",
    "InputSource",
    "Inputs",
    "OwnInput",
    "Reject",
    "format_rejections",
]

SLOTS = ("wheel_speed", "brake_pressure", "drive_torque")
ACCEL_SLOT = "acceleration"  # optional: the body's longitudinal acceleration (m/s^2)


MIN_STALE_BUDGET = 0.05  # s: never flag an input stale sooner (production inputs come at 10-20 ms)
STALE_INTERVALS = 3.0  # measured intervals without a frame before an input is stale
MAX_INTERVAL = 0.2  # s: a longer gap is an outage, not the message's rate
INTERVAL_GAIN = 0.125  # running-mean gain of a message's measured interval


class RateMeter:
    """A message's interval as measured on the bus: the median of the last three intervals
    (one lost or early frame does not count) in a running mean (jitter), so that a car sending
    every 20 ms a message its DBC gives 10 ms for is not flagged stale between frames."""

    def __init__(self) -> None:
        self.last = -math.inf
        self.recent = [0.0, 0.0, 0.0]
        self.interval = 0.0  # s; 0 until three intervals were measured

    def arrived(self, t: float) -> None:
        gap, self.last = t - self.last, t
        if not 0.0 < gap <= MAX_INTERVAL:
            return
        r = self.recent
        r[0], r[1], r[2] = r[1], r[2], gap
        if r[0] == 0.0:
            return
        med = max(min(r[0], r[1]), min(max(r[0], r[1]), r[2]))
        self.interval = med if self.interval == 0.0 else (
            self.interval + INTERVAL_GAIN * (med - self.interval))


class InputSource(Protocol):
    """One input message: which slot it fills, its checks, its values in estimator units."""

    name: str
    slot: str  # one of SLOTS
    frame_id: int
    cycle_time: float  # s, the DBC's (or the profile's); 0: measured on the bus
    counter_bits: int  # 0: the message has no alive counter
    reverse: bool  # the last decoded frame said the car reverses

    def decode(self, data: bytes | bytearray) -> Sequence[float]:
        """FL FR RL RR in the slot's unit (NaN: not available); FrameError if a check fails.
        Wheel speeds come as magnitudes, ``reverse`` set when the car goes backwards."""
        ...

    def counter_of(self, data: bytes | bytearray) -> int | None: ...

    @property
    def taps(self) -> Sequence[Any]:
        """Other signals of the message an input needs (vehicle_network.Tap); () for ours."""
        ...


class OwnInput:
    """An input message of the project's own network (E2E profile 2, per-wheel signals)."""

    counter_bits = 4
    reverse = False  # the network's wheel speeds are unsigned
    taps: tuple[()] = ()  # no other signals: every input per wheel in its own message

    def __init__(self, codec: MessageCodec, slot: str) -> None:
        self.codec = codec
        self.name, self.frame_id, self.cycle_time = codec.name, codec.frame_id, codec.cycle_time
        self.slot = slot
        self.keys = wheel_signals(codec.name)
        self.counter_of = codec.counter_of
        self.values = [math.nan] * 4  # reused: the tick path allocates no list per frame

    def decode(self, data: bytes | bytearray) -> list[float]:
        values, out = self.codec.decode(data), self.values
        k = self.keys
        if len(k) == 1:  # the accelerometer: one value for the car
            out[0] = values[k[0]]
            return out
        out[0], out[1], out[2], out[3] = values[k[0]], values[k[1]], values[k[2]], values[k[3]]
        return out


def own_sources(network: Network) -> list[OwnInput]:
    slots = (*SLOTS, ACCEL_SLOT)
    return [OwnInput(network[n], slots[i]) for i, n in enumerate(network.input_messages)]


class Inputs:
    """Freshest accepted inputs: wheel speeds (rad/s), brake pressures (bar), drive torques (N m).

    A NaN value is a signal its sender marked not available. ``sources`` are the input
    messages (a :class:`Network`: the project's own three). State is kept by message name.
    """

    def __init__(self, sources: Network | Sequence[InputSource], stale_cycles: float = 10.0,
                 min_budget: float = MIN_STALE_BUDGET) -> None:
        srcs: Sequence[InputSource] = (own_sources(sources) if isinstance(sources, Network)
                                       else sources)
        self.sources = {s.frame_id: s for s in srcs}
        self.name_of = {s.slot: s.name for s in srcs}  # slot -> message
        for s in srcs:  # a car's accelerometer: one more signal of a message
            if any(tap.role == "acceleration" for tap in s.taps):
                self.name_of[ACCEL_SLOT] = s.name
        names = [s.name for s in srcs]
        self.reverse = False  # the car reverses (a wheel speed below zero, or a flag)
        # the counter check and the rates time gaps with the driver's stamps; False: with the
        # receiver's time ``t`` (a lockstep run, where the bus clock is the plant's)
        self.gaps_on_stamps = True
        self.wheel_speed = [math.nan] * 4
        self.brake_pressure = [math.nan] * 4
        self.drive_torque = [math.nan] * 4
        self.acceleration = math.nan  # m/s^2, forward positive (NaN: none on this bus yet)
        self.has_acceleration = ACCEL_SLOT in self.name_of
        # messages the estimator runs without: the accelerometer's alone
        self.optional = {s.name for s in srcs if s.slot == ACCEL_SLOT or (
            s.slot == "aux" and all(tap.role == "acceleration" for tap in s.taps))}
        self.new_wheel_speed = False  # a WheelSpeeds frame arrived since take_wheel_speed()
        # a brake and a drive torque frame (the values of the slot) since take_torque_frames()
        self.new_brake = self.new_drive = False
        self.wheel_speed_time = -math.inf  # arrival of the freshest accepted WheelSpeeds
        self.wheel_speed_stamp: float | None = None  # and its driver timestamp (wall clock)
        self.received_at = {n: -math.inf for n in names}
        # The DBC's budget; receive() raises it to STALE_INTERVALS measured intervals when the
        # message comes slower than the DBC says.
        self.dbc_budget = {s.name: max(stale_cycles * s.cycle_time, min_budget) for s in srcs}
        self.budget = dict(self.dbc_budget)
        self.rates = {n: RateMeter() for n in names}
        # A gap of more than a few cycles makes counter arithmetic meaningless: start over.
        self.monitors = {s.frame_id: CounterMonitor(
            timeout=4 * max(s.cycle_time, 1e-3), bits=s.counter_bits)
            for s in srcs if s.counter_bits}
        self.rejected = [0] * len(Reject)
        self.accepted = dict.fromkeys(names, 0)
        self.superseded = 0  # wheel-speed frames replaced by a newer one before a tick used them
        self.other = 0  # a log's frames of IDs that are no input (the car's other traffic)
        self.last_error = ""
        self._targets = {"wheel_speed": self.wheel_speed, "brake_pressure": self.brake_pressure,
                         "drive_torque": self.drive_torque}
        self._reversing: dict[str, bool] = {}
        # A crank (or percent) torque: brought to the wheels at each wheel speed, through the
        # ratio measured with it (core.driveline); held while it is unknown, as the observers
        # hold a missing torque, with drive_known False.
        drive: Any = next((s for s in srcs if getattr(s, "driveline", None) is not None), None)
        self.driveline = Driveline(drive.driveline) if drive is not None else None
        self.split = drive.spec.share if drive is not None else (0.0,) * 4
        self.drive_known = self.driveline is None
        self.driven = [i for i in range(4) if self.split[i] > 0.0]
        # brake flags (the ESC brakes on its own, an ABS modulates): the brake torque is not
        # known until unknown_hold s after the last raised flag
        brake: Any = next((s for s in srcs if s.slot == "brake_pressure"), None)
        spec = getattr(brake, "spec", None)
        self.unknown_hold = getattr(spec, "unknown_hold", 0.0)
        # a pedal flag counts for an uncalibrated pressure only (a calibrated one is known
        # while pressed)
        self.pedal_counts = getattr(brake, "uncalibrated", False)
        self.brake_unknown_until = -math.inf

    @property
    def rejected_total(self) -> int:
        return sum(self.rejected)

    @property
    def lost(self) -> int:
        """Input frames missing inside accepted counter gaps."""
        return sum(m.lost for m in self.monitors.values())

    def receive(self, frame_id: int, data: bytes | bytearray, t: float, *, is_remote: bool = False,
                is_error: bool = False, is_fd: bool = False, stamp: float | None = None
                ) -> Reject | None:
        """Check one received frame and take its values; the reason when it is rejected.

        ``t`` is the receiver's monotonic time (staleness); ``stamp`` the frame's arrival time
        as the bus driver stamped it, if any: the counter check times gaps with it, so that a
        receiver that read a backlog late still sees the gaps as they were on the bus.
        """
        src = self.sources.get(frame_id)
        if src is None or is_remote or is_error or is_fd:
            self.last_error = f"frame 0x{frame_id:03X}: unknown, remote, error or FD frame"
            return self.reject(Reject.OTHER)
        try:
            values = src.decode(data)
        except FrameError as err:
            self.last_error = str(err)
            return self.reject(err.reason)
        gap_t = t if stamp is None or not self.gaps_on_stamps else stamp  # times the gaps
        monitor = self.monitors.get(frame_id)
        if monitor is not None:
            status = monitor.check(src.counter_of(data) or 0, gap_t)
            if status in (CounterStatus.REPEATED, CounterStatus.WRONG_SEQUENCE):
                self.last_error = f"counter: {src.name}: {status.name.lower()}"
                return self.reject(Reject.COUNTER)
        taps = src.taps
        if taps:
            self._tap(taps, src.tapped, t)  # type: ignore[attr-defined]
        if src.slot == "drive_torque" and self.driveline is not None:
            self.driveline.torque_sample(t, values[0])
        elif src.slot == ACCEL_SLOT:
            self.acceleration = values[0]
        elif src.slot != "aux":
            self._targets[src.slot][:] = values
            if src.slot == "brake_pressure":
                self.new_brake = True
            elif src.slot == "drive_torque":
                self.new_drive = True
        if src.reverse or self._reversing:
            self._reversing[src.name] = src.reverse
            self.reverse = any(self._reversing.values())
        name = src.name
        self.received_at[name] = t
        self.accepted[name] += 1
        meter = self.rates[name]
        meter.arrived(gap_t)
        self.budget[name] = max(self.dbc_budget[name], STALE_INTERVALS * meter.interval)
        if src.slot == "wheel_speed":
            if self.driveline is not None:
                self._drive_at(t, values)
            if self.new_wheel_speed:
                self.superseded += 1
            self.new_wheel_speed = True
            self.wheel_speed_time = t
            self.wheel_speed_stamp = stamp
        return None

    def _tap(self, taps: Sequence[Any], values: Sequence[float], t: float) -> None:
        """Another signal an input needs, from an accepted frame (NaN: not in this frame)."""
        dl = self.driveline
        for tap, x in zip(taps, values):
            role = tap.role
            if role == "acceleration":  # NaN too: a saturated reading is none
                self.acceleration = x
            elif not math.isfinite(x):
                continue
            elif tap.flag:
                if x and (self.pedal_counts or role != "brake_unknown:pedal"):
                    self.brake_unknown_until = t + self.unknown_hold
            elif dl is None:
                continue
            elif role == "engine_speed":
                dl.engine_speed(t, x)
            elif role == "turbine_speed":
                dl.turbine_speed(t, x)
            elif role == "gear":
                dl.gear_value(t, x)
            elif role == "reference":
                dl.reference_torque(t, x)

    def _drive_at(self, t: float, wheel_speed: Sequence[float]) -> None:
        """The drive torque at the wheels with this wheel speed (the ratio's)."""
        assert self.driveline is not None
        ws = [wheel_speed[i] for i in self.driven if math.isfinite(wheel_speed[i])]
        total = self.driveline.wheel_torque(t, sum(ws) / len(ws) if ws else math.nan)
        self.drive_known = math.isfinite(total)
        if self.drive_known:
            split = self.split
            for i in range(4):
                self.drive_torque[i] = total * split[i]
            self.new_drive = True
        elif not math.isfinite(self.drive_torque[0]):
            self.drive_torque[:] = [0.0] * 4  # none known yet: the observers' own start

    def brake_known(self, t: float) -> bool:
        """No flag says the brake signal misses the wheels' brake torque (within the hold)."""
        return t >= self.brake_unknown_until

    def torque_defined(self, t: float) -> bool:
        """The bus defines the wheel torque (the drive torque at the wheels, no flag against
        the brake); unlike a frame's staleness, what the observers were given meanwhile was
        not the wheels' torque at all."""
        return self.drive_known and self.brake_known(t)

    def torque_known(self, t: float) -> bool:
        """The wheel torque is known: its inputs fresh, the drive torque brought to the wheels,
        no flag against the brake (the daemon's condition for a VALID force)."""
        return (self.fresh_slot("brake_pressure", t) and self.fresh_slot("drive_torque", t)
                and self.drive_known and self.brake_known(t)
                and all(math.isfinite(x) for x in self.brake_pressure)
                and all(math.isfinite(x) for x in self.drive_torque))

    def reject(self, reason: Reject) -> Reject:
        self.rejected[reason] += 1
        return reason

    def take_wheel_speed(self) -> list[float] | None:
        """The wheel speeds if a new frame arrived since the last call, else None (predict)."""
        if not self.new_wheel_speed:
            return None
        self.new_wheel_speed = False
        return self.wheel_speed

    def take_torque_frames(self) -> tuple[bool, bool]:
        """Whether brake pressures and drive torques came in a frame since the last call (the
        torque's frames' ages, D30)."""
        brake, drive = self.new_brake, self.new_drive
        self.new_brake = self.new_drive = False
        return brake, drive

    def fresh(self, name: str, t: float) -> bool:
        return t - self.received_at[name] <= self.budget[name]

    def fresh_slot(self, slot: str, t: float) -> bool:
        """The slot's message is fresh; False for a slot this car does not have."""
        name = self.name_of.get(slot)
        return name is not None and self.fresh(name, t)

    def started(self) -> bool:
        """Every input message but the optional accelerometer has been received once."""
        return all(n > 0 for name, n in self.accepted.items() if name not in self.optional)

    def fresh_acceleration(self, t: float) -> float:
        """The acceleration if its message is fresh, else NaN."""
        return self.acceleration if self.fresh_slot(ACCEL_SLOT, t) else math.nan

    def logged_acceleration(self, t: float) -> float:
        """The acceleration within its DBC's budget, else NaN (a replay's: the same
        whichever reader decoded the log)."""
        name = self.name_of.get(ACCEL_SLOT)
        if name is None or t - self.received_at[name] > self.dbc_budget[name]:
            return math.nan
        return self.acceleration


def format_rejections(counts: Sequence[int] | Mapping[str, int]) -> str:
    """``crc 3, counter 1`` (reasons with a count, in :class:`Reject` order), or ``none``:
    from :attr:`Inputs.rejected` or a mapping of reason names to counts."""
    named = counts if isinstance(counts, Mapping) else {r.name: counts[r] for r in Reject}
    return ", ".join(f"{r.name.lower()} {named[r.name]}" for r in Reject
                     if named.get(r.name)) or "none"
