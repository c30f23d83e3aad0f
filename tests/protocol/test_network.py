"""The DBC and its codec: every message and signal round-trips at its limits, E2E profile 2,
invalid values, bus load."""

from __future__ import annotations

import math
import shutil
import subprocess
from pathlib import Path

import cantools
import pytest
from cantools.autosar import compute_profile2_crc
from hypothesis import given, settings
from hypothesis import strategies as st

from tireobs_can.errors import FrameError, Reject
from tireobs_can.protocol import e2e
from tireobs_can.protocol.busload import bus_load, frame_bits
from tireobs_can.protocol.network import (
    SYNC_ACK_MESSAGE,
    SYNC_MESSAGE,
    Network,
    default_dbc,
    load_database,
)

REPO_DBC = Path(__file__).parents[2] / "dbc" / "tireobs.dbc"
NET = Network()


def crc8h2f(data: bytes) -> int:
    """CRC-8H2F bit by bit (AUTOSAR: poly 0x2F, init 0xFF, final xor 0xFF), independent of the
    library the product uses."""
    crc = 0xFF
    for b in data:
        crc ^= b
        for _ in range(8):
            crc = ((crc << 1) ^ 0x2F) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


def test_repo_dbc_is_the_shipped_one_and_loads_strictly():
    assert REPO_DBC.resolve().read_bytes() == default_dbc().read_bytes()
    db = cantools.database.load_file(str(REPO_DBC), strict=True)
    assert {m.name for m in db.messages} == set(NET.codecs)
    for m in db.messages:  # cyclic, but the lockstep handshake (one a plant sample)
        assert m.length == 8 and not m.is_extended_frame
        assert bool(m.cycle_time) == (m.name not in (SYNC_MESSAGE, SYNC_ACK_MESSAGE)), m.name
        assert m.senders and m.comment
        assert len(NET[m.name].data_ids) == 16
    ids = [i for c in NET.codecs.values() for i in c.data_ids]
    assert len(ids) == len(set(ids)), "Data IDs must tell every message apart"


def test_every_signal_documents_its_invalid_value_or_that_it_has_none():
    for codec in NET.codecs.values():
        for sig in codec.message.signals:
            spec = codec.specs.get(sig.name)
            assert sig.comment, sig.name
            if spec is not None and spec.invalid is not None:
                assert "Invalid / not available: raw" in sig.comment, sig.name
                assert not spec.minimum <= spec.invalid <= spec.maximum, sig.name
            else:
                assert "No invalid value" in sig.comment, sig.name


def test_crc_is_autosar_crc8h2f_over_payload_and_data_id():
    assert crc8h2f(b"123456789") == 0xDF  # the standard check value
    codec = NET["WheelSpeeds"]
    frame = codec.encode({f"WheelSpeed_{w}": 50.0 for w in ("FL", "FR", "RL", "RR")}, counter=7)
    assert frame[1] & 0xF == 7
    assert frame[0] == crc8h2f(bytes(frame[1:]) + bytes([codec.data_ids[7]]))


@settings(max_examples=200, derandomize=True)
@given(payload=st.binary(min_size=8, max_size=8), data_id=st.integers(0, 255))
def test_crc_table_equals_cantools_profile2_helper(payload, data_id):
    ids = tuple((data_id + i) & 0xFF for i in range(16))
    assert e2e.crc(payload, ids) == compute_profile2_crc(payload, ids[payload[1] & 0xF])


def _limits(codec, name):
    spec = codec.specs[name]
    sig = codec.message.get_signal_by_name(name)
    values = [spec.minimum, spec.maximum, 0.5 * (spec.minimum + spec.maximum)]
    if spec.invalid is not None:
        values.append(None)
    return sig, values


@pytest.mark.parametrize("name", sorted(NET.codecs))
def test_every_signal_round_trips_at_its_limits_equal_to_cantools(name):
    codec = NET[name]
    db = codec.message
    pages = sorted({i for s in db.signals for i in (s.multiplexer_ids or ())}) or [None]
    for page in pages:
        sigs = [s for s in codec.specs if codec.message.get_signal_by_name(s).multiplexer_ids
                in (None, [page]) and s != codec.mux]
        for k in range(4):
            values = {}
            for s in sigs:
                _sig, vals = _limits(codec, s)
                values[s] = vals[k % len(vals)]
            if codec.mux:
                values[codec.mux] = float(page)
            frame = codec.encode(values, counter=k)
            out = codec.decode(frame)
            ref = db.decode(bytes(frame), decode_choices=False)  # cantools' own reading
            for s, x in values.items():
                if x is None:
                    assert math.isnan(out[s])
                    assert ref[s] == codec.specs[s].invalid
                else:
                    assert out[s] == pytest.approx(x, abs=codec.specs[s].scale / 2 + 1e-9)
                    assert out[s] == ref[s]


