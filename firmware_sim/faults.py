"""Fault injection on the plant emulator's frames, for tests of the estimator's checks (pure).

Each fault hits one frame of a chosen message with a probability per frame, from a seeded
generator, and at most once every ``spacing`` frames of that message, so that every fault can be
accounted for on its own (two losses in a row would look like one longer gap). What the receiver
must see for each kind, with the E2E profile 2 counter check of ``tireobs_can.protocol.e2e``:

    drop       the frame is not sent                      -> 1 frame lost (counter gap)
    delay      sent after the next ``delay_frames``        -> 1 rejected (counter), 1 lost
    duplicate  sent twice                                  -> 1 rejected (counter, repeated)
    crc        CRC byte corrupted                          -> 1 rejected (CRC), 1 lost
    counter    alive counter +5, CRC recomputed            -> 1 rejected (counter), 1 lost
    dlc        sent with 7 data bytes                      -> 1 rejected (length), 1 lost
    burst      held with the next ``burst_frames - 1``, then sent back to back -> none lost
    outage     this and the next ``outage_frames - 1`` frames are not sent -> the input goes
               stale, the estimates invalid, until the frames return (a new counter sequence)
"""

from __future__ import annotations

import random
from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import Enum
from typing import Protocol

from tireobs_can.errors import ConfigError
from tireobs_can.protocol import e2e
from tireobs_can.protocol.vehicle_network import MappedInput


class FaultKind(Enum):
    DROP = "drop"
    DELAY = "delay"
    DUPLICATE = "duplicate"
    CRC = "crc"
    COUNTER = "counter"
    DLC = "dlc"
    BURST = "burst"
    OUTAGE = "outage"


DEFAULT_TARGETS = ("WheelSpeeds", "BrakePressures")


@dataclass(frozen=True)
class FaultSpec:
    kind: FaultKind
    rate: float  # probability per frame
    messages: tuple[str, ...] = DEFAULT_TARGETS


def parse_fault(text: str) -> FaultSpec:
    """``KIND:RATE[:MSG1,MSG2]``, e.g. ``crc:0.01`` or ``drop:0.02:WheelSpeeds``."""
    parts = text.split(":")
    if len(parts) not in (2, 3):
        raise ConfigError(f"fault {text!r}: expected KIND:RATE[:MESSAGES]")
    try:
        kind = FaultKind(parts[0].lower())
    except ValueError:
        kinds = ", ".join(k.value for k in FaultKind)
        raise ConfigError(f"fault {text!r}: unknown kind (one of {kinds})") from None
    try:
        rate = float(parts[1])
    except ValueError:
        raise ConfigError(f"fault {text!r}: rate must be a number") from None
    if not 0.0 <= rate <= 1.0:
        raise ConfigError(f"fault {text!r}: rate must be within 0..1")
    msgs = tuple(m for m in parts[2].split(",") if m) if len(parts) == 3 else DEFAULT_TARGETS
    return FaultSpec(kind, rate, msgs)


@dataclass
class _Lane:
    """Fault state of one message."""

    cooldown: int = 0
    held: list[tuple[int, bytes]] = field(default_factory=list)  # (release after n frames, frame)
    burst: list[bytes] = field(default_factory=list)
    burst_left: int = 0
    outage_left: int = 0


class Protection(Protocol):
    """How a message's frames are protected, for the faults that break a check: a car's
    message (the make's checksum and counter) as well as ours (:class:`E2EProtection`)."""

    def corrupt_checksum(self, frame: bytes) -> bytes: ...

    def skip_counter(self, frame: bytes) -> bytes: ...


class E2EProtection:
    """The project's network: AUTOSAR E2E profile 2 with the message's Data IDs."""

    def __init__(self, data_ids: Sequence[int]) -> None:
        self.data_ids = data_ids

    def corrupt_checksum(self, frame: bytes) -> bytes:
        return bytes([frame[0] ^ 0x5A]) + frame[1:]

    def skip_counter(self, frame: bytes) -> bytes:
        bad = bytearray(frame)
        e2e.protect(bad, (frame[1] + 5) & e2e.COUNTER_MASK, self.data_ids)
        return bytes(bad)


