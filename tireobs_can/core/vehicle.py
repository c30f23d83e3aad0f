"""Four wheel observers and the fused vehicle speed (pure, no I/O).

Data path of one tick:

    wheel speeds, brake pressures, drive torques -> wheel torque -> 4 x observer.step
        -> fused vehicle speed (the free-rolling wheels', else the trusted wheels'; outlier
           rejection) -> speed handed back to wheels that lost it

Torque sign convention: drive torque positive, brake torque negative; the brake's torque is
``brake_gain * pressure`` opposing the (forward) wheel rotation, so the wheel torque is
``T = drive_torque - brake_gain * brake_pressure``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from tireobs_can.core.observer import SlidingModeObserver
from tireobs_can.core.params import DEFAULT_BRAKE_GAIN, FusionParams, ObserverParams
from tireobs_can.core.types import Health, VehicleEstimate, WheelEstimate

WHEELS = ("fl", "fr", "rl", "rr")


def wheel_torque(drive_torque: float, brake_pressure: float, brake_gain: float) -> float:
    """Wheel torque in N m from the measured drive torque and brake pressure (bar)."""
    return drive_torque - brake_gain * max(brake_pressure, 0.0)


def fuse_speed(
    speeds: Sequence[float], trusted: Sequence[bool], p: FusionParams
) -> tuple[float, int]:
    """Median-gated mean of the trusted wheels' speeds; all wheels when none is trusted."""
    pool = [v for v, ok in zip(speeds, trusted) if ok] or list(speeds)
    ordered = sorted(pool)
    n = len(ordered)
    median = ordered[n // 2] if n % 2 else 0.5 * (ordered[n // 2 - 1] + ordered[n // 2])
    gate = max(p.outlier_abs, p.outlier_rel * median)
    kept = [v for v in pool if abs(v - median) <= gate]
    if not kept:  # two wheels that disagree: neither can be told to be the outlier
        return median, 0
    total = 0.0
    for v in kept:  # left to right, as the C kernel adds (sum() compensates on Python 3.12+)
        total += v
    return total / len(kept), len(kept)


def not_valid(e: WheelEstimate, reason: int = 0) -> WheelEstimate:
    """The estimate with VALID cleared and the ``reason`` bits set."""
    health = (e.health & ~Health.VALID) | reason
    return e if health == e.health else replace(e, health=health)


def run_columns(wheels: int, rows: int) -> dict[str, np.ndarray]:
    """The output arrays of a run, as both estimators fill them: ``v_hat`` (rows) and
    ``F_hat, v_wheel, slip_hat, health`` (wheels, rows)."""
    return {"v_hat": np.empty(rows), "F_hat": np.empty((wheels, rows)),
            "v_wheel": np.empty((wheels, rows)), "slip_hat": np.empty((wheels, rows)),
            "health": np.empty((wheels, rows), dtype=np.int64)}


class VehicleEstimator:
    """The four wheel observers of the car and their fused speed: the float reference, in
    Python (the compiled kernel's integer step is its twin; use
    :func:`tireobs_can.make_estimator` rather than this class)."""

    def __init__(self, params: ObserverParams | None = None,
                 brake_gain: float = DEFAULT_BRAKE_GAIN, fusion: FusionParams | None = None
                 ) -> None:
        self.params = params or ObserverParams()
        self.brake_gain = brake_gain
        self.fusion = fusion or FusionParams()
        self.observers = [SlidingModeObserver(self.params) for _ in WHEELS]
        self._speeds = [0.0] * len(WHEELS)
        self._trusted = [False] * len(WHEELS)

    def reset(self) -> None:
        """Every wheel back to waiting for its first wheel speed."""
        for obs in self.observers:
            obs.reset(None)

    def step(
        self,
        dt: float,
        wheel_speed: Sequence[float | None],
        brake_pressure: Sequence[float],
        drive_torque: Sequence[float],
        unseen: Sequence[float] | None = None,
    ) -> VehicleEstimate:
        est = []
        for i, obs in enumerate(self.observers):
            p = brake_pressure[i]
            torque = wheel_torque(drive_torque[i], p if math.isfinite(p) else 0.0,
                                  self.brake_gain)
            e = obs.step(dt, wheel_speed[i], torque, unseen[i] if unseen is not None else 0.0)
            est.append(e)
            self._speeds[i] = e.v
            # at standstill the force is unknown but the speed (zero) is not
            self._trusted[i] = obs.speed_trusted and bool(
                e.health & (Health.VALID | Health.STANDSTILL))
        f_car = 0.0
        for e in est:  # left to right, as the C kernel adds
            f_car += e.force
        for obs in self.observers:
            obs.car, obs.f_car = True, 0.25 * f_car
        # a trusted wheel that rolls free measures the car's speed: those are the speed (D34)
        free = [ok and obs.free for ok, obs in zip(self._trusted, self.observers)]
        v, used = fuse_speed(self._speeds, free if any(free) else self._trusted, self.fusion)
        v_valid = any(self._trusted)
        if v_valid:
            # One car, one speed: a trusted wheel's own estimate is pulled toward the fused one
            # (from one wheel alone the split of the wheel's motion into slip and speed is weakly
            # observable: a driven wheel's force came out 80 N low at 10 ms without it).
            pull = min(1.0, dt / self.fusion.speed_time) if dt > 0.0 else 0.0
            # the trusted wheels' speed dispute and dynamics (D21), handed with their speed
            dispute = size = 0.0
            n = 0
            for i, obs in enumerate(self.observers):
                if self._trusted[i]:
                    dispute += obs.v - obs.v_anchor - obs.v_dyn
                    size += obs.v_abs
                    n += 1
            dispute, size = dispute / n, size / n
            for i, obs in enumerate(self.observers):
                if not self._trusted[i]:
                    # a locked/spinning wheel takes the car's speed
                    obs.align_speed(v, dispute, size)
                else:
                    obs.pull_speed(v, pull)
        if not v_valid:  # no wheel supports the speed: every wheel's slip is dead-reckoned
            est = [not_valid(e, Health.DEAD_RECKONED) for e in est]
        return VehicleEstimate(v, v_valid, used, tuple(est))

    def run(self, t: np.ndarray, omega: np.ndarray, torque: np.ndarray,
            t_prev: float | None = None, unseen: np.ndarray | None = None
            ) -> dict[str, np.ndarray]:
        """Every row of a run: ``omega`` and ``torque`` are (wheels, rows) with 1 or 4 wheels
        (wheel torque in N m), ``unseen`` likewise (D30; None: zeros); one wheel has no fusion
        partner, its own speed is the speed.
        Returns ``v_hat`` (rows) and ``F_hat, v_wheel, slip_hat, health`` (wheels, rows)."""
        nw, n = omega.shape
        out = run_columns(nw, n)
        zeros = [0.0] * nw
        if unseen is None:
            unseen = np.zeros((nw, n))
        prev = t_prev if t_prev is not None else t[0] if n else 0.0
        wheels: tuple[WheelEstimate, ...]
        for k in range(n):
            dt = float(t[k] - prev)
            prev = t[k]
            if nw == 1:
                obs = self.observers[0]
                e = obs.step(dt, float(omega[0, k]), float(torque[0, k]), float(unseen[0, k]))
                if not obs.speed_trusted:  # no partner to take the speed from: see step()
                    e = not_valid(e)
                wheels, v = (e,), e.v
            else:
                ve = self.step(dt, omega[:, k].tolist(), zeros, torque[:, k].tolist(),
                               unseen[:, k].tolist())
                wheels, v = ve.wheels, ve.v
            out["v_hat"][k] = v
            for i, e in enumerate(wheels):
                out["F_hat"][i, k] = e.force
                out["v_wheel"][i, k] = e.v
                out["slip_hat"][i, k] = e.slip
                out["health"][i, k] = int(e.health)
        return out
