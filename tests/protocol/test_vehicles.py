"""Vehicle profiles: a car's own DBC (opendbc's, or one of our making) as the estimator's inputs.

The plant emulator speaks each shipped profile's format; its frames must pass opendbc's own
checks, decode with cantools to what was sent, and replay to estimates that match the plant's
truth, with no force VALID where the bus carries no torque.
"""

from __future__ import annotations

import functools
import math
import sys
from pathlib import Path

import cantools
import numpy as np
import pytest

from firmware_sim.bus_node import PlantNode
from firmware_sim.faults import FaultInjector, parse_fault
from firmware_sim.scenario import load_scenario
from tireobs_can.cli import main
from tireobs_can.config import load_profile, observer_params, shipped_profiles
from tireobs_can.core.params import ObserverParams
from tireobs_can.core.vehicle import WHEELS
from tireobs_can.errors import DbcError, Reject
from tireobs_can.offline.estimation import estimate_columns
from tireobs_can.offline.logs import input_columns
from tireobs_can.protocol.profile import ProfileError, parse_profile
from tireobs_can.protocol.vehicle_network import Binding, bind_profile

pytest.importorskip("opendbc")
from opendbc.can.dbc import DBC
from opendbc.can.parser import get_raw_value

CARS = ["toyota", "vw_mqb", "honda", "ford", "hyundai"]
MY_CAR = Path(__file__).parents[1] / "data" / "vehicles" / "my_car.yaml"


@functools.cache
def _sides(name: str | Path, scenario: str, faults: FaultInjector | None = None
           ) -> tuple[list, dict, Binding, ObserverParams]:
    """The plant's frames of a scenario in a car's format (on that car: firmware_sim.car),
    its truth, and the estimator's binding of the same profile."""
    profile = load_profile(str(name))
    sc = load_scenario(scenario)
    node = PlantNode(None, sc, faults=faults, precompute=True,  # type: ignore[arg-type]
                     vehicle=bind_profile(profile, sc.vehicle.radius, sc.brake_gain))
    frames = node.record_offline()
    params = observer_params(ObserverParams(), profile)
    return frames, node.truth_columns(), bind_profile(profile, params.radius, 25.0), params


def _replay(frames: list, binding: Binding, params: ObserverParams
            ) -> tuple[dict, dict, object]:
    cols, inputs = input_columns(frames, binding)
    est = estimate_columns(cols, params, torque=binding.has_torque)
    keep = cols["wheel_speed_row"] == 1.0
    return ({k: v[keep] for k, v in est.items()}, {k: v[keep] for k, v in cols.items()},
            inputs)


def test_every_shipped_profile_loads_and_binds_to_its_dbc() -> None:
    assert set(CARS) | {"tireobs"} <= set(shipped_profiles())
    for name in shipped_profiles():
        p = load_profile(name)
        b = bind_profile(p, observer_params(ObserverParams(), p).radius, 25.0)
        assert b.input_ids() and len(set(b.input_ids())) == len(b.input_ids())
        assert p.has_torque  # every shipped car's bus carries a drive and a brake torque


