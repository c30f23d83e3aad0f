"""Driving scenarios: a frozen description of a run, parsed and validated from a YAML file.

A scenario names the car (``vehicle``), the road (surface changes in time, per wheel or all,
at once or over a ``ramp``: a road drying),
the driver's inputs (brake pressure and drive torque as piecewise-linear profiles), an optional
ABS pressure modulator, and the sensors. Shipped scenarios live in ``firmware_sim/scenarios/``.
"""

from __future__ import annotations

import difflib
import itertools
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from firmware_sim.abs import AbsConfig
from firmware_sim.plant import VehicleParams
from firmware_sim.sensors import AccelerometerConfig, WheelSpeedSensorConfig
from tireobs_can import fields as checks
from tireobs_can.config import read_yaml
from tireobs_can.core.tire import SURFACES
from tireobs_can.core.vehicle import DEFAULT_BRAKE_GAIN, WHEELS
from tireobs_can.errors import ScenarioError

__all__ = ["WHEELS", "Scenario", "ScenarioError", "load_scenario", "parse_scenario"]
SCENARIO_DIR = Path(__file__).parent / "scenarios"


@dataclass(frozen=True)
class Profile:
    """Piecewise-linear signal through (t, value) points, held constant outside them."""

    t: tuple[float, ...]
    value: tuple[float, ...]

    def __call__(self, t: float) -> float:
        return float(np.interp(t, self.t, self.value))


@dataclass(frozen=True)
class RoadChange:
    """From ``t`` on, ``wheels`` run on ``surface``. With a ``ramp`` (s) the road turns into it
    over that time (a road drying, a film of water building): the tire's coefficients move
    linearly from the road's before to the surface's. Later changes in the list override."""

    t: float
    surface: str
    wheels: tuple[str, ...] = WHEELS
    ramp: float = 0.0


@dataclass(frozen=True)
class Scenario:
    name: str
    duration: float
    brake_pressure: dict[str, Profile]
    drive_torque: dict[str, Profile]
    description: str = ""
    sample_period: float = 0.001
    substeps: int = 10
    seed: int = 1
    vehicle: VehicleParams = field(default_factory=VehicleParams)
    brake_gain: float = DEFAULT_BRAKE_GAIN  # N m per bar
    initial_speed: float = 20.0
    initial_omega: tuple[float, ...] | None = None  # None: free rolling, v/r
    initial_force: float = 0.0
    road: tuple[RoadChange, ...] = (RoadChange(0.0, "dry"),)
    abs: AbsConfig | None = None
    wheel_speed_sensor: WheelSpeedSensorConfig = field(default_factory=WheelSpeedSensorConfig)
    pressure_noise: float = 0.0  # bar
    drive_torque_signal: bool = True
    torque_noise: float = 0.0  # N m
    # pressure the ESC applies on its own (a cruise control's brake), bar per wheel: at the
    # wheels (their own pressure sensors see it) but not in a car's master cylinder
    esc_brake: dict[str, Profile] | None = None
    grade: Profile = Profile((0.0,), (0.0,))  # road grade along the run, percent (uphill +)
    accelerometer: AccelerometerConfig = field(default_factory=AccelerometerConfig)

    @property
    def n_samples(self) -> int:
        """Samples in a run: one every sample period from 0 to ``duration``, both included."""
        return round(self.duration / self.sample_period) + 1

    def resampled(self, sample_period: float) -> Scenario:
        """The same run sampled every ``sample_period`` s, on the same physics step (a slower
        plant for a machine that cannot hold the scenario's rate)."""
        h = self.sample_period / self.substeps
        return replace(self, sample_period=sample_period,
                       substeps=max(1, round(sample_period / h)))

    def tires_at(self, t: np.ndarray) -> np.ndarray:
        """The road's Magic Formula coefficients under each wheel at the sample times ``t``:
        (len(t), wheels, 4) as B, C, D, E. A change lands on the first sample at or after its
        time (to 1 ns)."""
        t = np.asarray(t, dtype=float)
        dry = SURFACES["dry"]
        out = np.tile(np.array([dry.B, dry.C, dry.D, dry.E]), (len(t), len(WHEELS), 1))
        for change in self.road:
            m = SURFACES[change.surface]
            new = np.array([m.B, m.C, m.D, m.E])
            since = t - change.t
            u = (np.clip(since / change.ramp, 0.0, 1.0) if change.ramp > 0.0
                 else np.ones_like(t))
            u[since < -1e-9] = 0.0
            idx = [WHEELS.index(w) for w in change.wheels]
            before = out[:, idx]
            u = u[:, None, None]
            out[:, idx] = np.where(u >= 1.0, new, before + u * (new - before))  # (exact: landed)
        return out


