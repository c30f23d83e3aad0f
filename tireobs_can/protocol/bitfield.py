"""A DBC signal as a bit field of its frame read as one integer (pure), both byte orders.

An Intel (little-endian) signal is bits ``shift .. shift+len-1`` of the frame read little-endian;
a Motorola (big-endian) one, whose DBC start bit is its most significant bit, is a run of bits of
the frame read big-endian. One model for our codec (:mod:`~tireobs_can.protocol.layout`) and a
car's (:mod:`~tireobs_can.protocol.vehicle_network`); scalar for a frame, numpy for a log.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from cantools.database.can import Signal

from tireobs_can.errors import DbcError


@dataclass(frozen=True, slots=True)
class BitField:
    name: str
    big: bool  # Motorola: a field of the big-endian frame integer
    shift: int
    mask: int
    sign_bit: int  # 0 for unsigned signals

    @classmethod
    def of(cls, sig: Signal, length: int) -> BitField:
        """The field of ``sig`` in a ``length``-byte frame; DbcError if it does not fit."""
        if sig.byte_order == "little_endian":
            shift = sig.start
        else:  # the MSB's place in the big-endian frame integer, and the bits below it
            shift = 8 * (length - 1 - sig.start // 8) + sig.start % 8 - sig.length + 1
        if shift < 0 or shift + sig.length > 8 * length:
            raise DbcError(f"signal {sig.name} does not fit in its {length}-byte message")
        return cls(sig.name, sig.byte_order != "little_endian", shift, (1 << sig.length) - 1,
                   1 << (sig.length - 1) if sig.is_signed else 0)

    @property
    def lo(self) -> int:
        """The smallest raw value the field holds."""
        return -self.sign_bit

    @property
    def hi(self) -> int:
        """The largest raw value the field holds."""
        return self.sign_bit - 1 if self.sign_bit else self.mask

    def clamped(self, raw: int) -> int:
        """``raw`` within the field's range."""
        return min(max(raw, self.lo), self.hi)

    def get(self, little: int, big: int) -> int:
        """The raw value from the frame read little-endian and big-endian."""
        raw = ((big if self.big else little) >> self.shift) & self.mask
        return raw - (self.sign_bit << 1) if raw & self.sign_bit else raw

    def bits(self, raw: int) -> int:
        """``raw`` placed in the field of its frame integer (the others zero)."""
        return (raw & self.mask) << self.shift

    def put(self, frame: bytearray, raw: int) -> None:
        """Write ``raw`` into the field of ``frame`` (in place)."""
        order: Any = "big" if self.big else "little"
        word = int.from_bytes(frame, order)
        word = (word & ~(self.mask << self.shift)) | self.bits(raw)
        frame[:] = word.to_bytes(len(frame), order)

    def column(self, little: np.ndarray, big: np.ndarray) -> np.ndarray:
        """:meth:`get` of every frame of a log: the uint64 frame integers in, int64 out."""
        word = big if self.big else little
        raw = ((word >> np.uint64(self.shift)) & np.uint64(self.mask)).astype(np.int64)
        return np.where(raw & self.sign_bit, raw - 2 * self.sign_bit, raw) if self.sign_bit \
            else raw


def frame_words(frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """An (n, length) uint8 array of frames as uint64 integers, little- and big-endian."""
    n, length = frames.shape
    little = np.zeros(n, dtype=np.uint64)
    big = np.zeros(n, dtype=np.uint64)
    for k in range(length):
        byte = frames[:, k].astype(np.uint64)
        little |= byte << np.uint64(8 * k)
        big |= byte << np.uint64(8 * (length - 1 - k))
    return little, big
