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
import re
from collections.abc import Iterable, Iterator
from pathlib import Path

import can
import numpy as np

from tireobs_can import e2e
from tireobs_can.e2e import CounterStatus
from tireobs_can.inputs import Inputs, Reject
from tireobs_can.network import (
    INPUT_MESSAGES,
    WHEEL_SUFFIXES,
    FrameError,
    Network,
    wheel_signals,
)
from tireobs_can.scoring import Accuracy, score
from tireobs_can.vehicle import WHEELS

# The replay's column of each input message's per-wheel signals (``<column>_<wheel>``).
INPUT_COLUMN = {"WheelSpeeds": "omega", "BrakePressures": "brake_pressure",
                "DriveTorque": "drive_torque"}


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
    for j, name in enumerate(INPUT_COLUMN.values()):
        for i, w in enumerate(WHEELS):
            cols[f"{name}_{w}"] = data[:, 1 + 4 * j + i]
    return cols, inputs


def log_input_columns(path: str | Path, network: Network | None = None
                      ) -> tuple[dict[str, np.ndarray], Inputs]:
    """:func:`input_columns` of a log file: candump ``-L`` logs through the vectorised reader
    (about 20 times faster), every other log, or line, through python-can's readers."""
    if not Path(path).is_file():
        raise LogError(f"{path}: no such file")
    if Path(path).suffix.lower() == ".log":
        fast = candump_input_columns(path, network)
        if fast is not None:
            return fast
    return input_columns(read_log(path), network)


# One candump -L line of a classic frame: "(1797136714.822148) vcan0 0C0#3100000120000480",
# possibly followed by python-can's direction flag. Anything else (FD "##", remote "#R", error
# frames, comments) sends the whole log to the general reader.
_ANY_LINE = re.compile(
    rb"^\([0-9]+\.[0-9]+\) \S+ [0-9A-Fa-f]+#[0-9A-Fa-f]*(?: [RT])?\r?$", re.M)
_CHUNK = 1 << 23  # bytes of log text parsed at a time


def _input_line(ids: Iterable[int]) -> re.Pattern[bytes]:
    """The lines of the input frames, by standard ID (hex digits in either case)."""
    alts = b"|".join(f"{i:03X}".encode() for i in ids)
    return re.compile(rb"^\(([0-9]+\.[0-9]+)\) \S+ (?i:(" + alts +
                      rb"))#([0-9A-Fa-f]*)(?: [RT])?\r?$", re.M)


def candump_input_columns(path: str | Path, network: Network | None = None
                          ) -> tuple[dict[str, np.ndarray], Inputs] | None:
    """:func:`input_columns` of a candump ``-L`` log, vectorised; None if the log holds a line
    it does not read (then :func:`input_columns` over :func:`read_log` gives the answer).

    Same checks, same order, same counts: length, CRC, range and invalid values over whole
    arrays; only the alive counter, which needs each frame's history, is checked frame by frame.
    """
    net = network or Network()
    wanted = {net[n].frame_id: n for n in INPUT_MESSAGES}
    if any(net.codecs[n].layout is None for n in wanted.values()):
        return None
    pattern = _input_line(wanted)
    stamps: list[bytes] = []
    ids: list[bytes] = []
    payloads: list[bytes] = []
    with open(path, "rb") as fh:
        rest = b""
        while True:
            block = fh.read(_CHUNK)
            text = rest + block
            if block:
                cut = text.rfind(b"\n") + 1
                text, rest = text[:cut], text[cut:]
            lines = text.count(b"\n") + (0 if not text or text.endswith(b"\n") else 1)
            if len(_ANY_LINE.findall(text)) != lines:
                return None
            found = pattern.findall(text)
            if found:
                ts, frame_ids, data = zip(*found)
                stamps += ts
                ids += frame_ids
                payloads += data
            if not block:
                break
    if any(len(d) % 2 for d in payloads):
        return None
    id_of = np.array([int(i, 16) for i in dict.fromkeys(ids)] or [0])
    spelled = {i: k for k, i in enumerate(dict.fromkeys(ids))}
    frame_id = id_of[np.array([spelled[i] for i in ids], dtype=np.int64)] if ids else id_of[:0]
    t_all = np.array(stamps, dtype=np.bytes_).astype(np.float64) if stamps else np.zeros(0)
    inputs = Inputs(net)
    accepted: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
    for i, name in wanted.items():
        pos = np.flatnonzero(frame_id == i)
        accepted[name] = _check_frames(inputs, net[name], pos, t_all[pos],
                                       [payloads[k] for k in pos.tolist()])
    ws_pos, ws_t, ws_val = accepted["WheelSpeeds"]
    if not len(ws_pos):
        raise LogError("no valid WheelSpeeds frame in the log")
    cols = {"t": ws_t - ws_t[0], "t_bus": ws_t}
    for w, column in zip(WHEELS, ws_val.T):
        cols[f"omega_{w}"] = column
    for name in ("BrakePressures", "DriveTorque"):
        prefix = INPUT_COLUMN[name]
        p, _t, values = accepted[name]
        j = np.searchsorted(p, ws_pos) - 1  # the freshest frame before each wheel-speed frame
        fresh = (np.where(j[:, None] >= 0, values[np.maximum(j, 0)], np.nan) if len(p)
                 else np.full((len(ws_pos), 4), np.nan))
        if name == "DriveTorque":
            fresh = np.nan_to_num(fresh, nan=0.0)
        for w, column in zip(WHEELS, fresh.T):
            cols[f"{prefix}_{w}"] = column
    return cols, inputs


