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

from tireobs_can.errors import ConfigError, TireobsError
from tireobs_can.fields import mapping, number

WHEELS = ("FL", "FR", "RL", "RR")
KINDS = ("wheel_speed", "brake_pressure", "brake_torque", "drive_torque")
# Units a signal may carry, to the estimator's unit (rad/s for angular, m/s for linear speeds).
SPEED_UNITS = {"km/h": 1 / 3.6, "m/s": 1.0, "mph": 0.44704}  # linear: omega = v / radius
ANGULAR_UNITS = {"rad/s": 1.0, "rpm": 2 * 3.141592653589793 / 60}
UNITS = {"wheel_speed": (*SPEED_UNITS, *ANGULAR_UNITS), "brake_pressure": ("bar", "kPa", "MPa"),
         "brake_torque": ("N.m",), "drive_torque": ("N.m",)}
PRESSURE_TO_BAR = {"bar": 1.0, "kPa": 0.01, "MPa": 10.0}
CHECKS = ("checksum", "counter", "e2e")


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

    @property
    def shared(self) -> bool:
        return len(self.signals) == 1


@dataclass(frozen=True)
class VehicleParams:
    rolling_radius: tuple[float, float] = (0.3, 0.3)  # m, front and rear axle
    wheel_load: tuple[float, float] = (4000.0, 4000.0)  # N on one wheel, front and rear
    wheel_inertia: float = 1.0  # kg m^2


@dataclass(frozen=True)
class VehicleProfile:
    name: str
    description: str
    dbc: str  # an opendbc DBC name, or a path (relative to the profile file, made absolute)
    inputs: dict[str, InputMap]  # by kind; a kind not here is not available on this car
    vehicle: VehicleParams = VehicleParams()
    estimates_base_id: int | None = None  # frame ID of the first estimate message; None: ours
    own_network: bool = False  # the project's network (AUTOSAR E2E profile 2, its own DBC)

    @property
    def has_torque(self) -> bool:
        """Whether the wheel torque is known: a drive torque and a brake input."""
        return "drive_torque" in self.inputs and (
            "brake_pressure" in self.inputs or "brake_torque" in self.inputs)

    def can_estimate(self) -> list[str]:
        """What this profile's inputs allow, one phrase each (``tireobs-can vehicles``)."""
        out = ["vehicle speed and slips from the wheel speeds"]
        if self.has_torque:
            out.append("tire forces (wheel torque known)")
        return out

    def cannot_estimate(self) -> list[str]:
        if self.has_torque:
            return []
        missing = [k for k in ("drive_torque", "brake_pressure") if k not in self.inputs
                   and not (k == "brake_pressure" and "brake_torque" in self.inputs)]
        return [f"tire forces (no {' and no '.join(m.replace('_', ' ') for m in missing)} "
                "on this bus): sent as the invalid value, health STALE"]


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


def _input(kind: str, raw: Any, key: str) -> InputMap:
    raw = mapping(raw, key, _INPUT_KEYS)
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
    invalid_raw = raw.get("invalid_raw", [])
    if not isinstance(invalid_raw, list) or any(
            isinstance(x, bool) or not isinstance(x, int) for x in invalid_raw):
        raise ConfigError(f"{key}.invalid_raw: expected a list of integers")
    cycle = raw.get("cycle_ms")
    return InputMap(
        kind, raw["message"], signals, unit, tuple(checks), share,
        _names(raw["counter"], f"{key}.counter") if "counter" in raw else (),
        _flags(raw.get("invalid_when", {}), f"{key}.invalid_when"),
        _flags(raw.get("reverse_when", {}), f"{key}.reverse_when"),
        tuple(invalid_raw),
        None if cycle is None else number(cycle, f"{key}.cycle_ms", positive=True) / 1e3)


_TOP_KEYS = {"name", "description", "dbc", "inputs", "vehicle", "estimates_base_id",
             "own_network"}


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
                      {"rolling_radius", "wheel_load", "wheel_inertia"})
        d = VehicleParams()
        params = VehicleParams(
            _pair(veh.get("rolling_radius", list(d.rolling_radius)), "vehicle.rolling_radius"),
            _pair(veh.get("wheel_load", list(d.wheel_load)), "vehicle.wheel_load"),
            number(veh.get("wheel_inertia", d.wheel_inertia), "vehicle.wheel_inertia",
                   positive=True))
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
        return VehicleProfile(raw["name"], str(raw.get("description", "")), raw["dbc"], inputs,
                              params, base, own)
    except ProfileError:
        raise
    except TireobsError as err:
        raise ProfileError(f"{source}: {err}") from None
