"""Lockstep runs (``tireobs-plant --lockstep``, ``tireobs-can run --clock bus``) on the
in-process virtual bus: the same run, frame for frame, however slow the machine; and the wall
clock's own accounting, every period a tick or a counted miss, on a starved loop."""

from __future__ import annotations

import math
import random
import threading

import can
import numpy as np
import pytest

from firmware_sim.bus_node import PlantNode
from firmware_sim.faults import FaultInjector, parse_fault
from firmware_sim.scenario import load_scenario
from tireobs_can.config import Config, ServiceConfig
from tireobs_can.daemon.bus import open_estimator_bus
from tireobs_can.daemon.lockstep import BusClock
from tireobs_can.daemon.service import EstimatorService
from tireobs_can.errors import BusError, ConfigError, LogError
from tireobs_can.offline.frames import estimate_frames, lockstep_times
from tireobs_can.offline.scoring import score_frames
from tireobs_can.protocol.lockstep import WRAP_US, LockstepCodec
from tireobs_can.protocol.network import Network
from tireobs_can.runtime.timing import Pacer

NET = Network()
CODEC = LockstepCodec(NET)
FAULTS = ("crc:0.02", "drop:0.02", "counter:0.02", "duplicate:0.02", "dlc:0.02", "delay:0.02")


class _SlowBus(can.BusABC):
    """A bus whose receive stalls at random, as a starved guest's does."""

    def __init__(self, inner: can.BusABC, seed: int) -> None:
        self.inner, self.rng = inner, random.Random(seed)
        super().__init__(channel=None)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        if self.rng.random() < 0.05:
            threading.Event().wait(self.rng.uniform(0.0, 0.004))
        return self.inner.recv(timeout)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.inner.send(msg, timeout)

    def shutdown(self) -> None:
        self.inner.shutdown()
        super().shutdown()


def _lockstep_run(channel: str, seconds: float, window: int, slow: int | None = None,
                  faults: tuple[str, ...] = ()):
    """Plant and daemon in two threads on the virtual bus, a spy recording everything (each
    with a network of its own: a codec keeps its alive counter)."""
    est_bus: can.BusABC = open_estimator_bus("virtual", channel, NET, lockstep=True)
    if slow is not None:
        est_bus = _SlowBus(est_bus, slow)
    plant_bus = can.Bus(interface="virtual", channel=channel,
                        can_filters=[{"can_id": CODEC.ack.frame_id, "can_mask": 0x7FF}])
    spy = can.Bus(interface="virtual", channel=channel)
    cfg = Config(service=ServiceConfig(interface="virtual", channel=channel, clock="bus",
                                       rt_priority=0, lock_memory=False, log_interval=3600.0))
    svc = EstimatorService(cfg, est_bus, Network())
    inj = FaultInjector([parse_fault(f) for f in faults], seed=3) if faults else None
    node = PlantNode(plant_bus, load_scenario("paper_braking"), Network(), inj, lockstep=True,
                     precompute=True, lockstep_window=window)
    stop = threading.Event()
    th = threading.Thread(target=svc.run, args=(stop,))
    th.start()
    try:
        node.run(threading.Event(), seconds)
    finally:
        stop.set()
        th.join()
    msgs = []
    while (m := spy.recv(0)) is not None:
        msgs.append(m)
    for b in (est_bus, plant_bus, spy):
        b.shutdown()
    return node, svc.stats(), msgs


def _payloads(msgs: list[can.Message], name: str) -> list[bytes]:
    fid = NET[name].frame_id
    return [bytes(m.data) for m in msgs if m.arbitration_id == fid]


def test_a_lockstep_run_is_the_same_run_however_slow_the_receiver():
    fast = _lockstep_run("ls-fast", 1.0, window=1)
    slow = _lockstep_run("ls-slow", 1.0, window=8, slow=11)
    for node, stats, msgs in (fast, slow):
        assert node.samples == node.syncs == stats.syncs == stats.ticks == 1001
        assert stats.missed == 0 and stats.lost == 0 and stats.tx_errors == 0
        assert stats.accepted == {"WheelSpeeds": 1001, "BrakePressures": 1001,
                                  "DriveTorque": 101, "VehicleAccel": 101}
        assert stats.sent["BenchSyncAck"] == 1001
        frames = estimate_frames(msgs, NET, lockstep=True)
        # one estimate a tick, stamped with its sample's plant time
        assert np.allclose(frames["TireForces"]["t_bus"], np.arange(1001) * 1e-3)
        acc, valid = score_frames(frames, node.truth_columns())
        assert acc.f_rmse < 10.0 and acc.v_rmse < 0.1 and valid > 0.99, (acc, valid)
    for name in ("TireForces", "VehicleSpeedEst", "EstimatorStatus"):
        assert _payloads(fast[2], name) == _payloads(slow[2], name), name


def test_a_lockstep_run_with_faults_accounts_for_each_one_exactly():
    node, stats, _ = _lockstep_run("ls-faults", 1.5, window=4, slow=5, faults=FAULTS)
    got = node.faults.totals() if node.faults else {}
    assert all(got.get(k.split(":")[0], 0) > 0 for k in FAULTS), got
    rej = stats.rejected
    assert rej["CRC"] == got["crc"] and rej["LENGTH"] == got["dlc"]
    assert rej["COUNTER"] == got["counter"] + got["duplicate"] + got["delay"]
    assert stats.lost == got["drop"] + got["crc"] + got["counter"] + got["dlc"] + got["delay"]
    assert stats.ticks == stats.syncs == node.samples and stats.missed == 0