@pytest.mark.parametrize("car", CARS)
def test_plant_frames_pass_opendbc_checks_and_decode_to_what_was_sent(car: str) -> None:
    frames, truth, binding, _ = _sides(car, "paper_braking")
    od = DBC(binding.profile.dbc)
    by_id = {m.frame_id: m for m in binding.sources}
    seen = dict.fromkeys(by_id, 0)
    last_counter: dict[int, int] = {}
    for msg in frames:
        m = by_id.get(msg.arbitration_id)
        if m is None:
            continue
        seen[m.frame_id] += 1
        data = bytearray(msg.data)
        for sig in od.addr_to_msg[m.frame_id].sigs.values():
            if sig.calc_checksum is not None:  # opendbc's own checksum of the make
                assert get_raw_value(data, sig) == sig.calc_checksum(m.frame_id, sig, data)
        c = m.counter_of(data)
        if c is not None and m.frame_id in last_counter:
            assert c == (last_counter[m.frame_id] + 1) % (1 << m.counter_bits)
        if c is not None:
            last_counter[m.frame_id] = c
    assert all(n > 0 for n in seen.values())
    ws = binding.vehicle.inputs["wheel_speed"]  # type: ignore[union-attr]
    dt = ws.cycle_time or 0.01
    assert seen[ws.frame_id] == pytest.approx(load_scenario("paper_braking").duration / dt,
                                              rel=0.05)
    # cantools decodes the car's frame to the plant's wheel speed, within one resolution step
    first = next(f for f in frames if f.arbitration_id == ws.frame_id)
    phys = ws.message.decode(bytes(first.data), decode_choices=False)
    r = sum(binding.profile.vehicle.rolling_radius) / 2  # the plant runs on the car's wheel
    # a linear speed in km/h; an angular one of the car's own (front) wheel
    unit = {"km/h": 3.6, "rad/s": 1.0 / binding.profile.vehicle.rolling_radius[0]}[ws.spec.unit]
    got = phys[ws.spec.signals[0]]
    assert got == pytest.approx(truth["omega_fl"][0] * r * unit,
                                abs=abs(ws.conv[0][0]) + 1e-9)


# traction_low_speed: front drive on snow from 1 m/s, the rear wheels free (60-96 N RMS over
# VALID before D34, docs/observer.md: their speed lagged the car's)
SCENARIOS = ("traction_dry", "paper_braking", "wet_lock", "abs_cycling", "drive_shifts",
             "cruise_brake", "city_drive", "traction_low_speed")


@pytest.mark.parametrize("scenario", SCENARIOS)
@pytest.mark.parametrize("car", CARS)
def test_replay_in_a_cars_format_valid_is_right_and_only_where_the_torque_is_known(
        car: str, scenario: str) -> None:
    """On the plant's car in each shipped profile's format: VALID speed and forces within the
    promise (1 m/s, 10 % of the wheel load) on all but 0.2 % of the samples, the forces VALID
    only where the bus makes the wheel torque known, and accurate there (60 N RMSE)."""
    frames, truth, binding, params = _sides(car, scenario)
    est, cols, inputs = _replay(frames, binding, params)
    assert sum(inputs.rejected) == 0
    v_true = np.interp(cols["t_bus"], truth["t_bus"], truth["v_true"])
    speed_wrong = (est["v_valid"] == 1.0) & (np.abs(est["v_hat"] - v_true) > 1.0)
    assert speed_wrong.mean() <= 0.002
    known = cols["torque_known"] == 1.0
    for w in WHEELS:
        valid = est[f"health_{w}"].astype(int) & 1 == 1
        assert not np.any(valid & ~known), "a force VALID whose torque the bus does not give"
        err = est[f"F_hat_{w}"] - np.interp(cols["t_bus"], truth["t_bus"], truth[f"F_true_{w}"])
        wrong = valid & (np.abs(err) > 0.1 * params.normal_load)
        assert wrong.mean() <= 0.002, (w, wrong.mean())
        if valid.mean() >= 0.05:
            assert np.sqrt(np.mean(err[valid] ** 2)) <= 60.0, w


def test_a_speed_the_accelerometer_cannot_bound_is_not_valid() -> None:
    """VW's mu_jump: a four-wheel stop from the first instant, so no offset is learnt and
    the reading's doubt grows 0.45 m/s a second; past 1.6 s it can no longer bound the gap to
    the observers' speed within 1 m/s (D33). The forces lost VALID there and the speed kept
    it, 1.13 m/s off on two samples; now neither is VALID, and the speed that is stays within
    its 1 m/s."""
    frames, truth, binding, params = _sides("vw_mqb", "mu_jump")
    est, cols, _ = _replay(frames, binding, params)
    v_true = np.interp(cols["t_bus"], truth["t_bus"], truth["v_true"])
    valid = est["v_valid"] == 1.0
    assert valid.mean() > 0.3
    assert np.max(np.abs(est["v_hat"] - v_true)[valid]) <= 1.0


