"""Seeded families of generated scenarios: the cases VALID must hold on (pure, no I/O).

Member ``k`` of family ``seed`` is drawn from its own random stream (``[seed, k]``), so one
member is regenerated alone from the two numbers, whatever the size of the family. A member is
a scenario (the road, the driver's torque or pressure profile, the sensors) and the way the
estimator sees it: the input period and its jitter, whether the inputs are sampled together,
and the observer's model errors (mass, inertia and radius off from the car's).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field, replace

import numpy as np

from firmware_sim.abs import AbsConfig
from firmware_sim.plant import VehicleParams
from firmware_sim.scenario import WHEELS, Profile, RoadChange, Scenario
from firmware_sim.sensors import WheelSpeedSensorConfig
from tireobs_can.core.params import DEFAULT_BRAKE_GAIN
from tireobs_can.core.tire import SURFACES

SHAPES = ("step", "ramp", "square", "sine", "chirp", "abs")
SENSORS = {  # the shipped scenarios' wheel-speed sensor models
    "ideal": WheelSpeedSensorConfig(),
    "tone_wheel": WheelSpeedSensorConfig(model="tone_wheel", teeth=48),
    "noisy": WheelSpeedSensorConfig(noise_std=0.2, dropout=0.02),
}
ROADS = ("dry", "wet", "snow", "ice")
BY_GRIP = tuple(sorted(ROADS, key=lambda name: SURFACES[name].D))  # ice, snow, wet, dry
SLOW_SHARE = 0.2  # of the members with one road: it changes slowly
SLOW_STREAM = 1  # the slow change's random stream, [seed, index, SLOW_STREAM]
RAMP = (0.3, 1.5)  # s, the slow change's duration
DURATION = 2.0  # s
START = 0.3  # s: the excitation starts here (the observer converges before)
PROFILE_STEP = 0.002  # s between the points of a sine or chirp profile


@dataclass(frozen=True)
class Member:
    """One generated case: the scenario, and how the estimator sees it."""

    seed: int
    index: int
    scenario: Scenario
    period: float  # s between input frames
    jitter: float  # of the period
    together: bool  # wheel speed and torque sampled at the same instants
    model_error: dict[str, float] = field(default_factory=dict)  # ObserverParams factors
    label: str = ""

    @property
    def sensors(self) -> str:
        return next(k for k, v in SENSORS.items() if v == self.scenario.wheel_speed_sensor)


def _levels(rng: np.random.Generator, peak: float) -> tuple[float, float]:
    """A base and a top level, N m: the top from a third of the peak to past it."""
    return float(rng.uniform(0.05, 0.5)) * peak, float(rng.uniform(0.3, 1.3)) * peak


def _profile(rng: np.random.Generator, shape: str, base: float, top: float) -> Profile:
    """The torque profile of ``shape`` between ``base`` and ``top`` (N m, magnitudes)."""
    f = float(rng.uniform(1.0, 10.0))
    if shape == "step":
        t0 = float(rng.uniform(START, 1.2))
        return Profile((0.0, START, t0, t0 + 0.005), (0.0, base, base, top))
    if shape == "ramp":
        t0, t1 = sorted(rng.uniform(START, 1.6, 2))
        return Profile((0.0, START, float(t0), float(t1)), (0.0, base, base, top))
    if shape == "square":  # rounded edges
        edge = float(rng.uniform(0.005, 0.03))
        ts, vs, t, level = [0.0, START], [0.0, base], START, base
        while t < DURATION:
            t += 0.5 / f
            nxt = top if level == base else base
            ts += [t - 0.5 * edge, t + 0.5 * edge]
            vs += [level, nxt]
            level = nxt
        return Profile(tuple(ts), tuple(vs))
    grid = np.arange(START, DURATION + PROFILE_STEP, PROFILE_STEP)
    tau = grid - START
    if shape == "sine":
        phase = 2 * np.pi * f * tau
    else:  # chirp from 1 Hz to f1
        f1 = float(rng.uniform(5.0, 10.0))
        phase = 2 * np.pi * (tau + 0.5 * (f1 - 1.0) * tau**2 / (DURATION - START))
    v = base + (top - base) * 0.5 * (1.0 - np.cos(phase))
    return Profile((0.0, *grid.tolist()), (0.0, *v.tolist()))


def _slow_change(rng: np.random.Generator, road0: str, notes: list[str]) -> list[RoadChange]:
    """With SLOW_SHARE, the road turns into the next surface up or down (a road drying, a
    film of water, a snow patch thinning) over RAMP s, every wheel."""
    if rng.random() >= SLOW_SHARE:
        return []
    k = BY_GRIP.index(road0)
    nxt = [j for j in (k - 1, k + 1) if 0 <= j < len(BY_GRIP)]
    other = BY_GRIP[nxt[int(rng.integers(len(nxt)))]]
    t0 = round(float(rng.uniform(0.4, 1.2)), 3)
    ramp = round(float(rng.uniform(*RAMP)), 3)
    notes.append(f"~>{other}@{t0:g}s over {ramp:g}s")
    return [RoadChange(t0, other, ramp=ramp)]


def member(seed: int, index: int) -> Member:
    """Member ``index`` of family ``seed``."""
    rng = np.random.default_rng([seed, index])
    car = VehicleParams()
    road0 = ROADS[int(rng.choice(4, p=[0.35, 0.3, 0.2, 0.15]))]
    road = [RoadChange(0.0, road0)]
    notes = [road0]
    if rng.random() < 0.25:  # a jump to another surface
        other = ROADS[int(rng.integers(4))]
        t_jump = round(float(rng.uniform(0.6, 1.6)), 3)
        road.append(RoadChange(t_jump, other))
        notes.append(f"->{other}@{t_jump:g}s")
    if rng.random() < 0.2:  # split: the left wheels on another surface
        other = ROADS[int(rng.integers(4))]
        road.append(RoadChange(0.0, other, ("fl", "rl")))
        notes.append(f"left {other}")
    if len(road) == 1:  # perhaps a slow change (drawn aside: the other members stay as drawn)
        road += _slow_change(np.random.default_rng([seed, index, SLOW_STREAM]), road0, notes)
    mu = min(SURFACES[c.surface].D for c in road)
    peak = mu * car.normal_load * car.radius  # N m: the road's peak at the wheel
    shape = SHAPES[int(rng.integers(len(SHAPES)))]
    drive = shape != "abs" and rng.random() < 0.3
    n_wheels = int(rng.integers(1, 5))
    wheels = tuple(sorted(rng.choice(4, n_wheels, replace=False)))
    base, top = _levels(rng, peak)
    if shape == "abs":
        base, top = 0.0, float(rng.uniform(1.5, 3.0)) * peak
        prof = Profile((0.0, START, START + 0.1), (0.0, 0.0, top))
    else:
        prof = _profile(rng, shape, base, top)
    zero = Profile((0.0,), (0.0,))
    scale = 1.0 if drive else 1.0 / DEFAULT_BRAKE_GAIN  # N m -> bar
    inputs = {w: Profile(prof.t, tuple(x * scale for x in prof.value)) if i in wheels
              else zero for i, w in enumerate(WHEELS)}
    sensors = ("ideal", "tone_wheel", "noisy")[int(rng.integers(3))]
    period = float(np.round(np.exp(rng.uniform(0.0, np.log(50.0))))) * 1e-3
    errors = {}
    if rng.random() < 0.5:
        errors["mass"] = float(rng.uniform(0.75, 1.25))
    if rng.random() < 0.5:
        errors["inertia"] = float(rng.uniform(0.75, 1.25))
    if rng.random() < 0.3:
        errors["radius"] = float(rng.uniform(0.97, 1.03))
    sc = Scenario(
        name=f"family{seed}-{index}",
        duration=DURATION,
        brake_pressure=dict.fromkeys(WHEELS, zero) if drive else inputs,
        drive_torque=inputs if drive else dict.fromkeys(WHEELS, zero),
        seed=int(rng.integers(1 << 31)),
        initial_speed=float(rng.uniform(8.0, 35.0)) if not drive else float(rng.uniform(3, 25)),
        road=tuple(road),
        abs=AbsConfig() if shape == "abs" else None,
        wheel_speed_sensor=SENSORS[sensors],
        pressure_noise=0.3 if sensors == "noisy" else 0.0,
    )
    wheel_names = "".join(WHEELS[i][0] + WHEELS[i][1] for i in wheels)
    label = (f"{'drive' if drive else 'brake'} {shape} {base:.0f}-{top:.0f} N m on {wheel_names}, "
             f"{' '.join(notes)}, {sc.initial_speed:.0f} m/s, {sensors}, "
             f"{period * 1e3:g} ms" + "".join(f", {k} x{v:.2f}" for k, v in errors.items()))
    return Member(seed, index, sc, period, float(rng.uniform(0.0, 0.2)), bool(rng.random() < 0.5),
                  errors, label)


def family(seed: int, n: int) -> list[Member]:
    return [member(seed, k) for k in range(n)]


def batches(members: list[Member]) -> Iterator[list[Member]]:
    """The members in groups that can be stepped as one batch (same sensor models)."""
    for name in SENSORS:
        group = [m for m in members if m.sensors == name]
        if group:
            yield group


def without_model_error(m: Member) -> Member:
    return replace(m, model_error={})
