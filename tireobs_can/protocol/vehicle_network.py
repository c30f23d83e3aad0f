"""A car's own messages as the estimator's inputs: a profile bound to the car's DBC (adapter).

:class:`VehicleNetwork` loads the profile's DBC (a file, or an opendbc DBC by name: opendbc
composes its ``*_generated`` DBCs itself), checks that every message and signal the profile names
exists, and builds one :class:`MappedInput` per input. A mapped input decodes a frame in this
order: length, the make's checksum (opendbc's own implementation, from opendbc's DBC parser, which
marks each make's CHECKSUM and COUNTER signals), not-available flags and raw values, plausibility
(a wheel faster than 500 km/h is a RANGE reject); the alive counter is the receiver's
(:class:`~tireobs_can.protocol.inputs.Inputs`). Values come out in the estimator's units: wheel
speeds in rad/s of the observers' rolling radius, brake inputs as the pressure per wheel that
the estimator's brake gain turns into the wheel's brake torque, drive torques in N m.

Signals are read as bit fields of the frame taken as one integer (little- or big-endian: the
DBC's Intel and Motorola byte orders; :mod:`~tireobs_can.protocol.bitfield`), with cantools'
scale and offset: decoding a foreign frame costs about what decoding one of ours does
(``tireobs-can bench``). The DBC comes through :func:`~tireobs_can.protocol.dbc.load_dbc`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

from cantools.database.can import Database, Message

from tireobs_can.errors import DbcError, FrameError, Reject
from tireobs_can.protocol.bitfield import BitField
from tireobs_can.protocol.dbc import EXTRA, load_dbc
from tireobs_can.protocol.inputs import InputSource, own_sources
from tireobs_can.protocol.network import (
    BENCH_MESSAGES,
    INPUT_MESSAGES,
    Network,
    id_collisions,
    load_database,
)
from tireobs_can.protocol.profile import (
    ANGULAR_UNITS,
    PRESSURE_TO_BAR,
    SPEED_UNITS,
    InputMap,
    ProfileError,
    VehicleProfile,
)

OMEGA_MAX = 500.0 / 3.6 / 0.2  # rad/s: 500 km/h on a 0.2 m wheel; faster is not a wheel speed
TORQUE_MAX = 1e5  # N m
PRESSURE_MAX = 1000.0  # bar
# The estimator's input slots, and the kind of each mapped input that fills it.
SLOT_OF = {"wheel_speed": "wheel_speed", "brake_pressure": "brake_pressure",
           "brake_torque": "brake_pressure", "drive_torque": "drive_torque", "aux": "aux"}


@dataclass(frozen=True)
class Tap:
    """One more signal of a message that an input needs (an engine speed, a gear, a flag):
    read after the frame passed its checks, in the signal's physical value."""

    role: str  # engine_speed, turbine_speed, gear, reference, acceleration; brake_unknown:..
    field: BitField
    scale: float
    offset: float
    mux: tuple[BitField, frozenset[int]] | None = None  # only in frames of these mux values
    value: int = 1  # brake_unknown: the raw value that raises the flag

    @property
    def flag(self) -> bool:
        return self.role.startswith("brake_unknown")

    def read(self, little: int, big: int) -> float:
        """The value; NaN if this frame's multiplexer does not carry the signal."""
        if self.mux is not None and self.mux[0].get(little, big) not in self.mux[1]:
            return math.nan
        raw = self.field.get(little, big)
        if self.flag:
            return 1.0 if raw == self.value else 0.0
        # an acceleration at its field's end: the signal (or sensor) saturates, not a reading
        # (Honda's 9 bits end at 5.1 m/s^2)
        if self.role == "acceleration" and raw in (self.field.lo, self.field.hi):
            return math.nan
        return raw * self.scale + self.offset

    @classmethod
    def of(cls, role: str, message: Message, name: str, value: int = 1) -> Tap:
        sig = message.get_signal_by_name(name)
        mux = None
        if sig.multiplexer_ids:
            mux_sig = message.get_signal_by_name(sig.multiplexer_signal)  # type: ignore
            mux = (BitField.of(mux_sig, message.length), frozenset(sig.multiplexer_ids))
        return cls(role, BitField.of(sig, message.length), float(sig.conversion.scale),
                   float(sig.conversion.offset), mux, value)


