"""AUTOSAR E2E profile 2 protection of a frame, and the receiver's alive-counter check.

Layout (every frame of ``dbc/tireobs.dbc``): byte 0 is the CRC-8H2F (polynomial 0x2F) over bytes
1..n-1 followed by the Data ID; the low nibble of byte 1 is the alive counter 0..15, and the Data
ID is taken from the message's 16-entry ``E2EDataIDList`` by that counter (profile 2's defence
against masquerading frames). The CRC is table-driven here: cantools' profile 2 helper computes
the same value (the tests check it on every Data ID) but through crccheck's generic CRC objects,
5.6 us a frame against 0.7 us for the table (``tireobs-can bench``), and every frame in or out
of the 1 kHz tick pays it.

The counter check (pure: time is an argument) follows the profile 2 receiver with one change
that production stacks make too: a single frame with a wild counter is rejected alone, without
re-synchronising on it, so one bad frame costs one frame. The receiver only re-synchronises on a
new sequence after ``sync_frames`` consecutive frames continue it, or after a timeout.
"""

from __future__ import annotations

from collections.abc import Sequence
from enum import IntEnum

import numpy as np

COUNTER_MASK = 0x0F


def _crc8h2f_table() -> tuple[int, ...]:
    """CRC-8H2F (AUTOSAR, polynomial 0x2F, MSB first) of every byte value."""
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x2F) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


_TABLE = _crc8h2f_table()


def parse_data_ids(text: str) -> tuple[int, ...]:
    """The 16 Data IDs of a message from its ``E2EDataIDList`` attribute ("0x10 0x11 ...")."""
    ids = tuple(int(tok, 0) for tok in text.replace(",", " ").split())
    if len(ids) != 16 or not all(0 <= i <= 0xFF for i in ids):
        raise ValueError(f"E2EDataIDList needs 16 byte values, got {text!r}")
    return ids


def crc(data: bytes | bytearray, data_ids: Sequence[int]) -> int:
    """Profile 2 CRC of a frame: CRC-8H2F (start and final XOR 0xFF) over bytes 1..n-1 and
    then the Data ID selected by the frame's counter (byte 0 is not covered)."""
    table, value = _TABLE, 0xFF
    for b in data[1:]:
        value = table[value ^ b]
    return table[value ^ data_ids[data[1] & COUNTER_MASK]] ^ 0xFF


def crc_array(frames: np.ndarray, data_ids: Sequence[int]) -> np.ndarray:
    """:func:`crc` of every row of an (n, length) uint8 array of frames at once."""
    table = np.array(_TABLE, dtype=np.uint8)
    value = np.full(len(frames), 0xFF, dtype=np.uint8)
    for k in range(1, frames.shape[1]):
        value = table[value ^ frames[:, k]]
    ids = np.array(data_ids, dtype=np.uint8)[frames[:, 1] & COUNTER_MASK]
    return table[value ^ ids] ^ 0xFF


def protect(frame: bytearray, counter: int, data_ids: Sequence[int]) -> None:
    """Write the alive counter and then the CRC into an encoded frame, in place."""
    frame[1] = (frame[1] & 0xF0) | (counter & COUNTER_MASK)
    frame[0] = crc(frame, data_ids)


def crc_ok(data: bytes | bytearray, data_ids: Sequence[int]) -> bool:
    return len(data) >= 2 and data[0] == crc(data, data_ids)


class CounterStatus(IntEnum):
    INITIAL = 0  # first frame, or first after a timeout: accepted, sequence starts here
    OK = 1
    OK_SOME_LOST = 2  # accepted; 1..max_delta-1 frames were lost before it
    REPEATED = 3  # same counter as the last accepted frame: rejected
    WRONG_SEQUENCE = 4  # jump beyond max_delta (or backwards): rejected


