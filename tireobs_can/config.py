"""Estimator configuration: ``load_config(path) -> Config``, validated once (adapter: reads YAML).

The file holds any of the :class:`ObserverParams` fields at the top level or under ``observer:``,
plus ``brake_gain`` (N m/bar) and ``fixed_point`` (bool). Unknown keys, wrong types and
impossible values are errors that name the key.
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
class Config:
    observer: ObserverParams = field(default_factory=ObserverParams)
    brake_gain: float = 25.0
    fixed_point: bool = False


# Fields that may be zero or negative; every other number must be positive.
_SIGNED = {"viscous", "theta1_init", "q1", "q2"}


def parse_config(raw: Any, source: str = "config") -> Config:
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise ConfigError(f"{source}: expected a mapping of settings")
    raw = dict(raw)
    obs_raw = raw.pop("observer", {}) or {}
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
    return Config(params, float(gain), fixed)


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
