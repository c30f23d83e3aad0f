"""Stale and missing inputs, arbitrary frames and values: the estimator predicts within its
budget, then sends invalid values instead of stale numbers, recovers by itself, and never lets
a NaN, an exception or an out-of-bounds number out.

The service's tick is driven here without a clock or threads: one tick per plant sample, the
frames of that sample received first, so the figures (recovery times) are exact and repeatable.
"""

from __future__ import annotations

import math
import threading
import time
import types
from collections.abc import Callable

import can
import numpy as np
import pytest
from capture_bus import CaptureBus
from fixed_oracle import FixedPointObserver
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tireobs_can.config import Config, ServiceConfig
from tireobs_can.core.observer import SlidingModeObserver
from tireobs_can.core.params import MAX_SPEED
from tireobs_can.core.types import Health
from tireobs_can.daemon.service import EstimatorService
from tireobs_can.errors import BusError
from tireobs_can.protocol.inputs import Inputs
from tireobs_can.protocol.network import Network, wheel_signals
from tireobs_can.runtime.timing import Histogram

NET = Network()
W = ("FL", "FR", "RL", "RR")
WL = ("fl", "fr", "rl", "rr")


Drop = Callable[[str, float], bool]  # (message, t) -> leave this frame out


def drive(cols: dict[str, np.ndarray], drop: Drop, reference: bool = False,
          na_wheel: Callable[[float], int | None] = lambda t: None) -> dict[str, np.ndarray]:
    """Run the service over a plant run; per tick: time, forces sent (NaN = invalid), health."""
    now = {"t": 0.0}
    bus = CaptureBus()
    cfg = Config(service=ServiceConfig(interface="virtual", rt_priority=0, lock_memory=False,
                                       compiled_kernel=not reference))
    svc = EstimatorService(cfg, bus, NET, clock=lambda: now["t"])
    svc.pacer = types.SimpleNamespace(ticks=0, missed=0, lateness=Histogram(), last_tick=0.0,
                                      shift=lambda dt: None)  # ticks on the frames' grid
    tf = NET["TireForces"]
    out_t, out_f = [], []
    for k, t in enumerate(cols["t"]):
        now["t"] = t
        values = {name: {sig: cols[f"{col}_{x}"][k] for sig, x in zip(wheel_signals(name), WL)}
                  for name, col in (("WheelSpeeds", "omega"), ("BrakePressures", "brake_pressure"),
                                    ("DriveTorque", "drive_torque"))}
        na = na_wheel(t)
        if na is not None:
            values["WheelSpeeds"][f"WheelSpeed_{W[na]}"] = None
        for name, vals in values.items():
            if name == "DriveTorque" and k % 10:
                continue
            if not drop(name, t):
                codec = NET[name]
                svc.inputs.receive(codec.frame_id, codec.encode(vals), t, stamp=t)
        svc.pacer.ticks = k
        svc.tick(t, 1e-3 if k else 0.0)
        data = next(d for fid, d in bus.sent if fid == tf.frame_id)  # this tick's forces
        forces = tf.decode(data)
        out_t.append(t)
        out_f.append([forces[f"TireForce_{w}"] for w in W])
        bus.sent.clear()
    f = np.array(out_f)
    return {"t": np.array(out_t), "F": f, "valid": np.isfinite(f),
            "truth": np.stack([cols[f"F_true_{x}"] for x in WL], axis=1)}


def recovery(run: dict[str, np.ndarray], back: float, band: float = 100.0) -> tuple[float, float]:
    """(s until every wheel is valid again, s until every force error is within ``band``)."""
    t = run["t"]
    after = t >= back
    ok = np.all(run["valid"], axis=1) & after
    t_valid = float(t[np.argmax(ok)] - back) if ok.any() else math.inf
    err = np.abs(np.nan_to_num(run["F"], nan=1e9) - run["truth"])
    good = np.all(err < band, axis=1) & after
    # from that instant on, not just once
    idx = np.flatnonzero(after & ~good)
    t_acc = float(t[idx[-1] + 1] - back) if idx.size and idx[-1] + 1 < len(t) else (
        0.0 if not idx.size else math.inf)
    return t_valid, t_acc


@pytest.fixture
def braking(scenario_run):
    return scenario_run("paper_braking")


def test_a_5_ms_gap_is_predicted_through_without_invalid_frames(braking):
    run = drive(braking, lambda name, t: name == "WheelSpeeds" and 2.0 <= t < 2.005)
    assert np.all(run["valid"][run["t"] > 0.3])  # after the start-up transient (a reset)


