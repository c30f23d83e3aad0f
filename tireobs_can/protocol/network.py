"""The tireobs CAN network: messages of ``dbc/tireobs.dbc``, encoded and decoded with cantools.

One :class:`MessageCodec` per message turns a mapping of physical values into a protected frame
(clamped to the DBC range, ``None``/NaN sent as the signal's invalid raw value, alive counter and
E2E profile 2 CRC written) and back. Decoding checks, in this order, the length, the CRC, the
DBC range of every signal; nothing of a frame that fails is returned. The alive counter is the
receiver's business (:mod:`tireobs_can.protocol.inputs`), since it needs the frame's history.

The layout and the conversions are cantools' (from the DBC); the bit packing of messages made
of little-endian integer signals is :class:`~tireobs_can.protocol.layout.FrameLayout`'s, which
gives the same bytes in less time (``tireobs-can bench``); other messages are packed by cantools.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cache
from importlib import resources
from pathlib import Path
from typing import cast

from cantools.database.can import Database, Message, Signal

from tireobs_can.core.ecu import EcuScaling, RawSignal
from tireobs_can.errors import DbcError, FrameError, Reject
from tireobs_can.protocol import e2e
from tireobs_can.protocol.dbc import load_dbc
from tireobs_can.protocol.layout import FrameLayout

WHEEL_SUFFIXES = ("FL", "FR", "RL", "RR")
# Message roles: what the estimator reads and what it sends.
INPUT_MESSAGES = ("WheelSpeeds", "BrakePressures", "DriveTorque")
# An optional input: the body's longitudinal acceleration (one signal, not per wheel).
ACCEL_MESSAGE, ACCEL_SIGNAL = "VehicleAccel", "LongAccel"
OUTPUT_MESSAGES = ("TireForces", "VehicleSpeedEst", "EstimatorStatus", "EstimatorDiag")
# The road's grip (docs/observer.md#the-roads-grip): sent where the DBC has these messages.
GRIP_MESSAGES = ("RoadGrip", "GripFront", "GripRear")
OWN_MESSAGES = (*OUTPUT_MESSAGES, *GRIP_MESSAGES)
TRUTH_MESSAGE = "VehicleSpeedRef"
# Test bench only, lockstep runs (docs/can.md#lockstep): the plant's "sample sent" and the
# estimator's "ticked up to it"; never on a vehicle, never read by a daemon on the wall clock.
SYNC_MESSAGE, SYNC_ACK_MESSAGE = "BenchSync", "BenchSyncAck"
BENCH_MESSAGES = (TRUTH_MESSAGE, SYNC_MESSAGE, SYNC_ACK_MESSAGE)
# Messages with one signal per wheel, and that signal's name before the wheel suffix.
WHEEL_SIGNAL = {"WheelSpeeds": "WheelSpeed", "BrakePressures": "BrakePressure",
                "DriveTorque": "DriveTorque", "TireForces": "TireForce",
                "VehicleSpeedEst": "Slip", "EstimatorStatus": "Health"}


def grip_signals(message: str) -> tuple[str, ...]:
    """The grip messages' signals but the CRC and counter, in the order the payloads give."""
    if message == "RoadGrip":
        return (*(f"MuUsed_{w}" for w in WHEEL_SUFFIXES), "Surface")
    pair = WHEEL_SUFFIXES[:2] if message == "GripFront" else WHEEL_SUFFIXES[2:]
    return tuple(f"{s}_{w}" for w in pair for s in ("MuMax", "MuMaxLo", "MuMaxHi", "MuState"))


@cache
def wheel_signals(message: str) -> tuple[str, ...]:
    """The per-wheel signal names of a message, FL FR RL RR (made once: the tick asks often);
    the accelerometer's one signal for its message."""
    if message == ACCEL_MESSAGE:
        return (ACCEL_SIGNAL,)
    return tuple(f"{WHEEL_SIGNAL[message]}_{w}" for w in WHEEL_SUFFIXES)


def mux_pages(message: Message) -> tuple[int | None, ...]:
    """The multiplexer values of a message, one frame each; ``(None,)`` if it has none."""
    ids = sorted({i for s in message.signals for i in (s.multiplexer_ids or ())})
    return tuple(ids) or (None,)


