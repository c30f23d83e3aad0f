"""Estimator configuration: ``load_config(path) -> Config``, validated once (adapter: reads YAML).

The file holds any of the :class:`ObserverParams` fields at the top level or under ``observer:``,
plus ``brake_gain`` (N m/bar), ``fixed_point`` (bool) and the daemon's settings under
``service:`` (:class:`ServiceConfig`). Unknown keys, wrong types and impossible values are errors
that name the key.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import yaml

from tireobs_can.observer import ObserverParams


class ConfigError(ValueError):
    """A configuration that cannot be used; the message names the key."""


@dataclass(frozen=True)
class ServiceConfig:
    """The estimator daemon: its bus, its tick and its real-time requests."""

    interface: str = "socketcan"  # any python-can interface ("virtual" for in-process use)
    channel: str = "vcan0"
    dbc: str | None = None  # None: the DBC shipped with the package
    tick_rate: float = 1000.0  # Hz
    rt_priority: int = 50  # SCHED_FIFO priority asked for (0: do not ask)
    lock_memory: bool = True  # mlockall when permitted
    spin: float = 0.0  # s busy-waited before each deadline (trades CPU for jitter)
    stale_cycles: float = 10.0  # an input is stale after this many of its DBC cycles (>= 50 ms)
    log_interval: float = 10.0  # s between statistics lines in the log
    bus_give_up: float = 60.0  # s without a usable bus before the daemon exits (code 5)
    compiled_kernel: bool = True  # observers in C when built (same numbers); false: Python
    receive_at_tick: bool = True  # read the socket at each tick (else also while waiting)
    phase_lock: bool = True  # move the tick grid to just after the WheelSpeeds arrivals
    phase_margin: float = 0.0001  # s, least time from a WheelSpeeds arrival to its tick


@dataclass(frozen=True)
class Config:
    observer: ObserverParams = field(default_factory=ObserverParams)
    brake_gain: float = 25.0
    fixed_point: bool = False
    service: ServiceConfig = field(default_factory=ServiceConfig)


def _parse_service(raw: Any, source: str) -> ServiceConfig:
    if not isinstance(raw, dict):
        raise ConfigError(f"{source}: service: expected a mapping")
    kinds = {f.name: f.type for f in fields(ServiceConfig)}
    values: dict[str, Any] = {}
    for key, value in raw.items():
        kind = kinds.get(key)
        where = f"{source}: service.{key}"
        if kind is None:
            raise ConfigError(f"{where}: unknown key")
        if kind == "bool":
            if not isinstance(value, bool):
                raise ConfigError(f"{where}: expected true or false, got {value!r}")
        elif kind in ("str", "str | None"):
            if not (isinstance(value, str) and value) and not (value is None and "None" in kind):
                raise ConfigError(f"{where}: expected a name, got {value!r}")
        elif kind == "int":
            if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= 99:
                raise ConfigError(f"{where}: expected an integer 0..99, got {value!r}")
        else:
            may_be_zero = key in ("spin", "phase_margin")
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
                    math.isfinite(value) and (value > 0 or (may_be_zero and value == 0))):
                raise ConfigError(f"{where}: expected a positive number, got {value!r}")
            value = float(value)
        values[key] = value
    return ServiceConfig(**values)


# Fields that may be zero or negative; every other number must be positive.
_SIGNED = {"viscous", "theta1_init", "q1", "q2"}


def parse_config(raw: Any, source: str = "config") -> Config:
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise ConfigError(f"{source}: expected a mapping of settings")
    raw = dict(raw)
    obs_raw = raw.pop("observer", {}) or {}
    service = _parse_service(raw.pop("service", {}) or {}, source)
    if not isinstance(obs_raw, dict):
        raise ConfigError(f"{source}: observer: expected a mapping")
    names = {f.name for f in fields(ObserverParams)}
    values: dict[str, float] = {}
    top: dict[str, Any] = {}
    for key, value in [*raw.items(), *obs_raw.items()]:
        if key in names:
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ConfigError(f"{source}: {key}: expected a number, got {value!r}")
            x = float(value)
            if not math.isfinite(x) or (key not in _SIGNED and x <= 0.0) or (
                    key in ("viscous", "q1", "q2") and x < 0.0):
                raise ConfigError(f"{source}: {key}: {value!r} is not a possible value")
            values[key] = x
        elif key in ("brake_gain", "fixed_point") and key in raw:
            top[key] = value
        else:
            raise ConfigError(f"{source}: {key}: unknown key")
    params = replace(ObserverParams(), **values)
    if params.theta2_min >= params.theta2_max:
        raise ConfigError(f"{source}: theta2_min: must be below theta2_max")
    gain = top.get("brake_gain", 25.0)
    if isinstance(gain, bool) or not isinstance(gain, (int, float)) or not gain > 0:
        raise ConfigError(f"{source}: brake_gain: expected a positive number, got {gain!r}")
    fixed = top.get("fixed_point", False)
    if not isinstance(fixed, bool):
        raise ConfigError(f"{source}: fixed_point: expected true or false, got {fixed!r}")
    return Config(params, float(gain), fixed, service)


def load_config(path: str | Path | None) -> Config:
    if path is None:
        return Config()
    try:
        text = Path(path).read_text()
    except OSError as err:
        raise ConfigError(f"{path}: cannot read config ({err.strerror})") from err
    try:
        raw = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise ConfigError(f"{path}: not valid YAML ({str(err).splitlines()[0]})") from err
    return parse_config(raw, str(path))
