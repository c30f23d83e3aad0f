"""``tireobs-can calibrate``: a car's profile fitted to its drives against its accelerometer,
written as an overlay that ``--vehicle`` takes; and the replay's force balance (no truth)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest
from capture_bus import CaptureBus

from firmware_sim.bus_node import PlantNode
from firmware_sim.scenario import WHEELS, Profile, load_scenario
from tireobs_can.cli import main
from tireobs_can.config import load_profile
from tireobs_can.errors import UsageError
from tireobs_can.offline.calibration import calibrate
from tireobs_can.offline.replay import ReplayOptions, replay_stream
from tireobs_can.protocol.profile import ProfileError
from tireobs_can.protocol.vehicle_network import bind_profile


def _drive(tmp: Path, name: str, brake: bool = True, seed: int = 1) -> Path:
    """The city drive (30 s: pulling, coasting, braking with the pedal, up and down hill) of a
    RAV4 in its own frames: a plant drive, efficiency 0.9, one bar per unit of the unscaled
    pressure, no rolling resistance."""
    sc = replace(load_scenario("city_drive"), name=name, seed=seed)
    if not brake:
        sc = replace(sc, brake_pressure=dict.fromkeys(WHEELS, Profile((0.0,), (0.0,))))
    node = PlantNode(None, sc,  # type: ignore[arg-type]
                     vehicle=bind_profile(load_profile("toyota"), sc.vehicle.radius,
                                          sc.brake_gain))
    return node.record_log(tmp / f"{name}.log")


@pytest.fixture(scope="module")
def drives(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("drives")
    mistuned = tmp / "mistuned.yaml"  # the profile 17 % low on efficiency, an unscaled brake
    mistuned.write_text("base: toyota\nvehicle: {rolling_resistance: 0}\n"
                        "inputs:\n  drive_torque: {efficiency: 0.75}\n")
    return tmp, _drive(tmp, "a", seed=1), _drive(tmp, "b", seed=2), mistuned


def test_calibrate_fits_the_efficiency_and_the_brake_s_scale(drives):
    _, a, _, mistuned = drives
    fit, overlay = calibrate([a], str(mistuned))
    assert fit.samples > 1000
    assert overlay["base"] == str(mistuned.resolve())
    assert overlay["inputs"]["drive_torque"]["efficiency"] == pytest.approx(0.9, abs=0.04)
    assert overlay["inputs"]["brake_pressure"]["raw_scale"] == pytest.approx(1.0, abs=0.05)
    assert 0.0 <= overlay["vehicle"]["rolling_resistance"] <= 60.0
    assert fit.rms_after < 0.5 * fit.rms_before


def test_the_overlay_goes_to_vehicle_and_balances_another_drive(drives, capsys):
    tmp, a, b, mistuned = drives
    out = tmp / "my_rav4.yaml"
    assert main(["calibrate", str(a), "--vehicle", str(mistuned), "-o", str(out)]) == 0
    said = capsys.readouterr().out
    assert "drive torque x" in said and str(out) in said
    profile = load_profile(str(out))  # an overlay over an overlay over toyota
    assert profile.name == "toyota" and profile.dbc == "toyota_new_mc_pt_generated"
    assert profile.inputs["brake_pressure"].raw_scale == pytest.approx(1.0, abs=0.05)
    before = replay_stream(b, tmp / "b0.csv", ReplayOptions(vehicle=str(mistuned)))
    after = replay_stream(b, tmp / "b1.csv", ReplayOptions(vehicle=str(out)))
    assert before.balance is not None and after.balance is not None
    # on the other drive: closer, and the braking's forces known (the brake has its scale)
    assert after.balance.rms < 0.7 * before.balance.rms and after.balance.rms <= 150.0
    assert after.balance.n > 1.1 * before.balance.n
    assert abs(after.balance.slope - 1.0) < 0.03 < abs(before.balance.slope - 1.0)
    assert after.balance.off_share == 0.0


def test_what_the_drives_do_not_excite_is_not_fitted(tmp_path, drives):
    _, _, _, mistuned = drives
    fit, overlay = calibrate([_drive(tmp_path, "no_brake", brake=False)], str(mistuned))
    assert fit.brake_scale is None and "brake_pressure" not in overlay.get("inputs", {})
    assert fit.drive_scale is not None


def test_calibrate_refuses_what_it_cannot_fit(tmp_path, drives):
    _, a, _, _ = drives
    with pytest.raises(UsageError, match="car's profile"):
        calibrate([a], "tireobs")
    short = tmp_path / "short.log"
    short.write_text("\n".join(a.read_text().splitlines()[:3000]) + "\n")
    with pytest.raises(UsageError, match="at least 200"):
        calibrate([short], "toyota")


def test_an_overlay_s_base_is_checked(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("base: toyotta\n")
    with pytest.raises(ProfileError, match="did you mean toyota"):
        load_profile(str(bad))
    loop = tmp_path / "loop.yaml"
    loop.write_text("base: loop.yaml\n")
    with pytest.raises(ProfileError, match="more than 4 deep"):
        load_profile(str(loop))
    fine = tmp_path / "fine.yaml"
    fine.write_text("base: vw_mqb\nvehicle: {rolling_resistance: 210}\n")
    p = load_profile(str(fine))
    assert p.vehicle.rolling_resistance == 210.0 and p.vehicle.wheel_inertia == 0.9
    assert p.inputs["acceleration"].signals == ("ESP_Laengsbeschl",)


def test_the_replay_learns_a_mistuned_profile_online_and_says_so(drives, capsys):
    """The daemon's online calibration, in the replay: the profile 17 % low on efficiency
    asks for the drive torque x 0.9 / 0.75 = 1.2; the profile as the plant drives, for x 1."""
    tmp, a, _, mistuned = drives
    assert main(["replay", str(a), "--vehicle", str(mistuned), "-o", str(tmp / "m.csv")]) == 0
    said = capsys.readouterr().out
    assert "online calibration over" in said and "drive torque x 1.1" in said
    for vehicle, k in ((str(mistuned), 0.9 / 0.75), ("toyota", 1.0)):
        cal = replay_stream(a, tmp / "k.csv", ReplayOptions(vehicle=vehicle)).calibration
        assert cal is not None and cal.seconds > 20.0
        drive = cal.get("drive")
        assert drive is not None and drive == pytest.approx(k, abs=0.03)
        assert cal.get("brake") is None  # an unscaled brake: its torque is not known pressed


def test_the_daemon_learns_what_the_replay_does_and_sends_it_on_its_diag_page(tmp_path):
    """A VW whose profile says the brake 30 % strong and the driveline 13 % weak: the daemon,
    ticked at 1 kHz over the drive's frames, learns the brake x 1/1.3 and the drive x
    0.92/0.80, as the replay of the same frames does, and page 4 of EstimatorDiag says so."""
    import types

    from tireobs_can.config import Config, ServiceConfig, observer_params
    from tireobs_can.core.params import ObserverParams
    from tireobs_can.daemon.service import EstimatorService
    from tireobs_can.runtime.timing import Histogram

    pytest.importorskip("opendbc")
    sc = replace(load_scenario("city_drive"), duration=12.0, seed=3)  # pull, coast, brake
    node = PlantNode(None, sc,  # type: ignore[arg-type]
                     vehicle=bind_profile(load_profile("vw_mqb"), sc.vehicle.radius,
                                          sc.brake_gain))
    log = node.record_log(tmp_path / "golf.log")
    off = tmp_path / "off.yaml"
    off.write_text("base: vw_mqb\ninputs:\n  brake_pressure: {brake_gain: [28.6, 13.0]}\n"
                   "  drive_torque: {efficiency: 0.80}\n")
    replayed = replay_stream(log, tmp_path / "r.csv", ReplayOptions(vehicle=str(off)))
    profile = load_profile(str(off))
    cfg = Config(service=ServiceConfig(interface="virtual", rt_priority=0, lock_memory=False,
                                       transmit_on_car_bus=True))
    binding = bind_profile(profile, observer_params(ObserverParams(), profile).radius,
                           cfg.brake_gain)
    bus = CaptureBus()
    svc = EstimatorService(cfg, bus, binding)
    svc.pacer = types.SimpleNamespace(ticks=0, missed=0, lateness=Histogram(),  # type: ignore
                                      last_tick=0.0, shift=lambda dt: None)
    frames = [m for m in node.record_offline(0.0)
              if m.arbitration_id in binding.input_ids()]  # (the truth is no input)
    tick, k, i = frames[0].timestamp, 0, 0
    while i < len(frames):
        while i < len(frames) and frames[i].timestamp <= tick:
            svc.on_frame(frames[i], frames[i].timestamp)
            i += 1
        svc.pacer.ticks = k  # type: ignore[union-attr]
        svc.tick(tick, 1e-3 if k else 0.0)
        k, tick = k + 1, tick + 1e-3
    assert svc.calibration is not None and replayed.calibration is not None
    live, offline = svc.calibration.calibration, replayed.calibration
    assert live.known[:2] == (True, True) and live.seconds > 8.0
    for got, want in zip(live.value[:2], (0.92 / 0.80, 1.0 / 1.3)):
        assert got == pytest.approx(want, abs=0.03)
    for x, y in zip(live.value, offline.value):
        assert x == pytest.approx(y, abs=0.01 * max(abs(y), 1.0))
    diag = binding.network["EstimatorDiag"]
    pages = [diag.decode(d) for fid, d in bus.sent if fid == diag.frame_id]
    last = [p for p in pages if p["DiagPage"] == 4][-1]  # (a page a second on a car's bus)
    assert last["DriveTorqueScale"] == pytest.approx(live.value[0], abs=0.01)
    assert last["BrakeTorqueScale"] == pytest.approx(live.value[1], abs=0.01)
    assert live.seconds - 1.5 <= last["CalibrationTime"] <= live.seconds + 0.5
    said = svc.stats()  # and in the log line and the --stats file
    assert f"brake x {live.value[1]:.3g}" in said.summary()
    assert said.as_json()["calibration"]["drive"]["value"] == live.value[0]
