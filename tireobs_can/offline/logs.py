"""Recorded bus logs (candump ``-L``, .asc, .blf, ... via python-can) as replay input (adapter).

:func:`log_input_columns` decodes a log with the network's DBC, checks every frame as the daemon
checks it, and gives one row per accepted input frame, each input at its own frame's time as the
daemon applies it (``omega_*`` on the ``WheelSpeeds`` rows, NaN elsewhere: the observer predicts;
``brake_pressure_*`` and ``drive_torque_*`` on their own rows, held in between), i.e. the offline
replay's input: ``t`` from the first wheel-speed frame, ``t_bus`` the frame's timestamp (epoch
seconds, as candump writes it), ``wheel_speed_row`` 1 on the rows of a wheel-speed frame (the
rows a replay writes out). candump ``-L`` logs go through the vectorised reader
(:mod:`~tireobs_can.offline.candump`), every other format through python-can.
"""

from __future__ import annotations

import io
import itertools
import os
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any

import can
import numpy as np

from tireobs_can.core.vehicle import WHEELS
from tireobs_can.errors import LogError
from tireobs_can.offline.candump import (
    Accepted,
    accel_at_wheel_speeds,
    candump_blocks,
    fast_readable,
    frame_columns,
)
from tireobs_can.protocol.inputs import SLOTS, Inputs
from tireobs_can.protocol.network import ACCEL_MESSAGE, INPUT_MESSAGES, Network
from tireobs_can.protocol.vehicle_network import Binding


def read_log(path: str | Path) -> Iterator[can.Message]:
    """Messages of a log in any format python-can reads, chosen by the file suffix."""
    path = Path(path)
    if not path.is_file():
        raise LogError(f"{path}: no such file")
    yield from _messages(path, _reader(path))


def _reader(path: Path) -> Any:
    try:
        return can.LogReader(str(path))
    except Exception as err:  # an unknown suffix, or a file its reader refuses at once
        raise LogError(f"{path}: {err}") from err


def _messages(path: Path, reader: Any) -> Iterator[can.Message]:
    try:
        yield from reader
    except Exception as err:  # every reader raises its own parse errors
        raise LogError(f"{path}: not a readable {path.suffix} log ({err})") from err
    finally:
        reader.stop()


