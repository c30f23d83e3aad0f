"""Warnings rate-limited per key, so that a fault repeated a thousand times a second stays
readable in the journal (the suppressed ones are counted and reported with the next)."""

from __future__ import annotations

import logging
import math


class RateLimitedLog:
    """At most one warning per ``interval`` seconds per key; time is an argument."""

    def __init__(self, logger: logging.Logger, interval: float = 5.0) -> None:
        self.log = logger
        self.interval = interval
        self.last: dict[str, float] = {}
        self.suppressed: dict[str, int] = {}

    def warning(self, key: str, msg: str, now: float) -> None:
        if now - self.last.get(key, -math.inf) >= self.interval:
            n = self.suppressed.pop(key, 0)
            self.log.warning("%s%s", msg, f" (+{n} more since last report)" if n else "")
            self.last[key] = now
        else:
            self.suppressed[key] = self.suppressed.get(key, 0) + 1