class CounterMonitor:
    """Alive-counter check of one received message."""

    def __init__(self, max_delta: int = 3, sync_frames: int = 2, timeout: float = 0.1,
                 first_gap: float = 0.1, bits: int = 4) -> None:
        self.mask = (1 << bits) - 1  # a car's counters are 2 to 4 bits wide (ours: 4)
        self.max_delta = min(max_delta, self.mask)
        self.sync_frames = sync_frames
        self.timeout = timeout
        self.first_gap = first_gap
        self.last: int | None = None  # counter of the last accepted frame
        self.last_time = 0.0
        self.candidate: int | None = None  # a rejected sequence that may be the sender's new one
        self.candidate_run = 0
        self.lost = 0  # frames missing inside accepted gaps
        self.interval = 0.0  # smoothed time between accepted frames (the sender's real rate)

    def check(self, counter: int, t: float) -> CounterStatus:
        mask = self.mask
        counter &= mask
        # After a silence of more than ten of the sender's periods the counter may have
        # wrapped (16 frames): the next frame starts a new sequence.
        # Before the period is known (one frame seen), any gap up to the timeout counts.
        limit = max(self.timeout, 10.0 * self.interval) if self.interval else self.first_gap
        if self.last is None or t - self.last_time > limit:
            return self._accept(counter, t, CounterStatus.INITIAL)
        delta = (counter - self.last) & mask
        if delta == 0:
            return CounterStatus.REPEATED
        if delta <= self.max_delta:
            self.lost += delta - 1
            return self._accept(counter, t, CounterStatus.OK if delta == 1
                                else CounterStatus.OK_SOME_LOST)
        # Out of sequence: reject, but follow it as a candidate new sequence (a restarted
        # sender); only after sync_frames frames continuing it does the receiver switch over.
        if self.candidate is not None and (counter - self.candidate) & mask == 1:
            self.candidate_run += 1
        else:
            self.candidate_run = 1
        self.candidate = counter
        if self.candidate_run > self.sync_frames:
            return self._accept(counter, t, CounterStatus.INITIAL)
        return CounterStatus.WRONG_SEQUENCE

    def check_many(self, counters: np.ndarray, stamps: np.ndarray) -> np.ndarray:
        """:meth:`check` of a run of frames in order, by whole arrays where the run is plain
        (every frame one to max_delta counts on within the timeout, no candidate sequence
        pending): the same statuses, lost count and state as frame by frame, which the other
        runs (a repeat, a jump, a silence) still go through."""
        n = len(counters)
        c = np.asarray(counters, dtype=np.int64) & self.mask
        t = np.asarray(stamps, dtype=np.float64)
        if n == 0:
            return np.zeros(0, dtype=np.uint8)
        first = self.last is None
        prev_c = np.concatenate([[0 if first else self.last], c[:-1]])
        prev_t = np.concatenate([[self.last_time], t[:-1]])
        delta = (c - prev_c) & self.mask
        gap = t - prev_t
        body = slice(1, None) if first else slice(None)
        plain = (self.candidate is None and bool(np.all((delta[body] >= 1)
                 & (delta[body] <= self.max_delta) & (gap[body] <= self.timeout))))
        if not plain:
            return np.array([self.check(int(x), float(s)) for x, s in zip(c, t)], dtype=np.uint8)
        status = np.where(delta == 1, CounterStatus.OK, CounterStatus.OK_SOME_LOST).astype(np.uint8)
        if first:
            status[0] = CounterStatus.INITIAL
        self.lost += int(np.sum(delta[body] - 1))
        # the sender's period (_accept), over the frames that update it, in order
        update = (status != CounterStatus.OK_SOME_LOST) & (gap >= 0) & (gap < 1)
        if first:
            update[0] = False
        interval = self.interval
        for g in gap[update].tolist():
            rate = 1.0 if not interval else 0.2 if g > interval else 0.02
            interval += rate * (g - interval)
        self.interval = interval
        self.last, self.last_time = int(c[-1]), float(t[-1])
        self.candidate, self.candidate_run = None, 0
        return status

    def _accept(self, counter: int, t: float, status: CounterStatus) -> CounterStatus:
        gap = t - self.last_time
        if self.last is not None and status is not CounterStatus.OK_SOME_LOST and 0 <= gap < 1:
            # The sender's period, from consecutive frames: quick to rise, slow to fall, so
            # that a burst of queued frames does not shrink the timeout below the real rate.
            rate = 1.0 if not self.interval else 0.2 if gap > self.interval else 0.02
            self.interval += rate * (gap - self.interval)
        self.last, self.last_time = counter, t
        self.candidate, self.candidate_run = None, 0
        return status