class FrameDecoder:
    """:func:`input_columns` a batch of frames at a time: the checks' counts, the alive-counter
    histories, the held values and the log's time origin carry over from batch to batch."""

    def __init__(self, network: Network | Binding | None = None) -> None:
        self.network: Network | Binding = network if network is not None else Network()
        sources = self.network.sources if isinstance(self.network, Binding) else self.network
        self.inputs = Inputs(sources)
        self.inputs.other = 0
        # each slot's frames under the project's message name (the replay's columns)
        # (a message of other signals only, an engine speed, a flag: "aux", no rows of its own)
        self.name_of = {fid: INPUT_MESSAGES[SLOTS.index(src.slot)] if src.slot in SLOTS
                        else "aux" for fid, src in self.inputs.sources.items()}
        # a crank torque is brought to the wheels at each wheel speed: on the wheel speed's
        # row, as the daemon steps with both
        self.composed = self.inputs.driveline is not None
        self.t0: float | None = None  # bus time of the log's first accepted wheel-speed frame
        self.position = 0  # frames fed so far
        self.damage = ""  # why the log ended before its end (a truncated file), if it did

    def columns(self, accepted: Accepted, reverse: np.ndarray | None = None,
                known: np.ndarray | None = None) -> dict[str, np.ndarray] | None:
        """The replay's rows of a batch's accepted frames; None before the first wheel speed."""
        if self.t0 is None and not len(accepted["WheelSpeeds"][0]):
            return None
        cols = frame_columns(accepted, self.t0)
        if self.t0 is None:
            self.t0 = float(cols["t_bus"][0])
        if ACCEL_MESSAGE in accepted:  # the vectorised reader's: at each wheel speed
            cols["accel"] = accel_at_wheel_speeds(accepted, cols, self.inputs)
        if reverse is not None:
            rows = cols["wheel_speed_row"] == 1.0
            cols["reverse"] = np.zeros(len(rows))
            cols["reverse"][rows] = reverse  # every wheel-speed frame has its row
        if known is not None:  # at each wheel speed: the wheel torque known (fresh and
            rows = cols["wheel_speed_row"] == 1.0  # defined, inputs.torque_known) and defined
            cols["torque_known"] = np.ones(len(rows))
            cols["torque_defined"] = np.ones(len(rows))
            cols["torque_known"][rows] = known == 2
            cols["torque_defined"][rows] = known >= 1
        return cols

    def feed(self, messages: Iterable[can.Message]) -> dict[str, np.ndarray] | None:
        inputs = self.inputs
        frames: dict[str, tuple[list[int], list[float], list[list[float]]]] = {
            n: ([], [], []) for n in INPUT_MESSAGES}
        latest = {"WheelSpeeds": inputs.wheel_speed, "BrakePressures": inputs.brake_pressure,
                  "DriveTorque": inputs.drive_torque}
        reverse: list[bool] = []
        known: list[int] = []  # 2: torque known, 1: defined but stale, 0: not defined
        drive: list[list[float]] = []
        accel: list[float] = []  # the acceleration at each wheel speed
        other = 0
        k = self.position - 1
        for k, msg in enumerate(messages, start=self.position):
            name = self.name_of.get(msg.arbitration_id)
            if name is None or msg.is_extended_id:
                other += 1  # other nodes' traffic is not an input (the daemon's kernel filter)
                continue
            t = float(msg.timestamp)
            if inputs.receive(msg.arbitration_id, msg.data, t, is_remote=msg.is_remote_frame,
                              is_error=msg.is_error_frame, is_fd=msg.is_fd) is None:
                if name == "aux" or (name == "DriveTorque" and self.composed):
                    continue  # taken in by the inputs; its rows are the wheel speeds'
                if name == "WheelSpeeds" and self.composed:
                    drive.append(list(inputs.drive_torque))
                pos, stamps, values = frames[name]
                pos.append(k)
                stamps.append(t)
                values.append(list(latest[name]))
                if name == "WheelSpeeds":
                    accel.append(inputs.logged_acceleration(t))
                    reverse.append(inputs.reverse)
                    known.append(inputs.torque_known(t) + inputs.torque_defined(t))
                inputs.new_wheel_speed = False
        self.position = k + 1
        inputs.other += other
        accepted = {n: (np.array(p, dtype=np.int64), np.array(t, dtype=np.float64),
                        np.array(v, dtype=np.float64).reshape(-1, 4))
                    for n, (p, t, v) in frames.items()}
        car = isinstance(self.network, Binding)
        cols = self.columns(accepted, np.array(reverse, dtype=np.float64) if car else None,
                            np.array(known, dtype=np.float64) if car else None)
        if cols is not None and inputs.has_acceleration:
            cols["accel"] = np.full(len(cols["t"]), np.nan)
            cols["accel"][cols["wheel_speed_row"] == 1.0] = accel
        if cols is not None and self.composed:  # one composed torque per wheel-speed row
            rows = cols["wheel_speed_row"] == 1.0
            composed = np.array(drive, dtype=np.float64).reshape(-1, 4)
            for i, w in enumerate(WHEELS):
                cols[f"drive_torque_{w}"][rows] = composed[:, i]
        return cols


def input_columns(messages: Iterable[can.Message], network: Network | Binding | None = None
                  ) -> tuple[dict[str, np.ndarray], Inputs]:
    """Replay input from the frames; the :class:`Inputs` holds the rejection counts and
    ``other`` the frames of IDs that are no input (a car's other traffic). With a car's
    profile (a :class:`Binding`) the columns get ``reverse``, 1 on the wheel-speed rows taken
    while the car reversed."""
    decoder = FrameDecoder(network)
    cols = decoder.feed(messages)
    if cols is None:
        raise LogError("no valid WheelSpeeds frame in the log")
    return cols, decoder.inputs