def test_the_esc_braking_unseen_makes_no_force_valid_and_the_drive_is_scored() -> None:
    """cruise_brake: the ESC brakes 2.0-3.5 s for the cruise control; a car's master cylinder
    does not show it, its flag does (Toyota ACC_BRAKING, VW ESP_Eingriff, Honda's brake
    request): no force VALID from the flag to its hold after. Before and after, the cruise's
    forces are VALID on every car, the crank torques brought to the wheels included."""
    for car in CARS:
        frames, _, binding, params = _sides(car, "cruise_brake")
        est, cols, _ = _replay(frames, binding, params)
        t = cols["t"]
        # from the flag's first frame (a 10-20 ms message: the pressure is 2 bar by then) to
        # the hold after its last
        brake = (t >= 2.04) & (t < 3.5 + binding.profile.inputs.get(
            "brake_pressure", binding.profile.inputs.get("brake_torque")).unknown_hold - 0.04)
        for w in WHEELS:
            valid = est[f"health_{w}"].astype(int) & 1 == 1
            assert not np.any(valid & brake), (car, w)
            assert valid[(t > 1.0) & (t < 2.0)].mean() > 0.9, (car, w)
            assert valid[t > 5.0].mean() > 0.9, (car, w)


def test_no_force_is_valid_while_the_gearbox_shifts_or_the_converter_slips() -> None:
    """drive_shifts through the plant's gearbox (firmware_sim.driveline): where the car's
    crank torque is not the wheels' (a shift, the converter open below 7 m/s), no VALID; a
    shift's first 30 ms move the ratio by less than its tolerance (1 %) and may stay VALID
    (the engine's inertia is taken out: the force is right there, the test above)."""
    for car in ("toyota", "vw_mqb", "honda", "hyundai"):
        profile = load_profile(car)
        sc = load_scenario("drive_shifts")
        node = PlantNode(None, sc, precompute=True,  # type: ignore[arg-type]
                         vehicle=bind_profile(profile, sc.vehicle.radius, sc.brake_gain))
        frames = node.record_offline()
        params = observer_params(ObserverParams(), profile)
        est, cols, _ = _replay(frames, bind_profile(profile, params.radius, 25.0), params)
        series = node.signals.series  # type: ignore[union-attr]
        k = np.clip(np.searchsorted(node.truth_columns()["t_bus"], cols["t_bus"]), 0,
                    len(series.shifting) - 1)
        shift_on = np.convolve(series.shifting, np.ones(31), "full")[:len(series.shifting)]
        broken = (shift_on[k] >= 31) | (series.turbine_rpm[k] < 0.97 * series.engine_rpm[k])
        assert broken.mean() > 0.1  # the run does shift and slip
        valid = est["health_fl"].astype(int) & 1 == 1
        assert not np.any(valid & broken), car
        assert valid.mean() > 0.4, car


def test_a_car_of_our_own_making_with_torque_gives_forces_and_moves_its_estimates() -> None:
    frames, truth, binding, params = _sides(MY_CAR, "paper_braking")
    assert binding.has_torque
    assert binding.network["TireForces"].frame_id == 0x600  # 0x0C0 is the car's BrakeInfo
    est, cols, _ = _replay(frames, binding, params)
    errs = []
    for w in WHEELS:
        ok = est[f"health_{w}"].astype(int) & 1 != 0
        f_true = np.interp(cols["t_bus"], truth["t_bus"], truth[f"F_true_{w}"])
        errs.append((est[f"F_hat_{w}"] - f_true)[ok])
    e = np.concatenate(errs)
    assert len(e) > 0.8 * 4 * len(est["t"])
    assert np.sqrt(np.mean(e ** 2)) < 80.0  # measured 58.8 N at 10 ms frames (docs)


