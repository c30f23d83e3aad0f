"""The emulated car as a vehicle profile describes it: its hydraulics, its driveline, its flags.

A car's bus gives one master-cylinder pressure (or one total brake torque) and one engine
torque, so the car brakes every wheel in its brake balance and drives its driven wheels in its
split: :func:`car_scenario` reshapes a scenario that way (the front-left wheel keeps its input,
the others follow the profile's shares), and the plant's truth is that car's.
:class:`CarSignals` gives, per sample, what the car's own messages carry beyond the wheel
signals: the master-cylinder pressure, the powertrain's crank torque, engine and turbine speeds
and gear (:mod:`firmware_sim.driveline`), and the flags that say the brake signal misses the
wheels' torque (the pedal pressed on an uncalibrated signal, the ABS modulating, the ESC
braking on its own).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from firmware_sim.driveline import DrivelineSeries, GearboxParams, driveline_series
from firmware_sim.scenario import WHEELS, Profile, Scenario
from firmware_sim.simulate import Sample
from tireobs_can.protocol.profile import InputMap, VehicleProfile

PEDAL = 0.3  # bar: the driver's pressure above which the pedal switch is on
REFERENCE_TORQUE = 250.0  # N m: a percent torque's reference (Hyundai's TQ_STND)


def _balanced(profiles: dict[str, Profile], share: tuple[float, ...]) -> dict[str, Profile]:
    """Every wheel's input the reference wheel's times its share over the reference's."""
    ref = next(i for i, s in enumerate(share) if s > 0.0)
    base = profiles[WHEELS[ref]]
    return {w: Profile(base.t, tuple(x * share[i] / share[ref] for x in base.value))
            for i, w in enumerate(WHEELS)}


def car_scenario(sc: Scenario, profile: VehicleProfile) -> Scenario:
    """The scenario on this car: its wheel (the profile's, as the observers take it:
    config.observer_params), its brake balance and drive split where its bus has one shared
    signal for them (per-wheel signals leave the inputs as they are)."""
    v = profile.vehicle
    radius, load = sum(v.rolling_radius) / 2, sum(v.wheel_load) / 2
    omega0 = (None if sc.initial_omega is None else
              tuple(w * sc.vehicle.radius / radius for w in sc.initial_omega))
    drag = v.drag / 4 if v.drag is not None else sc.vehicle.drag
    sc = replace(sc, vehicle=replace(sc.vehicle, radius=radius, normal_load=load,
                                     quarter_mass=load / 9.81, inertia=v.wheel_inertia,
                                     drag=drag),
                 initial_omega=omega0)
    brake = profile.inputs.get("brake_pressure") or profile.inputs.get("brake_torque")
    drive = profile.inputs.get("drive_torque")
    if brake is not None and brake.shared and any(brake.share):
        sc = replace(sc, brake_pressure=_balanced(sc.brake_pressure, brake.share))
    if drive is not None and drive.shared and any(drive.share):
        sc = replace(sc, drive_torque=_balanced(sc.drive_torque, drive.share))
    return sc


class CarSignals:
    """What a car's messages carry for each sample of a lap, beyond the wheel signals."""

    def __init__(self, profile: VehicleProfile, lap: list[Sample], radius: float) -> None:
        self.profile = profile
        self.drive: InputMap | None = profile.inputs.get("drive_torque")
        self.series: DrivelineSeries | None = None
        dl = self.drive.driveline if self.drive is not None else None
        if dl is not None and lap:
            split = np.array(self.drive.share)  # type: ignore[union-attr]
            driven = split > 0.0
            omega = np.array([s.omega for s in lap])
            torque = np.array([s.drive_torque for s in lap])
            self.gearbox = GearboxParams(efficiency=dl.efficiency, delay=dl.delay,
                                         engine_inertia=dl.engine_inertia)
            self.series = driveline_series(
                self.gearbox, np.array([s.t for s in lap]), omega[:, driven].mean(axis=1),
                torque[:, driven].sum(axis=1), radius)
            self.forward = dl.forward

    def drive_values(self, k: int, sample: Sample) -> list[float]:
        """The drive torque message's value: at the wheels, or the crank's (N m or %)."""
        if self.series is None or self.drive is None:
            return list(sample.drive_torque)
        crank = float(self.series.crank_torque[k])
        if self.drive.at == "percent":
            crank = min(max(100.0 * crank / REFERENCE_TORQUE, 0.0), 99.6)
        return [crank] * 4

    def taps(self, k: int, sample: Sample) -> dict[str, float]:
        """Every other signal by its role (core.driveline's and the brake's flags)."""
        out = {"brake_unknown:pedal": float(np.any(
                   (sample.brake_demand if sample.brake_demand is not None
                    else sample.brake_pressure) > PEDAL)),
               "brake_unknown:abs": float(bool(sample.abs_active)),
               "brake_unknown:esc": float(bool(sample.esc_active)),
               "acceleration": float(sample.accel)}
        s = self.series
        if s is not None:
            gear = int(s.gear[k])
            fwd = self.forward
            out.update(engine_speed=float(s.engine_rpm[k]), turbine_speed=float(s.turbine_rpm[k]),
                       reference=REFERENCE_TORQUE,
                       gear=float(gear if gear in fwd or not fwd else fwd[0]))
        return out

    def brake_values(self, spec: InputMap, sample: Sample) -> list[float]:
        """A shared master-cylinder pressure is the driver's (no ABS, no ESC in it); a brake
        torque or per-wheel pressures are what the wheels get."""
        if spec.kind == "brake_pressure" and spec.shared and sample.brake_demand is not None:
            return [float(x) for x in sample.brake_demand]
        return [float(x) if math.isfinite(x) else math.nan for x in sample.brake_pressure]
