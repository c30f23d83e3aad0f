"""The consistency monitor of the float observer (docs/observer.md, D15; pure).

Over a window of samples the wheel equation J (y_b - y_a) = int(T - fw w) - r int(F) gives the
mean force from measurements alone; the estimate's mean must agree with it. The observer adds
the window's terms at every step (``_window_sums``) and judges at every sample.
"""

from __future__ import annotations

from tireobs_can.core.params import WINDOW_CAP, Gains, ObserverParams


class ConsistencyMonitor:
    """The open window's sums and the one that closed last; ``converged`` once one passed."""

    p: ObserverParams
    g: Gains
    converged: bool
    failed: bool
    unconverged_for: float
    sq: float
    w: float
    f: float
    # the consistency window (D15): first sample, length, sums of F, F^2, T/r, (T/r)^2
    y_win: float | None
    win_t: float
    sf: float
    sf2: float
    sd: float
    sd2: float
    prev: tuple[float, float, float, float, float, float] | None

    def _window_sums(self, h: float, T: float) -> None:
        """The wheel equation's terms over the consistency window (D15):
        int F^ dt, int F^2 dt, int (T - fw w)/r dt, int ((T - fw w)/r)^2 dt; and the third
        since the last sample (D20)."""
        g = self.g
        tr = (T - g.fw * self.w) * g.inv_r
        self.sq += h * tr
        if self.y_win is None:
            return
        self.win_t += h
        self.sf += h * self.f
        self.sf2 += h * self.f * self.f
        self.sd += h * tr
        self.sd2 += h * tr * tr

    def _open_window(self, y: float | None, keep: bool = False) -> None:
        """A new window from sample ``y`` (None: none yet); ``keep`` keeps the one that just
        closed, so that every sample until the next closes is judged over both."""
        if keep:
            self.prev = (self.y_win or 0.0, self.win_t, self.sf, self.sf2, self.sd, self.sd2)
        else:
            self.prev = None
        self.y_win = y  # the sample the consistency window starts at (None: none yet)
        self.win_t = self.sf = self.sf2 = self.sd = self.sd2 = 0.0

    def _check_window(self, y: float) -> None:
        """Consistency monitor (docs/observer.md, D15), at every sample: over a window of at
        least consistency_window the wheel equation J (y_b - y_a) = int(T - fw w) - r int(F)
        gives the mean force from measurements alone; the estimate's mean must agree with it
        within f_tol, and the estimate must not swing more than the torque explains (the
        oscillation of a loop too fast for the interval). A failed window latches UNCONVERGED.
        Windows tumble; a sample before the current one is long enough is judged over it and
        the one before it, so a fault is seen at the first sample after it."""
        p = self.p
        # (half a nominal step of slack: a sum of steps is not exact, and the fixed-point twin
        # counts whole steps)
        if self.y_win is None or self.win_t > (WINDOW_CAP + 0.5) * p.max_step:
            self._open_window(y)  # none yet, or one too long to judge (samples this slow
            return  # never converge: _learn_interval)
        if self.win_t >= self.g.window:
            self._judge(y - self.y_win, self.win_t, self.sf, self.sf2, self.sd, self.sd2, True)
            self._open_window(y, keep=True)
        elif self.prev is not None:
            y0, t, sf, sf2, sd, sd2 = self.prev
            self._judge(y - y0, t + self.win_t, sf + self.sf, sf2 + self.sf2, sd + self.sd,
                        sd2 + self.sd2, False)

    def _judge(self, dy: float, t: float, sf: float, sf2: float, sd: float, sd2: float,
               alone: bool) -> None:
        """A window passed sets ``converged``; one failed latches ``failed`` until a window
        judged alone (not over the failed one) passes, or the interval's check (D20)."""
        g = self.g
        allowed = g.f_tol * t
        mean_err = sf - (sd - g.j_over_r * dy)
        swing_f = sf2 * t - sf * sf  # t^2 var(F^)
        swing_d = sd2 * t - sd * sd  # t^2 var((T - fw w) / r)
        # (with the inertia as uncertain as configured: J dy/r is in the wheel equation's mean;
        # the swing's deviation at most f_tol beyond the torque's, so a sine's peaks, 1.4 f_tol,
        # stay under the false-valid bound of 2 f_tol: D35)
        if (abs(mean_err) + g.j_unc * abs(dy) <= allowed
                and swing_f <= allowed * allowed + swing_d):
            self.converged = True
            self.failed = self.failed and not alone
        else:
            self.failed = True