Checksum = Callable[[bytearray], int]


class MappedInput:
    """One input of the estimator from one of the car's messages: checks and conversion."""

    def __init__(self, spec: InputMap, message: Message, checksum: Checksum | None,
                 checksum_field: BitField | None, counter: Sequence[BitField],
                 radius: tuple[float, float], obs_radius: float, brake_gain: float,
                 taps: Sequence[Tap] = ()) -> None:
        self.spec = spec
        self.kind = spec.kind
        self.slot = SLOT_OF[spec.kind]
        self.message = message
        self.name = message.name
        self.frame_id = message.frame_id
        self.length = message.length
        dbc_cycle = (message.cycle_time or 0) / 1000.0
        self.cycle_time = spec.cycle_time or dbc_cycle  # s; 0: measured on the bus
        length = message.length
        sigs = [message.get_signal_by_name(s) for s in spec.signals]
        self.fields = tuple(BitField.of(s, length) for s in sigs)
        self.conv = tuple((float(s.conversion.scale), float(s.conversion.offset)) for s in sigs)
        self.checksum, self.checksum_field = checksum, checksum_field
        self.counter_fields = tuple(counter)
        self.counter_bits = sum(f.mask.bit_length() for f in counter)
        self.counter_big = any(f.big for f in counter)
        self.invalid = tuple((BitField.of(message.get_signal_by_name(n), length), v)
                             for n, v in spec.invalid_when)
        self.reverse_flags = tuple((BitField.of(message.get_signal_by_name(n), length), v)
                                   for n, v in spec.reverse_when)
        self.invalid_raw = frozenset(spec.invalid_raw)
        self.need_big = any(f.big for f in (*self.fields, *self.counter_fields,
                                            *(f for f, _ in self.invalid),
                                            *(f for f, _ in self.reverse_flags),
                                            *((checksum_field,) if checksum_field else ())))
        self.gain = self._gains(spec, radius, obs_radius, brake_gain)
        # the plant's frames of an uncalibrated pressure: one bar per unit of the signal
        self.uncalibrated = spec.unit == "raw" and spec.raw_scale is None
        self.tx_gain = self._gains(replace(spec, raw_scale=1.0), radius, obs_radius,
                                   brake_gain) if self.uncalibrated else self.gain
        self.limit = {"wheel_speed": OMEGA_MAX, "drive_torque": TORQUE_MAX}.get(
            self.slot, PRESSURE_MAX)
        self.reverse = False  # the last accepted frame said the car reverses
        self.values = [math.nan] * 4
        # a crank or percent torque: what brings it to the wheels, in rad/s of the observers
        self.driveline = (replace(spec.driveline, radius=obs_radius)
                          if spec.driveline is not None else None)
        self.taps = tuple(taps)
        self.tapped = [math.nan] * len(self.taps)  # the last frame's tap values
        self.need_big = self.need_big or any(t.field.big or (t.mux is not None and t.mux[0].big)
                                             for t in self.taps)

    @staticmethod
    def _gains(spec: InputMap, radius: tuple[float, float], obs_radius: float,
               brake_gain: float) -> tuple[float, float, float, float]:
        """Physical signal value to the estimator's unit, per wheel FL FR RL RR."""
        axle = (radius[0], radius[0], radius[1], radius[1])
        if spec.kind == "wheel_speed":
            if spec.unit in SPEED_UNITS:  # a linear wheel speed: omega of the observers' radius
                return tuple(SPEED_UNITS[spec.unit] / obs_radius for _ in axle)  # type: ignore
            k = ANGULAR_UNITS[spec.unit]  # an angular one: the axle's rolling radius first
            return tuple(k * r / obs_radius for r in axle)  # type: ignore[return-value]
        if spec.kind == "brake_pressure":
            # uncalibrated (unit raw, no scale): zero while the pedal flag says released, and
            # unknown otherwise (inputs.Inputs)
            bar = (spec.raw_scale or 0.0) if spec.unit == "raw" else PRESSURE_TO_BAR[spec.unit]
            if spec.shared:  # N m per bar of the axle, as a pressure for the estimator's gain
                return tuple(bar * g / brake_gain for g in spec.share)  # type: ignore
            return (bar, bar, bar, bar)
        if spec.kind == "brake_torque":  # N m of brake torque, as a pressure
            return tuple(s / brake_gain for s in spec.share)  # type: ignore[return-value]
        if spec.kind == "aux" or spec.at != "wheels":  # the driveline brings it to the wheels
            return (1.0, 1.0, 1.0, 1.0)
        return spec.share  # drive torque: the split (and ratio) of a shared signal, else 1

    def decode(self, data: bytes | bytearray) -> list[float]:
        """The four values of a frame in the estimator's units (NaN: not available);
        FrameError if it fails a check. Sets :attr:`reverse`."""
        if len(data) != self.length:
            raise FrameError(Reject.LENGTH, f"{self.name}: {len(data)} bytes, "
                             f"expected {self.length}")
        little = int.from_bytes(data, "little")
        big = int.from_bytes(data, "big") if self.need_big else 0
        if self.checksum is not None and self.checksum_field is not None and \
                self.checksum_field.get(little, big) != self.checksum(bytearray(data)):
            raise FrameError(Reject.CRC, f"{self.name}: checksum mismatch")
        available = all(f.get(little, big) != v for f, v in self.invalid)
        out = self.values
        tapped = self.tapped
        for k, tap in enumerate(self.taps):
            tapped[k] = tap.read(little, big)
        if not self.fields:  # a message of taps only
            return out
        shared = len(self.fields) == 1
        for i in range(4):
            f = self.fields[0 if shared else i]
            raw = f.get(little, big)
            if not available or raw in self.invalid_raw:
                out[i] = math.nan
                continue
            scale, offset = self.conv[0 if shared else i]
            x = (raw * scale + offset) * self.gain[i]
            if not abs(x) <= self.limit:
                raise FrameError(Reject.RANGE, f"{self.name}.{f.name} = "
                                 f"{raw * scale + offset:g} is not a possible {self.kind}")
            out[i] = x
        self.reverse = any(f.get(little, big) == v for f, v in self.reverse_flags)
        if self.slot == "wheel_speed":  # backwards is not forwards: the magnitude, flagged
            for i in range(4):
                if out[i] < 0.0:
                    self.reverse = self.reverse or out[i] < -REVERSE_OMEGA
                    out[i] = -out[i]
        return out

    def counter_of(self, data: bytes | bytearray) -> int | None:
        if not self.counter_fields:
            return None
        little = int.from_bytes(data, "little")
        big = int.from_bytes(data, "big") if self.counter_big else 0
        value, bits = 0, 0
        for f in self.counter_fields:
            value |= (f.get(little, big) & f.mask) << bits
            bits += f.mask.bit_length()
        return value

    # -- transmit side (the plant emulator speaking this car's format) -------------------------

    def encode(self, values: Sequence[float], counter: int,
               taps: dict[str, float] | None = None) -> bytearray:
        """A frame of ``values`` (estimator units, FL FR RL RR; NaN: the first invalid raw
        value) and ``taps`` (by role) with ``counter`` and the make's checksum written."""
        frame = bytearray(self.length)
        if taps:
            self.put_taps(frame, taps)
        shared = len(self.fields) == 1
        for i, f in enumerate(self.fields):
            scale, offset = self.conv[i]
            x = values[i] if not shared else _shared_value(values, self.tx_gain)
            if not math.isfinite(x):
                if not self.invalid_raw:
                    raise ValueError(f"{self.name}: no invalid raw value for {x!r}")
                raw = min(self.invalid_raw)
            else:
                phys = x / self.tx_gain[i] if not shared else x
                raw = f.clamped(round((phys - offset) / scale))
            f.put(frame, raw)
        self.put_counter(frame, counter)
        self.protect(frame)
        return frame

    def put_taps(self, frame: bytearray, values: dict[str, float]) -> None:
        """Write the taps' values (physical; a flag's 1.0 or 0.0) into a frame, before
        :meth:`protect`; a multiplexed tap's multiplexer is set to its first value."""
        for tap in self.taps:
            x = values.get(tap.role, math.nan)
            if not math.isfinite(x):
                continue
            if tap.mux is not None:
                tap.mux[0].put(frame, min(tap.mux[1]))
            if tap.flag:
                raw = tap.value if x else (0 if tap.value else 1)
            else:
                raw = tap.field.clamped(round((x - tap.offset) / tap.scale))
            tap.field.put(frame, raw)

    def put_counter(self, frame: bytearray, value: int) -> None:
        """Write the counter into its field(s), low bits first (as :meth:`counter_of` reads)."""
        bits = 0
        for f in self.counter_fields:
            f.put(frame, (value >> bits) & f.mask)
            bits += f.mask.bit_length()

    def protect(self, frame: bytearray) -> None:
        """Write the make's checksum into a frame (after any change of its bytes)."""
        if self.checksum is not None and self.checksum_field is not None:
            self.checksum_field.put(frame, self.checksum(frame))


