"""What the estimators take and give: health bits, estimates, the wheel observer interface.

    estimate = estimator.step(dt, wheel_speed, torque)

``dt`` is the time since the previous call (s), ``wheel_speed`` the measured wheel speed (rad/s,
``None`` or NaN when the sample is missing), ``torque`` the wheel torque (N m, drive positive,
brake negative) that acts from this instant until the next call (zero-order hold).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntFlag


class Health(IntFlag):
    """Per-wheel health bits, as carried by the status frame."""

    VALID = 1  # force and slip may be used: none of NOT_VALID holds
    STALE = 2  # wheel speed missing for longer than the staleness budget
    LOCKED = 4  # wheel locked while the car moves: force not observable (held), not VALID
    STANDSTILL = 8  # car (nearly) stopped: force not observable, slip undefined; not VALID
    RESET = 16  # the observer diverged and was re-initialised (latched for a while)
    SATURATED = 32  # the force estimate reached its physical bound: not VALID
    UNCONVERGED = 64  # not known to be right: the consistency monitor has not passed, or failed
    DEAD_RECKONED = 128  # this wheel's speed is dead-reckoned (locked, or past the peak)


def health_names(h: int) -> str:
    """A health byte by its bits' names (``UNCONVERGED+DEAD_RECKONED``); ``none`` for 0."""
    return "+".join(b.name for b in Health if b.name and int(h) & b.value) or "none"


NOT_VALID = (Health.STALE | Health.LOCKED | Health.STANDSTILL | Health.RESET | Health.SATURATED
             | Health.UNCONVERGED)


@dataclass(frozen=True, slots=True)
class WheelEstimate:
    """One wheel's estimate after a step; all fields are finite by construction."""

    omega: float  # rad/s
    v: float  # vehicle speed seen from this wheel, m/s
    force: float  # longitudinal tire force, N (braking negative)
    slip: float  # (r*omega - v) / max(v, r*omega, v_low)
    theta1: float
    theta2: float
    health: Health


@dataclass(frozen=True, slots=True)
class VehicleEstimate:
    """The four wheels' estimates after a tick, and the fused vehicle speed."""

    v: float  # fused vehicle speed, m/s
    v_valid: bool  # at least one wheel's own speed estimate was trusted and fresh
    wheels_used: int  # wheels that entered the fused speed
    wheels: tuple[WheelEstimate, ...]
