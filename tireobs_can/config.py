"""Estimator configuration: ``load_config(path) -> Config``, validated once (adapter: reads YAML).

The file holds any of the :class:`ObserverParams` fields at the top level or under ``observer:``,
plus ``brake_gain`` (N m/bar), ``fixed_point`` (bool) and the daemon's settings under
``service:`` (:class:`ServiceConfig`). Unknown keys, wrong types and impossible values are errors
that name the key.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass, field, fields, replace
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

from tireobs_can.core.params import DEFAULT_BRAKE_GAIN, ObserverParams
from tireobs_can.errors import ConfigError, TireobsError
from tireobs_can.fields import build, field_names, mapping, number
from tireobs_can.protocol.profile import ProfileError, VehicleProfile, parse_profile

CLOCKS = ("monotonic", "bus")  # ServiceConfig.clock
# ServiceConfig numbers that may be zero; every other one must be positive.
_MAY_BE_ZERO = frozenset({"spin", "phase_margin"})


@dataclass(frozen=True)
class ServiceConfig:
    """The estimator daemon: its bus, its tick and its real-time requests."""

    interface: str = "socketcan"  # any python-can interface ("virtual" for in-process use)
    channel: str = "vcan0"
    dbc: str | None = None  # None: the DBC shipped with the package
    vehicle: str | None = None  # vehicle profile, shipped name or YAML file; None: our network
    base_id: int | None = None  # first estimate frame ID; None: the profile's (else the DBC's)
    tick_rate: float = 1000.0  # Hz
    rt_priority: int = 50  # SCHED_FIFO priority asked for (0: do not ask)
    lock_memory: bool = True  # mlockall when permitted
    spin: float = 0.0  # s busy-waited before each deadline (trades CPU for jitter)
    stale_cycles: float = 10.0  # an input is stale after this many of its DBC cycles (>= 50 ms)
    log_interval: float = 10.0  # s between statistics lines in the log
    bus_give_up: float = 60.0  # s without a usable bus before the daemon exits (code 5)
    compiled_kernel: bool = True  # observers in C when built (same numbers); false: Python
    # the whole tick in C where it can run (our network on a socket: daemon/ctick.py; the same
    # frames); false: the Python tick
    c_tick: bool = True
    receive_at_tick: bool = True  # read the socket at each tick (else also while waiting)
    phase_lock: bool = True  # move the tick grid to just after the WheelSpeeds arrivals
    phase_margin: float = 0.0001  # s, least time from a WheelSpeeds arrival to its tick
    # "monotonic": real time (production); "bus": a lockstep test run, the ticks paced by the
    # plant's BenchSync frames (tireobs-plant --lockstep; docs/can.md#lockstep)
    clock: str = "monotonic"
    # Where the estimates go: None, the input channel (on a car's bus only with
    # transmit_on_car_bus: a prototype on a production car's powertrain bus must not transmit
    # there unless asked); a channel name, a second bus of the same interface (a second CAN,
    # a vcan bridged to the controller); "none", nowhere (listen-only).
    output_channel: str | None = None
    transmit_on_car_bus: bool = False

    def __post_init__(self) -> None:
        for f in fields(self):
            key, value = f.name, getattr(self, f.name)
            if f.type == "bool":
                if not isinstance(value, bool):
                    raise ConfigError(f"{key}: expected true or false, got {value!r}")
            elif key == "clock":
                if value not in CLOCKS:
                    raise ConfigError(f"clock: expected one of {', '.join(CLOCKS)}, got {value!r}")
            elif f.type in ("str", "str | None"):
                if not (isinstance(value, str) and value) and not (
                        value is None and "None" in f.type):
                    raise ConfigError(f"{key}: expected a name, got {value!r}")
            elif f.type == "int":
                if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= 99:
                    raise ConfigError(f"{key}: expected an integer 0..99, got {value!r}")
            elif f.type == "int | None":
                if value is not None and (isinstance(value, bool) or not isinstance(value, int)
                                          or not 0 <= value <= 0x7F0):
                    raise ConfigError(f"{key}: expected a standard frame ID, got {value!r}")
            else:
                x = number(value, key, 0.0, positive=key not in _MAY_BE_ZERO)
                object.__setattr__(self, key, x)


@dataclass(frozen=True)
class Config:
    observer: ObserverParams = field(default_factory=ObserverParams)
    brake_gain: float = DEFAULT_BRAKE_GAIN  # N m per bar
    fixed_point: bool = False
    service: ServiceConfig = field(default_factory=ServiceConfig)

    def __post_init__(self) -> None:
        object.__setattr__(self, "brake_gain",
                           number(self.brake_gain, "brake_gain", positive=True))
        if not isinstance(self.fixed_point, bool):
            raise ConfigError(f"fixed_point: expected true or false, got {self.fixed_point!r}")


def parse_config(raw: Any, source: str = "config") -> Config:
    """A :class:`Config` from a mapping (as read from YAML); errors name ``source`` and key."""
    params_keys = field_names(ObserverParams)
    try:
        if not isinstance(raw, dict | None):
            raise ConfigError("expected a mapping of settings")
        raw = dict(raw or {})
        unknown = sorted(set(raw) - params_keys - {"observer", "service", "brake_gain",
                                                   "fixed_point"})
        if unknown:
            raise ConfigError(f"{unknown[0]}: unknown key")
        obs = mapping(raw.get("observer") or {}, "observer", params_keys)
        top = {k: v for k, v in raw.items() if k in params_keys}
        merged = {**top, **obs}  # observer: wins over the top level
        if ("p1" in merged or "p2" in merged) and "pole_floor" not in merged:
            # poles set by hand are used at every measured interval (docs/observer.md, D14)
            d = ObserverParams()
            merged["pole_floor"] = number(merged.get("p1", d.p1), "p1") + number(
                merged.get("p2", d.p2), "p2")
        params = ObserverParams(**merged)
        service = build(ServiceConfig, raw.get("service") or {}, "service")
        return Config(params, raw.get("brake_gain", DEFAULT_BRAKE_GAIN),
                      raw.get("fixed_point", False), service)
    except TireobsError as err:
        raise ConfigError(f"{source}: {err}") from None


def read_yaml(path: str | Path, what: str, error: type[TireobsError] = ConfigError) -> Any:
    """The parsed YAML of a file; an unreadable or malformed file is one ``error`` line."""
    try:
        text = Path(path).read_text()
    except OSError as err:
        raise error(f"{path}: cannot read {what} ({err.strerror})") from err
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)  # where the parser gave up: file:line
        where = f"{path}:{mark.line + 1}" if mark is not None else str(path)
        problem = getattr(err, "problem", None) or str(err).splitlines()[0]
        raise error(f"{where}: not valid YAML ({problem})") from err


def load_config(path: str | Path | None) -> Config:
    if path is None:
        return Config()
    return parse_config(read_yaml(path, "config"), str(path))


DEFAULT_PROFILE = "tireobs"


def shipped_profiles() -> dict[str, Path]:
    """The vehicle profiles shipped with the package, by name."""
    folder = Path(str(resources.files("tireobs_can") / "vehicles"))
    return {p.stem: p for p in sorted(folder.glob("*.yaml"))}


def load_profile(name_or_path: str | None) -> VehicleProfile:
    """A shipped profile by name, or a profile file (YAML); None: the project's own network.
    A DBC path in a profile file is taken relative to that file. A file with ``base: NAME``
    (a shipped profile or another file) is an overlay: its keys over the base's, mappings
    merged key by key (what ``tireobs-can calibrate`` writes)."""
    name = name_or_path or DEFAULT_PROFILE
    path = _profile_path(name)
    return parse_profile(_profile_raw(path), str(path))


def _profile_path(name: str, overlay: Path | None = None) -> Path:
    shipped = shipped_profiles()
    path = shipped.get(name) or (overlay.parent / name if overlay is not None else Path(name))
    if name not in shipped and not path.is_file():
        close = difflib.get_close_matches(name, list(shipped), n=2)
        hint = f"did you mean {' or '.join(close)}? " if close else ""
        where = f"{overlay}: base: " if overlay is not None else ""
        raise ProfileError(f"{where}{name}: no shipped vehicle profile of that name ({hint}"
                           f"shipped: {', '.join(shipped)}) and no such file")
    return path


def _profile_raw(path: Path, depth: int = 0) -> Any:
    """A profile file's mapping, its overlays resolved, its DBC path made absolute."""
    raw = read_yaml(path, "vehicle profile", ProfileError)
    if not isinstance(raw, dict):
        return raw
    if "base" in raw:
        base = raw["base"]
        if not isinstance(base, str) or not base:
            raise ProfileError(f"{path}: base: expected a profile's name or file")
        if depth >= 4:
            raise ProfileError(f"{path}: base: overlays more than 4 deep")
        merged = _merged(_profile_raw(_profile_path(base, path), depth + 1),
                         {k: v for k, v in raw.items() if k != "base"})
        if "dbc" in raw:
            merged["dbc"] = _dbc_of(raw, path)
        return merged
    if "dbc" in raw:
        raw["dbc"] = _dbc_of(raw, path)
    return raw


def _dbc_of(raw: dict[str, Any], path: Path) -> Any:
    """A DBC file named relative to its profile's file, made absolute (a shipped profile of our
    own network names the package's DBC; an opendbc name is not a file)."""
    dbc = raw["dbc"]
    if not isinstance(dbc, str) or not dbc.lower().endswith(".dbc") or Path(dbc).is_absolute():
        return dbc
    if raw.get("own_network") and path in shipped_profiles().values():
        return dbc
    return str(path.parent / dbc)


def _merged(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in over.items():
        out[k] = _merged(base[k], v) if isinstance(v, dict) and isinstance(
            base.get(k), dict) else v
    return out


def observer_params(params: ObserverParams, profile: VehicleProfile) -> ObserverParams:
    """The observers' parameters for a car: the profile's wheel (one set for the four
    wheels: the mean of the axles)."""
    if profile.own_network:
        return params
    v = profile.vehicle
    load = sum(v.wheel_load) / 2
    return replace(params, radius=sum(v.rolling_radius) / 2, normal_load=load,
                   mass=load / 9.81, inertia=v.wheel_inertia,
                   drag=v.drag / 4 if v.drag is not None else params.drag)
