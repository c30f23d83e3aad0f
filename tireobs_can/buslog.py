"""Recorded bus logs (candump ``-L``, .asc, .blf, ... via python-can) as columns (adapter).

Two views of a log, decoded with the network's DBC and checked like the daemon checks frames:

* :func:`input_columns`: one row per accepted ``WheelSpeeds`` frame with the freshest brake
  pressures and drive torques, i.e. the offline replay's input (``t`` from the first frame);
* :func:`estimate_frames`: the estimator's own frames (forces, speed, slips, health), to score a
  recorded run against the plant's truth with :func:`score_frames`.

Every row also has ``t_bus``, the frame's timestamp (epoch seconds, as candump writes it).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator
from pathlib import Path

import can
import numpy as np

from tireobs_can.inputs import Inputs, Reject
from tireobs_can.network import WHEEL_SUFFIXES, FrameError, Network
from tireobs_can.scoring import Accuracy, score
from tireobs_can.vehicle import WHEELS


class LogError(ValueError):
    """A bus log that cannot be read."""


def read_log(path: str | Path) -> Iterator[can.Message]:
    """Messages of a log in any format python-can reads, chosen by the file suffix."""
    path = Path(path)
    if not path.is_file():
        raise LogError(f"{path}: no such file")
    try:
        reader = can.LogReader(str(path))
    except ValueError as err:
        raise LogError(f"{path}: {err}") from err
    try:
        yield from reader
    except Exception as err:  # every reader raises its own parse errors
        raise LogError(f"{path}: not a readable {path.suffix} log ({err})") from err
    finally:
        reader.stop()


def input_columns(messages: Iterable[can.Message], network: Network | None = None
                  ) -> tuple[dict[str, np.ndarray], Inputs]:
    """Replay input from the frames; the :class:`Inputs` holds the rejection counts."""
    net = network or Network()
    inputs = Inputs(net)
    ws_id = net["WheelSpeeds"].frame_id
    wanted = set(net.input_ids())
    rows: list[tuple[float, ...]] = []
    for msg in messages:
        if msg.arbitration_id not in wanted or msg.is_extended_id:
            continue  # other nodes' traffic is not an input (the daemon's kernel filter)
        t = float(msg.timestamp)
        if inputs.receive(msg.arbitration_id, msg.data, t, is_remote=msg.is_remote_frame,
                          is_error=msg.is_error_frame, is_fd=msg.is_fd) is None \
                and msg.arbitration_id == ws_id:
            rows.append((t, *inputs.wheel_speed, *inputs.brake_pressure,
                         *[0.0 if math.isnan(d) else d for d in inputs.drive_torque]))
            inputs.new_wheel_speed = False
    if not rows:
        raise LogError("no valid WheelSpeeds frame in the log")
    data = np.array(rows)
    cols = {"t": data[:, 0] - data[0, 0], "t_bus": data[:, 0]}
    for j, name in enumerate(("omega", "brake_pressure", "drive_torque")):
        for i, w in enumerate(WHEELS):
            cols[f"{name}_{w}"] = data[:, 1 + 4 * j + i]
    return cols, inputs


def estimate_frames(messages: Iterable[can.Message], network: Network | None = None
                    ) -> dict[str, dict[str, np.ndarray]]:
    """The estimator's frames by message: ``t_bus``, ``counter``, ``crc_ok`` and every signal.

    Frames that fail their CRC are kept with ``crc_ok`` 0 and NaN signals, so that a test can
    count them; nothing else is dropped.
    """
    net = network or Network()
    names = ("TireForces", "VehicleSpeedEst", "EstimatorStatus", "EstimatorDiag",
             "VehicleSpeedRef", "WheelSpeeds", "BrakePressures", "DriveTorque")
    ids = {net[n].frame_id: net[n] for n in names if n in net.codecs}
    rows: dict[str, list[dict[str, float]]] = {n: [] for n in names}
    for msg in messages:
        codec = ids.get(msg.arbitration_id)
        if codec is None or msg.is_extended_id:
            continue
        row = {"t_bus": float(msg.timestamp), "counter": float(codec.counter_of(msg.data))
               if len(msg.data) > 1 else math.nan, "crc_ok": 1.0}
        try:
            row.update(codec.decode(msg.data))
        except FrameError as err:
            row["crc_ok"] = 0.0 if err.reason == "CRC" else 1.0
            row["error"] = 1.0
        rows[codec.name].append(row)
    out: dict[str, dict[str, np.ndarray]] = {}
    for name, rs in rows.items():
        keys = sorted({k for r in rs for k in r})
        out[name] = {k: np.array([r.get(k, math.nan) for r in rs]) for k in keys}
    return out


def score_frames(frames: dict[str, dict[str, np.ndarray]], truth: dict[str, np.ndarray],
                 settle: float = 0.5) -> tuple[Accuracy, float]:
    """Accuracy of the estimate frames against the plant's truth (interpolated at each frame's
    bus time), over frames sent valid; also the fraction of frames sent valid after ``settle``."""
    forces, speed = frames["TireForces"], frames["VehicleSpeedEst"]
    if not len(forces.get("t_bus", ())) or not len(speed.get("t_bus", ())):
        raise LogError("no TireForces / VehicleSpeedEst frames to score")
    t0 = truth["t_bus"][0]
    tf = forces["t_bus"]
    est = {"t": tf - t0}
    tr: dict[str, np.ndarray] = {}
    for w, s in zip(WHEELS, WHEEL_SUFFIXES):
        est[f"F_hat_{w}"] = forces[f"TireForce_{s}"]
        tr[f"F_true_{w}"] = np.interp(tf, truth["t_bus"], truth[f"F_true_{w}"])
    est["v_hat"] = np.interp(tf, speed["t_bus"], speed["VehicleSpeed"])
    tr["v_true"] = np.interp(tf, truth["t_bus"], truth["v_true"])
    inside = (tf >= truth["t_bus"][0]) & (tf <= truth["t_bus"][-1])
    valid = inside & np.all([np.isfinite(est[f"F_hat_{w}"]) for w in WHEELS], axis=0) \
        & np.isfinite(est["v_hat"])
    after = inside & (est["t"] >= settle)
    frac = float(np.mean(valid[after])) if np.any(after) else 0.0
    keep = valid
    acc = score({k: v[keep] for k, v in est.items()}, {k: v[keep] for k, v in tr.items()},
                settle)
    return acc, frac


def rejected_summary(inputs: Inputs) -> str:
    parts = [f"{r.name.lower()} {inputs.rejected[r]}" for r in Reject if inputs.rejected[r]]
    return ", ".join(parts) or "none"