def test_an_estimate_id_taken_by_the_car_is_one_line_naming_both(tmp_path: Path) -> None:
    text = MY_CAR.read_text().replace("estimates_base_id: 0x600", "")
    (tmp_path / "car.yaml").write_text(text)
    (tmp_path / "my_car.dbc").write_text((MY_CAR.parent / "my_car.dbc").read_text())
    profile = load_profile(str(tmp_path / "car.yaml"))
    with pytest.raises(DbcError, match=r"TireForces \(0x0C0\) collides with the vehicle's "
                       r"BrakeInfo"):
        bind_profile(profile, 0.3, 25.0)
    assert bind_profile(profile, 0.3, 25.0, base_id=0x640).network["TireForces"].frame_id \
        == 0x640


def test_faults_in_vw_format_are_rejected_exactly() -> None:
    faults = FaultInjector([parse_fault("crc:0.05:ESP_05"), parse_fault("counter:0.05:ESP_05"),
                            parse_fault("dlc:0.05:ESP_19")], seed=3)
    frames, _, binding, params = _sides("vw_mqb", "paper_braking", faults)
    _, _, inputs = _replay(frames, binding, params)
    inj = faults.injected
    assert inj["ESP_05"].get("crc", 0) > 0 and inj["ESP_19"].get("dlc", 0) > 0
    assert inputs.rejected[Reject.CRC] == inj["ESP_05"].get("crc", 0)
    assert inputs.rejected[Reject.COUNTER] == inj["ESP_05"].get("counter", 0)
    assert inputs.rejected[Reject.LENGTH] == inj["ESP_19"].get("dlc", 0)


def test_reverse_driving_is_never_valid() -> None:
    """Toyota's offset of -67.67 km/h carries reverse: a negative wheel speed. The estimator
    uses the magnitude and flags everything not valid while the car reverses."""
    binding = bind_profile(load_profile("toyota"), 0.355, 25.0)
    ws = binding.vehicle.inputs["wheel_speed"]  # type: ignore[union-attr]
    frames = []
    import can

    for k in range(300):  # 1.5 s forwards at 3 m/s, then 2 s backwards at 2 m/s
        v = 3.0 if k < 120 else -2.0
        omega = v / 0.355
        frames.append(can.Message(timestamp=1.0 + 0.012 * k, arbitration_id=ws.frame_id,
                                  is_extended_id=False, data=ws.encode([omega] * 4, 0)))
    cols, _ = input_columns(frames, binding)
    est = estimate_columns(cols, observer_params(ObserverParams(), binding.profile),
                           torque=False)
    back = cols["reverse"] == 1.0
    assert back.sum() == 180
    assert est["v_valid"][:120].mean() > 0.7  # forwards: valid once settled
    assert not np.any(est["v_valid"][back] == 1.0)
    assert not any(np.any(est[f"health_{w}"][back].astype(int) & 1) for w in WHEELS)


def test_profile_errors_name_the_key(tmp_path: Path) -> None:
    good = {"name": "x", "dbc": "x.dbc", "inputs": {"wheel_speed": {
        "message": "M", "signals": {w: f"S{w}" for w in ("FL", "FR", "RL", "RR")},
        "unit": "km/h"}}}
    parse_profile(good, "x.yaml")
    cases = [
        ({**good, "inputs": {}}, "inputs.wheel_speed: missing"),
        ({**good, "colour": 1}, "profile.colour: unknown key"),
        ({**good, "inputs": {"wheel_speed": {**good["inputs"]["wheel_speed"], "unit": "knots"}}},
         "inputs.wheel_speed.unit: 'knots'"),
        ({**good, "inputs": {**good["inputs"], "brake_pressure": {
            "message": "B", "signal": "P", "unit": "bar"}}}, "inputs.brake_pressure.brake_gain"),
        ({**good, "vehicle": {"rolling_radius": -1}}, "vehicle.rolling_radius"),
        ({**good, "inputs": {"wheel_speed": {**good["inputs"]["wheel_speed"],
                                             "checks": ["e2e"]}}}, "inputs.wheel_speed.checks"),
    ]
    for raw, msg in cases:
        with pytest.raises(ProfileError, match=f"x.yaml: {msg}"):
            parse_profile(raw, "x.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\ndbc: nosuch.dbc\ninputs: {wheel_speed: {message: M}}\n")
    assert main(["replay", "some.log", "--vehicle", str(bad), "-o", str(tmp_path / "e.csv")]) == 3
    assert main(["run", "--vehicle", "nosuch", "--interface", "virtual"]) == 3


