"""The vectorised candump reader gives the replay exactly what python-can's reader plus the
daemon's checks give: same rows, same values, same rejections by reason, same losses."""

from __future__ import annotations

import numpy as np
import pytest

from tireobs_can.offline.candump import candump_input_columns, write_input_log
from tireobs_can.offline.logs import input_columns, log_input_columns, read_log
from tireobs_can.protocol import e2e
from tireobs_can.protocol.inputs import Reject
from tireobs_can.protocol.network import Network

NET = Network()


@pytest.fixture(scope="module")
def clean_log(tmp_path_factory, request):
    from firmware_sim.scenario import load_scenario
    from firmware_sim.simulate import run

    cols = run(load_scenario("noisy_dropouts"))  # NaN wheel speeds: invalid values on the bus
    path = tmp_path_factory.mktemp("logs") / "clean.log"
    write_input_log(path, {k: v[:3000] for k, v in cols.items()}, NET)
    return path


def _same(path):
    fast = candump_input_columns(path, NET)
    assert fast is not None
    slow = input_columns(read_log(path), NET)
    (fc, fi), (sc, si) = fast, slow
    assert fc.keys() == sc.keys()
    for k in sc:
        assert np.array_equal(fc[k], sc[k], equal_nan=True), k
    assert fi.rejected == si.rejected
    assert fi.accepted == si.accepted
    assert fi.lost == si.lost
    return fc, fi


def test_clean_log_reads_alike(clean_log):
    cols, inputs = _same(clean_log)
    assert cols["wheel_speed_row"].sum() == 3000 and inputs.rejected_total == 0
    assert np.isnan(cols["omega_fl"]).any()  # the dropouts came through as NaN


def _frame(name, values, counter):
    return NET[name].encode(values, counter=counter).hex().upper()


def test_corrupted_log_rejects_alike(clean_log, tmp_path):
    lines = clean_log.read_text().splitlines()
    out = []
    for k, line in enumerate(lines):
        head, data = line.rsplit("#", 1)
        if k % 97 == 5:  # payload changed, CRC not: CRC
            data = data[:6] + ("00" if data[6:8] != "00" else "11") + data[8:]
        elif k % 131 == 7:  # 6 bytes: LENGTH
            data = data[:12]
        elif k % 211 == 9:  # the same frame twice: COUNTER (repeated)
            out.append(line)
        elif 1500 <= k < 1512:  # 12 frames gone: a counter jump beyond max_delta
            continue
        out.append(f"{head}#{data}")
        if k % 300 == 11:  # other traffic, standard and extended, is skipped
            forces = dict.fromkeys(NET["TireForces"].specs, 0.0)
            out.append(f"{head.rsplit(' ', 1)[0]} 0C0#{_frame('TireForces', forces, 0)}")
            out.append(f"{head.rsplit(' ', 1)[0]} 18FF00FA#0011223344556677")
        if k == 2000:  # a value beyond the DBC range, well protected: RANGE
            ws = NET["WheelSpeeds"]
            spec = ws.specs["WheelSpeed_FL"]
            values = {f.name: 0 for f in ws.layout.fields}
            values["WheelSpeed_FL"] = spec.maximum + 5 * spec.scale  # not the invalid value
            assert spec.invalid is None or spec.invalid > values["WheelSpeed_FL"]
            raw = bytearray(ws.layout.encode(values))
            e2e.protect(raw, 0, ws.data_ids)
            out.append(f"{head.rsplit(' ', 1)[0]} 0A0#{raw.hex().upper()}")
    path = tmp_path / "bad.log"
    path.write_text("\n".join(out) + "\n")
    _cols, inputs = _same(path)
    for reason in (Reject.CRC, Reject.LENGTH, Reject.COUNTER, Reject.RANGE):
        assert inputs.rejected[reason] > 0, reason.name


def test_other_lines_fall_back_to_python_can(clean_log, tmp_path):
    path = tmp_path / "remote.log"
    text = clean_log.read_text()
    path.write_text(text + "(1800000099.000000) vcan0 0A0#R\n")
    assert candump_input_columns(path, NET) is None
    cols, _ = log_input_columns(path, NET)  # the general reader takes it
    assert cols["wheel_speed_row"].sum() == 3000
