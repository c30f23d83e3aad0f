"""candump ``-L`` logs of the input frames, read and written at numpy speed (adapter).

:func:`candump_input_columns` is :func:`~tireobs_can.offline.logs.input_columns` over a candump
log, vectorised: same checks, same order, same counts; :func:`write_input_log` writes the input
frames a run's columns stand for.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator
from pathlib import Path

import numpy as np

from tireobs_can.core.vehicle import WHEELS
from tireobs_can.errors import LogError
from tireobs_can.protocol import e2e
from tireobs_can.protocol.e2e import CounterStatus
from tireobs_can.protocol.inputs import Inputs, Reject
from tireobs_can.protocol.network import (
    ACCEL_MESSAGE,
    ACCEL_SIGNAL,
    INPUT_MESSAGES,
    MessageCodec,
    Network,
    wheel_signals,
)

# The replay's column of each input message's per-wheel signals (``<column>_<wheel>``).
INPUT_COLUMN = {"WheelSpeeds": "omega", "BrakePressures": "brake_pressure",
                "DriveTorque": "drive_torque"}


_CHUNK = 1 << 23  # bytes of log text parsed at a time


Accepted = dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]  # positions, times, values


def fast_readable(network: Network) -> bool:
    """Whether every input message packs by bit fields (the vectorised checks need that)."""
    return all(network[n].layout is not None for n in INPUT_MESSAGES)


_HEX = np.full(256, 255, dtype=np.uint8)  # hex digit -> value; 255: not a hex digit
for _k, _c in enumerate(b"0123456789abcdef"):
    _HEX[_c] = _HEX[ord(chr(_c).upper())] = _k
_DIGIT = np.zeros(256, dtype=bool)
_DIGIT[ord("0"):ord("9") + 1] = True


def _digits(buf: np.ndarray, start: np.ndarray, width: int) -> np.ndarray:
    """The ``width`` bytes from each start, as a (lines, width) matrix."""
    return buf[start[:, None] + np.arange(width)[None, :]]


def parse_lines(text: bytes, wanted: Iterable[int]
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
    """The frames of the ``wanted`` standard IDs in candump ``-L`` text, by whole arrays: their
    positions among the lines, IDs, times, payloads (frames, 8) and payload lengths. None if a line
    is not a classic frame's (FD "##", a comment, a blank) or an input frame's fields are not
    what candump writes (remote "#R", odd hex): the general reader takes those logs. The time
    is parsed exactly as ``float()`` parses it: the digits as one integer over 10^decimals."""
    if not text:
        z = np.zeros(0, dtype=np.int64)
        return z, z, z.astype(np.float64), np.zeros((0, 8), np.uint8), z
    if not text.endswith(b"\n"):
        text += b"\n"
    buf = np.frombuffer(text, dtype=np.uint8)
    ends = np.flatnonzero(buf == 10)
    starts = np.concatenate([[0], ends[:-1] + 1])
    stop = ends - (buf[np.maximum(ends - 1, 0)] == 13)  # a line's end before any \r
    close, hashes = np.flatnonzero(buf == 41), np.flatnonzero(buf == 35)  # ")" and "#"
    if len(close) != len(ends) or len(hashes) != len(ends) or np.any(buf[starts] != 40) \
            or np.any(close <= starts + 1) or np.any(hashes >= stop) or np.any(close >= hashes) \
            or np.any(buf[close + 1] != 32):
        return None  # a line without "(t) ", ")" and one "#": FD, comments, blanks
    # "(t) iface ID#DATA[ R|T]": an input's ID is the three hex digits before "#" (an
    # extended ID's eight digits, another node's frame, is no input)
    h = np.minimum(hashes, len(buf) - 1)
    ident = np.full(len(ends), -1, dtype=np.int64)
    three = (hashes - 3 > close + 2) & (buf[np.maximum(hashes - 4, 0)] == 32)
    digits = [_HEX[buf[np.maximum(h - k, 0)]].astype(np.int64) for k in (3, 2, 1)]
    ok = three & (digits[0] < 16) & (digits[1] < 16) & (digits[2] < 16)
    ident[ok] = (digits[0] << 8 | digits[1] << 4 | digits[2])[ok]
    pos = np.flatnonzero(np.isin(ident, list(wanted)))
    if not len(pos):
        return pos, pos, np.zeros(0), np.zeros((0, 8), np.uint8), pos
    hs, st, sp, cl = hashes[pos], stop[pos], starts[pos], close[pos]
    # the payload up to the line's end, or to a direction flag " R" / " T"
    flag = (st - hs >= 3) & (buf[st - 2] == 32) & np.isin(buf[st - 1], (82, 84))
    d_len = np.where(flag, st - 2, st) - hs - 1
    if np.any((d_len % 2 == 1) | (d_len > 16) | (d_len < 0)):
        return None
    width = int(d_len.max()) if len(d_len) else 0
    dval = _HEX[_digits(buf, hs + 1, width)] if width else np.zeros((len(pos), 0), np.uint8)
    inside = np.arange(width)[None, :] < d_len[:, None]
    if np.any((dval == 255) & inside):
        return None  # remote ("#R") and error frames, not hex
    dval = np.where(inside, dval, 0)
    data = np.zeros((len(pos), 8), dtype=np.uint8)
    data[:, :width // 2] = dval[:, 0::2] << 4 | dval[:, 1::2]
    # times: one layout (the usual candump -L, "%10d.%06d") at once, others line by line
    t_len = cl - sp - 1
    tw = int(t_len[0])
    tch = _digits(buf, sp + 1, tw) if np.all(t_len == tw) else None
    if tch is not None:
        point = np.flatnonzero(tch[0] == 46)
        plain = len(point) == 1 and 0 < point[0] < tw - 1 and np.all(tch[:, point[0]] == 46)
        body = np.delete(tch, point, axis=1) if plain else tch
        if plain and tw <= 18 and np.all(_DIGIT[body]):
            number = np.zeros(len(pos), dtype=np.int64)
            for j in range(body.shape[1]):
                number = number * 10 + (body[:, j] - 48)
            t = number / 10.0 ** (tw - 1 - point[0])
            return pos, ident[pos], t, data, d_len // 2
    try:
        t = np.array([float(text[a + 1:b]) for a, b in zip(sp.tolist(), cl.tolist())])
    except ValueError:
        return None
    return pos, ident[pos], t, data, d_len // 2


def candump_blocks(path: str | Path, network: Network, inputs: Inputs,
                   block: int = _CHUNK, damage: list[str] | None = None
                   ) -> Iterator[tuple[Accepted, int] | int]:
    """The accepted input frames of a candump ``-L`` log a block of text at a time, checked
    into ``inputs`` (its counts and alive-counter histories carry over); positions count from
    the log's first frame. A block with a line this reader does not take (FD, remote and error
    frames, comments) ends the iteration with its byte offset: the general reader goes on from
    there. Each block comes with the byte offset it ends at. A last line cut short (a log
    copied while it was written) is left out and said in ``damage``."""
    wanted = {network[n].frame_id: n for n in network.input_messages}
    first = 0  # position of the block's first frame in the log
    offset = 0  # byte offset of the block's text
    with open(path, "rb") as fh:
        rest = b""
        while True:
            chunk = fh.read(block)
            text = rest + chunk
            cut = text.rfind(b"\n") + 1
            if chunk:
                text, rest = text[:cut], text[cut:]
            elif cut < len(text) and text[cut:].strip():  # the end: a line without its end
                text, tail = text[:cut], text[cut:]
                if damage is not None:
                    lines = first + text.count(b"\n")
                    damage.append(f"truncated: its last line is cut short ({tail[:40]!r}); the "
                                  f"{lines} lines before it were replayed")
            parsed = parse_lines(text, wanted)
            if parsed is None:
                yield offset
                return
            line, ident, t_all, data, length = parsed
            lines = text.count(b"\n")
            inputs.other += lines - len(t_all)  # other IDs' frames: a car's traffic
            if len(t_all):
                accepted: Accepted = {}
                for i, name in wanted.items():
                    pos = np.flatnonzero(ident == i)
                    p, t, v = _check_frames(inputs, network[name], line[pos], t_all[pos],
                                            data[pos], length[pos])
                    accepted[name] = (p + first, t, v)
                yield accepted, offset + len(text)
            first += lines  # a block without input frames still holds lines
            offset += len(text)
            if not chunk:
                return


def candump_input_columns(path: str | Path, network: Network | None = None
                          ) -> tuple[dict[str, np.ndarray], Inputs] | None:
    """:func:`input_columns` of a candump ``-L`` log, vectorised; None if the log holds a line
    it does not read (then :func:`input_columns` over :func:`read_log` gives the answer).

    Same checks, same order, same counts: length, CRC, range and invalid values over whole
    arrays, the alive counter over runs of frames in sequence (:func:`_counter_checks`).
    """
    net = network or Network()
    if not fast_readable(net):
        return None
    inputs = Inputs(net)
    parts: list[Accepted] = []
    for item in candump_blocks(path, net, inputs):
        if isinstance(item, int):
            return None
        parts.append(item[0])
    accepted = {n: tuple(np.concatenate([p[n][j] for p in parts]) if parts else
                         (np.zeros(0, np.int64), np.zeros(0), np.zeros((0, 4)))[j]
                         for j in range(3)) for n in net.input_messages}
    cols = frame_columns(accepted)  # type: ignore[arg-type]
    if ACCEL_MESSAGE in accepted:
        cols["accel"] = accel_at_wheel_speeds(accepted, cols, inputs)  # type: ignore[arg-type]
    return cols, inputs


def accel_at_wheel_speeds(accepted: Accepted, cols: dict[str, np.ndarray], inputs: Inputs
                          ) -> np.ndarray:
    """The acceleration at each wheel-speed row of ``cols``, as
    :meth:`Inputs.logged_acceleration` gives it (the last accepted reading within its DBC
    budget; ``inputs`` holds the one before this batch), NaN on the other rows."""
    pos, t, values = accepted[ACCEL_MESSAGE]
    ws_pos, ws_t = accepted["WheelSpeeds"][0], accepted["WheelSpeeds"][1]
    t_all = np.concatenate([[inputs.received_at[ACCEL_MESSAGE]], t])
    a_all = np.concatenate([[inputs.acceleration], values[:, 0]])
    idx = np.searchsorted(pos, ws_pos)  # readings before each wheel speed (+1: the held one)
    at = np.where(ws_t - t_all[idx] <= inputs.dbc_budget[ACCEL_MESSAGE], a_all[idx], np.nan)
    if len(t):
        inputs.acceleration, inputs.received_at[ACCEL_MESSAGE] = float(values[-1, 0]), t[-1]
    out = np.full(len(cols["t"]), np.nan)
    out[cols["wheel_speed_row"] == 1.0] = at
    return out


def frame_columns(accepted: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]],
                  t0: float | None = None) -> dict[str, np.ndarray]:
    """The replay's columns from each input message's accepted frames (positions in the log,
    times, four wheel values): one row per frame in log order from the first wheel-speed frame
    on, each message's values on its own rows and NaN on the others (the replay holds pressure
    and torque between their frames, and the observer predicts between wheel speeds, as the
    daemon does). A drive torque its sender marked not available counts as none (0 N m).
    ``t0``: a later chunk of a log, whose first wheel-speed frame came at bus time ``t0``.
    ``t`` is rounded to the microsecond, the resolution of candump ``-L`` and .asc: an epoch
    time and an .asc time relative to the start differ in their last bits, and an estimate's
    decision at a threshold must not follow them."""
    ws_pos = accepted["WheelSpeeds"][0]
    if t0 is None and not len(ws_pos):
        raise LogError("no valid WheelSpeeds frame in the log")
    pos = np.concatenate([accepted[n][0] for n in INPUT_MESSAGES])
    t = np.concatenate([accepted[n][1] for n in INPUT_MESSAGES])
    kind = np.concatenate([np.full(len(accepted[n][0]), i) for i, n in enumerate(INPUT_MESSAGES)])
    order = np.argsort(pos, kind="stable")
    if t0 is None:
        order = order[pos[order] >= ws_pos[0]]  # nothing to estimate before the first wheel speed
        t0 = float(t[order[0]])
    # to the microsecond every log format stores: one recording, the same estimates in each
    cols = {"t": np.round((t[order] - t0) * 1e6) * 1e-6, "t_bus": t[order], "wheel_speed_row": (
        kind[order] == INPUT_MESSAGES.index("WheelSpeeds")).astype(np.float64)}
    for i, name in enumerate(INPUT_MESSAGES):
        own = accepted[name][2]
        values = np.full((len(pos), 4), np.nan)  # in the concatenation's order, as pos and t
        values[kind == i] = np.nan_to_num(own, nan=0.0) if name == "DriveTorque" else own
        for w, column in zip(WHEELS, values[order].T):
            cols[f"{INPUT_COLUMN[name]}_{w}"] = column
    return cols


def _check_frames(inputs: Inputs, codec: MessageCodec, pos: np.ndarray, t: np.ndarray,
                  data: np.ndarray, length: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(positions, times, wheel values) of the frames of one message that pass every check;
    the rejections are counted in ``inputs`` as :meth:`Inputs.receive` counts them."""
    n = len(pos)
    good_len = length == codec.length
    raw = np.where(good_len[:, None], data[:, :codec.length], 0).astype(np.uint8)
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
    keep = np.zeros(n, dtype=bool)
    idx = np.flatnonzero(checked)
    status = inputs.monitors[codec.frame_id].check_many(raw[idx, 1] & e2e.COUNTER_MASK, t[idx])
    ok = (status != CounterStatus.REPEATED) & (status != CounterStatus.WRONG_SEQUENCE)
    keep[idx[ok]] = True
    inputs.rejected[Reject.COUNTER] += int(np.count_nonzero(~ok))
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
    names = [*INPUT_COLUMN, *((ACCEL_MESSAGE,) if "accel" in cols
                              and ACCEL_MESSAGE in net.codecs else ())]
    every = {n: max(1, round(net[n].cycle_time / step)) for n in names}
    count = 0
    with open(path, "w") as fh:
        for k in range(len(t)):
            for name in names:
                if k % every[name]:
                    continue
                codec = net[name]
                if name == ACCEL_MESSAGE:
                    x = float(cols["accel"][k])
                    vals: dict[str, float | None] = {ACCEL_SIGNAL: None if math.isnan(x) else x}
                else:
                    col = INPUT_COLUMN[name]
                    vals = {s: (None if math.isnan(x := float(cols[f"{col}_{w}"][k])) else x)
                            for s, w in zip(wheel_signals(name), WHEELS)}
                fh.write(f"({t_epoch + t[k]:.6f}) vcan0 {codec.frame_id:03X}#"
                         f"{codec.encode(vals).hex().upper()}\n")
                count += 1
    return count
