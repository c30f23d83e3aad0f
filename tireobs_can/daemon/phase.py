"""Phase lock of the tick grid onto the wheel-speed frames' arrivals (pure: waits in, shifts out).

A wheel speed that arrives just after a tick waits a whole period for the next one, so the grid is
moved, a little each frame, until the frames arrive a margin before a tick. The margin is
``margin`` plus the 99th percentile of the arrivals' lateness against their recent mean (the
sender's jitter; estimated online once the lock is in, one step up for a later frame, 1/99 of a
step down for any other), so that all but about one frame in a hundred of a jittery sender make
their tick; a frame that missed its tick (its wait wraps round) counts as late. Errors are wrapped
into half a period: the grid moves the short way.
"""

from __future__ import annotations

GAIN = 0.1  # fraction of the phase error corrected per WheelSpeeds frame
STEP = 50e-6  # s: largest grid shift per tick (a tick's dt stays within 5 % of the period)
QUANTILE = 0.99  # the margin covers this fraction of the arrivals' lateness
QUANTILE_STEP = 5e-6  # s: step of its online estimate (up on a late frame, down else)
MEAN_GAIN = 0.05  # smoothing of the arrivals' mean phase, the reference of lateness
LOCK_FRAMES = 100  # frames to pull in the lock before the jitter is estimated


class PhaseLock:
    """``shift = lock.update(wait)``: how far to move the tick grid (s, later is positive)
    after a frame waited ``wait`` s for its tick to start."""

    def __init__(self, period: float, margin: float) -> None:
        self.period = period
        self.margin = margin  # s, least time from a frame's arrival to its tick
        self.target = margin  # s, the wait aimed at: margin plus the jitter
        self.jitter = 0.0  # s, 99th percentile of the arrivals' lateness
        self.mean = margin  # s, the arrivals' recent mean wait for their tick
        self.frames = 0

    def update(self, wait: float) -> float:
        period = self.period
        if not 0.0 <= wait < period:
            return 0.0  # a late tick or a backlog: no phase information
        err = wait - self.target
        err -= period * round(err / period)
        dev = wait - self.mean  # this frame against the recent ones (wrapped alike)
        dev -= period * round(dev / period)
        self.mean += MEAN_GAIN * dev
        self.frames += 1
        if self.frames > LOCK_FRAMES:
            if -dev > self.jitter:  # later than the 99th percentile so far
                self.jitter += QUANTILE_STEP * QUANTILE
            else:
                self.jitter = max(self.jitter - QUANTILE_STEP * (1.0 - QUANTILE), 0.0)
            self.target = min(self.margin + self.jitter, 0.8 * period)
        # a frame that waited longer than the target: the grid moves earlier (a negative shift)
        return -min(max(GAIN * err, -STEP), STEP)
