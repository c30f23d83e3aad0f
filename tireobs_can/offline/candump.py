"""candump ``-L`` logs of the input frames, read and written at numpy speed (adapter).

:func:`candump_input_columns` is :func:`~tireobs_can.offline.logs.input_columns` over a candump
log, vectorised: same checks, same order, same counts; :func:`write_input_log` writes the input
frames a run's columns stand for.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from tireobs_can.core.vehicle import WHEELS
from tireobs_can.errors import LogError
from tireobs_can.protocol import e2e
from tireobs_can.protocol.e2e import CounterStatus
from tireobs_can.protocol.inputs import Inputs, Reject
from tireobs_can.protocol.network import INPUT_MESSAGES, MessageCodec, Network, wheel_signals

# The replay's column of each input message's per-wheel signals (``<column>_<wheel>``).
INPUT_COLUMN = {"WheelSpeeds": "omega", "BrakePressures": "brake_pressure",
                "DriveTorque": "drive_torque"}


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
    return frame_columns(accepted), inputs


def frame_columns(accepted: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]
                  ) -> dict[str, np.ndarray]:
    """The replay's columns from each input message's accepted frames (positions in the log,
    times, four wheel values): one row per frame in log order from the first wheel-speed frame
    on, each message's values on its own rows and NaN on the others (the replay holds pressure
    and torque between their frames, and the observer predicts between wheel speeds, as the
    daemon does). A drive torque its sender marked not available counts as none (0 N m)."""
    ws_pos = accepted["WheelSpeeds"][0]
    if not len(ws_pos):
        raise LogError("no valid WheelSpeeds frame in the log")
    pos = np.concatenate([accepted[n][0] for n in INPUT_MESSAGES])
    t = np.concatenate([accepted[n][1] for n in INPUT_MESSAGES])
    kind = np.concatenate([np.full(len(accepted[n][0]), i) for i, n in enumerate(INPUT_MESSAGES)])
    order = np.argsort(pos, kind="stable")
    order = order[pos[order] >= ws_pos[0]]  # nothing to estimate before the first wheel speed
    cols = {"t": t[order] - t[order[0]], "t_bus": t[order], "wheel_speed_row": (
        kind[order] == INPUT_MESSAGES.index("WheelSpeeds")).astype(np.float64)}
    for i, name in enumerate(INPUT_MESSAGES):
        own = accepted[name][2]
        values = np.full((len(pos), 4), np.nan)  # in the concatenation's order, as pos and t
        values[kind == i] = np.nan_to_num(own, nan=0.0) if name == "DriveTorque" else own
        for w, column in zip(WHEELS, values[order].T):
            cols[f"{INPUT_COLUMN[name]}_{w}"] = column
    return cols


def _check_frames(inputs: Inputs, codec: MessageCodec, pos: np.ndarray, t: np.ndarray,
                  hexdata: list[bytes]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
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
    assert codec.layout is not None  # candump_input_columns steps aside for messages without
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