Chunks = Iterator[tuple[dict[str, np.ndarray], float]]


def log_chunks(path: str | Path, network: Network | Binding | None = None,
               frames: int = 1 << 16, block: int = 1 << 23) -> tuple[Chunks, FrameDecoder]:
    """The replay's input of a log in chunks, for logs longer than memory, each with the share
    of the file read: candump ``-L`` through the vectorised reader a block of text at a time
    (the general reader from the first block it does not take), every other format through
    python-can ``frames`` at a time. The decoder's :class:`Inputs` holds the counts once the
    chunks are consumed."""
    path = Path(path)
    if not path.is_file():
        raise LogError(f"{path}: no such file")
    size = max(path.stat().st_size, 1)
    decoder = FrameDecoder(network)

    def batches(messages: Iterator[can.Message], where: Callable[[], int]) -> Chunks:
        while True:
            batch = list(itertools.islice(messages, frames))
            if not batch:
                return
            cols = decoder.feed(batch)
            if cols is not None:
                yield cols, min(where() / size, 1.0)

    def chunks() -> Chunks:
        net = decoder.network
        if path.suffix.lower() == ".log" and isinstance(net, Network) and fast_readable(net):
            cut: list[str] = []
            for item in candump_blocks(path, net, decoder.inputs, block, cut):
                if isinstance(item, int):  # the general reader from this byte on
                    with open(path, "rb") as raw:
                        raw.seek(item)
                        reader = can.CanutilsLogReader(
                            io.TextIOWrapper(raw, encoding="ascii", errors="replace"))
                        yield from batches(_messages(path, reader), _position(raw))
                    break
                cols = decoder.columns(item[0])
                if cols is not None:
                    yield cols, item[1] / size
            decoder.damage = cut[0] if cut else ""
        else:
            reader = _reader(path)
            yield from batches(_messages(path, reader), _position(getattr(reader, "file", None)))
            decoder.damage = _truncation(path, reader, decoder.position)
        if decoder.t0 is None:
            other = int(decoder.inputs.other)
            hint = (f" (its {other} frames are of other IDs: a car's log? --vehicle NAME maps "
                    "a car's frames; tireobs-can vehicles lists the profiles)"
                    if other and isinstance(net, Network) else "")
            raise LogError(f"{path}: no valid WheelSpeeds frame in the log{hint}")

    return chunks(), decoder


def _truncation(path: Path, reader: Any, frames: int) -> str:
    """A log shorter than its own header says (a BLF's file size: a copy cut short, a logger
    that lost power): what was read of it, else ""."""
    said = getattr(reader, "file_size", 0) if isinstance(reader, can.BLFReader) else 0
    size = path.stat().st_size
    if said > size:
        return (f"truncated: {size} of the {said} bytes its header gives; the {frames} frames "
                "before the cut were replayed")
    return ""


def _position(fh: Any) -> Callable[[], int]:
    """The OS's position in a reader's file (its buffer read ahead: close enough), or 0."""
    try:
        fd = fh.fileno()
    except (AttributeError, OSError, ValueError):
        return lambda: 0

    def where() -> int:
        try:
            return os.lseek(fd, 0, os.SEEK_CUR)
        except OSError:  # the reader closed it: the whole file is read
            return 1 << 62

    return where


def log_input_columns(path: str | Path, network: Network | Binding | None = None
                      ) -> tuple[dict[str, np.ndarray], Inputs]:
    """:func:`input_columns` of a log file, whole: the chunks of :func:`log_chunks` joined."""
    chunks, decoder = log_chunks(path, network)
    parts = [cols for cols, _ in chunks]
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}, decoder.inputs