class CarProtection:
    """A car's message (:class:`~tireobs_can.protocol.vehicle_network.MappedInput`): the
    make's checksum and counter, as the car's format places them."""

    def __init__(self, message: MappedInput) -> None:
        self.message = message

    def corrupt_checksum(self, frame: bytes) -> bytes:
        m = self.message
        f = m.checksum_field
        if f is None:
            raise ValueError(f"{m.name} has no checksum to corrupt")
        bad = bytearray(frame)
        f.put(bad, (f.get(int.from_bytes(bad, "little"), int.from_bytes(bad, "big")) ^ 0x5)
              & f.mask)
        return bytes(bad)

    def skip_counter(self, frame: bytes) -> bytes:
        """5 ahead, or for a 2-bit counter the previous frame's value (a repeat); the checksum
        made right again."""
        m = self.message
        if not m.counter_fields:
            raise ValueError(f"{m.name} has no counter to break")
        now = m.counter_of(frame) or 0
        bad = bytearray(frame)
        m.put_counter(bad, now + 5 if m.counter_bits >= 3 else now - 1)
        m.protect(bad)
        return bytes(bad)


class FaultInjector:
    def __init__(self, specs: Sequence[FaultSpec], seed: int = 1, spacing: int = 8,
                 delay_frames: int = 3, burst_frames: int = 10, outage_frames: int = 100) -> None:
        self.specs = tuple(specs)
        self.rng = random.Random(seed)
        self.spacing = max(spacing, delay_frames + 2, burst_frames + 1)
        self.delay_frames = delay_frames
        self.burst_frames = burst_frames
        self.outage_frames = outage_frames
        self.events: list[tuple[float, str, str]] = []  # (time given to process, message, kind)
        self._now = 0.0
        self.lanes: dict[str, _Lane] = {}
        self.injected: dict[str, dict[str, int]] = {}  # message -> kind -> count

    def process(self, name: str, frame: bytes, data_ids: Sequence[int] | Protection,
                quiet: bool = False, t: float = 0.0) -> list[bytes]:
        """The frames to put on the bus now for one frame the plant wants to send.

        No fault hits the first ``spacing`` frames of a message (the receiver needs a sequence
        to judge the next one by) nor any frame while ``quiet`` (the end of a run, where a lost
        frame could not be told from the end of the traffic).
        """
        lane = self.lanes.setdefault(name, _Lane(cooldown=self.spacing))
        if quiet and not lane.burst_left:
            lane.cooldown = max(lane.cooldown, 1)
        self._now = t
        prot: Protection = (E2EProtection(data_ids) if isinstance(data_ids, Sequence)
                            else data_ids)
        out = self._decide(name, lane, frame, prot)
        released = []
        for i, (left, held) in enumerate(lane.held):
            lane.held[i] = (left - 1, held)
            if left - 1 <= 0:
                released.append(held)
        lane.held = [h for h in lane.held if h[0] > 0]
        return out + released

    def _decide(self, name: str, lane: _Lane, frame: bytes, prot: Protection) -> list[bytes]:
        if lane.outage_left:
            lane.outage_left -= 1
            return []
        if lane.burst_left:
            lane.burst.append(frame)
            lane.burst_left -= 1
            if lane.burst_left:
                return []
            out, lane.burst = lane.burst, []
            return out
        if lane.cooldown:
            lane.cooldown -= 1
            return [frame]
        for spec in self.specs:
            if name in spec.messages and spec.rate and self.rng.random() < spec.rate:
                lane.cooldown = self.spacing
                counts = self.injected.setdefault(name, {})
                counts[spec.kind.value] = counts.get(spec.kind.value, 0) + 1
                self.events.append((self._now, name, spec.kind.value))
                return self._apply(spec.kind, lane, frame, prot)
        return [frame]

    def _apply(self, kind: FaultKind, lane: _Lane, frame: bytes, prot: Protection
               ) -> list[bytes]:
        if kind is FaultKind.DROP:
            return []
        if kind is FaultKind.DELAY:
            lane.held.append((self.delay_frames + 1, frame))
            return []
        if kind is FaultKind.DUPLICATE:
            return [frame, frame]
        if kind is FaultKind.CRC:
            return [prot.corrupt_checksum(frame)]
        if kind is FaultKind.COUNTER:
            return [prot.skip_counter(frame)]
        if kind is FaultKind.DLC:
            return [frame[:-1]]
        if kind is FaultKind.OUTAGE:
            lane.outage_left = self.outage_frames - 1
            return []
        lane.burst = [frame]
        lane.burst_left = self.burst_frames - 1
        return []

    def totals(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for counts in self.injected.values():
            for kind, n in counts.items():
                out[kind] = out.get(kind, 0) + n
        return out
