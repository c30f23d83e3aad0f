"""The bench ECU's ABS: a per-wheel pressure modulator on slip and wheel deceleration (pure).

A rule-based cycle of the classic kind (Bosch's phases, simplified): the driver's pressure
passes through until the wheel decelerates faster than the car can (the tire is at its peak);
the pressure is held, and dumped once the slip is past ``release_slip``; held again while the
wheel spins back up; then rebuilt slowly until the wheel dives again. Each cycle drives the tire
through and past its friction peak, a few times a second. It reads the plant's true slip and
wheel speed, as a bench ECU with perfect sensors would.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np


@dataclass(frozen=True)
class AbsConfig:
    """Thresholds and rates of the modulator (a passenger car's, order of magnitude)."""

    release_slip: float = -0.15  # dump while slip is below this
    reapply_slip: float = -0.05  # rebuild once slip is back above this
    decel_threshold: float = 25.0  # m/s^2 of r w': a wheel slowing faster is past its peak
    accel_threshold: float = 5.0  # m/s^2 of r w': rebuild once the spin-up is below this
    dump_rate: float = 600.0  # bar/s
    build_rate: float = 1000.0  # bar/s: the first build, while the ABS is not cycling
    slow_build_rate: float = 100.0  # bar/s: the rebuild of each cycle
    cut_out_speed: float = 2.5  # m/s: slower, the ABS lets the wheels lock (as real ones do)


class Phase(IntEnum):
    PASS = 0  # the driver's pressure, rate-limited by build_rate
    HOLD = 1  # the wheel dives: wait for the slip to pass release_slip
    DUMP = 2
    RECOVER = 3  # held while the wheel spins back up
    REBUILD = 4  # slow build until the wheel dives again


class AbsModulator:
    """The pressure at each wheel, from the driver's demand and the wheel's motion."""

    def __init__(self, cfg: AbsConfig, shape: tuple[int, ...]) -> None:
        self.cfg = cfg
        self.phase = np.zeros(shape, dtype=np.int8)  # ([cars,] wheels)
        self.pressure = np.zeros(shape)
        self.rw_last: np.ndarray | None = None

    def step(self, demand: np.ndarray, slip: np.ndarray, rw: np.ndarray,
             v: float | np.ndarray, dt: float) -> np.ndarray:
        """Advance one sample period of ``dt``; ``rw`` is r times the wheel speed and ``v``
        the car's speed, m/s."""
        c, ph, p = self.cfg, self.phase, self.pressure
        decel = np.zeros_like(rw) if self.rw_last is None else (rw - self.rw_last) / dt
        self.rw_last = rw.copy()
        dives, spun_up = decel < -c.decel_threshold, decel < c.accel_threshold
        past = slip < c.release_slip
        nxt = ph.copy()
        # (a dive at small slip is the tire's force building up behind a fast pressure rise)
        nxt[(ph == Phase.PASS) & dives & (slip < c.reapply_slip)] = Phase.HOLD
        nxt[(ph == Phase.HOLD) & past] = Phase.DUMP
        steady = decel > -0.5 * c.decel_threshold  # (hysteresis: no hold-build chatter)
        nxt[(ph == Phase.HOLD) & ~past & steady] = Phase.REBUILD  # the peak held: no dump
        nxt[(ph == Phase.DUMP) & ~spun_up] = Phase.RECOVER  # the wheel spins up
        back = slip > c.reapply_slip
        nxt[(ph == Phase.RECOVER) & back & spun_up] = Phase.REBUILD
        nxt[(ph == Phase.RECOVER) & ~back & spun_up] = Phase.DUMP  # stalled short of stable
        nxt[(ph == Phase.REBUILD) & dives] = Phase.HOLD
        nxt[np.broadcast_to(np.asarray(v)[..., None] < c.cut_out_speed, nxt.shape)] = Phase.PASS
        rate = np.select([nxt == Phase.PASS, nxt == Phase.DUMP, nxt == Phase.REBUILD],
                         [c.build_rate, -c.dump_rate, c.slow_build_rate], 0.0)
        p = np.clip(p + rate * dt, 0.0, demand)
        # the driver asks for no more than the ABS would give: the ABS is out of the loop
        nxt[(nxt == Phase.REBUILD) & (p >= demand)] = Phase.PASS
        self.phase, self.pressure = nxt, p
        return p.copy()
