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

from collections.abc import Iterable, Iterator
from pathlib import Path

import can
import numpy as np

from tireobs_can.errors import LogError
from tireobs_can.offline.candump import candump_input_columns, frame_columns
from tireobs_can.protocol.inputs import SLOTS, Inputs
from tireobs_can.protocol.network import INPUT_MESSAGES, Network
from tireobs_can.protocol.vehicle_network import Binding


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


def input_columns(messages: Iterable[can.Message], network: Network | Binding | None = None
                  ) -> tuple[dict[str, np.ndarray], Inputs]:
    """Replay input from the frames; the :class:`Inputs` holds the rejection counts and
    ``other`` the frames of IDs that are no input (a car's other traffic). With a car's
    profile (a :class:`Binding`) the columns get ``reverse``, 1 on the wheel-speed rows taken
    while the car reversed."""
    sources = network.sources if isinstance(network, Binding) else network or Network()
    inputs = Inputs(sources)
    # each slot's frames under the project's message name (the replay's columns)
    name_of = {fid: INPUT_MESSAGES[SLOTS.index(src.slot)]
               for fid, src in inputs.sources.items()}
    frames: dict[str, tuple[list[int], list[float], list[list[float]]]] = {
        n: ([], [], []) for n in INPUT_MESSAGES}
    latest = {"WheelSpeeds": inputs.wheel_speed, "BrakePressures": inputs.brake_pressure,
              "DriveTorque": inputs.drive_torque}
    reverse: list[bool] = []
    other = 0
    for k, msg in enumerate(messages):
        name = name_of.get(msg.arbitration_id)
        if name is None or msg.is_extended_id:
            other += 1  # other nodes' traffic is not an input (the daemon's kernel filter)
            continue
        t = float(msg.timestamp)
        if inputs.receive(msg.arbitration_id, msg.data, t, is_remote=msg.is_remote_frame,
                          is_error=msg.is_error_frame, is_fd=msg.is_fd) is None:
            pos, stamps, values = frames[name]
            pos.append(k)
            stamps.append(t)
            values.append(list(latest[name]))
            if name == "WheelSpeeds":
                reverse.append(inputs.reverse)
            inputs.new_wheel_speed = False
    inputs.other = other
    cols = frame_columns({n: (np.array(p, dtype=np.int64), np.array(t, dtype=np.float64),
                              np.array(v, dtype=np.float64).reshape(-1, 4))
                          for n, (p, t, v) in frames.items()})
    if isinstance(network, Binding):
        rows = cols["wheel_speed_row"] == 1.0
        cols["reverse"] = np.zeros(len(rows))
        cols["reverse"][rows] = np.array(reverse, dtype=np.float64)
    return cols, inputs


def log_input_columns(path: str | Path, network: Network | Binding | None = None
                      ) -> tuple[dict[str, np.ndarray], Inputs]:
    """:func:`input_columns` of a log file: candump ``-L`` logs through the vectorised reader
    (about 20 times faster), every other log, or line, through python-can's readers."""
    if not Path(path).is_file():
        raise LogError(f"{path}: no such file")
    if Path(path).suffix.lower() == ".log" and not isinstance(network, Binding):
        fast = candump_input_columns(path, network)
        if fast is not None:
            return fast
    return input_columns(read_log(path), network)