@pytest.mark.parametrize("reference", [False, True], ids=["kernel", "reference"])
def test_a_80_ms_gap_goes_invalid_after_the_budget_and_recovers(braking, reference):
    run = drive(braking, lambda name, t: name == "WheelSpeeds" and 2.0 <= t < 2.08, reference)
    t, valid = run["t"], np.all(run["valid"], axis=1)
    assert np.all(valid[(t > 0.3) & (t < 2.045)])  # predicting within the 50 ms budget
    assert not np.any(valid[(t > 2.052) & (t < 2.08)])  # then invalid, not stale numbers
    t_valid, t_acc = recovery(run, 2.08)
    assert t_valid <= 0.002 and t_acc <= 0.05, (t_valid, t_acc)


def test_a_1_s_outage_restarts_the_observers_and_recovers(braking):
    run = drive(braking, lambda name, t: name == "WheelSpeeds" and 1.5 <= t < 2.5)
    t, valid = run["t"], np.all(run["valid"], axis=1)
    assert not np.any(valid[(t > 1.552) & (t < 2.5)])
    t_valid, t_acc = recovery(run, 2.5)
    assert t_valid <= 0.15 and t_acc <= 0.3, (t_valid, t_acc)  # RESET holds 0.1 s


def test_stale_brake_pressure_invalidates_every_wheel_until_it_returns(braking):
    run = drive(braking, lambda name, t: name == "BrakePressures" and 2.0 <= t < 2.1)
    t, valid = run["t"], np.all(run["valid"], axis=1)
    assert not np.any(valid[(t > 2.052) & (t < 2.1)])
    assert recovery(run, 2.1)[0] <= 0.002


def test_a_not_available_wheel_speed_invalidates_that_wheel_only(braking):
    run = drive(braking, lambda name, t: False, na_wheel=lambda t: 1 if 2.0 <= t < 2.1 else None)
    t = run["t"]
    window = (t > 2.052) & (t < 2.1)
    assert not np.any(run["valid"][window, 1])
    assert np.all(run["valid"][window][:, [0, 2, 3]])


# -- arbitrary input -------------------------------------------------------------------------

