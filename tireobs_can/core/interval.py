"""The wheel-speed interval, learned in whole nominal steps (pure): which gain design a wheel
uses (docs/observer.md, D14). The float reference and the compiled kernel's
``fxp_learn_interval`` learn the same integers."""

from __future__ import annotations

from tireobs_can.core.params import DESIGNS, LEARN_CAP


class IntervalLearner:
    """The last intervals between samples and the design they select."""

    iv1: int  # the last two intervals, steps (0: none yet)
    iv2: int
    ema8: int  # their running mean, steps x 256
    design: int  # the design in use: index of the learned interval, steps - 1
    too_slow: bool  # the last interval was longer than any design

    def _forget_interval(self) -> None:
        self.iv1 = self.iv2 = self.ema8 = self.design = 0
        self.too_slow = False

    def _learn_interval(self, steps: int) -> None:
        """The largest of the median of the last three intervals (one dropped or late frame
        does not keep a slow design), their running mean (a slower bus counts within a few
        frames) and the interval just ended (its own sample is corrected with the design for
        its length: fast gains across a long step ring; D14)."""
        steps = min(max(steps, 1), LEARN_CAP)
        a, b = (self.iv1, self.iv2) if self.iv1 else (steps, steps)
        median = max(min(a, b), min(max(a, b), steps))
        self.ema8 = steps << 8 if not self.iv1 else self.ema8 + (((steps << 8) - self.ema8) >> 2)
        self.iv1, self.iv2 = b, steps
        self.design = min(max(median, (self.ema8 + 128) >> 8, steps), DESIGNS) - 1
        # slower than any design: the estimate is not known to be right until a faster sample
        self.too_slow = steps > DESIGNS
