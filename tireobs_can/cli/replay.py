"""``tireobs-can replay``: the estimator over a recorded CSV, column file or bus log."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from tireobs_can.config import Config, load_config, load_profile, observer_params
from tireobs_can.errors import UsageError
from tireobs_can.offline.columns import read_columns, write_columns
from tireobs_can.offline.logs import log_input_columns
from tireobs_can.offline.replay import estimate_columns
from tireobs_can.offline.scoring import score
from tireobs_can.protocol.inputs import format_rejections
from tireobs_can.protocol.network import Network, load_database
from tireobs_can.protocol.vehicle_network import Binding, bind_profile

LOG_SUFFIXES = (".log", ".asc", ".blf", ".trc", ".mf4", ".db")


def add_subparser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("replay", help="run the estimator over a recorded CSV or bus log")
    p.add_argument("input", help="CSV (or .npz) with t, omega[_w], torque[_w] or "
                   "brake_pressure[_w], or a bus log: candump -L .log, .asc, .blf (any "
                   "python-can format)")
    p.add_argument("-o", "--output", required=True,
                   help="estimates to write: CSV, or .npz (fastest, for long runs)")
    p.add_argument("--config", help="YAML overriding observer parameters")
    p.add_argument("--fixed", action="store_true", help="use the fixed-point observer")
    p.add_argument("--dbc", help="DBC to decode a bus log with (default: the shipped one)")
    p.add_argument("--vehicle", metavar="NAME|FILE",
                   help="a car's log: the vehicle profile that maps its frames "
                   "(tireobs-can vehicles lists the shipped ones)")
    p.add_argument("--truth", help="plant truth CSV to score a bus log against (t_bus column)")
    p.add_argument("--plot", help="PNG of estimates against the truth (needs matplotlib)")
    p.set_defaults(func=run)


def _read_input(path: str, dbc: str | None, vehicle: Binding | None) -> dict[str, np.ndarray]:
    if Path(path).suffix.lower() not in LOG_SUFFIXES:
        if vehicle is not None:
            raise UsageError(f"{path}: --vehicle maps a bus log's frames, not columns")
        return read_columns(path)
    network = vehicle if vehicle is not None else Network(load_database(dbc))
    cols, inputs = log_input_columns(path, network)
    speed = inputs.name_of["wheel_speed"]
    print(f"{path}: {int(cols['wheel_speed_row'].sum())} {speed} frames decoded "
          f"({len(cols['t'])} input frames), rejected frames: "
          f"{format_rejections(inputs.rejected)}"
          + (f", {inputs.other} frames of other IDs ignored" if vehicle is not None else ""))
    return cols


def _accuracy_line(est: dict[str, np.ndarray], cols: dict[str, np.ndarray]) -> str | None:
    try:
        a = score(est, cols)
    except ValueError:  # no truth in the input
        return None
    if np.isnan(a.f_rmse):  # no force estimated (a car without torque)
        return (f"accuracy after 0.5 s: v RMSE {a.v_rmse:.3f} m/s (max {a.v_max:.2f} m/s); "
                "no force estimated")
    return (f"accuracy after 0.5 s: F RMSE {a.f_rmse:.1f} N (max {a.f_max:.0f} N), "
            f"v RMSE {a.v_rmse:.3f} m/s (max {a.v_max:.2f} m/s), "
            f"within 10 % of peak |F| from {a.t_band:.3f} s")


def run(args: argparse.Namespace) -> int:
    cfg: Config = load_config(args.config)
    vehicle, params = None, cfg.observer
    if args.vehicle:
        profile = load_profile(args.vehicle)
        params = observer_params(cfg.observer, profile)
        vehicle = bind_profile(profile, params.radius, cfg.brake_gain, args.dbc)
    cols = _read_input(args.input, args.dbc or cfg.service.dbc, vehicle)
    if args.truth:
        truth = read_columns(args.truth)
        if "t_bus" in cols and "t_bus" in truth:  # a bus log: align the truth on bus time
            t_bus = cols["t_bus"]
            if t_bus[-1] < truth["t_bus"][0] or t_bus[0] > truth["t_bus"][-1]:
                # a format with times from the log's start (.asc): align the first frames
                t_bus = t_bus - t_bus[0] + truth["t_bus"][0]
                print(f"{args.input}: its times are not the truth's bus times; aligned on the "
                      "first frame")
            cols.update({k: np.interp(t_bus, truth["t_bus"], v)
                         for k, v in truth.items() if "_true" in k})
    t0 = time.perf_counter()
    est = estimate_columns(cols, params, cfg.brake_gain, fixed=args.fixed or cfg.fixed_point,
                           torque=vehicle is None or vehicle.has_torque)
    elapsed = time.perf_counter() - t0
    if "wheel_speed_row" in cols:  # a bus log: one estimate row per wheel-speed frame
        keep = cols["wheel_speed_row"] == 1.0
        est = {k: v[keep] for k, v in est.items()}
        cols = {k: v[keep] for k, v in cols.items()}
    if vehicle is None:  # the columns as before vehicle profiles; a car's log adds v_valid
        est.pop("v_valid")
    write_columns(args.output, est)
    wheels = sum(1 for k in est if k.startswith("F_hat"))
    print(f"{args.input}: {len(est['t'])} rows x {wheels} wheel(s) in {elapsed:.2f} s "
          f"-> {args.output}")
    line = _accuracy_line(est, cols)
    if line:
        print(line)
    if vehicle is not None:
        print(f"vehicle speed VALID {100 * est['v_valid'].mean():.1f} % of the wheel-speed "
              "frames" + ("" if vehicle.has_torque else
                          "; forces: none (this bus carries no wheel torque)"))
    if args.plot:
        from tireobs_can.errors import writing
        from tireobs_can.offline.plot import plot_run

        with writing(args.plot):
            plot_run(est, cols, args.plot, title=Path(args.input).name)
        print(f"plot -> {args.plot}")
    return 0
