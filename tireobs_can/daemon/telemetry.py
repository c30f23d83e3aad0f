"""The daemon's figures as snapshots: one :class:`TickStats` for the log, the JSON file at exit,
the tests and the demo (pure)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from tireobs_can.core.calibration import PARAMETERS, Calibration
from tireobs_can.protocol.inputs import format_rejections
from tireobs_can.runtime.timing import Histogram


@dataclass
class TickStats:
    """Figures of a run so far."""

    ticks: int
    missed: int
    elapsed: float  # s since the tick loop started: ticks + missed ~ elapsed / period
    lateness: Histogram
    latency: Histogram
    rejected: dict[str, int]  # by Reject name
    accepted: dict[str, int]  # by input message
    lost: int
    superseded: int
    sent: dict[str, int]  # by output message
    tx_errors: int
    bus_errors: int
    reopens: int
    cpu_load: float  # percent of one core over the whole run
    grid_shift: float = 0.0  # s the tick grid was moved (phase lock): periods = elapsed - it
    syncs: int | None = None  # lockstep (clock: bus): the plant's syncs answered
    calibration: Calibration | None = None  # learnt online (a bus with an accelerometer)

    def summary(self) -> str:
        """The statistics line of the log."""
        return (f"ticks {self.ticks}, deadline misses {self.missed}, tick lateness us "
                f"[{self.lateness.summary()}], frame-to-estimate latency us "
                f"[{self.latency.summary()}], inputs accepted {sum(self.accepted.values())}, "
                f"rejected: {format_rejections(self.rejected)}, lost {self.lost}, "
                f"sent {sum(self.sent.values())}, tx errors {self.tx_errors}, "
                f"bus errors {self.bus_errors} (reopened {self.reopens}), "
                f"CPU {self.cpu_load:.0f} %" + _calibration_said(self.calibration))

    def as_json(self) -> dict[str, Any]:
        """What ``tireobs-can run --stats`` writes."""
        return {"ticks": self.ticks, "deadline_misses": self.missed, "elapsed_s": self.elapsed,
                "rejected": self.rejected,
                "accepted": self.accepted, "lost": self.lost, "superseded": self.superseded,
                "sent": self.sent, "tx_errors": self.tx_errors, "bus_errors": self.bus_errors,
                "reopens": self.reopens, "cpu_load_percent": self.cpu_load,
                "grid_shift_s": self.grid_shift,
                **({"syncs": self.syncs} if self.syncs is not None else {}),
                "tick_lateness_us": self.lateness.figures_us(),
                "latency_us": self.latency.figures_us(),
                **({"calibration": _calibration_json(self.calibration)}
                   if self.calibration is not None else {})}


def _calibration_said(cal: Calibration | None) -> str:
    if cal is None:
        return ""
    said = [f"{name} {'x ' if name != 'rolling' else ''}{x:.3g}{' N' if name == 'rolling' else ''}"
            if ok else f"{name} not known" for name, x, ok in zip(PARAMETERS, cal.value, cal.known)]
    return f", calibration over {cal.seconds:.0f} s: {', '.join(said)}"


def _calibration_json(cal: Calibration) -> dict[str, Any]:
    return {"seconds": cal.seconds, **{name: {"value": x, "sigma": s, "known": ok}
                                       for name, x, s, ok in zip(PARAMETERS, cal.value,
                                                                 cal.sigma, cal.known)}}


def since(stamp: float | None, wall: float) -> float | None:
    """Seconds from a frame's driver timestamp (wall clock) to ``wall``; None without a stamp
    or when the difference is not plausible (the wall clock jumped)."""
    if stamp is None:
        return None
    age = wall - stamp
    return age if 0.0 <= age < 1.0 else None


def elapsed(loop: tuple[float, float], now: float) -> float:
    """Seconds the tick loop has run (or ran): 0 before it starts."""
    start, end = loop
    if math.isnan(start):
        return 0.0
    return (now if math.isnan(end) else end) - start