def test_the_new_profile_keys_check_what_they_need(tmp_path: Path) -> None:
    base = load_profile("toyota")
    assert base.inputs["drive_torque"].driveline is not None  # (parsed from the shipped file)
    ws = {"message": "M", "signals": {w: f"S{w}" for w in ("FL", "FR", "RL", "RR")},
          "unit": "km/h"}
    crank = {"message": "E", "signal": "T", "unit": "N.m", "at": "crank",
             "split": [0.5, 0.5, 0, 0], "engine_speed": {"message": "R", "signal": "N"},
             "lock_speed": 10}
    brake = {"message": "B", "signal": "P", "unit": "bar", "brake_gain": [20, 10]}
    good = {"name": "x", "dbc": "x.dbc", "inputs": {"wheel_speed": ws, "drive_torque": crank,
                                                    "brake_pressure": brake}}
    assert parse_profile(good, "x.yaml").has_torque

    def drive(**kw: object) -> dict:
        return {**good, "inputs": {**good["inputs"], "drive_torque": {**crank, **kw}}}

    def without(key: str) -> dict:
        return {k: v for k, v in crank.items() if k != key}

    cases = [
        ({**good, "inputs": {**good["inputs"], "drive_torque": without("engine_speed")}},
         "inputs.drive_torque.engine_speed: a crank torque needs the engine speed"),
        ({**good, "inputs": {**good["inputs"], "drive_torque": without("lock_speed")}},
         "inputs.drive_torque: a crank torque needs to know when the converter"),
        (drive(at="flywheel"), "inputs.drive_torque.at: 'flywheel' is not one of"),
        (drive(ratio=3.0), "inputs.drive_torque.ratio: a crank torque's ratio is measured"),
        (drive(split=[0.8, 0.8, 0, 0]), "inputs.drive_torque.split: the parts"),
        (drive(gear={"message": "G", "signal": "S"}), "inputs.drive_torque.gear.forward"),
        (drive(at="percent"), "inputs.drive_torque.reference: a percent torque"),
        ({**good, "inputs": {**good["inputs"], "brake_pressure": {**brake, "unit": "raw"}}},
         "inputs.brake_pressure.raw_scale: a pressure without a unit needs its scale"),
        ({**good, "inputs": {**good["inputs"], "brake_pressure": {**brake, "unknown_when": [
            {"message": "F", "signal": "A", "value": 1}]}}},
         r"inputs.brake_pressure.unknown_when\[0\].means"),
        ({**good, "estimate_cycle_ms": {"TireForce": 10}}, "estimate_cycle_ms.TireForce"),
    ]
    for raw, msg in cases:
        with pytest.raises(ProfileError, match=f"x.yaml: {msg}"):
            parse_profile(raw, "x.yaml")


def test_the_estimates_on_every_shipped_cars_bus_take_at_most_5_percent(
        capsys: pytest.CaptureFixture) -> None:
    """At the profile's cycles (10 ms forces, 20 ms speed and slips): the worst-case load
    of the estimator's frames on a 500 kbit/s bus; the daemon still computes at 1 kHz."""
    import re

    for car in CARS:
        assert main(["busload", "--vehicle", car]) == 0
        out = capsys.readouterr().out
        total = re.search(r"\*\*total\*\*.*?\*\*([0-9.]+) %\*\*", out)
        assert total and float(total.group(1)) <= 5.0, out


def test_without_opendbc_the_error_names_the_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "opendbc", None)
    with pytest.raises(DbcError, match=r"tireobs-can\[vehicles\]"):
        bind_profile(load_profile("toyota"), 0.355, 25.0)


