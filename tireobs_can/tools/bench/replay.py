"""Replay throughput in wheel-steps per second: columns in memory, whole files, candump logs."""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from firmware_sim.scenario import load_scenario
from firmware_sim.simulate import run as simulate_run
from tireobs_can.core import kernel
from tireobs_can.core.vehicle import WHEELS
from tireobs_can.offline.candump import INPUT_COLUMN, write_input_log
from tireobs_can.offline.columns import read_columns, write_columns
from tireobs_can.offline.estimation import estimate_columns
from tireobs_can.offline.logs import input_columns, log_input_columns, read_log

SCENARIO = "noisy_dropouts"  # lost samples included: the replay pays for the gaps too


def _long_run(seconds: float) -> dict[str, np.ndarray]:
    """A run of ``seconds`` at 1 kHz: the scenario's lap, again and again, on one time base."""
    base = simulate_run(load_scenario(SCENARIO))
    keys = ["t"] + [f"{n}_{w}" for n in INPUT_COLUMN.values() for w in WHEELS]
    n = len(base["t"])
    reps = max(1, math.ceil(seconds * 1000 / n))
    cols = {k: np.tile(base[k], reps)[: int(seconds * 1000)] for k in keys}
    cols["t"] = np.arange(len(cols["t"])) * 1e-3
    return cols


def replay_figures(hours: float, tmp: Path, naive_seconds: float = 30.0) -> dict[str, Any]:
    """Wheel-steps per second: Python loop (naive) and compiled kernel on columns in memory,
    then whole files (CSV and .npz in, estimates out) and a candump log, as a user runs them."""
    cols = _long_run(hours * 3600)
    steps = 4 * len(cols["t"])
    out: dict[str, Any] = {"rows": len(cols["t"]), "wheel_steps": steps}
    short = {k: v[: int(naive_seconds * 1000)] for k, v in cols.items()}
    t0 = time.perf_counter()
    estimate_columns(short, backend="python")
    out["python loop (columns in memory)"] = 4 * len(short["t"]) / (time.perf_counter() - t0)
    if kernel.available():
        t0 = time.perf_counter()
        estimate_columns(cols)
        out["compiled kernel (columns in memory)"] = steps / (time.perf_counter() - t0)
    for suffix in (".npz", ".csv"):
        src, dst = tmp / f"long{suffix}", tmp / f"est{suffix}"
        write_columns(src, cols)
        t0 = time.perf_counter()
        write_columns(dst, estimate_columns(read_columns(src)))
        out[f"file to file, {suffix} (read, estimate, write)"] = steps / (
            time.perf_counter() - t0)
        src.unlink()
        dst.unlink()
    log_seconds = min(hours * 3600, 60.0)
    log = tmp / "long.log"
    write_input_log(log, {k: v[: int(log_seconds * 1000)] for k, v in cols.items()})
    for label, read in (("python-can reader", lambda: input_columns(read_log(log))),
                        ("vectorised reader", lambda: log_input_columns(log))):
        t0 = time.perf_counter()
        frames = read()[0]
        estimate_columns(frames)
        out[f"candump log, {log_seconds:g} s, {label} (parse, check, estimate)"] = 4 * float(
            frames["wheel_speed_row"].sum()) / (time.perf_counter() - t0)
    log.unlink()
    return out
