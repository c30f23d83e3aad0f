"""The demo: plant emulator and estimator daemon together on an in-process virtual bus (adapter).

Three python-can ``virtual`` buses on one channel: the plant node sends the sensor frames in real
time, the estimator service ticks at 1 kHz and sends its estimates, and a recorder writes every
frame to a candump ``-L`` log. At the end the log is read back, decoded with the DBC and the
estimate frames are scored against the plant's truth: the same path a user takes with a real
bus and ``candump -L``.
"""

from __future__ import annotations

import math
import sys
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from pathlib import Path

import can
import numpy as np

from firmware_sim.bus_node import PlantNode
from firmware_sim.faults import FaultInjector
from firmware_sim.scenario import Scenario
from tireobs_can.config import Config
from tireobs_can.core.types import health_names
from tireobs_can.daemon.bus import bind, open_estimator_bus
from tireobs_can.daemon.service import EstimatorService
from tireobs_can.daemon.telemetry import TickStats
from tireobs_can.offline.frames import estimate_frames
from tireobs_can.offline.logs import read_log
from tireobs_can.offline.scoring import Accuracy, score_frames
from tireobs_can.protocol.vehicle_network import bind_profile

# What the demo's run is held to: the vcan tests' bounds (F over the frames sent VALID)
TARGETS = {"f_rmse": 60.0, "v_rmse": 0.3, "valid": 0.98}


@dataclass
class DemoResult:
    accuracy: Accuracy
    valid_fraction: float
    stats: TickStats
    log_path: Path
    frames_logged: int
    truth: dict[str, np.ndarray]
    plant_sent: dict[str, int]
    frames: dict[str, dict[str, np.ndarray]]  # the log, decoded by message
    has_torque: bool = True  # the bus carries the wheel torque: forces are estimated
    own_network: bool = True  # the project's network: the torque always known, VALID targeted

    def verdict(self) -> str:
        """PASS or FAIL against :data:`TARGETS`, with each figure and its bound. On a car's
        bus the torque is known only part of the time: the forces are scored where they were
        sent VALID, if anywhere, and their share is not a target."""
        a, checks = self.accuracy, []
        if self.has_torque and (self.own_network or math.isfinite(a.f_rmse)):
            checks.append((a.f_rmse <= TARGETS["f_rmse"],
                           f"F RMSE (VALID samples) {a.f_rmse:.1f} <= {TARGETS['f_rmse']:g} N"))
        checks.append((a.v_rmse <= TARGETS["v_rmse"],
                       f"v RMSE {a.v_rmse:.3f} <= {TARGETS['v_rmse']:g} m/s"))
        if self.has_torque and self.own_network:
            checks.append((self.valid_fraction >= TARGETS["valid"],
                           f"VALID {100 * self.valid_fraction:.1f} >= "
                           f"{100 * TARGETS['valid']:g} % of the frames"))
        ok = all(passed for passed, _ in checks)  # a NaN figure fails its check
        return f"verdict: {'PASS' if ok else 'FAIL'} ({'; '.join(t for _, t in checks)})"


def run_demo(sc: Scenario, cfg: Config, log_path: Path, duration: float | None = None,
             live: Callable[[str], None] | None = print, channel: str = "vcan0",
             live_every: float = 0.5, faults: FaultInjector | None = None,
             periods: Mapping[str, float] | None = None) -> DemoResult:
    """Run the scenario (or its first ``duration`` s); ``faults`` and ``periods`` (s, by message
    name) go to the plant node."""
    binding = bind(cfg)  # service.vehicle: the car's frames (the project's network by default)
    # the emulated car's bus is the demo's own: the estimates go out on it to be scored
    cfg = replace(cfg, service=replace(cfg.service, transmit_on_car_bus=True))
    net = binding.network
    # the plant's wheel is the scenario's: the car's linear wheel speeds stay the true ones
    plant_side = bind_profile(binding.profile, sc.vehicle.radius, sc.brake_gain,
                              cfg.service.dbc, cfg.service.base_id)
    stop = threading.Event()
    plant_bus = can.Bus(interface="virtual", channel=channel)
    est_bus = open_estimator_bus("virtual", channel, binding)
    rec_bus = can.Bus(interface="virtual", channel=channel)
    writer = can.Logger(str(log_path))
    recording = threading.Event()
    recording.set()

    def record() -> None:  # until told to stop, then until the queue is empty: nothing is lost
        while (msg := rec_bus.recv(0.05)) is not None or recording.is_set():
            if msg is not None:
                writer.on_message_received(msg)

    svc = EstimatorService(cfg, est_bus, binding)
    plant = PlantNode(plant_bus, sc, net, faults, periods, precompute=True,
                      vehicle=plant_side if binding.vehicle is not None else None)
    plant.prepare()  # the lap is computed before any clock starts
    # Three threads share the GIL: hand it over often, or a waiting tick is late by the
    # interpreter's default 5 ms switch interval.
    switch = sys.getswitchinterval()
    sys.setswitchinterval(2e-4)
    plant_stop = threading.Event()  # the lap's end, or an interrupt
    threads = [threading.Thread(target=svc.run, args=(stop,), name="estimator"),
               threading.Thread(target=plant.run, args=(plant_stop, duration), name="plant")]
    recorder = threading.Thread(target=record, name="recorder")
    recorder.start()
    try:
        for th in threads:
            th.start()
        next_line = time.monotonic()
        while threads[1].is_alive():
            threads[1].join(timeout=0.05)
            if live and time.monotonic() >= next_line:
                next_line += live_every
                line = _live_line(plant, svc)
                if line:
                    live(line)
        time.sleep(0.02)  # the last frames' estimates
    finally:
        plant_stop.set()
        stop.set()
        for th in threads:
            th.join()
        sys.setswitchinterval(switch)
        recording.clear()
        recorder.join()
        writer.stop()
        for bus in (plant_bus, svc.bus, rec_bus):
            bus.shutdown()
    truth = plant.truth_columns()
    frames = estimate_frames(read_log(log_path), net)
    acc, frac = score_frames(frames, truth)
    n = sum(len(f.get("t_bus", ())) for f in frames.values())
    return DemoResult(acc, frac, svc.stats(), log_path, n, truth, dict(plant.sent), frames,
                      binding.has_torque, binding.profile.own_network)


def _live_line(plant: PlantNode, svc: EstimatorService) -> str | None:
    s, e = plant.latest, svc.estimate
    if s is None or e is None:
        return None
    w = e.wheels[0]
    force = f"est {w.force:7.0f}" if svc.has_torque else "no force on this bus"
    v_sent = svc.speed_source(e, svc.clock()).v  # a car's unknown torque: the reference's
    return (f"t={plant.t_offset + s.t:4.1f} s  v {s.v:5.2f} m/s (est {v_sent:5.2f})  "
            f"F_fl {s.force[0]:7.0f} N ({force})  "
            f"slip_fl {s.slip[0]:+.3f} (est {w.slip:+.3f})  health_fl "
            f"{health_names(svc.health[0])}")  # as sent: a car's unknown torque is STALE
