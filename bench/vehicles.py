"""The estimator on each vehicle profile's own frames: accuracy, honesty of VALID, decode cost.

    PYTHONPATH=. python3 bench/vehicles.py [--profiles toyota,vw_mqb,...] [--scenarios ...]

For every profile and shipped scenario the plant emulator sends the car's frames (its messages,
rates, resolutions, counters and checksums; tireobs-plant --vehicle), the frames are replayed
through the profile exactly as the daemon reads them, and the estimates are compared with the
plant's truth at each wheel-speed frame: the share of frames whose speed is VALID, the speed
error over those (RMSE and worst), the worst error relative to the tolerance VALID promises
(above 1.00 would be a false VALID: on wheel speeds alone 0.15 m/s or 1 % of the speed; with
the observers the false-VALID bound of docs/accuracy.md, 1 m/s), the share of frames whose
wheel torque the car's bus gives (the drive torque at the wheels, no flag against the brake),
the share of wheel samples with a force VALID, their F RMSE and the share of them off by more
than 10 % of the wheel load. Then a city
drive of our own making on wheel speeds alone, and the cost of decoding and checking one input
frame of each profile against one of the project's own (median of 7 runs of 20 000 frames).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from firmware_sim.bus_node import PlantNode
from firmware_sim.scenario import load_scenario, shipped_scenarios
from tireobs_can.config import load_profile, observer_params
from tireobs_can.core.params import ObserverParams
from tireobs_can.core.reference import ReferenceParams, WheelSpeedReference
from tireobs_can.core.vehicle import WHEELS
from tireobs_can.offline.estimation import estimate_columns
from tireobs_can.offline.logs import input_columns
from tireobs_can.protocol.vehicle_network import bind_profile

PROFILES = "toyota,vw_mqb,honda,ford,hyundai,tests/data/vehicles/my_car.yaml"


def replay(profile_name: str, scenario: str) -> dict[str, float]:
    profile = load_profile(profile_name)
    sc = load_scenario(scenario)
    node = PlantNode(None, sc,  # type: ignore[arg-type]
                     vehicle=bind_profile(profile, sc.vehicle.radius, sc.brake_gain))
    frames = node.record_offline()
    truth = node.truth_columns()
    params = observer_params(ObserverParams(), profile)
    binding = bind_profile(profile, params.radius, 25.0)
    cols, _ = input_columns(frames, binding)
    est = estimate_columns(cols, params, torque=binding.has_torque)
    keep = cols["wheel_speed_row"] == 1.0
    t_bus = cols["t_bus"][keep]
    v_true = np.interp(t_bus, truth["t_bus"], truth["v_true"])
    err = est["v_hat"][keep] - v_true
    valid = est["v_valid"][keep] == 1.0
    known = cols["torque_known"][keep] == 1.0
    # the observers' speed promises 1 m/s; where the torque is unknown the wheel speeds' does
    bound = np.where(known, 1.0, np.maximum(0.15, 0.01 * v_true))
    ok = np.array([(est[f"health_{w}"][keep].astype(int) & 1) != 0 for w in WHEELS])
    f_err = np.array([est[f"F_hat_{w}"][keep] - np.interp(t_bus, truth["t_bus"],
                                                          truth[f"F_true_{w}"])
                      for w in WHEELS])
    f_false = float(np.mean(np.abs(f_err[ok]) > 0.1 * params.normal_load)) if ok.any() else 0.0
    f_valid = float(ok.mean())
    f_rmse = float(np.sqrt(np.mean(f_err[ok] ** 2))) if ok.any() else np.nan
    return {"valid": float(valid.mean()), "known": float(known.mean()), "f_rmse": f_rmse,
            "rmse": float(np.sqrt(np.mean(err[valid] ** 2))) if valid.any() else np.nan,
            "max": float(np.max(np.abs(err[valid]))) if valid.any() else np.nan,
            "ratio": float(np.max(np.abs(err[valid]) / bound[valid])) if valid.any() else 0.0,
            "f_valid": f_valid, "f_false": f_false}


def decode_cost(profile_name: str, n: int = 20000) -> float:
    """us to decode and check one wheel-speed frame of the profile (median of 7 runs)."""
    profile = load_profile(profile_name)
    binding = bind_profile(profile, 0.3, 25.0)
    src = next(s for s in binding.sources if s.slot == "wheel_speed")
    if binding.vehicle is None:
        frame = src.codec.encode({k: 20.0 for k in src.keys})
    else:
        frame = src.encode([60.0] * 4, 1)
    runs = []
    for _ in range(7):
        t0 = time.perf_counter()
        for _ in range(n):
            src.decode(frame)
            src.counter_of(frame)
        runs.append((time.perf_counter() - t0) / n * 1e6)
    return float(np.median(runs))


def city_drive(seed: int = 1) -> tuple[float, float]:
    """A 60 s drive of our own making on the wheel-speed reference alone, as a Toyota sends it
    (12 ms, 0.01 km/h, noise of 0.03 km/h per wheel): accelerations of -2.5..+2.2 m/s^2, two
    turns (yaw rate 0.3 and 0.4 rad/s, 1.6 m track, 2.7 m wheelbase), stops. Returns the share
    of frames VALID and the RMS difference from the four wheels' mean speed on them."""
    rng = np.random.default_rng(seed)
    dt = 0.012
    t = np.arange(0.0, 60.0, dt)
    a = np.zeros_like(t)
    for t0, t1, acc in ((2, 8, 1.8), (8, 15, 0.3), (18, 24, -1.2), (24, 27, -2.5),
                        (30, 36, 2.2), (52, 58, -1.6)):
        a[(t >= t0) & (t < t1)] = acc
    v = np.maximum(np.cumsum(a) * dt, 0.0)
    yaw = np.where((t > 10) & (t < 16), 0.3, 0.0) + np.where((t > 42) & (t < 47), -0.4, 0.0)
    steer = np.arctan(2.7 * yaw / np.maximum(v, 0.5))
    left, right = v - 0.8 * yaw, v + 0.8 * yaw
    wheels = np.array([left / np.cos(steer), right / np.cos(steer), left, right])
    wheels = np.round((wheels + rng.normal(0.0, 0.03 / 3.6, wheels.shape)) * 360) / 360
    out = WheelSpeedReference(ReferenceParams(radius=0.355)).run(t, wheels / 0.355)
    ok = out["v_valid"]
    return float(ok.mean()), float(np.sqrt(np.mean((out["v_hat"] - wheels.mean(0))[ok] ** 2)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profiles", default=PROFILES)
    ap.add_argument("--scenarios", default=",".join(p.stem for p in shipped_scenarios()))
    args = ap.parse_args()
    profiles = args.profiles.split(",")
    print("| profile | scenario | speed VALID | v RMSE if VALID | worst if VALID | worst / "
          "tolerance | torque known | force VALID | F RMSE if VALID | of which off > 10 % Fz |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    worst = 0.0
    for name in profiles:
        for scenario in args.scenarios.split(","):
            r = replay(name, scenario)
            worst = max(worst, r["ratio"])
            print(f"| {Path(name).stem} | {scenario} | {100 * r['valid']:.1f} % | "
                  f"{r['rmse']:.3f} m/s | {r['max']:.3f} m/s | {r['ratio']:.2f} | "
                  f"{100 * r['known']:.0f} % | {100 * r['f_valid']:.1f} % | "
                  f"{r['f_rmse']:.0f} N | {100 * r['f_false']:.2f} % |")
    print(f"\nworst error on a VALID speed, of its tolerance: {worst:.2f} (above 1: false VALID)")
    share, rms = city_drive()
    print(f"\ncity drive on wheel speeds alone (60 s, turns, up to 2.5 m/s^2): speed VALID "
          f"{100 * share:.1f} % of the frames, {rms:.3f} m/s RMS from the four wheels' mean")
    ours = decode_cost("tireobs")
    print(f"\ndecode and check one wheel-speed frame: tireobs {ours:.2f} us")
    for name in profiles:
        us = decode_cost(name)
        print(f"  {Path(name).stem}: {us:.2f} us ({us / ours:.2f} x ours)")


if __name__ == "__main__":
    main()