def _number(value: Any, key: str, lo: float | None = None, hi: float | None = None) -> float:
    return checks.number(value, key, lo, hi, error=ScenarioError)


def _mapping(value: Any, key: str, allowed: set[str]) -> dict[str, Any]:
    return checks.mapping(value, key, allowed, error=ScenarioError)


def _profile(points: Any, key: str) -> Profile:
    if not isinstance(points, list) or not points:
        raise ScenarioError(f"{key}: expected a list of [t, value] points")
    ts, vs = [], []
    for i, pt in enumerate(points):
        if not isinstance(pt, list) or len(pt) != 2:
            raise ScenarioError(f"{key}[{i}]: expected [t, value]")
        ts.append(_number(pt[0], f"{key}[{i}].t", 0.0))
        vs.append(_number(pt[1], f"{key}[{i}].value"))
    if any(b < a for a, b in itertools.pairwise(ts)):
        raise ScenarioError(f"{key}: times must not decrease")
    return Profile(tuple(ts), tuple(vs))


def _per_wheel(raw: Any, key: str, default: float) -> dict[str, Profile]:
    raw = _mapping(raw if raw is not None else {}, key, {"all", *WHEELS})
    base = _profile(raw["all"], f"{key}.all") if "all" in raw else Profile((0.0,), (default,))
    return {w: _profile(raw[w], f"{key}.{w}") if w in raw else base for w in WHEELS}


def _dataclass(cls: type, raw: Any, key: str) -> Any:
    names = {f.name: f for f in fields(cls)}
    raw = _mapping(raw if raw is not None else {}, key, set(names))
    kwargs: dict[str, Any] = {}
    for name, value in raw.items():
        default = getattr(cls(), name)
        if isinstance(default, str):
            if not isinstance(value, str):
                raise ScenarioError(f"{key}.{name}: expected a string")
            kwargs[name] = value
        elif isinstance(default, int) and not isinstance(default, bool):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ScenarioError(f"{key}.{name}: expected a positive integer")
            kwargs[name] = value
        else:
            kwargs[name] = _number(value, f"{key}.{name}")
    return cls(**kwargs)


