"""Bit layout of a DBC message, packed with integer shifts: cantools' encode and decode, faster.

cantools packs a frame through several Python layers around bitstruct; for the 1 kHz tick that is
most of a frame's cost. A message whose signals are all little-endian integers and not
multiplexed (every message on the estimation path) is packed here instead: the frame is one
little-endian integer, each signal a bit field of it. Physical/raw conversion is still cantools'
own (``signal.conversion``), so the two paths round alike; the tests check they give the same
bytes and values for every message. Other messages return None and stay with cantools.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from cantools.database.can import Message


@dataclass(frozen=True, slots=True)
class Field:
    name: str
    shift: int  # the signal's start bit: bit k of the little-endian frame integer
    mask: int
    sign_bit: int  # 0 for unsigned signals
    to_raw: Callable[[float], int | float]
    to_scaled: Callable[[int, bool], Any]


class FrameLayout:
    """Encode and decode one message's payload (no checks: the codec's business)."""

    def __init__(self, length: int, fields: tuple[Field, ...]) -> None:
        self.length = length
        self.fields = fields

    @classmethod
    def from_message(cls, message: Message) -> FrameLayout | None:
        fields = []
        for s in message.signals:
            if (s.byte_order != "little_endian" or s.is_float or s.is_multiplexer
                    or s.multiplexer_ids or s.start + s.length > 8 * message.length):
                return None
            conv = s.conversion
            fields.append(Field(s.name, s.start, (1 << s.length) - 1,
                                1 << (s.length - 1) if s.is_signed else 0,
                                conv.numeric_scaled_to_raw, conv.raw_to_scaled))
        return cls(message.length, tuple(fields))

    def encode(self, values: Mapping[str, float]) -> bytes:
        """The payload of ``values`` (every signal, physical units, inside its field)."""
        word = 0
        try:
            for f in self.fields:
                word |= (int(f.to_raw(values[f.name])) & f.mask) << f.shift
        except KeyError as err:
            raise ValueError(f"no value for signal {err.args[0]}") from None
        return word.to_bytes(self.length, "little")

    def raw_columns(self, frames: np.ndarray) -> dict[str, np.ndarray]:
        """The raw (integer) value of every signal of an (n, length) uint8 array of frames:
        :meth:`decode`'s bit fields for a whole log at once, before the conversions."""
        word = np.zeros(len(frames), dtype=np.uint64)
        for k in range(self.length):
            word |= frames[:, k].astype(np.uint64) << np.uint64(8 * k)
        out = {}
        for f in self.fields:
            raw = ((word >> np.uint64(f.shift)) & np.uint64(f.mask)).astype(np.int64)
            out[f.name] = np.where(raw & f.sign_bit, raw - 2 * f.sign_bit, raw) if f.sign_bit \
                else raw
        return out

    def decode(self, data: bytes | bytearray) -> dict[str, int | float]:
        """Physical values of every signal, as ``message.decode(data, decode_choices=False)``."""
        word = int.from_bytes(data, "little")
        out = {}
        for f in self.fields:
            raw = (word >> f.shift) & f.mask
            if raw & f.sign_bit:
                raw -= f.sign_bit << 1
            out[f.name] = f.to_scaled(raw, False)
        return out
