"""Bit layout of a DBC message, packed with integer shifts: cantools' encode and decode, faster.

cantools packs a frame through several Python layers around bitstruct; for the 1 kHz tick that is
most of a frame's cost. A message whose signals are all integers and not multiplexed (every
message on the estimation path) is packed here instead: each signal a
:class:`~tireobs_can.protocol.bitfield.BitField` of the frame integer. Physical/raw conversion is
still cantools' own (``signal.conversion``), so the two paths round alike; the tests check they
give the same bytes and values for every message. Other messages return None and stay with
cantools.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from cantools.database.can import Message

from tireobs_can.protocol.bitfield import BitField, frame_words


class FrameLayout:
    """Encode and decode one message's payload (no checks: the codec's business)."""

    def __init__(self, length: int, fields: tuple[BitField, ...],
                 to_raw: tuple[Callable[[float], int | float], ...],
                 to_scaled: tuple[Callable[[int, bool], Any], ...]) -> None:
        self.length = length
        self.fields = fields
        self._conv = tuple(zip(fields, to_raw, to_scaled))
        self._big = any(f.big for f in fields)

    @classmethod
    def from_message(cls, message: Message) -> FrameLayout | None:
        sigs = message.signals
        if any(s.is_float or s.is_multiplexer or s.multiplexer_ids for s in sigs):
            return None
        try:
            fields = tuple(BitField.of(s, message.length) for s in sigs)
        except ValueError:  # does not fit: cantools says why
            return None
        return cls(message.length, fields, tuple(s.conversion.numeric_scaled_to_raw for s in sigs),
                   tuple(s.conversion.raw_to_scaled for s in sigs))

    def encode(self, values: Mapping[str, float]) -> bytes:
        """The payload of ``values`` (every signal, physical units, inside its field)."""
        little = big = 0
        try:
            for f, to_raw, _ in self._conv:
                bits = (int(to_raw(values[f.name])) & f.mask) << f.shift  # BitField.bits
                if f.big:
                    big |= bits
                else:
                    little |= bits
        except KeyError as err:
            raise ValueError(f"no value for signal {err.args[0]}") from None
        if big:  # the fields do not overlap: the two orders' bytes combine by OR
            little |= int.from_bytes(big.to_bytes(self.length, "big"), "little")
        return little.to_bytes(self.length, "little")

    def raw_columns(self, frames: np.ndarray) -> dict[str, np.ndarray]:
        """The raw (integer) value of every signal of an (n, length) uint8 array of frames:
        :meth:`decode`'s bit fields for a whole log at once, before the conversions."""
        little, big = frame_words(frames)
        return {f.name: f.column(little, big) for f in self.fields}

    def decode(self, data: bytes | bytearray) -> dict[str, int | float]:
        """Physical values of every signal, as ``message.decode(data, decode_choices=False)``."""
        little = int.from_bytes(data, "little")
        big = int.from_bytes(data, "big") if self._big else 0
        out = {}
        for f, _, to_scaled in self._conv:  # BitField.get, inlined: the 1 kHz path
            raw = ((big if f.big else little) >> f.shift) & f.mask
            if raw & f.sign_bit:
                raw -= f.sign_bit << 1
            out[f.name] = to_scaled(raw, False)
        return out
