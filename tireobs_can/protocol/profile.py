"""A vehicle profile: which of a car's messages and signals feed the estimator (pure).

A profile maps the car's own DBC (a file, or an opendbc DBC by name) to the estimator's three
inputs, FL FR RL RR: the wheel speeds, the brake torque (as a pressure per wheel with the brake
gain, or a brake torque), the drive torque. Each input names its message, the signal per wheel
or one signal the wheels share (a master-cylinder pressure with a brake gain per axle, an axle
torque with a split), its unit, its flags and its checks. A missing input is a state the
estimator reports (no force without torque), not an error. :func:`parse_profile` checks a mapping
(as read from YAML) and names the key of every error; the DBC itself is checked against the
profile when the network is built (:mod:`tireobs_can.protocol.vehicle_network`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from tireobs_can.core.driveline import DrivelineParams
from tireobs_can.errors import ConfigError, TireobsError
from tireobs_can.fields import mapping, number

WHEELS = ("FL", "FR", "RL", "RR")
KINDS = ("wheel_speed", "brake_pressure", "brake_torque", "drive_torque", "acceleration")
# Units a signal may carry, to the estimator's unit (rad/s for angular, m/s for linear speeds).
SPEED_UNITS = {"km/h": 1 / 3.6, "m/s": 1.0, "mph": 0.44704}  # linear: omega = v / radius
ANGULAR_UNITS = {"rad/s": 1.0, "rpm": 2 * 3.141592653589793 / 60}
UNITS = {"wheel_speed": (*SPEED_UNITS, *ANGULAR_UNITS),
         "brake_pressure": ("bar", "kPa", "MPa", "raw"),
         "brake_torque": ("N.m",), "drive_torque": ("N.m",), "acceleration": ("m/s^2", "g")}
ACCEL_TO_MS2 = {"m/s^2": 1.0, "g": 9.81}
PRESSURE_TO_BAR = {"bar": 1.0, "kPa": 0.01, "MPa": 10.0}
CHECKS = ("checksum", "counter", "e2e")
TORQUE_AT = ("wheels", "crank", "percent")
# the signals a crank or percent torque needs besides its own, and which it may have
RATIO_SIGNALS = ("engine_speed", "turbine_speed", "gear", "reference")


class ProfileError(ConfigError):
    """A vehicle profile that cannot be used; the message names the profile and the key."""


@dataclass(frozen=True)
class InputMap:
    """One input of the estimator, from one message of the car."""

    kind: str  # one of KINDS
    message: str
    signals: tuple[str, ...]  # FL FR RL RR, or one signal shared by the four wheels
    unit: str
    checks: tuple[str, ...] = ()
    # shared signal: the part of it each wheel sees, FL FR RL RR (a brake gain per axle in
    # N m/bar for a pressure; a torque split for a torque, with the ratio folded in)
    share: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    counter: tuple[str, ...] = ()  # counter signal(s), low bits first; () = the DBC's COUNTER
    invalid_when: tuple[tuple[str, int], ...] = ()  # flag signal = value: input not available
    reverse_when: tuple[tuple[str, int], ...] = ()  # flag signal = value: the car reverses
    invalid_raw: tuple[int, ...] = ()  # raw values that mean "not available"
    cycle_time: float | None = None  # s; None: the DBC's GenMsgCycleTime, else measured
    # drive_torque: where the signal's torque acts ("wheels", "crank", "percent" of a
    # reference) and how it reaches the wheels (docs/vehicles.md#drive-torque)
    at: str = "wheels"
    driveline: DrivelineParams | None = None  # crank and percent: ratio, efficiency, delay
    signal_refs: tuple[tuple[str, SignalRef], ...] = ()  # (role, signal): engine_speed ...
    # brake: conditions that make the brake torque unknown (the ESC brakes on its own: the
    # cruise control's brake, an ABS modulating the wheels), each a flag = raw value
    # (flag, raw value, what it reports: pedal, abs, esc; the plant raises it on that event)
    unknown_when: tuple[tuple[SignalRef, int, str], ...] = ()
    unknown_hold: float = 0.5  # s after the last such flag before the brake is known again
    # unit "raw": the signal's value to bar (a calibration); None: uncalibrated, the brake is
    # known only while its pedal flag says released (and then it is zero)
    raw_scale: float | None = None
    # acceleration: m/s^2 added after the sign (the sensor's known zero error)
    offset: float = 0.0

    @property
    def shared(self) -> bool:
        return len(self.signals) == 1


@dataclass(frozen=True)
class SignalRef:
    """One more signal an input needs, from any of the car's messages."""

    message: str
    signal: str
    checks: tuple[str, ...] = ()


