"""The link to a CAN bus: opened with receive filters and a large buffer, and reopened after a
fault with doubling waits (one policy, for the estimator daemon and the plant node).

    link = BusLink(open_bus("socketcan", "vcan0", ids), opener, ReopenPolicy(give_up=60))
    try: link.bus.send(msg) ...
    except (can.CanError, OSError) as err: link.failed(err, now)   # closed; reopen is due
    link.try_reopen(now)   # every loop turn: reopens when due, BusError after give_up s

While the link is down (``link.up`` is False) the caller neither sends nor receives. Waits start
at ``first`` and double up to ``longest``; they keep doubling after a reopen until the bus works
again (:meth:`BusLink.delivered`), since a link that is still down makes the new socket fail at
once and must not be reopened every 50 ms.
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
    the kernel for socketcan, so other traffic never wakes the process)."""
    filters = None if receive_ids is None else [
        {"can_id": i, "can_mask": 0x7FF, "extended": False} for i in receive_ids]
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


class BusLink:
    """A bus that is reported, closed and reopened when it fails (never raises before
    ``give_up``); ``opener=None`` never reopens (the caller keeps the bus it has)."""

    def __init__(self, bus: can.BusABC, opener: Callable[[], can.BusABC] | None = None,
                 policy: ReopenPolicy | None = None, name: str = "bus",
                 warn: RateLimitedLog | None = None) -> None:
        self.bus = bus
        self.opener = opener
        self.policy = policy or ReopenPolicy()
        self.name = name
        self.warn = warn or RateLimitedLog(log)
        self.down_since: float | None = None
        self.next_reopen = 0.0
        self.backoff = self.policy.first
        self.errors = 0
        self.reopens = 0

    @property
    def up(self) -> bool:
        return self.down_since is None

    def delivered(self) -> None:
        """The bus works (a frame came or went): the next fault starts with the first wait."""
        self.backoff = self.policy.first

    def failed(self, err: Exception, now: float) -> None:
        """A receive or send failed (link down, interface gone, driver error)."""
        self.errors += 1
        self.warn.warning("bus", f"bus error on {self.name}: {err}", now)
        if self.opener is None or not self.up:
            return
        with contextlib.suppress(Exception):  # a broken bus may fail to close: dropped anyway
            self.bus.shutdown()
        self.down_since = now
        self.next_reopen = now + self.backoff

    def try_reopen(self, now: float) -> bool:
        """Reopen if the link is down and the wait is over; True when it was reopened."""
        if self.down_since is None or now < self.next_reopen or self.opener is None:
            return False
        try:
            self.bus = self.opener()
        except Exception as err:
            if now - self.down_since > self.policy.give_up:
                raise BusError(f"{self.name}: no bus for {now - self.down_since:.0f} s ({err}); "
                               "giving up") from err
            self.backoff = min(self.backoff * 2.0, self.policy.longest)
            self.next_reopen = now + self.backoff
            self.warn.warning("reopen", f"reopening {self.name} failed: {err}; next try in "
                              f"{self.backoff:.2f} s", now)
            return False
        log.warning("bus %s reopened after %.2f s down", self.name, now - self.down_since)
        self.reopens += 1
        self.down_since = None
        self.backoff = min(self.backoff * 2.0, self.policy.longest)
        return True

    def shutdown(self) -> None:
        """Close the bus in use (it may have been reopened)."""
        with contextlib.suppress(Exception):
            self.bus.shutdown()