def test_the_bus_clock_applies_frames_at_their_syncs_tick_and_answers_once():
    period_us = 1000
    wheel = NET["WheelSpeeds"]

    def sync(t_us: int, good: bool = True) -> can.Message:
        data = CODEC.sync_frame(t_us)
        if not good:
            data[0] ^= 0xFF
        return can.Message(arbitration_id=CODEC.sync.frame_id, is_extended_id=False, data=data)

    def speed() -> can.Message:
        return can.Message(arbitration_id=wheel.frame_id, is_extended_id=False,
                           data=wheel.encode({s: 30.0 for s in wheel.specs}))

    queue = [speed(), sync(5000), speed(), sync(10000, good=False), sync(10000), sync(10000),
             sync(3000), sync(WRAP_US - 1000), sync(0)]
    seen: list[float] = []
    clock = BusClock(period_us / 1e6, CODEC, lambda _t: queue.pop(0) if queue else None,
                     lambda _m, now: seen.append(now))
    ticks = []
    for _ in range(40):
        got = clock.wait()
        ticks.append((got, clock.answer))
    answered = [a for _, a in ticks if a is not None]
    # the first sync's tick at 5 ms with its frame; then 5 ticks to 10 ms, the second frame at
    # the last of them; the repeated 10 ms sync answered again without a tick; a bad sync
    # ignored; 3 ms (behind) and then 71 min ahead start the grid again; past the wrap, 0 is
    # the next tick
    assert answered == [5000, 10000, 10000, 3000, WRAP_US - 1000, 0]
    assert seen == [0.005, 0.010]
    ran = [g for g, _ in ticks if g is not None]
    assert [round(t * 1e3, 6) for t, _ in ran[:6]] == [5, 6, 7, 8, 9, 10]
    assert all(dt == pytest.approx(1e-3) for _, dt in ran)
    assert clock.bad_syncs == 1 and clock.restarts == 2 and clock.missed == 0
    assert clock.ticks == len(ran) == 6 + 1 + 2  # 3 ms restarts; WRAP-1 ms then 0 one apart


def test_a_plant_in_lockstep_without_an_estimator_says_what_is_missing():
    bus = can.Bus(interface="virtual", channel="ls-nobody")
    node = PlantNode(bus, load_scenario("paper_braking"), NET, lockstep=True, precompute=True,
                     ack_timeout=0.3, lockstep_window=1)
    with pytest.raises(BusError, match="--clock bus"):
        node.run(threading.Event(), 0.1)
    bus.shutdown()
    assert node.samples == 1


def test_lockstep_times_follow_the_syncs_and_the_acks_through_a_window():
    def msg(fid: int, data: bytes = bytes(8)) -> can.Message:
        return can.Message(arbitration_id=fid, is_extended_id=False, data=data)

    ws, tf = NET["WheelSpeeds"].frame_id, NET["TireForces"].frame_id
    log = [msg(ws), msg(CODEC.sync.frame_id, CODEC.sync_frame(1000)),
           msg(ws), msg(CODEC.sync.frame_id, CODEC.sync_frame(2000)),  # two in flight
           msg(tf), msg(CODEC.ack.frame_id, CODEC.ack_frame(1000)),
           msg(tf), msg(CODEC.ack.frame_id, CODEC.ack_frame(2000)), msg(tf)]
    assert lockstep_times(log, NET) == [0.001, 0.001, 0.002, 0.002, 0.001, 0.001, 0.002,
                                        0.002, 0.002]
    with pytest.raises(LogError, match="not a lockstep run"):
        lockstep_times(log[4:], NET)


def test_a_clock_that_is_neither_is_refused_with_its_key():
    with pytest.raises(ConfigError, match="clock"):
        ServiceConfig(clock="wall")


@pytest.mark.parametrize("seed", range(20))
def test_every_period_is_a_tick_or_a_counted_miss_however_starved(seed):
    """The wall clock's accounting (the daemon's Pacer): ticks that take up to 150 periods, a
    phase lock moving the grid, and a stop at any moment: after ``close`` the ticks and misses
    are exactly the periods the grid covered."""
    rng = random.Random(seed)
    now = [1000.0 + rng.random()]
    period = 1e-3

    def idle(t: float) -> None:
        now[0] += max(t, 0.0) + rng.choice((0.0, 0.0, 2e-5))  # a wake-up a little late

    pacer = Pacer(period, idle, clock=lambda: now[0])
    for _ in range(rng.randint(50, 400)):
        pacer.wait()
        work = rng.expovariate(1.0) * rng.choice((1e-5, 1e-3, 3e-2))
        now[0] += min(work, 0.15)  # the tick's work, the guest's stalls
        if rng.random() < 0.3:
            pacer.shift(rng.uniform(-5e-5, 5e-5))
    now[0] += rng.uniform(0.0, 0.2)  # the stop comes during the last tick's work
    pacer.close(now[0])
    covered = (now[0] - pacer.start - pacer.shifted) / period
    assert pacer.ticks + pacer.missed == math.floor(covered + 1e-9), covered