@dataclass(frozen=True)
class VehicleParams:
    rolling_radius: tuple[float, float] = (0.3, 0.3)  # m, front and rear axle
    wheel_load: tuple[float, float] = (4000.0, 4000.0)  # N on one wheel, front and rear
    wheel_inertia: float = 1.0  # kg m^2
    drag: float | None = None  # Cx, N s^2/m^2 of the car (0.5 rho cd A); None: the observers'
    rolling_resistance: float = 0.0  # N, the four tires': in the forces, not in M a + drag


@dataclass(frozen=True)
class VehicleProfile:
    name: str
    description: str
    dbc: str  # an opendbc DBC name, or a path (relative to the profile file, made absolute)
    inputs: dict[str, InputMap]  # by kind; a kind not here is not available on this car
    vehicle: VehicleParams = VehicleParams()
    estimates_base_id: int | None = None  # frame ID of the first estimate message; None: ours
    own_network: bool = False  # the project's network (AUTOSAR E2E profile 2, its own DBC)
    # (estimate message, s): its cycle on this bus where not the DBC's (a car's bus carries
    # 10-20 ms; the daemon computes at 1 kHz all the same)
    estimate_cycles: tuple[tuple[str, float], ...] = ()

    @property
    def has_torque(self) -> bool:
        """Whether the wheel torque is known: a drive torque and a brake input."""
        return "drive_torque" in self.inputs and (
            "brake_pressure" in self.inputs or "brake_torque" in self.inputs)

    def can_estimate(self) -> list[str]:
        """What this profile's inputs allow, one phrase each (``tireobs-can vehicles``)."""
        out = ["vehicle speed and slips from the wheel speeds"]
        accel = self.inputs.get("acceleration")
        if accel is not None:
            out.append(f"the speed while every wheel slips (locked, spinning), from the "
                       f"accelerometer ({accel.message}.{accel.signals[0]})")
        if not self.has_torque:
            return out
        if accel is not None:
            out.append("the forces checked against the accelerometer: their sum and M a + drag "
                       "(no force VALID where they disagree beyond 600 N + 15 % of M a)")
        drive = self.inputs["drive_torque"]
        how = {"wheels": "the torque at the wheels", "crank": "the crank torque",
               "percent": "the percent torque of a reference"}[drive.at]
        dl = drive.driveline
        if dl is not None:
            lock = ("the turbine speed" if dl.turbine else "the gear ratios" if dl.gear_ratios
                    else f"above {dl.lock_speed:g} m/s")
            how += (f" through the measured ratio (efficiency {dl.efficiency:g}, "
                    f"{dl.delay * 1e3:.0f} ms late; converter locked: {lock})")
        out.append(f"tire forces from {how}")
        return out

    def cannot_estimate(self) -> list[str]:
        if not self.has_torque:
            missing = [k for k in ("drive_torque", "brake_pressure") if k not in self.inputs
                       and not (k == "brake_pressure" and "brake_torque" in self.inputs)]
            return [f"tire forces (no {' and no '.join(m.replace('_', ' ') for m in missing)} "
                    "on this bus): sent as the invalid value, health STALE"]
        out = []
        if "acceleration" not in self.inputs:
            out.append("the speed while every wheel slips (no accelerometer mapped): "
                       "dead-reckoned, not valid")
        brake = self.inputs.get("brake_pressure") or self.inputs["brake_torque"]
        uncalibrated = brake.unit == "raw" and brake.raw_scale is None
        if uncalibrated:
            out.append("tire forces while braking (an uncalibrated pressure: known only "
                       "released; tireobs-can calibrate gives it its scale)")
        said = {"pedal": "the pedal is pressed", "abs": "the ABS modulates",
                "esc": "the ESC or the cruise control brakes"}
        for ref, _, means in brake.unknown_when:
            if means != "pedal":  # (a pedal flag counts only for an uncalibrated pressure)
                out.append(f"tire forces while {said[means]} ({ref.message}.{ref.signal}), and "
                           f"{brake.unknown_hold * 1e3:.0f} ms after")
        dl = self.inputs["drive_torque"].driveline
        if dl is not None:
            out.append("tire forces while shifting, in neutral, with the converter slipping "
                       f"or below the driven wheels' {dl.min_speed:g} m/s")
        return out