def _check_frames(inputs: Inputs, codec, pos: np.ndarray, t: np.ndarray, hexdata: list[bytes]
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(positions, times, wheel values) of the frames of one message that pass every check;
    the rejections are counted in ``inputs`` as :meth:`Inputs.receive` counts them."""
    n = len(pos)
    good_len = np.array([len(d) == 2 * codec.length for d in hexdata], dtype=bool)
    raw = np.zeros((n, codec.length), dtype=np.uint8)
    if good_len.any():
        raw[good_len] = np.frombuffer(bytes.fromhex(b"".join(
            d for d, ok in zip(hexdata, good_len) if ok).decode()), dtype=np.uint8
        ).reshape(-1, codec.length)
    inputs.rejected[Reject.LENGTH] += int(n - good_len.sum())
    crc = e2e.crc_array(raw, codec.data_ids)
    crc_ok = good_len & (crc == raw[:, 0])
    inputs.rejected[Reject.CRC] += int((good_len & ~crc_ok).sum())
    names = wheel_signals(codec.name)
    values = np.empty((n, len(names)))
    in_range = crc_ok.copy()
    for name, r in codec.layout.raw_columns(raw).items():
        spec = codec.specs.get(name)
        if spec is None:
            continue
        x = r * spec.scale + spec.offset  # cantools' raw * scale + offset, in float64
        invalid = x == spec.invalid if spec.invalid is not None else np.zeros(n, dtype=bool)
        ok = invalid | ((spec.minimum - spec.tol <= x) & (x <= spec.maximum + spec.tol))
        in_range &= ok | ~crc_ok
        if name in names:
            values[:, names.index(name)] = np.where(invalid, np.nan, x)
    checked = crc_ok & in_range
    inputs.rejected[Reject.RANGE] += int((crc_ok & ~in_range).sum())
    check = inputs.monitors[codec.frame_id].check
    keep = np.zeros(n, dtype=bool)
    idx = np.flatnonzero(checked)
    bad = (CounterStatus.REPEATED, CounterStatus.WRONG_SEQUENCE)
    for k, counter, stamp in zip(idx.tolist(), (raw[idx, 1] & e2e.COUNTER_MASK).tolist(),
                                 t[idx].tolist()):
        if check(counter, stamp) in bad:
            inputs.rejected[Reject.COUNTER] += 1
        else:
            keep[k] = True
    inputs.accepted[codec.name] += int(keep.sum())
    return pos[keep], t[keep], values[keep]


def write_input_log(path: str | Path, cols: dict[str, np.ndarray],
                    network: Network | None = None, t_epoch: float = 1.8e9) -> int:
    """The input frames a run's columns stand for (``omega_<w>``, ``brake_pressure_<w>``,
    ``drive_torque_<w>`` at times ``t``), each at its DBC cycle time, as a candump ``-L`` log;
    NaN is sent as the invalid value. Returns the number of frames written."""
    net = network or Network()
    t = cols["t"]
    step = float(np.median(np.diff(t))) if len(t) > 1 else 1e-3
    every = {n: max(1, round(net[n].cycle_time / step)) for n in INPUT_COLUMN}
    count = 0
    with open(path, "w") as fh:
        for k in range(len(t)):
            for name, col in INPUT_COLUMN.items():
                if k % every[name]:
                    continue
                codec = net[name]
                vals = {s: (None if math.isnan(x := float(cols[f"{col}_{w}"][k])) else x)
                        for s, w in zip(wheel_signals(name), WHEELS)}
                fh.write(f"({t_epoch + t[k]:.6f}) vcan0 {codec.frame_id:03X}#"
                         f"{codec.encode(vals).hex().upper()}\n")
                count += 1
    return count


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
