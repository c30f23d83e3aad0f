"""The estimator's inputs from the bus: frame checks, rejection counts, freshest values (pure).

Data path: frame -> checks (kind, length, CRC, range, alive counter) -> latest signals. A frame
that fails any check is counted under one :class:`Reject` reason and nothing of it is used (no
partial update). Time is an argument (the service's monotonic clock), never read here.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

from tireobs_can.errors import FrameError, Reject
from tireobs_can.protocol.e2e import CounterMonitor, CounterStatus
from tireobs_can.protocol.network import INPUT_MESSAGES, Network, wheel_signals

__all__ = ["MIN_STALE_BUDGET", "Inputs", "Reject", "format_rejections"]


MIN_STALE_BUDGET = 0.05  # s: never flag an input stale sooner (production inputs come at 10-20 ms)
STALE_INTERVALS = 3.0  # measured intervals without a frame before an input is stale
MAX_INTERVAL = 0.2  # s: a longer gap is an outage, not the message's rate
INTERVAL_GAIN = 0.125  # running-mean gain of a message's measured interval


class RateMeter:
    """A message's interval as measured on the bus: the median of the last three intervals
    (one lost or early frame does not count) in a running mean (jitter), so that a car sending
    every 20 ms a message its DBC gives 10 ms for is not flagged stale between frames."""

    def __init__(self) -> None:
        self.last = -math.inf
        self.recent = [0.0, 0.0, 0.0]
        self.interval = 0.0  # s; 0 until three intervals were measured

    def arrived(self, t: float) -> None:
        gap, self.last = t - self.last, t
        if not 0.0 < gap <= MAX_INTERVAL:
            return
        r = self.recent
        r[0], r[1], r[2] = r[1], r[2], gap
        if r[0] == 0.0:
            return
        med = max(min(r[0], r[1]), min(max(r[0], r[1]), r[2]))
        self.interval = med if self.interval == 0.0 else (
            self.interval + INTERVAL_GAIN * (med - self.interval))


class Inputs:
    """Freshest accepted inputs: wheel speeds (rad/s), brake pressures (bar), drive torques (N m).

    A NaN value is a signal its sender marked not available.
    """

    def __init__(self, network: Network, stale_cycles: float = 10.0,
                 min_budget: float = MIN_STALE_BUDGET) -> None:
        self.network = network
        self.codecs = {network[n].frame_id: network[n] for n in INPUT_MESSAGES}
        self.wheel_speed = [math.nan] * 4
        self.brake_pressure = [math.nan] * 4
        self.drive_torque = [math.nan] * 4
        self.new_wheel_speed = False  # a WheelSpeeds frame arrived since take_wheel_speed()
        self.wheel_speed_time = -math.inf  # arrival of the freshest accepted WheelSpeeds
        self.wheel_speed_stamp: float | None = None  # and its driver timestamp (wall clock)
        self.received_at = {n: -math.inf for n in INPUT_MESSAGES}
        # The DBC's budget; receive() raises it to STALE_INTERVALS measured intervals when the
        # message comes slower than the DBC says.
        self.dbc_budget = {n: max(stale_cycles * network[n].cycle_time, min_budget)
                           for n in INPUT_MESSAGES}
        self.budget = dict(self.dbc_budget)
        self.rates = {n: RateMeter() for n in INPUT_MESSAGES}
        # A gap of more than a few cycles makes counter arithmetic meaningless: start over.
        self.monitors = {c.frame_id: CounterMonitor(timeout=4 * max(c.cycle_time, 1e-3))
                         for c in self.codecs.values()}
        self.rejected = [0] * len(Reject)
        self.accepted = dict.fromkeys(INPUT_MESSAGES, 0)
        self.superseded = 0  # wheel-speed frames replaced by a newer one before a tick used them
        self.last_error = ""
        self._names = {n: wheel_signals(n) for n in INPUT_MESSAGES}
        self._targets = dict(zip(INPUT_MESSAGES,
                                 (self.wheel_speed, self.brake_pressure, self.drive_torque)))

    @property
    def rejected_total(self) -> int:
        return sum(self.rejected)

    @property
    def lost(self) -> int:
        """Input frames missing inside accepted counter gaps."""
        return sum(m.lost for m in self.monitors.values())

    def receive(self, frame_id: int, data: bytes | bytearray, t: float, *, is_remote: bool = False,
                is_error: bool = False, is_fd: bool = False, stamp: float | None = None
                ) -> Reject | None:
        """Check one received frame and take its values; the reason when it is rejected.

        ``t`` is the receiver's monotonic time (staleness); ``stamp`` the frame's arrival time
        as the bus driver stamped it, if any: the counter check times gaps with it, so that a
        receiver that read a backlog late still sees the gaps as they were on the bus.
        """
        codec = self.codecs.get(frame_id)
        if codec is None or is_remote or is_error or is_fd:
            self.last_error = f"frame 0x{frame_id:03X}: unknown, remote, error or FD frame"
            return self.reject(Reject.OTHER)
        try:
            values = codec.decode(data)
        except FrameError as err:
            self.last_error = str(err)
            return self.reject(err.reason)
        status = self.monitors[frame_id].check(codec.counter_of(data),
                                               t if stamp is None else stamp)
        if status in (CounterStatus.REPEATED, CounterStatus.WRONG_SEQUENCE):
            self.last_error = f"counter: {codec.name}: {status.name.lower()}"
            return self.reject(Reject.COUNTER)
        target = self._targets[codec.name]
        for i, key in enumerate(self._names[codec.name]):
            target[i] = values[key]
        self.received_at[codec.name] = t
        self.accepted[codec.name] += 1
        meter = self.rates[codec.name]
        meter.arrived(t if stamp is None else stamp)
        self.budget[codec.name] = max(self.dbc_budget[codec.name],
                                      STALE_INTERVALS * meter.interval)
        if codec.name == "WheelSpeeds":
            if self.new_wheel_speed:
                self.superseded += 1
            self.new_wheel_speed = True
            self.wheel_speed_time = t
            self.wheel_speed_stamp = stamp
        return None

    def reject(self, reason: Reject) -> Reject:
        self.rejected[reason] += 1
        return reason

    def take_wheel_speed(self) -> list[float] | None:
        """The wheel speeds if a new frame arrived since the last call, else None (predict)."""
        if not self.new_wheel_speed:
            return None
        self.new_wheel_speed = False
        return self.wheel_speed

    def fresh(self, name: str, t: float) -> bool:
        return t - self.received_at[name] <= self.budget[name]

    def started(self) -> bool:
        """Every input message has been received at least once."""
        return all(n > 0 for n in self.accepted.values())


def format_rejections(counts: Sequence[int] | Mapping[str, int]) -> str:
    """``crc 3, counter 1`` (reasons with a count, in :class:`Reject` order), or ``none``:
    from :attr:`Inputs.rejected` or a mapping of reason names to counts."""
    named = counts if isinstance(counts, Mapping) else {r.name: counts[r] for r in Reject}
    return ", ".join(f"{r.name.lower()} {named[r.name]}" for r in Reject
                     if named.get(r.name)) or "none"
