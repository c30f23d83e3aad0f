"""Checks of settings against their dataclass: one set of rules for YAML files and Python values.

The configuration (:mod:`tireobs_can.config`), the observer parameters and the plant's scenarios
all take a mapping of named values; these helpers check it and raise the caller's error class
with a message that names the key (``observer.mass: 0 is not a possible value``).
"""

from __future__ import annotations

import math
from dataclasses import fields
from typing import Any

from tireobs_can.errors import ConfigError, TireobsError


def number(value: Any, key: str, lo: float | None = None, hi: float | None = None, *,
           positive: bool = False, error: type[TireobsError] = ConfigError) -> float:
    """A finite number (not a bool) inside [lo, hi], and above 0 if ``positive``."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise error(f"{key}: expected a number, got {value!r}")
    x = float(value)
    if not math.isfinite(x) or (positive and x <= 0.0):
        raise error(f"{key}: {value!r} is not a possible value")
    if (lo is not None and x < lo) or (hi is not None and x > hi):
        raise error(f"{key}: {x} is outside [{lo}, {hi}]")
    return x


def mapping(value: Any, key: str, allowed: set[str], *,
            error: type[TireobsError] = ConfigError) -> dict[str, Any]:
    """A mapping whose keys are all ``allowed``; the first unknown key is named."""
    if not isinstance(value, dict):
        raise error(f"{key}: expected a mapping, got {type(value).__name__}")
    unknown = sorted(set(value) - allowed)
    if unknown:
        raise error(f"{key}.{unknown[0]}: unknown key")
    return value


def field_names(cls: type) -> set[str]:
    return {f.name for f in fields(cls)}


def build(cls: type, raw: Any, key: str, *, error: type[TireobsError] = ConfigError) -> Any:
    """``cls(**raw)`` after checking the keys; the dataclass checks its own values (in
    ``__post_init__``) and its message is prefixed with ``key``."""
    values = mapping(raw if raw is not None else {}, key, field_names(cls), error=error)
    try:
        return cls(**values)
    except TireobsError as err:
        raise error(f"{key}.{err}") from None