def test_merged_dbc_decodes_the_cars_signals_and_the_estimates(tmp_path: Path,
                                                               capsys: pytest.CaptureFixture
                                                               ) -> None:
    out = tmp_path / "merged.dbc"
    assert main(["dbc", "--vehicle", "vw_mqb", "-o", str(out)]) == 0
    db = cantools.database.load_file(str(out), strict=False)
    binding = bind_profile(load_profile("vw_mqb"), 0.316, 25.0)
    ws = binding.vehicle.inputs["wheel_speed"]  # type: ignore[union-attr]
    frame = ws.encode([30.0, 30.0, 30.0, 30.0], 0)
    decoded = db.decode_message(ws.frame_id, bytes(frame))
    assert decoded["ESP_VL_Radgeschw_02"] == pytest.approx(30.0 * 0.316 * 3.6, abs=0.01)
    tf = binding.network["TireForces"]
    data = tf.encode({f"TireForce_{w}": -1000.0 for w in ("FL", "FR", "RL", "RR")})
    assert db.decode_message(tf.frame_id, bytes(data))["TireForce_FL"] == -1000.0
    assert main(["vehicles"]) == 0
    listing = capsys.readouterr().out
    for car in CARS:
        assert f"{car}:" in listing
    assert "tire forces from the crank torque through the measured ratio" in listing
    assert "tire forces while the ESC or the cruise control brakes (PCM_CRUISE.ACC_BRAKING)" \
        in listing
    assert listing.count("from the accelerometer (") == len(CARS)
    assert "the speed while every wheel slips (locked, spinning), from the accelerometer " \
        "(KINEMATICS.ACCEL_X)" in listing


def test_demo_in_vw_format_sends_forces_where_the_bus_gives_the_torque(tmp_path: Path
                                                                        ) -> None:
    """The in-process demo in VW's format: the crank torque through the measured ratio gives
    forces once the gearbox's input turns with the engine (above the plant's 7 m/s lock-up);
    before, the forces go out flagged STALE."""
    from dataclasses import replace

    from tireobs_can.config import Config, ServiceConfig
    from tireobs_can.tools.demo import run_demo

    cfg = Config(service=replace(ServiceConfig(), rt_priority=0, lock_memory=False,
                                 vehicle="vw_mqb"))
    res = run_demo(load_scenario("drive_shifts"), cfg, tmp_path / "d.log", duration=6.0,
                   live=None)
    assert res.plant_sent["ESP_19"] > 450 and res.plant_sent["Motor_12"] > 450
    assert res.accuracy.v_rmse < 0.2 and res.valid_fraction > 0.3
    assert res.accuracy.f_rmse < 80.0  # over the frames sent VALID
    status = res.frames["EstimatorStatus"]
    valid = status["Health_FL"].astype(int) & 1 == 1
    t = status["t_bus"] - status["t_bus"][0]
    assert not np.any(valid[t < 1.0])  # the converter slips: the torque is not the wheels'
    assert valid[t > 2.5].mean() > 0.4


@pytest.mark.parametrize("suffix", [".log", ".asc", ".blf"])
def test_plant_log_in_a_cars_format_replays_from_every_log_format(tmp_path: Path,
                                                                  suffix: str,
                                                                  capsys: pytest.CaptureFixture
                                                                  ) -> None:
    from tireobs_can.cli.plant import main as plant_main
    from tireobs_can.offline.columns import read_columns

    log, truth, out = tmp_path / f"drive{suffix}", tmp_path / "truth.csv", tmp_path / "e.csv"
    assert plant_main(["--scenario", "traction_dry", "--vehicle", "toyota", "--all-traffic",
                       "--log", str(log), "--truth", str(truth)]) == 0
    assert main(["replay", str(log), "--vehicle", "toyota", "-o", str(out),
                 "--truth", str(truth)]) == 0
    text = capsys.readouterr().out
    assert "rejected frames: none" in text and "frames of other IDs ignored" in text
    assert "wheel torque known on 0.0 %, forces VALID on 0.0 %" in text  # below its lock-up
    est = read_columns(out)
    assert {"t", "v_hat", "v_valid", "F_hat_fl", "slip_hat_rr", "health_fl"} <= set(est)
    # traction_dry stays below Toyota's 10 m/s lock-up speed: the torque at the wheels is
    # never known, so no force is VALID and the speed is the wheel speeds' alone
    assert np.all(np.isfinite(est["F_hat_fl"]))
    assert not np.any(est["health_fl"].astype(int) & 1)
    assert est["v_valid"].mean() > 0.85
    line = next(ln for ln in text.splitlines() if ln.startswith("accuracy"))
    assert float(line.split("v RMSE (all samples) ")[1].split()[0]) < 0.05


