"""``tireobs-can demo``: plant and estimator on an in-process virtual bus, scored on the frames."""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import replace
from pathlib import Path

from tireobs_can.cli.common import parse_periods, positive
from tireobs_can.config import load_config
from tireobs_can.protocol.inputs import format_rejections


def add_subparser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="plant and estimator on an in-process virtual bus, "
                       "with a candump log and the accuracy summary")
    p.add_argument("--scenario", default="paper_braking",
                   help="YAML file or shipped name (default paper_braking; tireobs-plant --list)")
    p.add_argument("--duration", type=positive, metavar="S",
                   help="s of the scenario to run (default: all of it)")
    p.add_argument("--log", help="candump -L log to write (default: ./tireobs-demo-<time>.log)")
    p.add_argument("--truth", help="also write the plant's truth to this CSV")
    p.add_argument("--fault", action="append", default=[], metavar="KIND:RATE[:MSGS]",
                   help="plant fault injection, as tireobs-plant --fault: drop, delay, "
                   "duplicate, crc, counter, dlc, burst, outage (repeatable)")
    p.add_argument("--input-period", type=positive, metavar="MS",
                   help="send WheelSpeeds and BrakePressures every MS ms (default: DBC, 1 ms)")
    p.add_argument("--vehicle", metavar="NAME|FILE",
                   help="plant and estimator speak this car's frames (tireobs-can vehicles)")
    p.add_argument("--config", metavar="FILE.yaml",
                   help="observer parameters and service: section, as tireobs-can run's")
    p.add_argument("--fixed", action="store_true",
                   help="the compiled kernel or an error (no slow fallback)")
    p.set_defaults(func=run)


def _counts(counts: dict[str, int]) -> str:
    """``WHEEL_SPEEDS 333, ESP_05 100`` (or ``none``): a mapping for a person to read."""
    return ", ".join(f"{k} {v}" for k, v in counts.items()) or "none"


def _dbc_hint() -> str:
    from tireobs_can.protocol.network import default_dbc

    local = Path("dbc/tireobs.dbc")
    return str(local if local.is_file() else default_dbc())


def run(args: argparse.Namespace) -> int:
    from firmware_sim.faults import FaultInjector, parse_fault  # the plant: not the daemon's
    from firmware_sim.scenario import load_scenario
    from tireobs_can.daemon.bus import bind
    from tireobs_can.errors import InterruptError, writing
    from tireobs_can.offline.columns import write_columns
    from tireobs_can.tools.demo import run_demo

    cfg = load_config(args.config)
    if args.fixed:
        cfg = replace(cfg, fixed_point=True)
    if args.vehicle:
        cfg = replace(cfg, service=replace(cfg.service, vehicle=args.vehicle))
    sc = load_scenario(args.scenario)
    binding = bind(cfg)  # an unknown vehicle is said before anything runs
    faults = FaultInjector([parse_fault(f) for f in args.fault]) if args.fault else None
    periods = parse_periods([], args.input_period)
    log_path = Path(args.log or f"tireobs-demo-{time.strftime('%Y%m%d-%H%M%S')}.log")
    with writing(log_path):  # an unwritable log is said now, not after the run
        log_path.touch()
    print(f"scenario {sc.name}: {' '.join(sc.description.split())}")
    print(f"plant and estimator on an in-process virtual bus, 1 kHz, "
          f"{args.duration or sc.duration:g} s in real time, once the plant has computed its "
          "lap (a few seconds)", flush=True)
    try:
        res = run_demo(sc, cfg, log_path, args.duration, faults=faults, periods=periods)
    except KeyboardInterrupt:  # the log is incomplete: not left under its name
        log_path.unlink(missing_ok=True)
        raise InterruptError(f"the demo stopped; its incomplete log {log_path} removed") from None
    a, s = res.accuracy, res.stats
    if faults:
        print(f"faults injected: {_counts(faults.totals())}; rejected by the estimator: "
              f"{format_rejections(s.rejected)}")
    share = s.missed / max(s.ticks + s.missed, 1)
    print(f"estimator: {s.ticks} ticks, {s.missed} deadline misses ({100 * share:.1f} %), "
          f"tick lateness us [{s.lateness.summary()}], frame-to-estimate latency us "
          f"[{s.latency.summary()}]")
    if s.missed:  # what a miss is, and why here
        print("  a miss is a 1 ms tick that started more than a period late; here plant, "
              "estimator and recorder share one Python interpreter on this machine, so misses "
              "measure the machine's load, not the daemon's (alone on a vehicle computer: "
              "docs/performance.md); a late tick integrates the time it missed")
    print(f"inputs accepted {sum(s.accepted.values())}, rejected "
          f"{sum(s.rejected.values())}, lost {s.lost}; estimate frames sent {sum(s.sent.values())}")
    if args.vehicle:
        print(f"vehicle {args.vehicle}: the plant sent {_counts(res.plant_sent)}")
    if not binding.has_torque:  # a car without torque: the speed alone
        print(f"accuracy after 0.5 s: v RMSE (VALID samples: the frames sent valid) "
              f"{a.v_rmse:.3f} m/s "
              f"(max {a.v_max:.2f} m/s), {100 * res.valid_fraction:.1f} % of frames valid; "
              "no force (this car's bus carries no wheel torque; on wheel speeds alone the "
              "speed is valid only while no wheel slips: docs/vehicles.md)")
    elif math.isnan(a.f_rmse):  # nothing after the observers' settle time
        print("accuracy: no estimate frame after the 0.5 s settle time to score (the run "
              f"lasted {args.duration or sc.duration:g} s: give --duration 1 or more)")
    else:
        print(f"accuracy after 0.5 s: F RMSE (VALID samples: the frames sent valid; the "
              f"others carry no force) {a.f_rmse:.1f} N (max {a.f_max:.0f} N), v RMSE "
              f"(VALID samples) {a.v_rmse:.3f} m/s (max {a.v_max:.2f} m/s), "
              f"{100 * res.valid_fraction:.1f} % of frames valid")
    print(res.verdict())
    print(f"bus log ({res.frames_logged} frames, candump -L format): {log_path}")
    if args.vehicle:  # the car's frames and the estimates: one DBC holds both
        print(f"  decode it: tireobs-can dbc --vehicle {args.vehicle} -o merged.dbc && "
              f"cantools decode --no-strict merged.dbc < {log_path}")
    else:
        print(f"  decode it: cantools decode {_dbc_hint()} < {log_path}")
    if args.truth:
        write_columns(args.truth, res.truth)
        print(f"plant truth: {args.truth}")
    return 0