@settings(max_examples=300, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(frame_id=st.sampled_from([0x0A0, 0x0A1, 0x0A8, 0x123, 0x7FF]),
       data=st.binary(min_size=0, max_size=12),
       fix_crc=st.booleans(), remote=st.booleans(), fd=st.booleans())
def test_arbitrary_frames_never_raise_and_rejected_ones_change_nothing(frame_id, data, fix_crc,
                                                                       remote, fd):
    from tireobs_can.protocol import e2e

    inp = Inputs(NET)
    codec = NET.by_id.get(frame_id)
    data = bytearray(data)
    if fix_crc and codec is not None and len(data) >= 2:
        e2e.protect(data, data[1], codec.data_ids)  # a well-formed CRC over arbitrary payload
    before = (list(inp.wheel_speed), list(inp.brake_pressure), list(inp.drive_torque))
    reason = inp.receive(frame_id, bytes(data), 0.0, is_remote=remote, is_fd=fd)
    after = (inp.wheel_speed, inp.brake_pressure, inp.drive_torque)
    if reason is not None:
        assert [list(a) for a in after] == [list(b) for b in before]
        assert sum(inp.rejected) == 1
    else:
        for values, (lo, hi) in zip(after, ((0, 500), (0, 250), (-4000, 4000))):
            assert all(math.isnan(x) or lo <= x <= hi for x in values)


finite = st.floats(allow_nan=True, allow_infinity=True, width=64)


@settings(max_examples=200, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(steps=st.lists(st.tuples(st.floats(-1.0, 2.0) | finite, finite | st.none(), finite),
                      min_size=1, max_size=60),
       fixed=st.booleans())
def test_observers_never_emit_nan_inf_or_out_of_bounds(steps, fixed):
    obs = FixedPointObserver() if fixed else SlidingModeObserver()
    f_max = obs.p.mu_max * obs.p.normal_load
    for dt, omega, torque in steps:
        e = obs.step(dt, omega, torque)
        for x in (e.omega, e.v, e.force, e.slip, e.theta1, e.theta2):
            assert math.isfinite(x)
        assert 0.0 <= e.v <= MAX_SPEED + 1e-6 and abs(e.force) <= f_max + 1e-6
        assert -1.0 - 1e-9 <= e.slip <= 1.0 + 1e-9


def test_divergence_is_detected_reset_and_reported():
    obs = SlidingModeObserver()
    obs.step(0.001, 90.0, 0.0)
    seen = Health(0)
    for k in range(200):  # a wheel speed the model cannot follow: +1000 rad/s^2, no torque
        seen |= obs.step(0.001, 90.0 + 1.0 * k, 0.0).health
    assert seen & Health.RESET


# -- bus faults ------------------------------------------------------------------------------

class DeadBus(can.BusABC):
    """A bus whose interface went away: every receive and send fails, as SocketCAN's do."""

    def __init__(self) -> None:
        super().__init__(channel="dead")

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        raise can.CanOperationError("Failed to transmit: [Errno 100] Network is down")

    def _recv_internal(self, timeout: float | None):
        raise can.CanOperationError("Error receiving: [Errno 19] No such device")


def _svc(opener, give_up: float = 60.0) -> EstimatorService:
    cfg = Config(service=ServiceConfig(interface="virtual", rt_priority=0, lock_memory=False,
                                       bus_give_up=give_up))
    return EstimatorService(cfg, DeadBus(), NET, opener=opener)


def test_bus_fault_is_reported_retried_with_backoff_and_resumed():
    attempts: list[float] = []
    good = can.Bus(interface="virtual", channel="reopen-test")
    listener = can.Bus(interface="virtual", channel="reopen-test")

    def opener() -> can.BusABC:
        attempts.append(time.monotonic())
        if len(attempts) < 4:
            raise OSError(19, "No such device")  # the interface is not back yet
        return good

    svc = _svc(opener)
    stop = threading.Event()
    threading.Timer(1.5, stop.set).start()
    stats = svc.run(stop)
    frames = []
    while (m := listener.recv(0.0)) is not None:
        frames.append(m)
    good.shutdown()
    listener.shutdown()
    assert stats.bus_errors >= 1 and stats.reopens == 1 and len(attempts) == 4
    waits = np.diff(attempts)
    assert np.all(waits[1:] > 1.5 * waits[:-1])  # the waits double
    assert stats.ticks > 1000  # the loop kept ticking while the bus was down
    assert any(m.arbitration_id == NET["TireForces"].frame_id for m in frames)  # resumed


def test_a_bus_that_never_returns_ends_the_daemon_for_systemd_to_restart():
    def opener() -> can.BusABC:
        raise OSError(19, "No such device")

    svc = _svc(opener, give_up=0.3)
    with pytest.raises(BusError, match="giving up"):
        svc.run(threading.Event())


class FullQueueBus(CaptureBus):
    """Every other transmit fails as SocketCAN's does when the queue is full (ENOBUFS)."""

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if len(self.sent) % 2:
            self.sent.append((-1, b""))
            raise can.CanOperationError("Failed to transmit: [Errno 105] No buffer space")
        super().send(msg, timeout)


def test_a_full_transmit_queue_is_counted_and_the_loop_goes_on():
    cfg = Config(service=ServiceConfig(interface="virtual", rt_priority=0, lock_memory=False))
    svc = EstimatorService(cfg, FullQueueBus(), NET)
    stop = threading.Event()
    threading.Timer(0.3, stop.set).start()
    stats = svc.run(stop)
    # every period of the 0.3 s a tick or a counted miss; every other transmit failed
    assert stats.ticks > 0
    assert abs(stats.ticks + stats.missed - (stats.elapsed - stats.grid_shift) / 1e-3) <= 1
    assert stats.tx_errors > 0 and abs(stats.tx_errors - sum(stats.sent.values())) <= 1
    assert stats.sent["TireForces"] > 0 and stats.sent["VehicleSpeedEst"] > 0


def test_wall_clock_jumps_in_frame_stamps_change_nothing_but_one_gap():
    inp = Inputs(NET)
    codec = NET["WheelSpeeds"]
    stamps = [0.0, 0.001, 0.002, -3600.0, -3599.999, 7200.0, 7200.001]  # jumps back and forward
    for k, stamp in enumerate(stamps):
        data = codec.encode({f"WheelSpeed_{w}": 20.0 for w in W})
        assert inp.receive(codec.frame_id, data, k * 0.001, stamp=stamp) is None
    assert sum(inp.rejected) == 0 and inp.lost == 0
    assert inp.fresh("WheelSpeeds", 0.007)  # staleness is on the monotonic clock