def default_dbc() -> Path:
    """The DBC shipped inside the package (``dbc/tireobs.dbc`` in the source tree)."""
    return Path(str(resources.files("tireobs_can") / "dbc" / "tireobs.dbc"))


def load_database(path: str | Path | None = None) -> Database:
    """The estimator's own network: a DBC file, strictly checked (the shipped one by default)."""
    return load_dbc(path if path is not None else default_dbc(), strict=True)


@dataclass(frozen=True, slots=True)
class SignalSpec:
    name: str
    minimum: float  # DBC range
    maximum: float
    tol: float  # half a step: a decoded exact multiple never fails the range on rounding
    invalid: float | None  # physical value of the invalid / not-available raw value
    scale: float
    offset: float


def _signal_spec(sig: Signal) -> SignalSpec:
    attrs = sig.dbc.attributes if sig.dbc else {}
    scale, offset = float(sig.conversion.scale), float(sig.conversion.offset)
    raw_invalid = float(attrs["InvalidRawValue"].value) if "InvalidRawValue" in attrs else None
    invalid = raw_invalid * scale + offset if raw_invalid is not None else None
    lo = sig.minimum if sig.minimum is not None else -math.inf
    hi = sig.maximum if sig.maximum is not None else math.inf
    return SignalSpec(sig.name, lo, hi, abs(scale) / 2, invalid, scale, offset)


class MessageCodec:
    """Encode and decode one E2E-protected message of the network."""

    def __init__(self, message: Message) -> None:
        self.message = message
        self.name = message.name
        self.frame_id = message.frame_id
        self.length = message.length
        self.cycle_time = (message.cycle_time or 0) / 1000.0  # s; 0 = not cyclic
        attrs = message.dbc.attributes if message.dbc else {}
        if "E2EDataIDList" not in attrs:
            raise DbcError(f"{self.name}: no E2EDataIDList attribute")
        self.data_ids = e2e.parse_data_ids(str(attrs["E2EDataIDList"].value))
        self.crc_signal, self.counter_signal = f"{self.name}_Crc", f"{self.name}_Counter"
        self.specs = {s.name: _signal_spec(s) for s in message.signals
                      if s.name not in (self.crc_signal, self.counter_signal)}
        self.mux = next((s.name for s in message.signals if s.is_multiplexer), None)
        self.pages = mux_pages(message)
        self.layout = FrameLayout.from_message(message)  # None: cantools packs the frame
        self.counter = 0  # transmit side: the next alive counter

    def encode(self, values: Mapping[str, float | None], counter: int | None = None) -> bytearray:
        """A protected frame; ``counter=None`` uses and advances this codec's own counter."""
        if counter is None:
            counter, self.counter = self.counter, (self.counter + 1) & e2e.COUNTER_MASK
        data: dict[str, float] = {self.crc_signal: 0, self.counter_signal: counter & 0xF}
        for name, x in values.items():
            spec = self.specs[name]
            if x is None or not math.isfinite(x):
                if spec.invalid is None:
                    raise ValueError(f"{self.name}.{name}: no invalid value defined for {x!r}")
                data[name] = spec.invalid
            else:  # saturate at the DBC range: an estimate is bounded, never wrapped
                data[name] = min(max(x, spec.minimum), spec.maximum)
        frame = bytearray(self.layout.encode(data) if self.layout is not None else
                          self.message.encode(data, scaling=True, padding=False, strict=False))
        e2e.protect(frame, counter, self.data_ids)
        return frame

    def decode(self, data: bytes | bytearray) -> dict[str, float]:
        """Physical values of a frame (NaN for the invalid value); FrameError if it fails."""
        if len(data) != self.length:
            raise FrameError(Reject.LENGTH,
                                f"{self.name}: {len(data)} bytes, expected {self.length}")
        if not e2e.crc_ok(data, self.data_ids):
            raise FrameError(Reject.CRC, f"{self.name}: CRC mismatch")
        raw = (self.layout.decode(data) if self.layout is not None else cast(
            "Mapping[str, float]",
            self.message.decode(bytes(data), decode_choices=False, scaling=True)))
        out: dict[str, float] = {}
        for name, x in raw.items():
            spec = self.specs.get(name)
            if spec is None:
                continue
            x = float(x)
            if spec.invalid is not None and x == spec.invalid:
                x = math.nan
            elif not spec.minimum - spec.tol <= x <= spec.maximum + spec.tol:
                raise FrameError(Reject.RANGE,
                                    f"{self.name}.{name} = {x:g} outside the DBC range")
            out[name] = x
        return out

    @staticmethod
    def counter_of(data: bytes | bytearray) -> int:
        return data[1] & e2e.COUNTER_MASK


