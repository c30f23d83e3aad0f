"""The estimator's output messages as signal values: the mirror of the input checks (pure).

What :mod:`~tireobs_can.protocol.inputs` takes apart on the way in (frames -> checked values),
this puts together on the way out (estimates and health -> the signals of ``TireForces``,
``VehicleSpeedEst``, ``EstimatorStatus`` and the ``EstimatorDiag`` pages); the codec then encodes
and protects them. An estimate that is not VALID goes out as None: the signal's invalid raw value,
so a consumer can never read a number the estimator does not stand behind.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from enum import IntEnum

from tireobs_can.core.calibration import Calibration
from tireobs_can.core.friction import Grip
from tireobs_can.core.types import VehicleEstimate
from tireobs_can.errors import Reject
from tireobs_can.protocol.network import grip_signals, wheel_signals

Values = dict[str, float | None]
US_MAX = 65534.0  # us: the largest valid value of the diag pages' 16-bit timing signals


class Mode(IntEnum):
    """Values of EstimatorStatus.Mode (the DBC's value table)."""

    STARTING = 0
    RUNNING = 1
    DEGRADED = 2
    STOPPING = 3


def tire_forces(est: VehicleEstimate, valid: Sequence[bool]) -> Values:
    return {sig: (e.force if ok else None)
            for sig, e, ok in zip(wheel_signals("TireForces"), est.wheels, valid)}


def vehicle_speed(est: VehicleEstimate, valid: Sequence[bool], speed_valid: bool,
                  slip_valid: Sequence[bool] | None = None) -> Values:
    """The fused speed when ``speed_valid`` (a trusted wheel, fresh wheel speeds, forwards);
    each wheel's slip when that wheel is valid (or as ``slip_valid`` says)."""
    out: Values = {"VehicleSpeed": est.v if speed_valid else None}
    for sig, e, ok in zip(wheel_signals("VehicleSpeedEst"), est.wheels,
                          valid if slip_valid is None else slip_valid):
        out[sig] = e.slip if ok else None
    return out


def status(health: Sequence[int], speed_valid: bool, mode: Mode, deadline_misses: int,
           rejected_frames: int) -> Values:
    """Health bits per wheel, the daemon's mode, and its wrapping 8-bit counters."""
    out: Values = {sig: float(h) for sig, h in zip(wheel_signals("EstimatorStatus"), health)}
    out.update(SpeedValid=float(speed_valid), Mode=float(mode),
               DeadlineMisses=float(deadline_misses % 256),
               RejectedFrames=float(rejected_frames % 256))
    return out


def road_grip(grip: Grip, valid: Sequence[bool]) -> Values:
    """The friction used where the wheel's force is VALID, and the car's surface class (a NaN,
    like None, goes out as the signal's invalid value)."""
    names = grip_signals("RoadGrip")
    out: Values = {sig: (u if ok else None)
                   for sig, u, ok in zip(names, grip.mu_used, valid)}
    out[names[4]] = float(grip.car_surface)
    return out


def grip_axle(grip: Grip, message: str) -> Values:
    """An axle's friction potential (GripFront: FL FR, GripRear: RL RR): mu_max, its interval
    and its state; the values NaN (UNKNOWN) go out invalid."""
    names, first = grip_signals(message), 0 if message == "GripFront" else 2
    out: Values = {}
    for j, w in enumerate((first, first + 1)):
        mu, lo, hi, state = names[4 * j:4 * j + 4]
        out[mu], out[lo], out[hi] = grip.mu_max[w], grip.mu_lo[w], grip.mu_hi[w]
        out[state] = float(grip.state[w])
    return out


def _us(x: float) -> float | None:
    return min(x * 1e6, US_MAX) if math.isfinite(x) else None


def diag_latency(p50: float, p99: float, worst: float | None) -> Values:
    """Page 0: frame-to-estimate latency (s in, us on the bus; None: nothing measured yet)."""
    return {"DiagPage": 0.0, "LatencyP50": _us(p50), "LatencyP99": _us(p99),
            "LatencyMax": None if worst is None else _us(worst)}


def diag_timing(lateness_p99: float, lateness_max: float | None, cpu_percent: float) -> Values:
    """Page 1: tick lateness and the CPU use of the last window."""
    return {"DiagPage": 1.0, "TickJitterP99": _us(lateness_p99),
            "TickJitterMaxLong": None if lateness_max is None else _us(lateness_max),
            "CpuLoad": min(cpu_percent, 6553.4)}


def diag_rejections(page: int, rejected: Sequence[int], lost: int) -> Values:
    """Pages 2 and 3: the rejected input frames by reason (wrapping 16-bit counters)."""
    if page == 2:
        return {"DiagPage": 2.0, "RejectedCrc": float(rejected[Reject.CRC] % 65536),
                "RejectedCounter": float(rejected[Reject.COUNTER] % 65536),
                "RejectedLength": float(rejected[Reject.LENGTH] % 65536)}
    return {"DiagPage": 3.0, "RejectedRange": float(rejected[Reject.RANGE] % 65536),
            "RejectedOther": float(rejected[Reject.OTHER] % 65536),
            "InputFramesLost": float(lost % 65536)}


def diag_calibration(cal: Calibration | None) -> Values:
    """Page 4: the online calibration's values where known (None: not yet, or no
    accelerometer), and the seconds of driving learnt from."""
    if cal is None:
        return {"DiagPage": 4.0, "DriveTorqueScale": None, "BrakeTorqueScale": None,
                "RollingResistance": None, "CalibrationTime": 0.0}
    return {"DiagPage": 4.0, "DriveTorqueScale": cal.get("drive"),
            "BrakeTorqueScale": cal.get("brake"), "RollingResistance": cal.get("rolling"),
            "CalibrationTime": min(float(round(cal.seconds)), 4095.0)}