def test_random_frames_of_every_profile_are_counted_never_raise_never_nan() -> None:
    """Bad input gets a count, not a crash: random payloads of random lengths on every mapped
    ID, at random times, and the wheel-speed reference at absurd steps, stay finite."""
    import random

    from tireobs_can.core.reference import WheelSpeedReference
    from tireobs_can.protocol.inputs import Inputs

    rng = random.Random(3)
    for name in shipped_profiles():
        p = load_profile(name)
        b = bind_profile(p, observer_params(ObserverParams(), p).radius, 25.0)
        inputs, ref, t = Inputs(b.sources), WheelSpeedReference(), 0.0
        for _ in range(3000):
            src = rng.choice(b.sources)
            data = bytes(rng.getrandbits(8) for _ in range(rng.choice([0, 1, 7, 8, 8, 9, 64])))
            t += rng.choice([0.0, 1e-3, 0.01, 0.5, 1e5])
            inputs.receive(src.frame_id, data, t)
            speeds = inputs.take_wheel_speed()
            e = ref.step(rng.choice([0.0, 1e-3, -1.0, math.inf, math.nan, 1e300]),
                         speeds if speeds else (None,) * 4)
            assert math.isfinite(e.v) and all(math.isfinite(w.slip) for w in e.wheels)
        assert sum(inputs.rejected) + sum(inputs.accepted.values()) == 3000, name
        assert inputs.rejected[Reject.LENGTH] > 0, name


def test_the_walk_through_profile_in_the_docs_is_the_tested_one_and_runs_as_printed(
        tmp_path, monkeypatch, capsys):
    """docs/vehicles.md prints the whole my_car.yaml and two commands: the same file, and the
    commands, run as printed beside a copy of it, give what the page says."""
    import re
    import shlex

    from tireobs_can.cli.plant import main as plant_main

    page = (Path(__file__).parents[2] / "docs" / "vehicles.md").read_text()
    block = re.search(r"```yaml\n(.*?)```", page, re.S)
    assert block and block.group(1) == MY_CAR.read_text()
    (tmp_path / "my_car.yaml").write_text(block.group(1))
    (tmp_path / "my_car.dbc").write_text((MY_CAR.parent / "my_car.dbc").read_text())
    commands = re.findall(r"^ {8}(tireobs-(?:plant|can) .*my_car\.yaml.*)$", page, re.M)
    assert [c.split()[0] for c in commands] == ["tireobs-plant", "tireobs-can"], commands
    monkeypatch.chdir(tmp_path)
    assert plant_main(shlex.split(commands[0])[1:]) == 0
    assert main(shlex.split(commands[1])[1:]) == 0
    assert (tmp_path / "est.csv").is_file() and (tmp_path / "my_car.log").is_file()
    said = capsys.readouterr().out  # the figures the page quotes
    f_rmse = re.search(r"F RMSE \(all samples\) ([0-9.]+) N", said)
    v_rmse = re.search(r"v RMSE \(all samples\) ([0-9.]+) m/s", said)
    assert f_rmse and v_rmse and "501 wheel-speed frames decoded" in said, said
    assert f"F RMSE {f_rmse.group(1)} N" in page and f"RMSE {v_rmse.group(1)} m/s" in " ".join(
        page.split()), (f_rmse.group(1), v_rmse.group(1))
