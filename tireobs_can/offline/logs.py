"""Recorded bus logs (candump ``-L``, .asc, .blf, ... via python-can) as replay input (adapter).

:func:`log_input_columns` decodes a log with the network's DBC, checks every frame as the daemon
checks it, and gives one row per accepted ``WheelSpeeds`` frame with the freshest brake pressures
and drive torques, i.e. the offline replay's input (``t`` from the first frame, ``t_bus`` the
frame's timestamp: epoch seconds, as candump writes it). candump ``-L`` logs go through the
vectorised reader (:mod:`~tireobs_can.offline.candump`), every other format through python-can.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator
from pathlib import Path

import can
import numpy as np

from tireobs_can.core.vehicle import WHEELS
from tireobs_can.errors import LogError
from tireobs_can.offline.candump import INPUT_COLUMN, candump_input_columns
from tireobs_can.protocol.inputs import Inputs
from tireobs_can.protocol.network import Network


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