REVERSE_OMEGA = 0.5  # rad/s backwards (0.15 m/s): below it a wheel speed is noise about zero


def _shared_value(values: Sequence[float], gain: Sequence[float]) -> float:
    """The one signal value the wheels' values stand for (their mean, in the signal's unit)."""
    xs = [v / g for v, g in zip(values, gain) if g > 0 and math.isfinite(v)]
    return sum(xs) / len(xs) if xs else math.nan


def _opendbc_checks(dbc: str, message: str) -> tuple[Any, Any] | None:
    """opendbc's checksum and counter signals of a message: (checksum sig, counter sig)."""
    try:
        from opendbc.can.dbc import DBC
    except ImportError:
        raise ProfileError(f"the make's checksum comes from opendbc, which is not installed "
                           f"({EXTRA})") from None
    try:
        msg = DBC(dbc).name_to_msg.get(message)
    except FileNotFoundError:
        return None
    if msg is None:
        return None
    chk = next((s for s in msg.sigs.values() if s.calc_checksum is not None), None)
    cnt = next((s for s in msg.sigs.values() if s.type == 1), None)  # SignalType.COUNTER
    return chk, cnt


class VehicleNetwork:
    """A profile bound to its DBC: one :class:`MappedInput` per available input."""

    def __init__(self, profile: VehicleProfile, obs_radius: float, brake_gain: float,
                 db: Database | None = None) -> None:
        self.profile = profile
        if db is None:
            db = load_dbc(profile.dbc, strict=False)
        self.db = db
        self.inputs: dict[str, MappedInput] = {}
        # the other signals the inputs need, by message: (role, signal, flag value, checks)
        extra: dict[str, list[tuple[str, str, int, tuple[str, ...]]]] = {}
        for spec in profile.inputs.values():
            for role, ref in spec.signal_refs:
                extra.setdefault(ref.message, []).append((role, ref.signal, 1, ref.checks))
            for ref, value, means in spec.unknown_when:
                extra.setdefault(ref.message, []).append(
                    (f"brake_unknown:{means}", ref.signal, value, ref.checks))
        # the accelerometer: one more signal of a message (often one an input reads already)
        accel = profile.inputs.get("acceleration")
        if accel is not None:
            extra.setdefault(accel.message, []).append(
                ("acceleration", accel.signals[0], 1, accel.checks))
        own = {spec.message for kind, spec in profile.inputs.items() if kind != "acceleration"}
        for kind, spec in profile.inputs.items():
            if kind != "acceleration":
                self.inputs[kind] = self._bind(kind, spec, obs_radius, brake_gain,
                                               extra.get(spec.message, []))
        for message, taps in extra.items():  # messages of other signals only
            if message not in own:
                checks = tuple(sorted({c for *_, cs in taps for c in cs}))
                spec = InputMap("aux", message, (), "", checks)
                self.inputs[f"aux:{message}"] = self._bind("aux", spec, obs_radius,
                                                           brake_gain, taps)
        ids = [m.frame_id for m in self.inputs.values()]
        if len(set(ids)) != len(ids):
            raise ProfileError(f"{profile.name}: two inputs in one message; map each message "
                               "once")

    def _bind(self, kind: str, spec: InputMap, obs_radius: float, brake_gain: float,
              extra: Sequence[tuple[str, str, int, tuple[str, ...]]] = ()) -> MappedInput:
        key = f"{self.profile.name}: inputs.{kind}"
        try:
            msg = self.db.get_message_by_name(spec.message)
        except KeyError:
            raise ProfileError(f"{key}.message: {spec.message} is not in DBC "
                               f"{self.profile.dbc}") from None
        names = {s.name for s in msg.signals}
        for sig in (*spec.signals, *spec.counter, *(n for n, _ in spec.invalid_when),
                    *(n for n, _ in spec.reverse_when), *(n for _, n, _, _ in extra)):
            if sig not in names:
                raise ProfileError(f"{key}: signal {sig} is not in message {msg.name}")
        checksum: Checksum | None = None
        checksum_field = None
        counter_names = list(spec.counter)
        if "checksum" in spec.checks or ("counter" in spec.checks and not counter_names):
            found = _opendbc_checks(self.profile.dbc, msg.name)
            chk, cnt = found if found else (None, None)
            if "checksum" in spec.checks:
                if chk is None:
                    raise ProfileError(f"{key}.checks: opendbc has no checksum for "
                                       f"{msg.name} of {self.profile.dbc}")
                calc, address = chk.calc_checksum, msg.frame_id
                checksum = lambda d, c=calc, s=chk, a=address: int(c(a, s, d))  # noqa: E731
                checksum_field = BitField.of(msg.get_signal_by_name(chk.name), msg.length)
            if "counter" in spec.checks and not counter_names:
                if cnt is None:
                    raise ProfileError(f"{key}.counter: {msg.name} has no COUNTER signal in "
                                       "opendbc; name the counter signal(s)")
                counter_names = [cnt.name]
        if "counter" not in spec.checks:
            counter_names = []
        counter = [BitField.of(msg.get_signal_by_name(n), msg.length) for n in counter_names]
        taps = [Tap.of(role, msg, name, value) for role, name, value, _ in extra]
        accel = self.profile.inputs.get("acceleration")
        for i, tap in enumerate(taps):
            if tap.role == "acceleration" and accel is not None:  # its sign, unit, zero
                k = accel.share[0]
                taps[i] = replace(tap, scale=tap.scale * k, offset=tap.offset * k + accel.offset)
        return MappedInput(spec, msg, checksum, checksum_field, counter,
                           self.profile.vehicle.rolling_radius, obs_radius, brake_gain, taps)

    def input_ids(self) -> list[int]:
        return [m.frame_id for m in self.inputs.values()]


