"""The estimator's own frames in a recorded log, decoded by message (adapter), to count them and
to score them against the plant's truth (:func:`~tireobs_can.offline.scoring.score_frames`)."""

from __future__ import annotations

import math
from collections.abc import Iterable

import can
import numpy as np

from tireobs_can.errors import FrameError, LogError, Reject
from tireobs_can.protocol.lockstep import WRAP_US, LockstepCodec
from tireobs_can.protocol.network import (
    ACCEL_MESSAGE,
    OWN_MESSAGES,
    SYNC_ACK_MESSAGE,
    SYNC_MESSAGE,
    Network,
)


def estimate_frames(messages: Iterable[can.Message], network: Network | None = None,
                    lockstep: bool = False) -> dict[str, dict[str, np.ndarray]]:
    """The estimator's frames by message: ``t_bus``, ``counter``, ``crc_ok`` and every signal.

    Frames that fail their CRC are kept with ``crc_ok`` 0 and NaN signals, so that a test can
    count them; nothing else is dropped. ``lockstep``: a lockstep run's log, each frame's
    ``t_bus`` the plant time of its step (:func:`lockstep_times`), the handshake's frames
    (``BenchSync``, ``BenchSyncAck``) among the messages.
    """
    net = network or Network()
    names = (*OWN_MESSAGES, "VehicleSpeedRef", "WheelSpeeds", "BrakePressures", "DriveTorque",
             ACCEL_MESSAGE, SYNC_MESSAGE, SYNC_ACK_MESSAGE)
    ids = {net[n].frame_id: net[n] for n in names if n in net.codecs}
    rows: dict[str, list[dict[str, float]]] = {n: [] for n in names}
    msgs = list(messages)
    times = lockstep_times(msgs, net) if lockstep else [float(m.timestamp) for m in msgs]
    for msg, t in zip(msgs, times):
        codec = ids.get(msg.arbitration_id)
        if codec is None or msg.is_extended_id:
            continue
        row = {"t_bus": t, "counter": float(codec.counter_of(msg.data))
               if len(msg.data) > 1 else math.nan, "crc_ok": 1.0}
        try:
            row.update(codec.decode(msg.data))
        except FrameError as err:
            row["crc_ok"] = 0.0 if err.reason is Reject.CRC else 1.0
            row["error"] = 1.0
        rows[codec.name].append(row)
    out: dict[str, dict[str, np.ndarray]] = {}
    for name, rs in rows.items():
        keys = sorted({k for r in rs for k in r})
        out[name] = {k: np.array([r.get(k, math.nan) for r in rs]) for k in keys}
    return out


def lockstep_times(messages: list[can.Message], network: Network) -> list[float]:
    """The plant time (s) of each frame of a lockstep run's log, in bus order.

    The plant's frames of a sample come before its ``BenchSync``, which carries the sample's
    time; the estimator's frames of the ticks up to it come before its ``BenchSyncAck`` of the
    same time. So an estimator frame (its own messages and the ack) gets the time of the next
    ack, any other frame the time of the next sync, whatever the plant's window of samples in
    flight interleaves. Frames after the last one (the estimator's last words at its stop) get
    the last time. LogError when the log holds no sync at all: not a lockstep run.
    """
    codec = LockstepCodec(network)
    sync_id, ack_id = codec.sync.frame_id, codec.ack.frame_id
    own = {network[n].frame_id for n in OWN_MESSAGES if n in network.codecs} | {ack_id}
    out = [math.nan] * len(messages)
    waiting: dict[bool, list[int]] = {True: [], False: []}  # estimator's / others' frames
    last = {True: math.nan, False: math.nan}
    wraps = {True: 0, False: 0}
    for i, msg in enumerate(messages):
        ours = msg.arbitration_id in own and not msg.is_extended_id
        waiting[ours].append(i)
        if msg.arbitration_id not in (sync_id, ack_id):
            continue
        try:
            raw = codec.ack_time(msg.data) if ours else codec.sync_time(msg.data)
        except FrameError:
            continue
        prev = last[ours]
        if not math.isnan(prev) and raw + wraps[ours] * WRAP_US < prev * 1e6 - WRAP_US // 2:
            wraps[ours] += 1  # the 32-bit time wrapped
        t = last[ours] = (raw + wraps[ours] * WRAP_US) / 1e6
        for j in waiting[ours]:
            out[j] = t
        waiting[ours].clear()
    if math.isnan(last[False]):
        raise LogError("no BenchSync frame in the log: not a lockstep run")
    for ours, idx in waiting.items():
        t = last[ours] if not math.isnan(last[ours]) else last[False]
        for j in idx:
            out[j] = t
    return out
