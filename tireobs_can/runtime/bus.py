"""The link to a CAN bus: opened with receive filters and a large buffer, and reopened after a
fault with doubling waits (one policy, for the estimator daemon and the plant node).

    link = BusLink(open_bus("socketcan", "vcan0", ids), opener, ReopenPolicy(give_up=60))
    try: link.bus.recv(...) ...
    except (can.CanError, OSError) as err: link.failed(err, now)   # a reopen is due
    link.try_reopen(now)   # every loop turn: reopens when due, BusError after give_up s

A receiver's failed bus is closed at once (``close_on_failure``): while ``link.up`` is False it
neither sends nor receives. A sender keeps its bus (a full transmit queue passes) and swaps in
the new one when it opens. Waits start at ``first`` and double up to ``longest``; they keep
doubling after a reopen until the bus works again (:meth:`BusLink.delivered`), since a link
that is still down makes the new socket fail at once and must not be reopened every 50 ms.
"""

from __future__ import annotations

import contextlib
import logging
import math
import socket
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import can

from tireobs_can.errors import BusError
from tireobs_can.runtime.ratelimit import RateLimitedLog

log = logging.getLogger("tireobs_can.bus")
RECEIVE_BUFFER = 1 << 20  # bytes: a few thousand frames, so a stalled tick loses none


def open_bus(interface: str, channel: str, receive_ids: Iterable[int] | None = None
             ) -> can.BusABC:
    """A python-can bus; with ``receive_ids`` it receives only those standard IDs (filtered in
    the kernel for socketcan, so other traffic never wakes the process); with none of them, a
    bus to send on (python-can takes an empty filter list for no filter: the one extended ID
    0x1FFFFFFF is the filter then)."""
    ids = None if receive_ids is None else list(receive_ids)
    filters = None if ids is None else [
        {"can_id": i, "can_mask": 0x7FF, "extended": False} for i in ids] or [
        {"can_id": 0x1FFFFFFF, "can_mask": 0x1FFFFFFF, "extended": True}]
    try:
        bus = can.Bus(interface=interface, channel=channel, can_filters=filters)
    except (can.CanError, OSError, ValueError, ImportError) as err:
        raise BusError(f"cannot open {interface} channel {channel!r}: {err}") from err
    _grow_receive_buffer(bus)
    return bus


def _grow_receive_buffer(bus: can.BusABC) -> None:
    """The kernel's default socket buffer holds about 200 frames; a sender catching up after a
    stall can burst more than that at once."""
    sock = getattr(bus, "socket", None)
    if sock is None:
        return
    for opt in (getattr(socket, "SO_RCVBUFFORCE", None), socket.SO_RCVBUF):  # force: as root
        if opt is None:
            continue
        try:
            sock.setsockopt(socket.SOL_SOCKET, opt, RECEIVE_BUFFER)
            return
        except OSError:
            continue


@dataclass(frozen=True)
class ReopenPolicy:
    first: float = 0.05  # s: first wait before a reopen
    longest: float = 2.0  # s: longest wait between attempts
    give_up: float = math.inf  # s without a usable bus before BusError
    # True: a failed bus is closed at once and not used until reopened (a receiver, whose
    # socket would fail again at every read). False: it is kept, and replaced when a new one
    # opens (a sender, for which a full transmit queue is a passing failure).
    close_on_failure: bool = True


class BusLink:
    """A bus that is reported and reopened when it fails (never raises before ``give_up``);
    ``opener=None`` never reopens (the caller keeps the bus it has)."""

    def __init__(self, bus: can.BusABC, opener: Callable[[], can.BusABC] | None = None,
                 policy: ReopenPolicy | None = None, name: str = "bus",
                 warn: RateLimitedLog | None = None) -> None:
        self.bus = bus
        self.opener = opener
        self.policy = policy or ReopenPolicy()
        self.name = name
        self.warn = warn or RateLimitedLog(log)
        self.failing_since: float | None = None  # first failure since the bus last worked
        self.next_reopen: float | None = None  # a reopen is due then
        self.closed = False  # the failed bus was closed (close_on_failure)
        self.backoff = self.policy.first
        self.errors = 0
        self.reopens = 0

    @property
    def up(self) -> bool:
        """Whether the bus may be used now (False while a closed bus waits for its reopen)."""
        return not self.closed

    def delivered(self) -> None:
        """The bus works (a frame came or went): the next fault starts with the first wait."""
        self.backoff = self.policy.first
        if not self.closed:  # the kept bus recovered: no reopen needed
            self.failing_since = self.next_reopen = None

    def failed(self, err: Exception, now: float) -> None:
        """A receive or send failed (link down, interface gone, queue full, driver error)."""
        self.errors += 1
        self.warn.warning("bus", f"bus error on {self.name}: {err}", now)
        if self.opener is None or self.next_reopen is not None:
            return
        self.failing_since = now
        self.next_reopen = now + self.backoff
        if self.policy.close_on_failure:
            with contextlib.suppress(Exception):  # a broken bus may fail to close: dropped
                self.bus.shutdown()
            self.closed = True

    def try_reopen(self, now: float) -> bool:
        """Reopen if a reopen is due; True when the bus was replaced."""
        if self.next_reopen is None or now < self.next_reopen or self.opener is None:
            return False
        since = self.failing_since if self.failing_since is not None else now
        try:
            bus = self.opener()
        except Exception as err:
            if now - since > self.policy.give_up:
                raise BusError(f"{self.name}: no bus for {now - since:.0f} s ({err}); "
                               "giving up") from err
            self.backoff = min(self.backoff * 2.0, self.policy.longest)
            self.next_reopen = now + self.backoff
            self.warn.warning("reopen", f"reopening {self.name} failed: {err}; next try in "
                              f"{self.backoff:.2f} s", now)
            return False
        if not self.closed:
            with contextlib.suppress(Exception):
                self.bus.shutdown()
        log.warning("bus %s reopened after %.2f s", self.name, now - since)
        self.bus = bus
        self.reopens += 1
        self.closed = False
        self.failing_since = self.next_reopen = None
        self.backoff = min(self.backoff * 2.0, self.policy.longest)
        return True

    def shutdown(self) -> None:
        """Close the bus in use (it may have been reopened)."""
        with contextlib.suppress(Exception):
            self.bus.shutdown()
