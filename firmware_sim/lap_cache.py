"""Precomputed laps kept on disk, so that a slow machine's plant starts at once (adapter).

A lap is a pure function of the scenario (its seed included), of the plant's code and of numpy's
random streams, so it is stored under a hash of all three: an edited scenario or plant is a miss,
never a stale lap. A directory the process cannot write is only a miss too: the lap is computed.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import logging
import os
from pathlib import Path

import numpy as np

from firmware_sim.scenario import Scenario
from firmware_sim.simulate import Sample, Simulation
from tireobs_can.core import tire

log = logging.getLogger("firmware_sim.laps")

KEEP = 16  # laps kept in a directory, the most recently used
_PHYSICS = (*(Path(__file__).parent / n for n in ("scenario.py", "simulate.py", "plant.py",
                                                  "sensors.py", "abs.py")),
            Path(tire.__file__))  # the tires are the core's table (core/tire.py)
_WHEEL_FIELDS = ("wheel_speed", "brake_pressure", "drive_torque", "omega", "force", "slip", "mu",
                 "brake_demand")
_FLAGS = ("abs_active", "esc_active")
_CAR = ("accel", "grade")  # one value per car


@functools.cache
def _physics_digest() -> bytes:
    """The plant's code and numpy's version (read once: a process does not change them)."""
    h = hashlib.sha256(np.__version__.encode())
    for path in _PHYSICS:
        h.update(path.read_bytes())
    return h.digest()


def lap_key(sc: Scenario) -> str:
    h = hashlib.sha256(repr(sc).encode())  # tuples of floats: repr is exact
    h.update(_physics_digest())
    return h.hexdigest()[:24]


def _path(directory: Path, sc: Scenario) -> Path:
    return directory / f"{sc.name}-{lap_key(sc)}.npy"


def load_lap(directory: Path, sc: Scenario) -> list[Sample] | None:
    """The kept lap, or None (absent, unreadable or not this scenario's shape)."""
    path = _path(directory, sc)
    try:
        table = np.load(path, allow_pickle=False)
    except (OSError, ValueError):
        return None
    with contextlib.suppress(OSError):  # recently used (unless only readable here)
        os.utime(path)
    n = sc.n_samples
    head = 2 + len(_FLAGS) + len(_CAR)
    if table.shape != (n, head + 4 * len(_WHEEL_FIELDS)):
        return None
    wheels = table[:, head:].reshape(n, len(_WHEEL_FIELDS), 4)
    return [Sample(t=float(row[0]), v=float(row[1]), abs_active=bool(row[2]),
                   esc_active=bool(row[3]), accel=float(row[4]), grade=float(row[5]),
                   **{k: wheels[i, j] for j, k in enumerate(_WHEEL_FIELDS)})
            for i, row in enumerate(table)]


def store_lap(directory: Path, sc: Scenario, lap: list[Sample]) -> None:
    """One row a sample: t, v, the flags, accel and grade, then each per-wheel field's four
    wheels."""
    table = np.array([[s.t, s.v, *(float(getattr(s, k)) for k in (*_FLAGS, *_CAR)),
                       *np.concatenate([getattr(s, k) for k in _WHEEL_FIELDS])] for s in lap])
    path = _path(directory, sc)
    try:
        directory.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        with open(tmp, "wb") as f:
            np.save(f, table)
        tmp.replace(path)  # whole or absent: a reader never sees half a lap
        for old in sorted(directory.glob("*.npy"), key=lambda p: p.stat().st_mtime)[:-KEEP]:
            old.unlink(missing_ok=True)
    except OSError as err:
        log.warning("lap not kept in %s: %s", directory, err)


def precomputed_lap(sc: Scenario, directory: Path | None = None) -> list[Sample]:
    """The scenario's lap: from ``directory`` when it holds it, else computed (and kept)."""
    if directory is not None and (kept := load_lap(directory, sc)) is not None:
        log.info("lap of %s from %s", sc.name, directory)
        return kept
    samples = list(Simulation(sc))
    if directory is not None:
        store_lap(directory, sc, samples)
    return samples