def test_out_of_range_values_saturate_on_encode_and_are_rejected_on_decode():
    codec = NET["TireForces"]
    frame = codec.encode({"TireForce_FL": 1e9, "TireForce_FR": -1e9, "TireForce_RL": 0.0,
                          "TireForce_RR": math.inf})
    out = codec.decode(frame)
    assert out["TireForce_FL"] == 16380 and out["TireForce_FR"] == -16380
    assert math.isnan(out["TireForce_RR"])  # inf is not a number to send: invalid
    # a raw value that is neither in range nor the invalid value: 250.1 bar
    bp = NET["BrakePressures"]
    frame = bytearray(bp.message.encode({"BrakePressures_Crc": 0, "BrakePressures_Counter": 1,
                                         "BrakePressure_FL": 250.1, "BrakePressure_FR": 0,
                                         "BrakePressure_RL": 0, "BrakePressure_RR": 0},
                                        strict=False))
    e2e.protect(frame, 1, bp.data_ids)
    with pytest.raises(FrameError) as err:
        bp.decode(frame)
    assert err.value.reason is Reject.RANGE


def test_bad_length_and_crc_are_told_apart():
    codec = NET["WheelSpeeds"]
    frame = codec.encode({f"WheelSpeed_{w}": 10.0 for w in ("FL", "FR", "RL", "RR")})
    for data, reason in ((frame[:7], Reject.LENGTH),
                         (bytes([frame[0] ^ 1]) + frame[1:], Reject.CRC)):
        with pytest.raises(FrameError) as err:
            codec.decode(data)
        assert err.value.reason is reason


def test_bus_load_of_the_default_layout():
    assert frame_bits(8) == 135  # worst-case stuffing, 11-bit ID, with interframe space
    assert frame_bits(0) == 55
    rows = bus_load(load_database())
    at_1m = sum(r.load(1e6) for r in rows)
    assert at_1m < 0.70
    # 1 ms: the inputs and the estimates; 10 ms: VehicleAccel, DriveTorque, EstimatorStatus,
    # VehicleSpeedRef and the three grip messages
    assert at_1m == pytest.approx((4 * 135 / 1e-3 + 7 * 135 / 10e-3 + 5 * 135 / 0.1) / 1e6)


@pytest.mark.skipif(shutil.which("cantools") is None, reason="cantools CLI not on PATH")
def test_cantools_dump_reads_the_dbc():
    out = subprocess.run(["cantools", "dump", str(REPO_DBC)], capture_output=True, text=True,
                         check=True).stdout
    for name in NET.codecs:
        assert name in out


LAID_OUT = [c for c in NET.codecs.values() if c.layout is not None]


def test_estimation_path_is_packed_by_the_layout():
    names = {c.name for c in LAID_OUT}
    assert {"WheelSpeeds", "BrakePressures", "DriveTorque", "TireForces", "VehicleSpeedEst",
            "EstimatorStatus"} <= names
    assert NET["EstimatorDiag"].layout is None  # multiplexed: cantools packs it


@pytest.mark.parametrize("codec", LAID_OUT, ids=lambda c: c.name)
@settings(max_examples=150, derandomize=True)
@given(data=st.data())
def test_layout_packs_and_unpacks_exactly_as_cantools(codec, data):
    msg = codec.message
    payload = data.draw(st.binary(min_size=msg.length, max_size=msg.length))
    assert codec.layout.decode(payload) == msg.decode(payload, decode_choices=False,
                                                      scaling=True)
    values = {}
    for sig in msg.signals:
        lo = sig.minimum if sig.minimum is not None else sig.conversion.raw_to_scaled(0)
        hi = sig.maximum if sig.maximum is not None else sig.conversion.raw_to_scaled(
            (1 << sig.length) - 1 if not sig.is_signed else (1 << (sig.length - 1)) - 1)
        values[sig.name] = data.draw(st.floats(lo, hi))
    assert codec.layout.encode(values) == msg.encode(values, scaling=True, padding=False,
                                                     strict=False)


@pytest.mark.parametrize("codec", LAID_OUT, ids=lambda c: c.name)
def test_layout_raw_columns_are_cantools_raw_values(codec):
    import numpy as np

    rng = np.random.default_rng(11)
    frames = rng.integers(0, 256, (200, codec.length), dtype=np.uint8)
    cols = codec.layout.raw_columns(frames)
    for k in range(len(frames)):
        raw = codec.message.decode(frames[k].tobytes(), decode_choices=False, scaling=False)
        assert {name: int(col[k]) for name, col in cols.items()} == raw