@dataclass(frozen=True)
class Binding:
    """A profile ready to run: its input sources, the estimator's own network (outputs, on IDs
    checked against the car's DBC) and, for a car, the car's network."""

    profile: VehicleProfile
    sources: Sequence[InputSource]  # OwnInput (ours) or MappedInput (a car's)
    network: Network
    vehicle: VehicleNetwork | None

    @property
    def has_torque(self) -> bool:
        return self.profile.has_torque

    def input_ids(self) -> list[int]:
        return [s.frame_id for s in self.sources]


def bind_profile(profile: VehicleProfile, obs_radius: float, brake_gain: float,
                 dbc: str | None = None, base_id: int | None = None) -> Binding:
    """Load and check everything a profile needs; ``dbc`` overrides the estimator's own DBC,
    ``base_id`` the profile's estimates_base_id. A collision of an estimate message's ID with
    one of the car's messages is a DbcError naming both."""
    base = base_id if base_id is not None else profile.estimates_base_id
    net = Network(load_database(dbc), base)
    if profile.own_network:
        return Binding(profile, list(own_sources(net)), net, None)
    vnet = VehicleNetwork(profile, obs_radius, brake_gain)
    clashes = id_collisions(net, vnet.db, skip=(*INPUT_MESSAGES, *BENCH_MESSAGES))
    if clashes:
        raise DbcError(f"{profile.name}: {clashes[0]}; set estimates_base_id in the profile "
                       "(or --base-id)")
    return Binding(profile, list(vnet.inputs.values()), net, vnet)
