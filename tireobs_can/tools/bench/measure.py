"""How the bench measures: median per-call times, thread CPU, live-loop figures, real time."""

from __future__ import annotations

import contextlib
import ctypes
import math
import statistics
import time
from collections.abc import Callable, Iterator
from pathlib import Path

from tireobs_can.daemon.realtime import request_realtime
from tireobs_can.runtime.timing import Histogram

PERCENTILES = (50, 99, 99.9)  # of the tick lateness and the latency in every live figure


def per_call(fn: Callable[[], object], n: int, repeat: int = 5) -> float:
    """Median over ``repeat`` runs of the mean time of one call, in seconds."""
    runs = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        runs.append((time.perf_counter() - t0) / n)
    return statistics.median(runs)


def thread_cpu(tid: int) -> float:
    """CPU seconds of one thread of this process (Linux), NaN elsewhere."""
    try:
        return int(Path(f"/proc/self/task/{tid}/schedstat").read_text().split()[0]) / 1e9
    except (OSError, ValueError, IndexError):
        return math.nan


def figures(lateness: Histogram, latency: Histogram, ticks: int, wall: float, cpu: float,
             period: float, missed: int | None = None) -> dict[str, float]:
    """``missed``: deadlines skipped (absolute pacing); None: the ticks short of wall/period
    (a sleep-paced loop has no deadlines, it falls behind)."""
    if missed is None:
        missed = max(0, round(wall / period) - ticks)
    return {
        "ticks": ticks, "seconds": wall, "rate_hz": ticks / wall,
        "miss_pct": 100.0 * missed / max(ticks + missed, 1),
        **lateness.figures_us("jitter_", "_us", PERCENTILES),
        **latency.figures_us("latency_", "_us", PERCENTILES),
        "cpu_pct": 100.0 * cpu / wall,
    }


@contextlib.contextmanager
def rt_context(realtime: bool) -> Iterator[str]:
    """SCHED_FIFO 50 and locked memory for the calling thread while inside (what the daemon
    asks for), then memory unlocked again, so that the next run starts as it would alone;
    yields what was granted."""
    try:
        yield request_realtime(50 if realtime else 0, realtime)
    finally:
        if realtime:
            with contextlib.suppress(OSError, AttributeError):
                ctypes.CDLL(None).munlockall()
