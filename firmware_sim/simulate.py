"""Run a scenario through the plant and its sensors (pure: arrays in, arrays out).

Each sample period the sensors are read, then the driver/ABS inputs of that instant are held for
the next period while the plant integrates ``substeps`` steps (zero-order hold, like an ECU).
The result holds both the measurements (what goes on the bus) and the truth (for scoring).
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from firmware_sim.abs import AbsModulator
from firmware_sim.plant import N_WHEELS, G, Plant, PlantState
from firmware_sim.scenario import WHEELS, Scenario
from firmware_sim.sensors import SensorSuite
from tireobs_can.core.tire import MagicFormula
from tireobs_can.errors import ScenarioError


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

    t: float  # arrays: (wheels,) for one car, (cars, wheels) for a batch
    wheel_speed: np.ndarray  # measured, rad/s (NaN = dropped)
    brake_pressure: np.ndarray  # measured, bar
    drive_torque: np.ndarray  # measured, N m (zeros when the signal is not available)
    v: float | np.ndarray  # true vehicle speed
    omega: np.ndarray  # true wheel speed
    force: np.ndarray  # true tire force
    slip: np.ndarray  # true kinematic slip
    mu: np.ndarray  # peak friction of the road under each wheel
    # what a car's own signals show (firmware_sim.bus_node in a car's format): the driver's
    # pressure (a master cylinder's, before the ABS and without the ESC's), whether the ABS
    # modulates or the ESC brakes on its own (per car)
    brake_demand: np.ndarray | None = None
    abs_active: bool | np.ndarray = False
    esc_active: bool | np.ndarray = False
    # the body's accelerometer (v' + g sin(grade) + its error), m/s^2, and the road's grade
    # (percent) under the car: one per car
    accel: float | np.ndarray = math.nan
    grade: float | np.ndarray = 0.0


Tire = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]  # B, C, D, E per [car,] wheel
ROAD_CHUNK = 4096  # samples of the road's coefficients laid out at a time


class Simulation:
    """Steps a scenario one sample period at a time (the bus emulator paces this in real time).

    Given several scenarios it steps them as one batch of cars, every array one row per car
    (a family of hundreds runs in the time of a few); they must share the timing, the car and
    the sensor models. Each car keeps its own seed's random streams, so a member of a batch
    runs the same alone."""

    def __init__(self, sc: Scenario | Sequence[Scenario]) -> None:
        self.batch = not isinstance(sc, Scenario)
        scs: list[Scenario] = [sc] if isinstance(sc, Scenario) else list(sc)
        self.sc, self.scs = scs[0], scs
        _check_batch(scs)
        p = self.sc.vehicle
        omega0 = np.array([np.array(s.initial_omega, dtype=float) if s.initial_omega is not None
                           else np.full(N_WHEELS, s.initial_speed / p.radius) for s in scs])
        t = self.sc.sample_period * np.arange(self.sc.n_samples)
        self._load_road(0)
        first = self.road[0] if self.batch else self.road[0][None]
        slip0 = np.array([[slip_for_force(MagicFormula(*coef), s.initial_force / p.normal_load)
                           for coef in tires] for s, tires in zip(scs, first)])
        v0 = np.array([s.initial_speed for s in scs])
        state = (PlantState(0.0, v0, omega0, slip0, np.zeros_like(omega0)) if self.batch else
                 PlantState(0.0, float(v0[0]), omega0[0], slip0[0]))
        self.plant = Plant(p, state)
        self.sensors = SensorSuite(self.sc.wheel_speed_sensor, self.sc.pressure_noise,
                                   self.sc.torque_noise, state.omega, [s.seed for s in scs],
                                   self.sc.accelerometer)
        shape = omega0.shape if self.batch else omega0.shape[1:]
        self.has_abs = np.array([s.abs is not None for s in scs]).reshape((*shape[:-1], 1))
        cfg = next((s.abs for s in scs if s.abs is not None), None)
        self.abs = AbsModulator(cfg, shape) if cfg is not None else None
        self.k = 0
        self.n_samples = self.sc.n_samples
        # the driver's inputs on the sample grid, (samples, [cars,] wheels)
        self.demand = np.maximum(_on_grid(scs, "brake_pressure", t, self.batch), 0.0)
        self.esc = (np.maximum(_on_grid(scs, "esc_brake", t, self.batch), 0.0)
                    if any(s.esc_brake is not None for s in scs) else None)
        self.drive = _on_grid(scs, "drive_torque", t, self.batch)
        grade = np.array([np.interp(t, s.grade.t, s.grade.value) for s in scs]).T  # t, cars
        self.grade = grade if self.batch else grade[:, 0]
        self.slope = G * np.sin(np.arctan(self.grade / 100.0))  # g sin(grade), m/s^2

    def _load_road(self, k: int) -> None:
        """The road's coefficients on the sample grid from sample ``k``, ROAD_CHUNK samples
        of them ((samples, [cars,] wheels, B C D E): an hour's run holds no hour of them)."""
        t = self.sc.sample_period * np.arange(k, min(k + ROAD_CHUNK, self.sc.n_samples))
        road = np.stack([s.tires_at(t) for s in self.scs], axis=1)
        self.road = road if self.batch else road[:, 0]
        self._road_from = k

    def _inputs(self, slip: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        demand, drive = self.demand[self.k], self.drive[self.k]
        if self.abs is None:
            return demand, drive
        st = self.plant.state
        rw = self.sc.vehicle.radius * st.omega
        modulated = self.abs.step(demand, slip, rw, st.v, self.sc.sample_period)
        return np.where(self.has_abs, modulated, demand), drive

    def step(self) -> Sample:
        """Read the sensors at the current time, then advance the plant one sample period."""
        sc, plant = self.sc, self.plant
        st = plant.state
        t = self.k * sc.sample_period
        if self.k - self._road_from >= len(self.road):
            self._load_road(self.k)
        road = self.road[self.k - self._road_from]
        tire: Tire = (road[..., 0], road[..., 1], road[..., 2], road[..., 3])
        plant.update_force(tire)
        slip = plant.kinematic_slip()
        pressure, drive = self._inputs(slip)
        demand = self.demand[self.k]
        abs_active = np.any(pressure != demand, axis=-1)
        esc_active: bool | np.ndarray = False
        if self.esc is not None:
            pressure = pressure + self.esc[self.k]
            esc_active = np.any(self.esc[self.k] > 0.0, axis=-1)
        sample = Sample(
            t=t,
            wheel_speed=self.sensors.wheel_speed(st),
            brake_pressure=self.sensors.brake_pressure(pressure),
            drive_torque=(self.sensors.drive_torque(drive) if sc.drive_torque_signal
                          else np.zeros_like(drive)),
            v=np.copy(st.v) if self.batch else st.v,
            omega=st.omega.copy(),
            force=plant.force.copy(),
            slip=slip,
            mu=tire[2].copy(),
            brake_demand=demand,
            abs_active=abs_active,
            esc_active=esc_active,
            accel=self.sensors.acceleration(plant.specific_force()),
            grade=self.grade[self.k],
        )
        plant.advance(sc.sample_period / sc.substeps, sc.substeps, pressure * sc.brake_gain,
                      drive, tire, self.sensors.tone, self.slope[self.k])
        self.k += 1
        return sample

    def __iter__(self) -> Iterator[Sample]:
        while self.k < self.n_samples:
            yield self.step()


def _check_batch(scs: list[Scenario]) -> None:
    """The cars of a batch share one plant step, one car and one set of sensor models."""
    shared = ("duration", "sample_period", "substeps", "vehicle", "brake_gain",
              "wheel_speed_sensor", "pressure_noise", "drive_torque_signal", "torque_noise",
              "accelerometer")
    first = scs[0]
    for s in scs[1:]:
        for name in shared:
            if getattr(s, name) != getattr(first, name):
                raise ScenarioError(f"{s.name}: {name} differs from {first.name}'s; a batch "
                                    "of scenarios shares it")
        if s.abs is not None and first.abs is not None and s.abs != first.abs:
            raise ScenarioError(f"{s.name}: abs differs from {first.name}'s")


def _on_grid(scs: list[Scenario], name: str, t: np.ndarray, batch: bool) -> np.ndarray:
    grid = np.array([[np.interp(t, prof.t, prof.value) if prof is not None else np.zeros_like(t)
                      for prof in (getattr(s, name)[w] if getattr(s, name) else None
                                   for w in WHEELS)] for s in scs])  # cars, wheels, t
    grid = np.moveaxis(grid, -1, 0)
    return grid if batch else grid[:, 0]


def run(sc: Scenario) -> dict[str, np.ndarray]:
    """Whole run as CSV-ready columns: measurements plus ``*_true`` truth columns."""
    return _columns(list(Simulation(sc)))


def run_batch(scs: Sequence[Scenario]) -> list[dict[str, np.ndarray]]:
    """:func:`run` of each scenario, stepped as one batch (:class:`Simulation`)."""
    if not scs:
        return []
    batch = _columns(list(Simulation(scs)))  # (samples, cars) columns
    return [{k: v if k == "t" else v[:, i] for k, v in batch.items()} for i in range(len(scs))]


_MEASURED = (("wheel_speed", "omega"), ("brake_pressure", "brake_pressure"),
             ("drive_torque", "drive_torque"))
_TRUE = (("omega", "omega"), ("force", "F"), ("slip", "slip"), ("mu", "mu"))


def _columns(samples: list[Sample]) -> dict[str, np.ndarray]:
    """Columns of a run; of a batch, each (samples, cars)."""
    def wheels(name: str) -> np.ndarray:
        return np.array([getattr(s, name) for s in samples])  # samples, [cars,] wheels

    cols: dict[str, np.ndarray] = {"t": np.array([s.t for s in samples])}
    measured = [(key, wheels(name)) for name, key in _MEASURED]
    for i, w in enumerate(WHEELS):
        for key, m in measured:
            cols[f"{key}_{w}"] = m[..., i]
    cols["v_true"] = np.array([s.v for s in samples], dtype=float)
    cols["accel"] = np.array([s.accel for s in samples], dtype=float)
    cols["grade_true"] = np.array([s.grade for s in samples], dtype=float)
    for name, key in _TRUE:
        m = wheels(name)
        for i, w in enumerate(WHEELS):
            cols[f"{key}_true_{w}"] = m[..., i]
    return cols
