"""Run a scenario through the plant and its sensors (pure: arrays in, arrays out).

Each sample period the sensors are read, then the driver/ABS inputs of that instant are held for
the next period while the plant integrates ``substeps`` steps (zero-order hold, like an ECU).
The result holds both the measurements (what goes on the bus) and the truth (for scoring).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from firmware_sim.abs import AbsModulator
from firmware_sim.plant import N_WHEELS, Plant, PlantState
from firmware_sim.scenario import WHEELS, Scenario
from firmware_sim.sensors import SensorSuite
from firmware_sim.tire import SURFACES, MagicFormula, mu_arrays


def slip_for_force(tire: MagicFormula, mu: float) -> float:
    """Slip on the stable (pre-peak) branch where the tire gives friction coefficient ``mu``."""
    s_peak = 0.0
    grid = np.linspace(0.0, np.sign(mu) * 1.0, 4001) if mu else np.zeros(1)
    if mu:
        s_peak = float(grid[np.argmax(np.abs(tire.mu(grid)))])
    target = float(np.clip(mu, -tire.D, tire.D))
    lo, hi = sorted((0.0, s_peak))
    for _ in range(60):  # bisection: mu(s) is monotonic between 0 and the peak
        mid = 0.5 * (lo + hi)
        if tire.mu(mid) < target:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


@dataclass
class Sample:
    """One sample period of a run: measurements and truth at time ``t``."""

    t: float
    wheel_speed: np.ndarray  # measured, rad/s (NaN = dropped)
    brake_pressure: np.ndarray  # measured, bar
    drive_torque: np.ndarray  # measured, N m (zeros when the signal is not available)
    v: float  # true vehicle speed
    omega: np.ndarray  # true wheel speed
    force: np.ndarray  # true tire force
    slip: np.ndarray  # true kinematic slip
    mu: np.ndarray  # peak friction of the road under each wheel


class Simulation:
    """Steps a scenario one sample period at a time (the bus emulator paces this in real time)."""

    def __init__(self, sc: Scenario) -> None:
        self.sc = sc
        p = sc.vehicle
        omega0 = (np.array(sc.initial_omega, dtype=float) if sc.initial_omega is not None
                  else np.full(N_WHEELS, sc.initial_speed / p.radius))
        surfaces = sc.surfaces_at(0.0)
        slip0 = np.array([slip_for_force(SURFACES[s], sc.initial_force / p.normal_load)
                          for s in surfaces])
        self.plant = Plant(p, PlantState(0.0, sc.initial_speed, omega0, slip0))
        self.sensors = SensorSuite(sc.wheel_speed_sensor, sc.pressure_noise, sc.torque_noise,
                                   omega0, sc.seed)
        self.abs = AbsModulator(sc.abs, N_WHEELS) if sc.abs is not None else None
        self.k = 0
        self.n_samples = sc.n_samples

    def _inputs(self, t: float, slip: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        sc = self.sc
        demand = np.array([max(sc.brake_pressure[w](t), 0.0) for w in WHEELS])
        drive = np.array([sc.drive_torque[w](t) for w in WHEELS])
        if self.abs is None:
            return demand, drive
        rw = self.sc.vehicle.radius * self.plant.state.omega
        return self.abs.step(demand, slip, rw, self.plant.state.v, sc.sample_period), drive

    def step(self) -> Sample:
        """Read the sensors at the current time, then advance the plant one sample period."""
        sc, plant = self.sc, self.plant
        st = plant.state
        t = self.k * sc.sample_period
        tire = mu_arrays(sc.surfaces_at(t))
        plant.update_force(tire)
        slip = plant.kinematic_slip()
        pressure, drive = self._inputs(t, slip)
        sample = Sample(
            t=t,
            wheel_speed=self.sensors.wheel_speed(st),
            brake_pressure=self.sensors.brake_pressure(pressure),
            drive_torque=(self.sensors.drive_torque(drive) if sc.drive_torque_signal
                          else np.zeros(N_WHEELS)),
            v=st.v,
            omega=st.omega.copy(),
            force=plant.force.copy(),
            slip=slip,
            mu=tire[2].copy(),
        )
        hook = self.sensors.tone.on_substep if self.sensors.tone is not None else None
        plant.advance(sc.sample_period / sc.substeps, sc.substeps, pressure * sc.brake_gain,
                      drive, tire, hook)
        self.k += 1
        return sample

    def __iter__(self) -> Iterator[Sample]:
        while self.k < self.n_samples:
            yield self.step()


def run(sc: Scenario) -> dict[str, np.ndarray]:
    """Whole run as CSV-ready columns: measurements plus ``*_true`` truth columns."""
    samples = list(Simulation(sc))
    cols: dict[str, np.ndarray] = {"t": np.array([s.t for s in samples])}
    for i, w in enumerate(WHEELS):
        cols[f"omega_{w}"] = np.array([s.wheel_speed[i] for s in samples])
        cols[f"brake_pressure_{w}"] = np.array([s.brake_pressure[i] for s in samples])
        cols[f"drive_torque_{w}"] = np.array([s.drive_torque[i] for s in samples])
    cols["v_true"] = np.array([s.v for s in samples])
    for name in ("omega", "force", "slip", "mu"):
        key = "F" if name == "force" else name
        for i, w in enumerate(WHEELS):
            cols[f"{key}_true_{w}"] = np.array([getattr(s, name)[i] for s in samples])
    return cols
