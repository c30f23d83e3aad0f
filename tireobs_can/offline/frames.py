"""The estimator's own frames in a recorded log, decoded by message (adapter), to count them and
to score them against the plant's truth (:func:`~tireobs_can.offline.scoring.score_frames`)."""

from __future__ import annotations

import math
from collections.abc import Iterable

import can
import numpy as np

from tireobs_can.errors import FrameError, Reject
from tireobs_can.protocol.network import Network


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
            row["crc_ok"] = 0.0 if err.reason is Reject.CRC else 1.0
            row["error"] = 1.0
        rows[codec.name].append(row)
    out: dict[str, dict[str, np.ndarray]] = {}
    for name, rs in rows.items():
        keys = sorted({k for r in rs for k in r})
        out[name] = {k: np.array([r.get(k, math.nan) for r in rs]) for k in keys}
    return out
