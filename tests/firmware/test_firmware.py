"""The ECU step as Cortex-M4 firmware on QEMU: bit for bit the host build of the same fxp.c
(and that one the integer oracle's), and its cost.

The build and QEMU need gcc-arm-none-eabi and qemu-system-arm (``.ci/run`` installs them); the
tests that need them skip without them. The host tests below them run everywhere.
"""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from fixed_oracle import EcuEstimator, ratio

from tireobs_can.core.ecu import EcuGains, EcuScaling, Fault
from tireobs_can.core.kernel import CompiledEcu
from tireobs_can.core.types import Health
from tireobs_can.offline.estimation import estimate_columns
from tireobs_can.protocol.network import ecu_scaling
from tireobs_can.tools import firmware as fw

SCENARIOS = ["abs_cycling", "mu_jump", "noisy_dropouts", "paper_braking", "traction_dry",
             "traction_low_speed", "wet_lock"]
CORE = Path(fw.__file__).resolve().parents[1] / "core"
needs_mcu = pytest.mark.skipif(bool(fw.missing_tools()),
                               reason=f"needs {', '.join(fw.missing_tools())}")
COL = {name: i for i, name in enumerate(fw.OUT_COLUMNS)}


@pytest.fixture(scope="module")
def elf(tmp_path_factory):
    return fw.build(tmp_path_factory.mktemp("firmware"))


def _same(mcu: fw.McuRun, records: np.ndarray) -> None:
    """Every output and state word of every record equals the reference's (ticks aside)."""
    ref = fw.reference(records)
    diff = np.nonzero((mcu.outputs[:, :-1] != ref[:, :-1]).any(axis=1))[0]
    if len(diff):
        k = diff[0]
        cols = [(fw.OUT_COLUMNS[j], int(mcu.outputs[k, j]), int(ref[k, j]))
                for j in range(len(fw.OUT_COLUMNS) - 1) if mcu.outputs[k, j] != ref[k, j]]
        pytest.fail(f"{len(diff)} records differ, the first at {k}: {cols}")


# ---- on the emulated MCU ---------------------------------------------------------------------

@needs_mcu
@pytest.mark.parametrize("name", SCENARIOS)
def test_bit_exact_on_every_scenario(elf, scenario_run, name):
    cols = scenario_run(name)
    records = fw.raw_inputs(cols)
    mcu = fw.run_on_mcu(elf, records)
    _same(mcu, records)
    # and the raw boundary loses nothing: its VALID speed is as good as the daemon's fixed path
    # on the same inputs (the MCU reads no accelerometer: the host's aid, D25-D33, is left out)
    valid = mcu.outputs[:, COL["speed_valid"]] == 1
    err = mcu.outputs[valid, COL["speed"]] * EcuScaling().speed.factor - cols["v_true"][valid]
    host = estimate_columns({k: v for k, v in cols.items() if k != "accel"}, fixed=True)
    host_valid = host["v_valid"].astype(bool)
    host_err = host["v_hat"][host_valid] - cols["v_true"][host_valid]
    assert abs(valid.mean() - host_valid.mean()) < 0.01
    assert np.sqrt(np.mean(err**2)) < np.sqrt(np.mean(host_err**2)) + 0.01


def _random_records(seed: int, n: int = 3000) -> np.ndarray:
    """A wheel speed that drifts (so the observers converge) with lost samples, absurd raw
    values of every input, and dt of 0, of a few steps, of an hour and of 2^32-1 us."""
    rng = np.random.default_rng(seed)
    sc = EcuScaling()
    rec = np.zeros((n, fw.IN_WORDS), dtype=np.int64)
    rec[:, 0] = rng.choice([1000, 1000, 1000, 1000, 0, 2000, 7000, 999, 1501, 600_000,
                            3_600_000_000, 2**32 - 1], size=n,
                           p=[.5, .2, .1, .05, .03, .03, .02, .02, .02, .01, .01, .01])
    speed = np.clip(320 + np.cumsum(rng.normal(0, 2, n)), 0, 8000)
    absurd = [-1, -(2**31), 2**31 - 1, 9000, 65535]
    for i in range(4):
        ws = np.round(speed + rng.normal(0, 3, n))
        ws = np.where(rng.random(n) < 0.05, sc.wheel_speed.invalid, ws)
        rec[:, 1 + i] = np.where(rng.random(n) < 0.02, rng.choice(absurd, n), ws)
        bp = np.clip(np.round(rng.normal(200, 300, n)), 0, 2500)
        bp = np.where(rng.random(n) < 0.02, sc.brake_pressure.invalid, bp)
        rec[:, 5 + i] = np.where(rng.random(n) < 0.02, rng.choice(absurd, n), bp)
        dq = np.round(rng.normal(0, 800, n))
        dq = np.where(rng.random(n) < 0.02, sc.drive_torque.invalid, dq)
        rec[:, 9 + i] = np.where(rng.random(n) < 0.02, rng.choice(absurd, n), dq)
    return _as_int32(rec)


