"""The textbook estimator loop the project's is measured against (same inputs, outputs, checks)."""

from __future__ import annotations

import math
import threading
import time
from typing import cast

import can

from tireobs_can.core.params import DEFAULT_BRAKE_GAIN
from tireobs_can.core.vehicle import VehicleEstimator
from tireobs_can.protocol.network import Network, wheel_signals
from tireobs_can.runtime.timing import Histogram
from tireobs_can.tools.bench.measure import thread_cpu
from tireobs_can.tools.bench.micro import naive_crc


class NaiveEstimator(can.Listener):
    """The textbook loop: a python-can Notifier thread decodes each frame with cantools, the main
    loop sleeps one period with ``time.sleep``, steps the Python observers and encodes with
    cantools. Same inputs, same outputs, same checks (CRC) as the service."""

    def __init__(self, bus: can.BusABC, net: Network,
                 brake_gain: float = DEFAULT_BRAKE_GAIN) -> None:
        self.bus, self.net, self.db = bus, net, net.db
        self.vehicle = VehicleEstimator(brake_gain=brake_gain)
        self.ids = {net[n].frame_id: net[n] for n in ("WheelSpeeds", "BrakePressures",
                                                       "DriveTorque")}
        self.values = {n: [math.nan] * 4 for n in ("WheelSpeeds", "BrakePressures",
                                                   "DriveTorque")}
        self.new_speed: float | None = None  # driver stamp of a wheel speed not yet used
        self.lateness = Histogram()
        self.latency = Histogram(bin_width=10e-6, span=0.1)
        self.ticks = 0
        self.tids: set[int] = set()

    def on_message_received(self, msg: can.Message) -> None:
        self.tids.add(threading.get_native_id())
        codec = self.ids.get(msg.arbitration_id)
        if codec is None or msg.data[0] != naive_crc(msg.data, codec.data_ids):
            return
        sig = cast("dict[str, float]", self.db.decode_message(
            msg.arbitration_id, bytes(msg.data), decode_choices=False))
        self.values[codec.name] = [float(sig[s]) for s in wheel_signals(codec.name)]
        if codec.name == "WheelSpeeds":
            self.new_speed = msg.timestamp

    def run(self, stop: threading.Event, period: float = 1e-3) -> None:
        self.tids.add(threading.get_native_id())
        notifier = can.Notifier(self.bus, [self], timeout=0.1)
        tf, vs = self.net["TireForces"], self.net["VehicleSpeedEst"]
        msgs = [can.Message(arbitration_id=c.frame_id, is_extended_id=False) for c in (tf, vs)]
        t0 = prev = time.monotonic()
        counter = 0
        try:
            while not stop.is_set():
                time.sleep(period)
                now = time.monotonic()
                self.lateness.add(now - prev - period)  # relative pacing: each overshoot adds
                prev = now
                self.ticks += 1
                stamp, self.new_speed = self.new_speed, None
                speeds = self.values["WheelSpeeds"] if stamp is not None else [None] * 4
                est = self.vehicle.step(period, speeds, self.values["BrakePressures"],
                                        self.values["DriveTorque"])
                sig = [dict(zip(wheel_signals("TireForces"), (e.force for e in est.wheels))),
                       {"VehicleSpeed": est.v,
                        **dict(zip(wheel_signals("VehicleSpeedEst"),
                                   (e.slip for e in est.wheels)))}]
                for codec, msg, values in zip((tf, vs), msgs, sig):
                    data = bytearray(self.db.encode_message(
                        codec.frame_id, {**values, f"{codec.name}_Crc": 0,
                                         f"{codec.name}_Counter": counter}, strict=False))
                    data[0] = naive_crc(data, codec.data_ids)
                    msg.data = data
                    self.bus.send(msg)
                counter = (counter + 1) & 0xF
                if stamp is not None:
                    self.latency.add(time.time() - stamp)
        finally:
            self.cpu = sum(thread_cpu(t) for t in self.tids)  # before the Notifier's thread ends
            notifier.stop()
        self.wall = time.monotonic() - t0
