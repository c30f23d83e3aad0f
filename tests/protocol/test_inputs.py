"""Receiver checks: alive counters (profile 2 with hysteresis), rejected frames counted by reason,
nothing of a rejected frame used."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_sim.faults import FaultInjector, FaultKind, FaultSpec, parse_fault
from tireobs_can.protocol.e2e import CounterMonitor, CounterStatus
from tireobs_can.protocol.inputs import Inputs, Reject
from tireobs_can.protocol.network import Network

NET = Network()
W = ("FL", "FR", "RL", "RR")
S = CounterStatus


def feed(mon: CounterMonitor, counters, dt=0.001):
    return [mon.check(c, k * dt) for k, c in enumerate(counters)]


def test_counter_sequence_statuses():
    mon = CounterMonitor()
    assert feed(mon, [3, 4, 4, 6, 7]) == [S.INITIAL, S.OK, S.REPEATED, S.OK_SOME_LOST, S.OK]
    assert mon.lost == 1


def test_single_wild_counter_is_rejected_alone():
    mon = CounterMonitor()
    got = feed(mon, [0, 1, 2, 9, 3, 4])  # one frame with a wrong counter between good ones
    assert got == [S.INITIAL, S.OK, S.OK, S.WRONG_SEQUENCE, S.OK, S.OK]


def test_restarted_sender_is_followed_after_the_sync_frames():
    mon = CounterMonitor(sync_frames=2)
    got = feed(mon, [0, 1, 2, 10, 11, 12, 13])
    assert got == [S.INITIAL, S.OK, S.OK, S.WRONG_SEQUENCE, S.WRONG_SEQUENCE, S.INITIAL, S.OK]


def test_a_silence_restarts_the_sequence():
    mon = CounterMonitor(timeout=0.004)
    feed(mon, [0, 1, 2])
    assert mon.check(9, 0.050) == S.INITIAL  # 50 ms later the counter has wrapped: no verdict


def test_a_frame_lost_right_after_the_first_is_counted():
    mon = CounterMonitor(timeout=0.004)
    assert [mon.check(0, 0.0), mon.check(2, 0.020)] == [S.INITIAL, S.OK_SOME_LOST]
    assert mon.lost == 1


def test_counter_check_follows_a_slower_sender():
    mon = CounterMonitor(timeout=0.004)
    got = feed(mon, [0, 1, 2, 3, 4, 4, 9, 5], dt=0.010)  # 10 ms frames, above the timeout
    assert got[5] == S.REPEATED and got[6] == S.WRONG_SEQUENCE and got[7] == S.OK


def test_a_burst_does_not_hide_the_next_lost_frame():
    mon = CounterMonitor(timeout=0.004)
    t, c = 0.0, 0
    for _ in range(20):  # 10 ms sender
        mon.check(c, t)
        t, c = t + 0.010, (c + 1) & 15
    for _ in range(10):  # ten queued frames at once
        mon.check(c, t)
        t, c = t + 1e-5, (c + 1) & 15
    assert mon.check((c + 1) & 15, t + 0.020) == S.OK_SOME_LOST  # one frame lost
    assert mon.lost == 1


def frame(name, counter=None, **values):
    codec = NET[name]
    sig = {"WheelSpeeds": "WheelSpeed", "BrakePressures": "BrakePressure",
           "DriveTorque": "DriveTorque"}[name]
    return codec.frame_id, codec.encode({f"{sig}_{w}": values.get(w, 10.0) for w in W}, counter)


def test_rejected_frames_are_counted_by_reason_and_not_used():
    inp = Inputs(NET)
    fid, good = frame("WheelSpeeds", 0, FL=50.0)
    assert inp.receive(fid, good, 0.0) is None
    assert inp.wheel_speed[0] == 50.0
    _, nxt = frame("WheelSpeeds", 1, FL=60.0)
    cases = [
        (bytes([nxt[0] ^ 0xFF]) + nxt[1:], {}, Reject.CRC),
        (nxt[:6], {}, Reject.LENGTH),
        (nxt, {"is_remote": True}, Reject.OTHER),
        (nxt, {"is_fd": True}, Reject.OTHER),
        (nxt, {"is_error": True}, Reject.OTHER),
        (good, {}, Reject.COUNTER),  # repeated counter 0
    ]
    for data, flags, reason in cases:
        assert inp.receive(fid, data, 0.0005, **flags) is reason
    assert inp.receive(0x123, nxt, 0.0006) is Reject.OTHER
    assert inp.wheel_speed[0] == 50.0, "nothing of a rejected frame may be used"
    assert inp.rejected == [1, 1, 1, 0, 4]
    assert inp.receive(fid, nxt, 0.001) is None
    assert inp.wheel_speed[0] == 60.0


def test_not_available_signal_is_a_missing_sample_of_that_wheel_only():
    inp = Inputs(NET)
    codec = NET["WheelSpeeds"]
    data = codec.encode({"WheelSpeed_FL": None, "WheelSpeed_FR": 20.0, "WheelSpeed_RL": 20.0,
                         "WheelSpeed_RR": 20.0})
    assert inp.receive(codec.frame_id, data, 0.0) is None
    speeds = inp.take_wheel_speed()
    assert speeds is not None and math.isnan(speeds[0]) and speeds[1:] == [20.0] * 3
    assert inp.take_wheel_speed() is None  # no new frame: the observers predict


def test_inputs_go_stale_after_their_budget():
    inp = Inputs(NET)
    fid, data = frame("BrakePressures", 0)
    inp.receive(fid, data, 1.0)
    assert inp.fresh("BrakePressures", 1.04) and not inp.fresh("BrakePressures", 1.06)


@pytest.mark.parametrize(("kind", "reason", "lost"), [
    (FaultKind.DROP, None, 1), (FaultKind.DELAY, Reject.COUNTER, 1),
    (FaultKind.DUPLICATE, Reject.COUNTER, 0), (FaultKind.CRC, Reject.CRC, 1),
    (FaultKind.COUNTER, Reject.COUNTER, 1), (FaultKind.DLC, Reject.LENGTH, 1),
    (FaultKind.BURST, None, 0)])
def test_each_injected_fault_costs_exactly_what_the_fault_table_says(kind, reason, lost):
    inj = FaultInjector([FaultSpec(kind, 0.05, ("WheelSpeeds",))], seed=3)
    inp = Inputs(NET)
    codec = NET["WheelSpeeds"]
    t = 0.0
    for k in range(3000):
        t = k * 0.001
        data = bytes(codec.encode({f"WheelSpeed_{w}": 30.0 + k * 1e-3 for w in W}))
        for out in inj.process("WheelSpeeds", data, codec.data_ids):
            inp.receive(codec.frame_id, out, t)
    n = inj.injected["WheelSpeeds"][kind.value]
    assert n > 50
    expect = [0] * len(Reject)
    if reason is not None:
        expect[reason] = n
    assert inp.rejected == expect
    assert inp.lost == lost * n


def test_fault_option_parsing():
    spec = parse_fault("crc:0.5:WheelSpeeds")
    assert spec.kind is FaultKind.CRC and spec.rate == 0.5 and spec.messages == ("WheelSpeeds",)
    for bad in ("crc", "bogus:0.1", "crc:x", "crc:2"):
        with pytest.raises(ValueError):
            parse_fault(bad)


def test_a_message_slower_than_its_dbc_gets_a_budget_from_its_measured_rate():
    """BrakePressures every 20 ms (+-20 % jitter) where the DBC says 1 ms: not stale between
    frames nor after one lost frame, stale after three lost intervals; the DBC budget stays the
    floor for a message that comes as fast as the DBC says."""
    inp = Inputs(NET)
    assert inp.budget["BrakePressures"] == pytest.approx(0.05)
    t = 0.0
    for k in range(60):
        t = 0.02 * k + 0.004 * ((-1) ** k)
        fid, data = frame("BrakePressures", k % 16)
        assert inp.receive(fid, data, t) is None
    assert inp.budget["BrakePressures"] == pytest.approx(0.06, rel=0.1)
    assert inp.fresh("BrakePressures", t + 0.045)  # one frame lost, the next one late
    assert not inp.fresh("BrakePressures", t + 0.07)
    assert inp.budget["WheelSpeeds"] == pytest.approx(0.05)  # no frame of it yet: the DBC's


def test_an_outage_is_not_taken_for_the_rate():
    inp = Inputs(NET)
    for k, t in enumerate([0.0, 0.02, 0.04, 0.06, 1.06, 1.08, 1.10]):  # a 1 s outage
        fid, data = frame("BrakePressures", k % 16)
        inp.receive(fid, data, t)
    assert inp.rates["BrakePressures"].interval == pytest.approx(0.02)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.sampled_from([1, 1, 1, 1, 2, 3, 0, 5, 15]),
                          st.sampled_from([0.001, 0.001, 0.01, 0.0, 0.05, 0.2, 1.5, -0.001])),
                max_size=80),
       st.integers(0, 15), st.integers(0, 3))
def test_counter_check_by_arrays_is_the_frame_by_frame_check(steps, start, split):
    """check_many over runs of frames (plain ones by arrays) gives the statuses, the lost count
    and the state of check() frame by frame."""
    counters, stamps, c, t = [], [], start, 100.0
    for dc, dt in steps:
        c, t = (c + dc) & 15, t + dt
        counters.append(c)
        stamps.append(t)
    one, many = CounterMonitor(), CounterMonitor()
    expected = [one.check(x, s) for x, s in zip(counters, stamps)]
    cut = [0, *sorted({min(len(counters), k * 7 + split) for k in range(4)}), len(counters)]
    got: list[int] = []
    for a, b in itertools.pairwise(cut):
        got += many.check_many(np.array(counters[a:b]), np.array(stamps[a:b])).tolist()
    assert got == [int(s) for s in expected]
    assert (many.lost, many.last, many.last_time, many.candidate) == \
        (one.lost, one.last, one.last_time, one.candidate)
    assert many.interval == one.interval


def test_a_lockstep_receiver_times_gaps_in_plant_time():
    # In a lockstep run a starved guest delivers the frames of one plant millisecond half a
    # second apart on the kernel's stamps; timed on those, a dropped frame before the silence
    # looks like a new sequence and is not counted lost. Timed in plant time it is.
    from tireobs_can.protocol.network import Network, wheel_signals

    net = Network()
    ws = net["WheelSpeeds"]
    frames = [ws.encode(dict.fromkeys(wheel_signals("WheelSpeeds"), 50.0), counter=c)
              for c in range(4)]
    for on_stamps, lost in ((True, 0), (False, 1)):
        inp = Inputs(net)
        inp.gaps_on_stamps = on_stamps
        inp.receive(ws.frame_id, frames[0], 0.000, stamp=100.000)
        inp.receive(ws.frame_id, frames[1], 0.001, stamp=100.001)
        # frame 2 dropped; frame 3 comes after a 0.5 s stall of the guest, 2 ms of plant time
        assert inp.receive(ws.frame_id, frames[3], 0.003, stamp=100.501) is None
        assert inp.lost == lost