def parse_scenario(raw: Any, name: str = "scenario") -> Scenario:
    """Validate a scenario mapping (as read from YAML) into a :class:`Scenario`."""
    top = {f.name for f in fields(Scenario)} - {"wheel_speed_sensor", "pressure_noise",
                                                "drive_torque_signal", "torque_noise",
                                                "accelerometer",
                                                "initial_speed", "initial_omega", "initial_force"}
    raw = _mapping(raw, "scenario", top | {"initial", "sensors"})
    if "duration" not in raw:
        raise ScenarioError("duration: required")
    vehicle = _dataclass(VehicleParams, raw.get("vehicle"), "vehicle")
    for f in fields(VehicleParams):
        if getattr(vehicle, f.name) <= 0.0 and f.name != "viscous":
            raise ScenarioError(f"vehicle.{f.name}: must be positive")
    init = _mapping(raw.get("initial", {}), "initial", {"speed", "omega", "force"})
    omega0 = init.get("omega")
    if omega0 is not None:
        if isinstance(omega0, list):
            if len(omega0) != len(WHEELS):
                raise ScenarioError("initial.omega: expected one value or four")
            omega0 = tuple(_number(w, "initial.omega", 0.0) for w in omega0)
        else:
            omega0 = (_number(omega0, "initial.omega", 0.0),) * len(WHEELS)
    road = []
    for i, ch in enumerate(raw.get("road", [{"t": 0.0, "surface": "dry"}])):
        ch = _mapping(ch, f"road[{i}]", {"t", "surface", "wheels", "ramp"})
        surface = ch.get("surface")
        if surface not in SURFACES:
            raise ScenarioError(f"road[{i}].surface: {surface!r} is not one of {sorted(SURFACES)}")
        wheels = tuple(ch.get("wheels", WHEELS))
        if not set(wheels) <= set(WHEELS):
            raise ScenarioError(f"road[{i}].wheels: expected names from {WHEELS}")
        road.append(RoadChange(_number(ch.get("t", 0.0), f"road[{i}].t", 0.0), surface, wheels,
                               _number(ch.get("ramp", 0.0), f"road[{i}].ramp", 0.0, 3600.0)))
    sensors = _mapping(raw.get("sensors", {}), "sensors",
                       {"wheel_speed", "pressure_noise", "drive_torque", "accelerometer"})
    accel = _dataclass(AccelerometerConfig, sensors.get("accelerometer"), "sensors.accelerometer")
    if accel.noise < 0.0 or abs(accel.bias) > 5.0:
        raise ScenarioError("sensors.accelerometer: noise >= 0 and |bias| <= 5 m/s^2 expected")
    grade = _profile(raw["grade"], "grade") if "grade" in raw else Profile((0.0,), (0.0,))
    if any(abs(g) > 30.0 for g in grade.value):
        raise ScenarioError("grade: percent, within +-30 expected")
    wss = _dataclass(WheelSpeedSensorConfig, sensors.get("wheel_speed"), "sensors.wheel_speed")
    if wss.model not in ("ideal", "tone_wheel"):
        raise ScenarioError("sensors.wheel_speed.model: expected 'ideal' or 'tone_wheel'")
    if not 0.0 <= wss.dropout < 1.0 or wss.noise_std < 0.0:
        raise ScenarioError("sensors.wheel_speed: dropout in [0, 1) and noise_std >= 0 expected")
    dts = _mapping(sensors.get("drive_torque", {}), "sensors.drive_torque", {"available", "noise"})
    abs_raw = raw.get("abs")
    return Scenario(
        name=str(raw.get("name", name)),
        description=str(raw.get("description", "")),
        duration=_number(raw["duration"], "duration", 0.001, 3600.0),
        sample_period=_number(raw.get("sample_period", 0.001), "sample_period", 1e-4, 0.1),
        substeps=int(_number(raw.get("substeps", 10), "substeps", 1, 1000)),
        seed=int(_number(raw.get("seed", 1), "seed", 0)),
        vehicle=vehicle,
        brake_gain=_number(raw.get("brake_gain", DEFAULT_BRAKE_GAIN), "brake_gain", 0.1),
        initial_speed=_number(init.get("speed", 20.0), "initial.speed", 0.0, 100.0),
        initial_omega=omega0,
        initial_force=_number(init.get("force", 0.0), "initial.force"),
        road=tuple(road),
        abs=None if abs_raw is None else _dataclass(AbsConfig, abs_raw, "abs"),
        brake_pressure=_per_wheel(raw.get("brake_pressure"), "brake_pressure", 0.0),
        drive_torque=_per_wheel(raw.get("drive_torque"), "drive_torque", 0.0),
        esc_brake=(_per_wheel(raw["esc_brake"], "esc_brake", 0.0) if "esc_brake" in raw
                   else None),
        wheel_speed_sensor=wss,
        pressure_noise=_number(sensors.get("pressure_noise", 0.0), "sensors.pressure_noise", 0.0),
        drive_torque_signal=bool(dts.get("available", True)),
        torque_noise=_number(dts.get("noise", 0.0), "sensors.drive_torque.noise", 0.0),
        grade=grade,
        accelerometer=accel,
    )


def load_scenario(path: str | Path) -> Scenario:
    """Load a scenario from a path, or by name from the shipped scenarios; neither is one line
    with the closest shipped names and the list."""
    p = Path(path)
    if not p.exists() and (SCENARIO_DIR / f"{path}.yaml").exists():
        p = SCENARIO_DIR / f"{path}.yaml"
    if not p.exists():
        names = [q.stem for q in shipped_scenarios()]
        close = difflib.get_close_matches(p.stem, names, n=2)
        hint = f"did you mean {' or '.join(close)}? " if close else ""
        raise ScenarioError(f"{path}: no such scenario file and no shipped scenario of that "
                            f"name ({hint}shipped: {', '.join(names)})")
    try:
        return parse_scenario(read_yaml(p, "scenario", ScenarioError), p.stem)
    except ScenarioError as err:  # a key's error names the file too
        if str(err).startswith(str(p)):
            raise
        raise ScenarioError(f"{p}: {err}") from None


def shipped_scenarios() -> list[Path]:
    return sorted(SCENARIO_DIR.glob("*.yaml"))
