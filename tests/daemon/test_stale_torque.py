"""D30 in the daemon's tick: a wheel speed whose torque frame is older than it, on the bus.

A generated member (firmware_sim.family: seed 1 member 61, a drive torque modulating at a few
Hz on three wheels, every input in frames of its own every 28 ms) goes through the service's
tick frame by frame, ticking at 1 kHz on the frames' grid, as tests/daemon/test_reliability.py
drives it; the forces it sends are scored at the wheel-speed samples against the plant's truth,
and against the replay of the same frames (docs/observer.md, D30)."""

from __future__ import annotations

import types

import numpy as np
from capture_bus import CaptureBus

from firmware_sim.family import member
from firmware_sim.simulate import run
from tireobs_can.config import Config, ServiceConfig
from tireobs_can.core.types import Health
from tireobs_can.daemon.service import EstimatorService
from tireobs_can.offline.estimation import estimate_columns
from tireobs_can.protocol.network import Network, wheel_signals
from tireobs_can.runtime.timing import Histogram
from tireobs_can.tools.bench.families import SETTLE, observer_params
from tireobs_can.tools.bench.rates import as_on_the_bus

NET = Network()
W, WL = ("FL", "FR", "RL", "RR"), ("fl", "fr", "rl", "rr")
INPUTS = (("WheelSpeeds", "omega"), ("BrakePressures", "brake_pressure"),
          ("DriveTorque", "drive_torque"))


def test_a_torque_that_moved_since_its_frame_is_not_valid_in_the_daemon():
    m = member(1, 61)
    assert not m.together  # (the torque in frames of its own)
    cols = run(m.scenario)
    frames = as_on_the_bus(cols, m.period, m.jitter, m.scenario.seed, m.together)
    params = observer_params(m)
    now = {"t": 0.0}
    bus = CaptureBus()
    cfg = Config(observer=params, brake_gain=m.scenario.brake_gain,
                 service=ServiceConfig(interface="virtual", rt_priority=0, lock_memory=False))
    svc = EstimatorService(cfg, bus, NET, clock=lambda: now["t"])
    svc.pacer = types.SimpleNamespace(ticks=0, missed=0, lateness=Histogram(), last_tick=0.0,
                                      shift=lambda dt: None)
    tf = NET["TireForces"]
    sent, rows = [], []
    for k, t in enumerate(cols["t"]):
        now["t"] = t
        for name, col in INPUTS:
            if np.isfinite(frames[f"{col}_fl"][k]):
                codec = NET[name]
                vals = {s: frames[f"{col}_{x}"][k] for s, x in zip(wheel_signals(name), WL)}
                assert svc.inputs.receive(codec.frame_id, codec.encode(vals), t, stamp=t) is None
        svc.pacer.ticks = k
        svc.tick(t, 1e-3 if k else 0.0)
        if np.isfinite(frames["omega_fl"][k]) and t >= SETTLE:
            forces = tf.decode(next(d for fid, d in bus.sent if fid == tf.frame_id))
            sent.append([forces[f"TireForce_{w}"] for w in W])
            rows.append(k)
        bus.sent.clear()
    f = np.array(sent, dtype=np.float64)
    truth = np.stack([cols[f"F_true_{x}"][rows] for x in WL], axis=1)
    valid = np.isfinite(f)
    wrong = valid & (np.abs(np.where(valid, f, 0.0) - truth) > 0.1 * params.normal_load)
    # the replay of the same frames: the same rule (D30) from the same frames' ages
    est = estimate_columns(frames, params, m.scenario.brake_gain)
    replay = np.stack([(est[f"health_{x}"][rows].astype(int) & Health.VALID) != 0 for x in WL],
                      axis=1)
    assert wrong.sum() == 0, f"{wrong.sum()} of {valid.sum()} VALID forces off by 10 % of Fz"
    assert valid.sum() >= 0.8 * replay.sum() > 0  # (the daemon's VALID is the replay's)
