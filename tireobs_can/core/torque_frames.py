"""How far a wheel's torque may have moved since its frames came, and how far the force estimate
lags a torque still moving (D30, D31; pure, no I/O, no clock).

A wheel's torque is the sum of sources that come in frames of their own (a brake pressure, a
drive torque), and a wheel-speed sample comes between them: its torque is the last frame's,
up to a frame period old. A torque that has been moving moves on unseen, and the wheel
equation over the interval agrees with the stale torque as well as with the estimate that
lags it (docs/observer.md, D30). So each source keeps the rate at which its frames moved, as
a peak that decays over ``DECAY_TIME`` (a chirp's turn is not a stop), and a frame that comes
unchanged ends it (a plateau is seen). And the estimate itself follows a moving torque about
``LAG_TIME`` behind, however often the frames come (D31): each source also keeps its slope,
signed and low-passed over ``SLOPE_TIME`` (a noisy pressure's steps cancel, a ramp's add up).
At a sample the estimate may be off the torque's force by

    unseen = sum over sources of rate x (time since the source's frame) + |slope| LAG_TIME

(N m), which the observer adds to the torque's move since the last sample (D20's test).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

DECAY_TIME = 0.25  # s: a source's rate, held as a peak, decays over this
MIN_GAP = 1e-3  # s: two frames closer than a tick are a tick apart (the rate is per tick)
SLOPE_TIME = 0.005  # s: a source's signed slope is low-passed over this
LAG_TIME = 0.008  # s: the force estimate's lag behind a moving torque (measured, D31)


class TorqueFrames:
    """The unseen move of each wheel's torque, from its sources' frames (a list of per-wheel
    values a source, N m; NaN: no frame of that source this tick)."""

    def __init__(self, sources: int, wheels: int, decay_time: float = DECAY_TIME,
                 lag_time: float = LAG_TIME) -> None:
        self.decay_time, self.lag_time = decay_time, lag_time
        self.last = [[math.nan] * wheels for _ in range(sources)]  # each source's last frame
        self.age = [[0.0] * wheels for _ in range(sources)]  # s since it
        self.rate = [[0.0] * wheels for _ in range(sources)]  # N m/s, the decaying peak
        self.slope = [[0.0] * wheels for _ in range(sources)]  # N m/s, signed, low-passed
        self.unseen = [0.0] * wheels
        self._dt, self._decay = 0.0, 1.0  # the last tick's decay (the ticks are mostly alike)

    def step(self, dt: float, frames: Sequence[Sequence[float]]) -> list[float]:
        """One tick ``dt`` s after the last: each source's frames (N m, NaN: none); returns
        (and keeps in ``unseen``) each wheel's torque's possible move since its frames."""
        dt = dt if dt > 0.0 and math.isfinite(dt) else 0.0
        if dt != self._dt:
            self._dt, self._decay = dt, math.exp(-dt / self.decay_time)
        decay = self._decay
        lag = self.lag_time
        unseen = self.unseen
        for i in range(len(unseen)):
            unseen[i] = 0.0
        for last, age, rate, slope, values in zip(self.last, self.age, self.rate, self.slope,
                                                  frames, strict=True):
            for i, x in enumerate(values):
                a = age[i] + dt
                r = rate[i] * decay
                if math.isfinite(x):
                    if math.isfinite(last[i]):
                        gap = max(a, MIN_GAP)
                        moved = (x - last[i]) / gap
                        r = max(r, abs(moved)) if moved != 0.0 else 0.0  # (unchanged: a plateau)
                        slope[i] += min(1.0, gap / SLOPE_TIME) * (moved - slope[i])
                    last[i], a = x, 0.0
                age[i], rate[i] = a, r
                unseen[i] += r * a + abs(slope[i]) * lag
        return unseen
