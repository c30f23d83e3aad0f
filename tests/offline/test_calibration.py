"""``tireobs-can calibrate``: a car's profile fitted to its drives against its accelerometer,
written as an overlay that ``--vehicle`` takes; and the replay's force balance (no truth)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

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