def _pair(value: Any, key: str) -> tuple[float, float]:
    """One positive number for both axles, or [front, rear]."""
    if isinstance(value, list):
        if len(value) != 2:
            raise ConfigError(f"{key}: expected one number or [front, rear]")
        return (number(value[0], key, positive=True), number(value[1], key, positive=True))
    x = number(value, key, positive=True)
    return (x, x)


def _names(value: Any, key: str) -> tuple[str, ...]:
    if isinstance(value, str) and value:
        return (value,)
    if isinstance(value, list) and value and all(isinstance(v, str) and v for v in value):
        return tuple(value)
    raise ConfigError(f"{key}: expected a signal name or a list of them")


def _flags(value: Any, key: str) -> tuple[tuple[str, int], ...]:
    """``{signal: raw value}``: the flag signals and the raw value that raises each."""
    if not isinstance(value, dict):
        raise ConfigError(f"{key}: expected a mapping of signal: raw value")
    out = []
    for sig, v in value.items():
        if isinstance(v, bool) or not isinstance(v, int):
            raise ConfigError(f"{key}.{sig}: expected an integer raw value, got {v!r}")
        out.append((str(sig), v))
    return tuple(out)


_INPUT_KEYS = {"message", "signals", "signal", "unit", "checks", "brake_gain", "split", "ratio",
               "counter", "invalid_when", "reverse_when", "invalid_raw", "cycle_ms"}
_DRIVE_KEYS = {"at", "efficiency", "engine_inertia", "delay_ms", "gear_ratios", "lock_speed",
               "lock_slip", "ratio_tolerance", "steady_ms", "min_speed", *RATIO_SIGNALS}
_BRAKE_KEYS = {"unknown_when", "unknown_hold_ms", "raw_scale"}
_ACCEL_KEYS = {"sign", "offset"}


def _signal_ref(raw: Any, key: str, extra: frozenset[str] | set[str] = frozenset()
                ) -> SignalRef:
    raw = mapping(raw, key, {"message", "signal", "checks", *extra})
    for k in ("message", "signal"):
        if not isinstance(raw.get(k), str) or not raw[k]:
            raise ConfigError(f"{key}.{k}: expected a name")
    checks = raw.get("checks", [])
    if not isinstance(checks, list) or any(c not in ("checksum", "counter") for c in checks):
        raise ConfigError(f"{key}.checks: expected a list of checksum, counter")
    return SignalRef(raw["message"], raw["signal"], tuple(checks))


