"""Drives scored without truth: the four estimated forces against the car's accelerometer.

    PYTHONPATH=. python3 bench/real_logs.py LOG... --vehicle NAME [--calibrate-on LOG]
    PYTHONPATH=. python3 bench/real_logs.py          # drives of our own in each car's frames

For each log, replayed as the daemon reads it: over the samples where all four forces are VALID
(and the car moves), the sum of the forces against M a + Cx v^2 + F_roll (the accelerometer's
a; the profile's mass, drag and rolling resistance): its bias, rms and slope, the share of the
moving samples outside unseen braking where the forces are VALID, and the share of the VALID
samples off by more than 800 N. With ``--calibrate-on`` the same after ``tireobs-can
calibrate`` on that other drive (the targets: <= 300 N rms uncalibrated, <= 200 N calibrated,
VALID on >= 50 %, <= 1 % off by 800 N).

Without logs: the plant's city_drive (two seeds) in each shipped car's frames, scored with the
car's profile as shipped (its nominal efficiency, delay and brake scale are the plant's, but
the plant has no rolling resistance: the profile's shows as the bias) and after calibrating
on the other seed's drive; then what the online calibration learnt over each drive (and over
one with a VW profile made wrong on purpose).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

import yaml

from firmware_sim.bus_node import PlantNode
from firmware_sim.scenario import load_scenario
from tireobs_can.config import load_profile
from tireobs_can.offline.calibration import calibrate
from tireobs_can.offline.replay import ReplayOptions, replay_stream
from tireobs_can.offline.scoring import ForceBalance
from tireobs_can.protocol.vehicle_network import bind_profile

CARS = ("toyota", "vw_mqb", "honda", "ford", "hyundai")
HEADER = ("| car | drive | profile | bias | rms | slope | VALID (moving, braking seen) "
          "| VALID off > 800 N |\n|---|---|---|---|---|---|---|---|")


def plant_drive(car: str, seed: int, folder: Path) -> Path:
    sc = replace(load_scenario("city_drive"), seed=seed)
    node = PlantNode(None, sc,  # type: ignore[arg-type]
                     vehicle=bind_profile(load_profile(car), sc.vehicle.radius, sc.brake_gain))
    return node.record_log(folder / f"{car}-city_drive-{seed}.log")


ONLINE = ("| car | drive | profile | seconds learnt | drive torque x | brake torque x "
          "| rolling resistance |\n|---|---|---|---|---|---|---|")
# a profile wrong as profiles are: the brake's gains 30 % high, the driveline's efficiency 13 %
# low (the online calibration must find x 1/1.3 = 0.769 and x 0.92/0.80 = 1.150)
MISTUNED = {"base": "vw_mqb", "inputs": {"brake_pressure": {"brake_gain": [28.6, 13.0]},
                                         "drive_torque": {"efficiency": 0.80}}}
online_rows: list[str] = []


def balance(log: Path, vehicle: str, folder: Path, profile: str = "") -> ForceBalance:
    """The replay's balance; its online calibration kept for :data:`ONLINE`'s table."""
    rep = replay_stream(log, folder / f"{log.stem}.csv", ReplayOptions(vehicle=vehicle),
                        pipeline=False)
    assert rep.balance is not None
    if profile and rep.calibration is not None:
        c = rep.calibration
        said = [f"{x:{fmt}} +- {sd:{fmt}}" if ok else "not known"
                for x, sd, ok, fmt in zip(c.value, c.sigma, c.known, (".3f", ".3f", ".0f"))]
        online_rows.append(f"| {Path(vehicle).stem} | {log.stem} | {profile} | "
                           f"{c.seconds:.0f} s | " + " | ".join(said) + " |")
    return rep.balance


def row(car: str, drive: str, profile: str, b: ForceBalance) -> str:
    return (f"| {car} | {drive} | {profile} | {b.bias:+.0f} N | {b.rms:.0f} N | "
            f"{b.slope:.3f} | {100 * b.valid_share:.1f} % | {100 * b.off_share:.2f} % |")


def calibrated(logs: list[Path], vehicle: str, folder: Path, name: str) -> str:
    fit, overlay = calibrate(logs, vehicle)
    out = folder / f"{name}.yaml"
    out.write_text(yaml.safe_dump(overlay, sort_keys=False))
    said = {k: "not excited" if x is None else f"x {x:.3f}"
            for k, x in (("drive", fit.drive_scale), ("brake", fit.brake_scale))}
    print(f"  calibrated on {', '.join(p.name for p in logs)}: drive {said['drive']}, brake "
          f"{said['brake']}, rolling {fit.rolling:.0f} N", file=sys.stderr)
    return str(out)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("logs", nargs="*", type=Path)
    ap.add_argument("--vehicle", help="the logs' car profile (needed with logs)")
    ap.add_argument("--calibrate-on", type=Path, action="append", default=[],
                    help="a drive of the same car to calibrate on first (repeatable)")
    args = ap.parse_args()
    print(HEADER)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        if args.logs:
            if not args.vehicle:
                ap.error("--vehicle: the logs' car profile")
            for log in args.logs:
                print(row(args.vehicle, log.name, "as shipped",
                          balance(log, args.vehicle, folder, "as shipped")))
            if args.calibrate_on:
                fitted = calibrated(args.calibrate_on, args.vehicle, folder, "fitted")
                for log in args.logs:
                    print(row(args.vehicle, log.name, "calibrated", balance(log, fitted, folder)))
            return online_table()
        for car in CARS:
            a, b = plant_drive(car, 1, folder), plant_drive(car, 2, folder)
            print(row(car, "city_drive seed 2", "as shipped",
                      balance(b, car, folder, "as shipped")))
            fitted = calibrated([a], car, folder, f"{car}-fitted")
            print(row(car, "city_drive seed 2", "calibrated on seed 1",
                      balance(b, fitted, folder)))
            if car == MISTUNED["base"]:
                mistuned = folder / "mistuned.yaml"
                mistuned.write_text(yaml.safe_dump(MISTUNED))
                balance(b, str(mistuned), folder, "brake gains x 1.3, efficiency 0.80")
    return online_table()


def online_table() -> int:
    print("\nthe online calibration (the daemon's, in the replay) over each drive:")
    print(ONLINE)
    for line in online_rows:
        print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
