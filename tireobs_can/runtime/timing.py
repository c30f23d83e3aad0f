"""Timing of a periodic loop: absolute-deadline pacing and fixed-size histograms (adapter).

Every clock read is ``time.monotonic()`` (immune to wall-clock jumps). Deadlines are absolute,
``t0 + k * period``, so a late tick never shifts the ones after it: a run keeps its rate over
hours. Ticks missed entirely are counted and skipped, not caught up in a burst.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable


class Histogram:
    """Counts of durations in fixed bins (no allocation per sample); percentiles from the bins."""

    def __init__(self, bin_width: float = 10e-6, span: float = 0.1) -> None:
        self.bin_width = bin_width
        self.bins = [0] * (int(span / bin_width) + 1)  # the last bin holds everything beyond
        self.count = 0
        self.max = 0.0
        self.total = 0.0

    def add(self, x: float) -> None:
        x = max(x, 0.0)
        i = int(x / self.bin_width)
        self.bins[i if i < len(self.bins) else -1] += 1
        self.count += 1
        self.total += x
        if x > self.max:
            self.max = x

    def percentile(self, q: float) -> float:
        """Upper edge of the bin holding the q-th percentile (NaN when empty)."""
        if not self.count:
            return math.nan
        rank = q / 100.0 * self.count
        seen = 0
        for i, n in enumerate(self.bins):
            seen += n
            if seen >= rank and n:
                return min((i + 1) * self.bin_width, self.max)
        return self.max

    @property
    def mean(self) -> float:
        return self.total / self.count if self.count else math.nan

    def figures_us(self, prefix: str = "", suffix: str = "",
                   points: tuple[float, ...] = (50, 99)) -> dict[str, float]:
        """``p50``, ``p99`` (any ``points``; p99.9 is ``p999``) and ``max`` in us, each name
        between ``prefix`` and ``suffix``: the figures of a report or a JSON file."""
        out = {f"{prefix}p{q:g}{suffix}".replace(".", ""): self.percentile(q) * 1e6
               for q in points}
        out[f"{prefix}max{suffix}"] = self.max * 1e6
        return out

    def summary(self, scale: float = 1e6) -> str:
        if not self.count:
            return "n/a"
        return (f"p50 {self.percentile(50) * scale:.0f} p99 {self.percentile(99) * scale:.0f} "
                f"p99.9 {self.percentile(99.9) * scale:.0f} max {self.max * scale:.0f}")


class Pacer:
    """Absolute deadlines ``start + k * period``; ``wait`` blocks until the next one.

    ``idle(timeout)`` is called while waiting (the service receives frames there); it must
    return no later than ``timeout`` seconds. The last ``spin`` seconds are busy-waited, since
    the kernel's sleep and ``select`` timeouts overshoot by tens of microseconds.

    A late tick skips the deadlines it missed, and its ``dt`` spans them: an estimator
    integrates the real time, a simulator skips the samples whose time has passed. Every
    period is a tick or a miss: after :meth:`close`, ``ticks + missed`` is exactly
    ``floor((end - start - shifted) / period)``, however starved the loop was.
    """

    def __init__(self, period: float, idle: Callable[[float], None] | None = None,
                 spin: float = 0.0, clock: Callable[[], float] = time.monotonic) -> None:
        self.period = period
        self.idle = idle or time.sleep
        self.spin = spin
        self.clock = clock
        self.start = clock()
        self.deadline = self.start + period
        self.shifted = 0.0  # s the grid was moved by (phase alignment), in all
        self.last_tick = self.deadline - period  # grid time of the previous tick
        self.ticks = 0
        self.missed = 0  # deadlines skipped because a tick ran past the next one
        self.lateness = Histogram()  # tick start minus its deadline

    def wait(self) -> tuple[float, float]:
        """Block until the next deadline; returns (now, dt): dt is the grid time from the
        previous tick to this one, a multiple of the period when deadlines were missed."""
        clock, deadline = self.clock, self.deadline
        while True:
            remaining = deadline - clock()
            if remaining <= self.spin:
                break
            self.idle(remaining - self.spin)
        while clock() < deadline:
            pass
        now = clock()
        late = now - deadline
        self.lateness.add(late)
        skipped = int(late / self.period)  # deadlines that passed while this one was late
        self.missed += skipped
        self.ticks += 1
        tick = deadline + skipped * self.period
        dt, self.last_tick = tick - self.last_tick, tick
        self.deadline = tick + self.period
        return now, dt

    def shift(self, dt: float) -> None:
        """Move the deadline grid by ``dt`` from the next tick on (phase alignment to the input
        frames); that tick's ``dt`` includes the shift, so the observers integrate real time."""
        self.deadline += dt
        self.shifted += dt

    def close(self, now: float) -> None:
        """The loop ends at ``now``: the deadlines that passed since the last tick without
        one are missed too (a starved last tick would otherwise leave them uncounted)."""
        if now >= self.deadline:
            passed = int((now - self.deadline) / self.period) + 1
            self.missed += passed
            self.deadline += passed * self.period