def _as_int32(rec: np.ndarray) -> np.ndarray:
    """dt_us beyond 2^31 as the int32 bit pattern the firmware reads as uint32."""
    return np.where(rec > 2**31 - 1, rec - 2**32, rec).astype(np.int32)


@needs_mcu
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_bit_exact_on_random_sequences(elf, seed):
    records = _random_records(seed)
    mcu = fw.run_on_mcu(elf, records)
    _same(mcu, records)
    out = mcu.outputs
    # the absurd values were all flagged and saturated: outputs stay in their DBC ranges
    assert (out[:, COL["faults_fl"]] != 0).sum() > 100
    for w in fw.WHEELS:
        assert np.all(np.abs(out[:, COL[f"force_{w}"]]) <= 4096)
        assert np.all(np.abs(out[:, COL[f"slip_{w}"]]) <= 256)
    assert np.all((out[:, COL["speed"]] >= 0) & (out[:, COL["speed"]] <= 65535))


@needs_mcu
def test_extremes_of_every_input_saturate_and_flag(elf):
    """Each input at each extreme in turn, after a steady run: flagged, never VALID on a
    faulted torque, a reset after an hour's gap, and the same as the reference throughout."""
    sc = EcuScaling()
    steady = [1000, *[320] * 4, *[0] * 4, *[0] * 4]
    rows = [steady] * 400
    ext = {1: [0, sc.wheel_speed.hi, sc.wheel_speed.invalid, -1, 2**31 - 1, -(2**31)],
           5: [0, sc.brake_pressure.hi, sc.brake_pressure.invalid, -1, 2**31 - 1, -(2**31)],
           9: [sc.drive_torque.lo, sc.drive_torque.hi, sc.drive_torque.invalid, 2**31 - 1,
               -(2**31)]}
    marks = []
    for col, values in ext.items():
        for x in values:
            row = list(steady)
            row[col] = x
            marks.append((len(rows), col, x))
            rows += [row] + [steady] * 60
    for dt in (0, 3_600_000_000, 2**32 - 1):
        marks.append((len(rows), 0, dt))
        rows += [[dt, *steady[1:]]] + [steady] * 60
    rows += [steady] * 400
    records = _as_int32(np.array(rows, dtype=np.int64))
    mcu = fw.run_on_mcu(elf, records)
    _same(mcu, records)
    out = mcu.outputs
    assert out[399, COL["health_fl"]] & Health.VALID  # converged before the first extreme
    for k, col, x in marks:
        fault, health = out[k, COL["faults_fl"]], out[k, COL["health_fl"]]
        if col == 1 and x == sc.wheel_speed.invalid:
            assert fault == Fault.SPEED_INVALID
        elif col == 1 and not 0 <= x <= sc.wheel_speed.hi:
            assert fault == Fault.SPEED_RANGE
        elif col == 5 and (not 0 <= x <= sc.brake_pressure.hi or x == sc.brake_pressure.invalid):
            assert fault & Fault.PRESSURE and not health & Health.VALID
            assert health & Health.STALE
        elif col == 9 and not -sc.drive_torque.hi <= x <= sc.drive_torque.hi:
            assert fault & Fault.TORQUE and not health & Health.VALID
            assert out[k, COL["force_fl"]] == sc.force.invalid
        elif col == 0 and x > 0:
            assert health & Health.RESET  # an hour without a step: the wheel restarts
    # and it comes back: VALID again at the end
    assert out[-1, COL["health_fl"]] & Health.VALID


@needs_mcu
def test_cost_within_targets(elf, scenario_run):
    """Instructions (QEMU's icount, deterministic), code size and RAM: the issue's targets."""
    records = fw.raw_inputs(scenario_run("paper_braking"))
    mcu = fw.run_on_mcu(elf, records)
    assert 39.0 < mcu.instructions_per_tick < 41.0  # 25 MHz SysTick, one instruction a ns
    # per wheel step, at the 1 ms task's dt: 2 000 was the target; the monitor of D20 and D21
    # the ramp of D22 and the anchor of D24 (docs/observer.md) cost some 400 more, D32's mean
    # torque and D34's free wheel 20 each, D37's slip test 230 (a reciprocal and the products
    # of the slip's change): 2 480 at most, more where a sample was lost (docs/firmware.md)
    assert mcu.instructions.max() / 4 <= 2480
    size = fw.sizes(elf)
    # 8 KB was the target; D20 and D21 made it 9.4 KB, D22 and D24 10.8 KB, D32 and D34 11.0
    # KB, D37 11.6 KB (docs/firmware.md)
    assert sum(size[o]["text"] + size[o]["data"] for o in fw.STEP_OBJECTS) <= 11.7 * 1024
    # 256 B was the target; D22's ramp takes seven words more, D32 and D34 two, D37 four
    # (docs/firmware.md)
    assert mcu.state_bytes <= 304
    depth, chain = fw.worst_stack(elf.parent)
    assert chain[0] == "fxp_ecu_step" and "substep" in chain and depth <= 512
    assert depth < mcu.stack_bytes < 1024  # the run's painted stack: the step and the harness


