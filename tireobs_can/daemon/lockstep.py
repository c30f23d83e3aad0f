"""The bus clock of lockstep runs (``tireobs-can run --clock bus``): a test mode, never production.

The daemon's ticks follow the plant's ``BenchSync`` frames instead of the monotonic clock
(:mod:`tireobs_can.protocol.lockstep`): frames received before a sync belong to that sync's
time; the ticks on the grid up to it run with nothing new, the last one gets the frames, and
the estimator answers ``BenchSyncAck`` after that tick's own frames. Every count, every check
and every estimate of a run is then the same however fast the machine is, which is what a test
in an emulated VM needs. Same interface as :class:`~tireobs_can.runtime.timing.Pacer`, but
:meth:`BusClock.wait` returns None when no sync came within ``poll`` s (the loop checks its stop
event) and never misses a deadline.
"""

from __future__ import annotations

from collections.abc import Callable

import can

from tireobs_can.errors import FrameError
from tireobs_can.protocol.lockstep import WRAP_US, LockstepCodec
from tireobs_can.runtime.timing import Histogram

PENDING_CAP = 4096  # frames held for one sync; past that they are applied at once (no sync?)
MAX_GAP = 10_000  # ticks: a plant time further ahead, or behind, starts the grid again


class BusClock:
    """Ticks on the grid ``origin + k * period`` up to each sync's time, a tick per ``wait``."""

    def __init__(self, period: float, codec: LockstepCodec,
                 recv: Callable[[float], can.Message | None],
                 deliver: Callable[[can.Message, float], None], poll: float = 0.1) -> None:
        self.period = period
        self.period_us = max(1, round(period * 1e6))
        self.codec = codec
        self.recv, self.deliver, self.poll = recv, deliver, poll
        self.ticks = 0
        self.missed = 0  # never: a lockstep tick has no deadline
        self.lateness = Histogram()  # empty: nothing is late
        self.syncs = 0  # syncs answered
        self.bad_syncs = 0  # sync frames that failed their checks (ignored)
        self.restarts = 0  # plant times that jumped: the grid started again
        self.pending: list[can.Message] = []
        self._due: int | None = None  # unwrapped us of the sync being ticked to
        self._last: int | None = None  # unwrapped us of the last tick
        self._wraps = 0
        self._raw_last = 0
        self.answer: int | None = None  # the sync time to acknowledge after this tick

    def wait(self) -> tuple[float, float] | None:
        """The next tick's (time, dt), or None when no sync came within ``poll`` s (or
        one came again for the last tick: ``answer`` is set then, with no tick to run)."""
        self.answer = None
        if self._due is None and not self._receive():
            return None
        due = self._due
        assert due is not None
        if due == self._last:  # a sync again (its ack was lost, or it was sent twice): answer
            self.answer, self._due = due % WRAP_US, None
            return None
        if self._last is None or not due - MAX_GAP * self.period_us < self._last < due:
            if self._last is not None:
                self.restarts += 1
            self._last = due - self.period_us  # a new grid: its first tick at this sync
        self._last += self.period_us
        self.ticks += 1
        now = self._last / 1e6
        if self._last >= due:  # the sync's own tick: its frames arrive now
            for msg in self.pending:
                self.deliver(msg, now)
            self.pending.clear()
            self.answer = due % WRAP_US
            self._due = None
            self.syncs += 1
        return now, self.period

    def _receive(self) -> bool:
        """Read frames until a valid sync (True) or ``poll`` s without one (False)."""
        msg = self.recv(self.poll)
        while msg is not None:
            if msg.arbitration_id == self.codec.sync.frame_id and not msg.is_extended_id:
                try:
                    raw = self.codec.sync_time(msg.data)
                except FrameError:
                    self.bad_syncs += 1
                else:
                    self._due = self._unwrap(raw)
                    return True
            else:
                self.pending.append(msg)
                if len(self.pending) >= PENDING_CAP:  # a sender without syncs: do not hoard
                    now = (self._last or 0) / 1e6
                    for held in self.pending:
                        self.deliver(held, now)
                    self.pending.clear()
            msg = self.recv(0.0)
        return False

    def _unwrap(self, raw: int) -> int:
        if raw < self._raw_last - WRAP_US // 2:
            self._wraps += 1
        elif raw > self._raw_last + WRAP_US // 2 and self._wraps:
            self._wraps -= 1
        self._raw_last = raw
        return raw + self._wraps * WRAP_US

    def shift(self, dt: float) -> None:
        """No phase to lock: the plant's syncs place every tick."""