def _raw_int(value: Any, key: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(f"{key}: expected an integer raw value, got {value!r}")
    return value


def _drive(raw: dict[str, Any], key: str, share: tuple[float, ...], shared: bool
           ) -> tuple[str, DrivelineParams | None, tuple[tuple[str, SignalRef], ...]]:
    """``at`` and, for a crank or percent torque, its driveline and its other signals."""
    at = raw.get("at", "wheels")
    if at not in TORQUE_AT:
        raise ConfigError(f"{key}.at: {at!r} is not one of {', '.join(TORQUE_AT)}")
    if at == "wheels":
        for k in _DRIVE_KEYS - {"at"}:
            if k in raw:
                raise ConfigError(f"{key}.{k}: only for a crank or percent torque (at: crank)")
        return at, None, ()
    if not shared:
        raise ConfigError(f"{key}.signal: a crank torque is one signal, split over the wheels")
    if "ratio" in raw:
        raise ConfigError(f"{key}.ratio: a crank torque's ratio is measured (engine speed over "
                          "the driven wheels'); give gear_ratios to check it")
    if "engine_speed" not in raw:
        raise ConfigError(f"{key}.engine_speed: a crank torque needs the engine speed (rpm)")
    if (at == "percent") != ("reference" in raw):
        raise ConfigError(f"{key}.reference: a percent torque, and only it, needs the "
                          "reference torque (N m)")
    refs = []
    gear: tuple[int, ...] = ()
    for role in RATIO_SIGNALS:
        if role in raw:
            refs.append((role, _signal_ref(raw[role], f"{key}.{role}",
                                           {"forward"} if role == "gear" else set())))
    if "gear" in raw:
        fwd = raw["gear"].get("forward")
        if not isinstance(fwd, list) or not fwd:
            raise ConfigError(f"{key}.gear.forward: expected the raw values of the forward "
                              "gears")
        gear = tuple(_raw_int(v, f"{key}.gear.forward") for v in fwd)
    ratios = raw.get("gear_ratios", [])
    if not isinstance(ratios, list):
        raise ConfigError(f"{key}.gear_ratios: expected a list of overall ratios")
    lock = number(raw.get("lock_speed", 0.0), f"{key}.lock_speed", 0.0, 100.0)
    if not ("turbine_speed" in raw or ratios or lock > 0.0):
        raise ConfigError(f"{key}: a crank torque needs to know when the converter (or "
                          "clutch) is locked: turbine_speed, gear_ratios or lock_speed")
    if sum(share) > 1.0 + 1e-9:
        raise ConfigError(f"{key}.split: the parts of the torque at the wheels sum to more "
                          "than 1")
    d = DrivelineParams()
    params = DrivelineParams(
        efficiency=number(raw.get("efficiency", d.efficiency), f"{key}.efficiency", 0.3, 1.0),
        engine_inertia=number(raw.get("engine_inertia", d.engine_inertia),
                              f"{key}.engine_inertia", 0.0, 2.0),
        delay=number(raw.get("delay_ms", 0.0), f"{key}.delay_ms", 0.0, 500.0) / 1e3,
        percent=at == "percent", forward=gear,
        gear_ratios=tuple(number(g, f"{key}.gear_ratios", positive=True) for g in ratios),
        turbine="turbine_speed" in raw, lock_speed=lock,
        lock_slip=number(raw.get("lock_slip", d.lock_slip), f"{key}.lock_slip", 0.0, 0.5),
        ratio_tolerance=number(raw.get("ratio_tolerance", d.ratio_tolerance),
                               f"{key}.ratio_tolerance", 0.001, 0.2),
        steady_time=number(raw.get("steady_ms", d.steady_time * 1e3), f"{key}.steady_ms",
                           0.0, 2000.0) / 1e3,
        min_speed=number(raw.get("min_speed", d.min_speed), f"{key}.min_speed", 0.1, 50.0))
    return at, params, tuple(refs)


FLAG_MEANS = ("pedal", "abs", "esc")


def _brake(raw: dict[str, Any], kind: str, key: str
           ) -> tuple[tuple[tuple[SignalRef, int, str], ...], float, float | None]:
    """A brake input's unknown-when flags, their hold and a raw signal's scale."""
    if kind not in ("brake_pressure", "brake_torque"):
        for k in _BRAKE_KEYS:
            if k in raw:
                raise ConfigError(f"{key}.{k}: only for a brake input")
        return (), 0.5, None
    flags = raw.get("unknown_when", [])
    if not isinstance(flags, list):
        raise ConfigError(f"{key}.unknown_when: expected a list of "
                          "{message, signal, value}")
    unknown = []
    for i, f in enumerate(flags):
        k = f"{key}.unknown_when[{i}]"
        ref = _signal_ref(f, k, {"value", "means"})
        if f.get("means") not in FLAG_MEANS:
            raise ConfigError(f"{k}.means: what the flag reports, one of "
                              f"{', '.join(FLAG_MEANS)}")
        unknown.append((ref, _raw_int(f.get("value", 1), f"{k}.value"), f["means"]))
    hold = number(raw.get("unknown_hold_ms", 500.0), f"{key}.unknown_hold_ms", 0.0,
                  5000.0) / 1e3
    scale = None
    if raw.get("unit") == "raw":
        if "raw_scale" in raw:
            scale = number(raw["raw_scale"], f"{key}.raw_scale", positive=True)
        elif not any(means == "pedal" for *_, means in unknown):
            raise ConfigError(f"{key}.raw_scale: a pressure without a unit needs its scale, "
                              "bar per unit of the signal (a calibration), or a pedal flag in "
                              "unknown_when (the brake known only while released)")
    elif "raw_scale" in raw:
        raise ConfigError(f"{key}.raw_scale: only for unit raw")
    return tuple(unknown), hold, scale


def _input(kind: str, raw: Any, key: str) -> InputMap:
    raw = mapping(raw, key, _INPUT_KEYS | _DRIVE_KEYS | _BRAKE_KEYS | _ACCEL_KEYS)
    if not isinstance(raw.get("message"), str) or not raw["message"]:
        raise ConfigError(f"{key}.message: expected the message's name")
    if ("signals" in raw) == ("signal" in raw):
        raise ConfigError(f"{key}: give either signals (one per wheel) or signal (shared)")
    if "signals" in raw:
        sigs = mapping(raw["signals"], f"{key}.signals", set(WHEELS))
        missing = [w for w in WHEELS if w not in sigs]
        if missing:
            raise ConfigError(f"{key}.signals.{missing[0]}: missing")
        signals = tuple(_names(sigs[w], f"{key}.signals.{w}")[0] for w in WHEELS)
    else:
        signals = _names(raw["signal"], f"{key}.signal")[:1]
    unit = raw.get("unit")
    if unit not in UNITS[kind]:
        raise ConfigError(f"{key}.unit: {unit!r} is not one of {', '.join(UNITS[kind])}")
    checks = raw.get("checks", [])
    if not isinstance(checks, list) or any(c not in CHECKS for c in checks):
        raise ConfigError(f"{key}.checks: expected a list of {', '.join(CHECKS)}")
    share = (1.0, 1.0, 1.0, 1.0)
    if kind == "brake_pressure" and len(signals) == 1:
        if "brake_gain" not in raw:
            raise ConfigError(f"{key}.brake_gain: a shared pressure needs the brake gain per "
                              "axle, N m/bar [front, rear]")
        f, r = _pair(raw["brake_gain"], f"{key}.brake_gain")
        share = (f, f, r, r)
    elif kind in ("brake_torque", "drive_torque") and len(signals) == 1:
        split = raw.get("split")
        if not isinstance(split, list) or len(split) != 4:
            raise ConfigError(f"{key}.split: a shared torque needs its split FL FR RL RR")
        ratio = number(raw.get("ratio", 1.0), f"{key}.ratio", positive=True)
        s = [number(x, f"{key}.split", 0.0, 1.0) for x in split]
        share = (s[0] * ratio, s[1] * ratio, s[2] * ratio, s[3] * ratio)
    else:
        for k in ("brake_gain", "split", "ratio"):
            if k in raw:
                raise ConfigError(f"{key}.{k}: only for one signal shared by the wheels")
    offset = 0.0
    if kind == "acceleration":
        if len(signals) != 1:
            raise ConfigError(f"{key}.signal: the car's one longitudinal acceleration")
        sign = raw.get("sign", 1)
        if sign not in (1, -1):
            raise ConfigError(f"{key}.sign: 1 (braking reads negative) or -1 (it reads "
                              f"positive), got {sign!r}")
        share = (sign * ACCEL_TO_MS2[unit],) * 4
        offset = number(raw.get("offset", 0.0), f"{key}.offset", -5.0, 5.0)
    else:
        for k in _ACCEL_KEYS:
            if k in raw:
                raise ConfigError(f"{key}.{k}: only for the acceleration")
    invalid_raw = raw.get("invalid_raw", [])
    if not isinstance(invalid_raw, list) or any(
            isinstance(x, bool) or not isinstance(x, int) for x in invalid_raw):
        raise ConfigError(f"{key}.invalid_raw: expected a list of integers")
    cycle = raw.get("cycle_ms")
    at, driveline, refs = (_drive(raw, key, share, len(signals) == 1) if kind == "drive_torque" else
                           ("wheels", None, ()))
    if kind != "drive_torque":
        for k in _DRIVE_KEYS:
            if k in raw:
                raise ConfigError(f"{key}.{k}: only for the drive torque")
    unknown, hold, raw_scale = _brake(raw, kind, key)
    return InputMap(
        kind, raw["message"], signals, unit, tuple(checks), share,
        _names(raw["counter"], f"{key}.counter") if "counter" in raw else (),
        _flags(raw.get("invalid_when", {}), f"{key}.invalid_when"),
        _flags(raw.get("reverse_when", {}), f"{key}.reverse_when"),
        tuple(invalid_raw),
        None if cycle is None else number(cycle, f"{key}.cycle_ms", positive=True) / 1e3,
        at, driveline, refs, unknown, hold, raw_scale, offset)


_TOP_KEYS = {"name", "description", "dbc", "inputs", "vehicle", "estimates_base_id",
             "own_network", "estimate_cycle_ms"}
ESTIMATES = ("TireForces", "VehicleSpeedEst", "EstimatorStatus", "EstimatorDiag", "RoadGrip",
             "GripFront", "GripRear")


def parse_profile(raw: Any, source: str) -> VehicleProfile:
    """A :class:`VehicleProfile` from a mapping; errors name ``source`` and the key."""
    try:
        raw = mapping(raw, "profile", _TOP_KEYS)
        for k in ("name", "dbc"):
            if not isinstance(raw.get(k), str) or not raw[k]:
                raise ConfigError(f"{k}: expected a name")
        inputs_raw = mapping(raw.get("inputs"), "inputs", set(KINDS))
        inputs = {k: _input(k, v, f"inputs.{k}") for k, v in inputs_raw.items() if v is not None}
        if "wheel_speed" not in inputs:
            raise ConfigError("inputs.wheel_speed: missing (the one input the estimator needs)")
        if inputs["wheel_speed"].shared:
            raise ConfigError("inputs.wheel_speed.signals: one signal per wheel is needed")
        if "brake_pressure" in inputs and "brake_torque" in inputs:
            raise ConfigError("inputs: brake_pressure or brake_torque, not both")
        veh = mapping(raw.get("vehicle") or {}, "vehicle",
                      {"rolling_radius", "wheel_load", "wheel_inertia", "drag",
                       "rolling_resistance"})
        d = VehicleParams()
        params = VehicleParams(
            _pair(veh.get("rolling_radius", list(d.rolling_radius)), "vehicle.rolling_radius"),
            _pair(veh.get("wheel_load", list(d.wheel_load)), "vehicle.wheel_load"),
            number(veh.get("wheel_inertia", d.wheel_inertia), "vehicle.wheel_inertia",
                   positive=True),
            number(veh["drag"], "vehicle.drag", 0.0, 10.0) if "drag" in veh else None,
            number(veh.get("rolling_resistance", 0.0), "vehicle.rolling_resistance", 0.0,
                   5000.0))
        base = raw.get("estimates_base_id")
        if base is not None and (isinstance(base, bool) or not isinstance(base, int)
                                 or not 0 <= base <= 0x7F0):
            raise ConfigError(f"estimates_base_id: expected a standard ID 0..0x7F0, got {base!r}")
        own = raw.get("own_network", False)
        if not isinstance(own, bool):
            raise ConfigError(f"own_network: expected true or false, got {own!r}")
        for kind, m in inputs.items():
            if ("e2e" in m.checks) != own:
                raise ConfigError(f"inputs.{kind}.checks: e2e (AUTOSAR profile 2) is the "
                                  "project's own network's, and always checked there")
        cycles = mapping(raw.get("estimate_cycle_ms") or {}, "estimate_cycle_ms",
                         set(ESTIMATES))
        estimate_cycles = tuple((n, number(ms, f"estimate_cycle_ms.{n}", 1.0, 10000.0) / 1e3)
                                for n, ms in cycles.items())
        return VehicleProfile(raw["name"], str(raw.get("description", "")), raw["dbc"], inputs,
                              params, base, own, estimate_cycles)
    except ProfileError:
        raise
    except TireobsError as err:
        raise ProfileError(f"{source}: {err}") from None