@needs_mcu
def test_link_map_holds_no_soft_float_and_no_division(elf):
    syms = fw.symbols(elf)
    bad = [s for s in syms if re.match(
        r"__aeabi_(d|f|l?div|uldiv|ldiv|idiv|uidiv|i2d|ui2d|l2d|d2|f2)|__(add|sub|mul|div)[sd]f3"
        r"|__(fix|float)\w*[sd]f|__(u?div|u?mod)[sd]i3", s)]
    assert not bad, bad
    assert "fxp_ecu_step" in syms
    dis = "".join(subprocess.run(["arm-none-eabi-objdump", "-d", str(elf.parent / o)],
                                 check=True, capture_output=True, text=True).stdout
                  for o in fw.STEP_OBJECTS)
    assert not re.search(r"\s[su]div\s", dis)  # no hardware division either
    assert not re.search(r"\sv(add|mul|div|mov|ldr|str)\.f", dis)  # no FPU instruction


@pytest.mark.skipif(shutil.which("cppcheck") is None, reason="needs cppcheck")
def test_cppcheck_clean():
    r = subprocess.run(["cppcheck", "--enable=warning,style,performance,portability",
                        "--std=c99", "--error-exitcode=1", "-q", f"-I{CORE}",
                        str(CORE / "fxp.c"), str(CORE / "fxp_ecu.c"),
                        *map(str, fw.FIRMWARE_DIR.glob("*.c"))],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr


# ---- the reference, everywhere ---------------------------------------------------------------

def test_ratio_is_the_quotient_within_a_unit():
    rng = np.random.default_rng(7)
    for _ in range(20000):
        d = int(rng.integers(1, 2**31 - 1)) >> int(rng.integers(0, 30)) or 1
        a = int(rng.integers(-(2**31), 2**31 - 1))
        shift = int(rng.integers(0, 31 - max(d.bit_length() - 1, 0) + 16)) % 17
        exact = a * 2**shift / d
        if abs(exact) < 2**31 - 2:
            assert abs(ratio(a, d, shift) - exact) <= 1.0 + abs(exact) * 2**-28, (a, d, shift)


def test_step_has_no_float_and_no_division():
    code = re.sub(r"/\*.*?\*/", "", "".join((CORE / f).read_text() for f in (
        "fxp.c", "fxp_ecu.c", "fxp_ops.h", "fxp.h", "fxp_abi.h")), flags=re.S)
    assert not re.search(r"[/%]|\bfloat\b|\bdouble\b|math\.h", code)


@pytest.mark.parametrize("seed", [11, 12])
def test_host_ecu_is_the_oracle(seed):
    # fxp_ecu_step compiled for the host (the reference of the QEMU runs) gives the integer
    # oracle's outputs and states, record for record, on absurd and ordinary inputs alike.
    records = _random_records(seed, 1500)
    gains = EcuGains.from_params()
    host, oracle = CompiledEcu(gains), EcuEstimator(gains)
    for k, r in enumerate(records.tolist()):
        a = host.step_raw(r[0] & 0xFFFFFFFF, r[1:5], r[5:9], r[9:13])
        b = oracle.step_raw(r[0] & 0xFFFFFFFF, r[1:5], r[5:9], r[9:13])
        assert a == b, k
        for s, o in zip(host.wheels, oracle.observers):
            assert (s.w, s.v, s.f, s.th1, s.th2, s.s) == (o.w, o.v, o.f, o.th1, o.th2, o.s), k


def test_scaling_is_the_dbc():
    assert ecu_scaling() == EcuScaling()


def test_gains_are_int32_c():
    src = fw.gains_source(EcuGains.from_params())
    assert "const fxp_ecu_gains TIREOBS_GAINS" in src and ".k_s = {" in src
    assert all(-(2**31) <= int(x) < 2**31 for x in re.findall(r"-?\d+", src.split("=", 1)[1]))


def test_ecu_outputs_track_the_truth(scenario_run):
    """The raw outputs, decoded, are the estimates: speed within 0.1 m/s of the truth where
    VALID, force within 10 % of the wheel load on most VALID samples."""
    cols = scenario_run("paper_braking")
    records = fw.raw_inputs(cols)
    ecu_est = CompiledEcu(EcuGains.from_params())
    sc = EcuScaling()
    v_err, f_err = [], []
    for k, r in enumerate(records.tolist()):
        o = ecu_est.step_raw(r[0], r[1:5], r[5:9], r[9:13])
        if o.speed_valid:
            v_err.append(o.speed * sc.speed.factor - cols["v_true"][k])
        if o.health[0] & Health.VALID:
            f_err.append(o.force[0] * sc.force.factor - cols["F_true_fl"][k])
    assert len(v_err) > 0.8 * len(records) and np.sqrt(np.mean(np.square(v_err))) < 0.1
    assert len(f_err) > 0.5 * len(records) and np.percentile(np.abs(f_err), 90) < 400