class Network:
    """All messages of the tireobs network, by name and by frame ID.

    ``base_id`` moves the estimator's own messages (every message but the inputs) so that the
    first of them has that frame ID: on a car's bus, where the default IDs may be taken.
    """

    def __init__(self, db: Database | None = None, base_id: int | None = None) -> None:
        self.db = db or load_database()
        if base_id is not None:
            self.db = relocated(self.db, base_id)
        names = {m.name for m in self.db.messages}
        missing = [n for n in (*INPUT_MESSAGES, *OUTPUT_MESSAGES) if n not in names]
        if missing:
            raise DbcError(f"DBC lacks message(s) {', '.join(missing)}")
        self.codecs = {m.name: MessageCodec(m) for m in self.db.messages}
        self.by_id = {c.frame_id: c for c in self.codecs.values()}
        for msg in WHEEL_SIGNAL:
            for sig in wheel_signals(msg):
                if sig not in self.codecs[msg].specs:
                    raise DbcError(f"DBC message {msg} lacks signal {sig}")

    def __getitem__(self, name: str) -> MessageCodec:
        return self.codecs[name]

    def input_ids(self) -> list[int]:
        return [self.codecs[n].frame_id for n in self.input_messages]

    @property
    def input_messages(self) -> tuple[str, ...]:
        """The inputs this DBC has: the three per-wheel ones, and the accelerometer's if there."""
        return (*INPUT_MESSAGES, *((ACCEL_MESSAGE,) if ACCEL_MESSAGE in self.codecs else ()))


def relocated(db: Database, base_id: int) -> Database:
    """A copy of the network with the estimate messages moved to start at ``base_id`` (the
    inputs and the test bench's truth frame keep theirs)."""
    import copy

    out = copy.deepcopy(db)
    own = [m for m in out.messages if m.name in OWN_MESSAGES]
    shift = base_id - min(m.frame_id for m in own)
    for m in own:
        m.frame_id = m.frame_id + shift
        if not 0 <= m.frame_id <= 0x7FF:
            raise DbcError(f"base ID 0x{base_id:X} puts {m.name} outside the standard IDs")
    out.refresh()
    return out


def id_collisions(net: Network, other: Database, skip: Sequence[str] = INPUT_MESSAGES
                  ) -> list[str]:
    """One line for each of the estimator's messages whose ID a message of ``other`` uses."""
    theirs = {m.frame_id: m.name for m in other.messages if not m.is_extended_frame}
    return [f"estimate message {c.name} (0x{c.frame_id:03X}) collides with the vehicle's "
            f"{theirs[c.frame_id]} (0x{c.frame_id:03X})"
            for c in net.codecs.values() if c.name not in skip and c.frame_id in theirs]


def ecu_scaling(network: Network | None = None) -> EcuScaling:
    """The raw encodings of the ECU step's signals (:class:`~tireobs_can.core.ecu.EcuScaling`)
    as the network's DBC defines them: its factors, ranges and invalid raw values."""
    network = network or Network()

    def raw(message: str, signal: str) -> RawSignal:
        spec = network[message].specs[signal]
        if spec.invalid is None:
            raise DbcError(f"{message}.{signal}: the ECU step needs an InvalidRawValue")
        return RawSignal(spec.scale, round((spec.minimum - spec.offset) / spec.scale),
                         round((spec.maximum - spec.offset) / spec.scale),
                         round((spec.invalid - spec.offset) / spec.scale))

    return EcuScaling(raw("WheelSpeeds", "WheelSpeed_FL"),
                      raw("BrakePressures", "BrakePressure_FL"),
                      raw("DriveTorque", "DriveTorque_FL"), raw("TireForces", "TireForce_FL"),
                      raw("VehicleSpeedEst", "VehicleSpeed"), raw("VehicleSpeedEst", "Slip_FL"))
