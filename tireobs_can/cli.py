"""``tireobs-can``: the estimator's command line (adapter; logging configured only here).

Exit codes: 0 success, 2 bad command line, 3 bad configuration, scenario, DBC or input file,
4 unexpected internal error (``--debug`` shows the traceback), 5 the CAN bus cannot be opened.
"""

from __future__ import annotations

import argparse
import json
import logging
import signal
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np

from firmware_sim.bus_node import parse_periods
from firmware_sim.faults import FaultInjector, parse_fault
from firmware_sim.scenario import ScenarioError, load_scenario
from firmware_sim.simulate import run as simulate_run
from tireobs_can.buslog import LogError, log_input_columns, rejected_summary
from tireobs_can.config import Config, ConfigError, load_config
from tireobs_can.csvio import CsvError, read_columns, write_columns
from tireobs_can.network import DbcError, Network, load_database
from tireobs_can.observer_fixed import FixedPointObserver
from tireobs_can.replay import InputError, estimate_columns
from tireobs_can.scoring import score
from tireobs_can.sdnotify import SystemdNotifier
from tireobs_can.service import BusError, EstimatorService, open_bus, request_realtime

log = logging.getLogger("tireobs_can")
EXIT_USAGE, EXIT_INPUT, EXIT_INTERNAL, EXIT_BUS = 2, 3, 4, 5
LOG_SUFFIXES = (".log", ".asc", ".blf", ".trc", ".mf4", ".db")


def _estimate(cols: dict[str, np.ndarray], cfg: Config, fixed: bool) -> dict[str, np.ndarray]:
    factory = FixedPointObserver if (fixed or cfg.fixed_point) else None
    kwargs = {"factory": factory} if factory else {}
    return estimate_columns(cols, cfg.observer, cfg.brake_gain, **kwargs)


def _summary(est: dict[str, np.ndarray], cols: dict[str, np.ndarray]) -> str | None:
    try:
        a = score(est, cols)
    except ValueError:
        return None
    return (f"accuracy after 0.5 s: F RMSE {a.f_rmse:.1f} N (max {a.f_max:.0f} N), "
            f"v RMSE {a.v_rmse:.3f} m/s (max {a.v_max:.2f} m/s), "
            f"within 10 % of peak |F| from {a.t_band:.3f} s")


def cmd_simulate(args: argparse.Namespace) -> int:
    sc = load_scenario(args.scenario)
    cols = simulate_run(sc)
    write_columns(args.output, cols)
    print(f"{sc.name}: {len(cols['t'])} samples ({sc.duration:g} s) -> {args.output}")
    return 0


def _read_input(path: str, dbc: str | None) -> dict[str, np.ndarray]:
    if Path(path).suffix.lower() not in LOG_SUFFIXES:
        return read_columns(path)
    cols, inputs = log_input_columns(path, Network(load_database(dbc)))
    print(f"{path}: {len(cols['t'])} WheelSpeeds frames decoded, rejected frames: "
          f"{rejected_summary(inputs)}")
    return cols


def cmd_replay(args: argparse.Namespace) -> int:
    cfg = load_config(args.config)
    cols = _read_input(args.input, args.dbc or cfg.service.dbc)
    if args.truth:
        truth = read_columns(args.truth)
        if "t_bus" in cols and "t_bus" in truth:  # a bus log: align the truth on bus time
            cols.update({k: np.interp(cols["t_bus"], truth["t_bus"], v)
                         for k, v in truth.items() if "_true" in k})
    t0 = time.perf_counter()
    est = _estimate(cols, cfg, args.fixed)
    elapsed = time.perf_counter() - t0
    write_columns(args.output, est)
    wheels = sum(1 for k in est if k.startswith("F_hat"))
    print(f"{args.input}: {len(est['t'])} rows x {wheels} wheel(s) in {elapsed:.2f} s "
          f"-> {args.output}")
    line = _summary(est, cols)
    if line:
        print(line)
    if args.plot:
        from tireobs_can.plot import plot_run

        plot_run(est, cols, args.plot, title=Path(args.input).name)
        print(f"plot -> {args.plot}")
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    import json

    from tireobs_can.benchmark import run_all, table

    transports = () if args.no_live else (
        ("socketcan",) if args.interface == "socketcan" else ("processes", "in-process"))
    res = run_all(args.duration, args.replay_hours, args.repeat, transports, args.channel,
                  echo=lambda line: print(line, flush=True))
    print()
    print(table(res))
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=1))
        print(f"figures -> {args.json}")
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    from tireobs_can.demo import run_demo

    cfg = load_config(args.config)
    if args.fixed:
        cfg = replace(cfg, fixed_point=True)
    sc = load_scenario(args.scenario)
    log_path = Path(args.log or f"tireobs-demo-{time.strftime('%Y%m%d-%H%M%S')}.log")
    print(f"scenario {sc.name}: {' '.join(sc.description.split())}")
    print(f"plant and estimator on an in-process virtual bus, 1 kHz, "
          f"{args.duration or sc.duration:g} s in real time")
    faults = FaultInjector([parse_fault(f) for f in args.fault]) if args.fault else None
    res = run_demo(sc, cfg, log_path, args.duration, faults=faults,
                   periods=parse_periods([], args.input_period))
    a, s = res.accuracy, res.stats
    if faults:
        print(f"faults injected: {faults.totals()}; rejected by the estimator: "
              f"{ {k.lower(): v for k, v in s.rejected.items() if v} }")
    print(f"estimator: {s.ticks} ticks, {s.missed} deadline misses, tick lateness us "
          f"[{s.lateness.summary()}], frame-to-estimate latency us [{s.latency.summary()}]")
    print(f"inputs accepted {sum(s.accepted.values())}, rejected "
          f"{sum(s.rejected.values())}, lost {s.lost}; estimate frames sent {sum(s.sent.values())}")
    print(f"accuracy of the estimate frames after 0.5 s: F RMSE {a.f_rmse:.1f} N "
          f"(max {a.f_max:.0f} N), v RMSE {a.v_rmse:.3f} m/s (max {a.v_max:.2f} m/s), "
          f"{100 * res.valid_fraction:.1f} % of frames valid")
    print(f"bus log ({res.frames_logged} frames, candump -L format): {log_path}")
    print(f"  decode it: cantools decode {_dbc_hint()} < {log_path}")
    if args.truth:
        write_columns(args.truth, res.truth)
        print(f"plant truth: {args.truth}")
    return 0


def _dbc_hint() -> str:
    local = Path("dbc/tireobs.dbc")
    if local.is_file():
        return str(local)
    from tireobs_can.network import default_dbc

    return str(default_dbc())


def cmd_run(args: argparse.Namespace) -> int:
    cfg = load_config(args.config)
    over = {k: v for k, v in (("interface", args.interface), ("channel", args.channel),
                              ("dbc", args.dbc)) if v is not None}
    cfg = replace(cfg, service=replace(cfg.service, **over),
                  fixed_point=cfg.fixed_point or args.fixed)
    scfg = cfg.service
    net = Network(load_database(scfg.dbc))
    bus = open_bus(scfg.interface, scfg.channel, net)
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    if args.duration:
        timer = threading.Timer(args.duration, stop.set)
        timer.daemon = True
        timer.start()
    notifier = SystemdNotifier()
    svc = EstimatorService(cfg, bus, net,
                           opener=lambda: open_bus(scfg.interface, scfg.channel, net))
    try:
        rt = request_realtime(scfg.rt_priority, scfg.lock_memory)
        log.info("estimating on %s %s at %g Hz (%s); %s%s", scfg.interface,
                 scfg.channel, scfg.tick_rate, svc.kernel_name(), rt,
                 f"; systemd watchdog every {notifier.watchdog_interval:g} s"
                 if notifier.watchdog_interval else "")
        svc.run(stop, notifier=notifier)
    finally:
        svc.bus.shutdown()  # the bus in use: it may have been reopened
        notifier.close()
    log.info("stopped: %s", svc.summary())
    if args.stats:
        s = svc.stats()
        Path(args.stats).write_text(json.dumps({
            "ticks": s.ticks, "deadline_misses": s.missed, "rejected": s.rejected,
            "accepted": s.accepted, "lost": s.lost, "superseded": s.superseded,
            "sent": s.sent, "tx_errors": s.tx_errors, "bus_errors": s.bus_errors,
            "reopens": s.reopens, "cpu_load_percent": s.cpu_load,
            "tick_lateness_us": {"p50": s.lateness.percentile(50) * 1e6,
                                 "p99": s.lateness.percentile(99) * 1e6,
                                 "max": s.lateness.max * 1e6},
            "latency_us": {"p50": s.latency.percentile(50) * 1e6,
                           "p99": s.latency.percentile(99) * 1e6, "max": s.latency.max * 1e6},
        }, indent=1))
    return 0


def cmd_busload(args: argparse.Namespace) -> int:
    from tireobs_can.busload import bus_load_table

    try:
        periods = parse_periods(args.period)
    except ValueError as err:
        raise InputError(str(err)) from None
    print(bus_load_table(load_database(args.dbc), {k: s * 1e3 for k, s in periods.items()}))
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="tireobs-can", description=__doc__.splitlines()[0])
    ap.add_argument("--debug", action="store_true", help="show tracebacks and debug logs")
    sub = ap.add_subparsers(dest="command", required=True)
    p = sub.add_parser("simulate", help="run a scenario through the plant: truth + measurements")
    p.add_argument("scenario", help="scenario YAML file, or the name of a shipped scenario")
    p.add_argument("-o", "--output", required=True, help="CSV (or .npz) to write")
    p.set_defaults(func=cmd_simulate)
    p = sub.add_parser("bench", help="measure the 1 kHz path and the replay against the "
                       "naive path (table and JSON)")
    p.add_argument("--duration", type=float, default=60.0, help="s of each live run")
    p.add_argument("--replay-hours", type=float, default=1.0, help="length of the replayed run")
    p.add_argument("--repeat", type=int, default=5, help="runs per micro-benchmark (median)")
    p.add_argument("--interface", choices=("virtual", "socketcan"), default="virtual",
                   help="live runs on socketcan (--channel) instead of the stand-ins: plant and "
                   "estimator as two processes linked by AF_UNIX sockets, and as two threads "
                   "on the in-process virtual bus")
    p.add_argument("--channel", default="vcan0", help="SocketCAN channel of the live runs")
    p.add_argument("--no-live", action="store_true", help="skip the live runs")
    p.add_argument("--json", help="write every figure to this file")
    p.set_defaults(func=cmd_bench)

    p = sub.add_parser("replay", help="run the estimator over a recorded CSV or bus log")
    p.add_argument("input", help="CSV (or .npz) with t, omega[_w], torque[_w] or "
                   "brake_pressure[_w], or a bus log: candump -L .log, .asc, .blf (any "
                   "python-can format)")
    p.add_argument("-o", "--output", required=True,
                   help="estimates to write: CSV, or .npz (fastest, for long runs)")
    p.add_argument("--config", help="YAML overriding observer parameters")
    p.add_argument("--fixed", action="store_true", help="use the fixed-point observer")
    p.add_argument("--dbc", help="DBC to decode a bus log with (default: the shipped one)")
    p.add_argument("--truth", help="plant truth CSV to score a bus log against (t_bus column)")
    p.add_argument("--plot", help="PNG of estimates against the truth (needs matplotlib)")
    p.set_defaults(func=cmd_replay)
    p = sub.add_parser("demo", help="plant and estimator on an in-process virtual bus, "
                       "with a candump log and the accuracy summary")
    p.add_argument("--scenario", default="paper_braking", help="YAML file or shipped name")
    p.add_argument("--duration", type=float, help="s of the scenario to run (default: all)")
    p.add_argument("--log", help="candump -L log to write (default: ./tireobs-demo-<time>.log)")
    p.add_argument("--truth", help="also write the plant's truth to this CSV")
    p.add_argument("--fault", action="append", default=[], metavar="KIND:RATE[:MSGS]",
                   help="plant fault injection, as tireobs-plant --fault (repeatable)")
    p.add_argument("--input-period", type=float, metavar="MS",
                   help="send WheelSpeeds and BrakePressures every MS ms (default: DBC, 1 ms)")
    p.add_argument("--config")
    p.add_argument("--fixed", action="store_true", help="use the fixed-point observer")
    p.set_defaults(func=cmd_demo)
    p = sub.add_parser("run", help="the estimator daemon on a CAN bus (SocketCAN by default)")
    p.add_argument("--channel", help="CAN channel (default from config: vcan0)")
    p.add_argument("--interface", help="python-can interface (default socketcan)")
    p.add_argument("--config", help="YAML: observer parameters and the service: section")
    p.add_argument("--dbc", help="DBC overriding the shipped one")
    p.add_argument("--fixed", action="store_true", help="use the fixed-point observer")
    p.add_argument("--duration", type=float, help="stop after this many seconds")
    p.add_argument("--stats", help="write the run's counters and timing to this JSON at exit")
    p.set_defaults(func=cmd_run)
    p = sub.add_parser("busload", help="worst-case bus load of the DBC's cyclic messages")
    p.add_argument("--dbc", help="DBC (default: the shipped one)")
    p.add_argument("--period", action="append", default=[], metavar="NAME=MS",
                   help="cycle time override for one message (repeatable)")
    p.set_defaults(func=cmd_busload)
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.debug else logging.INFO,
                        format="%(levelname)s %(name)s: %(message)s")
    try:
        return int(args.func(args))
    except (ConfigError, ScenarioError, CsvError, InputError, DbcError, LogError) as err:
        if args.debug:
            raise
        print(f"tireobs-can: error: {err}", file=sys.stderr)
        return EXIT_INPUT
    except BusError as err:
        if args.debug:
            raise
        print(f"tireobs-can: error: {err}", file=sys.stderr)
        return EXIT_BUS
    except ImportError as err:
        if args.debug:
            raise
        print(f"tireobs-can: error: {err.name or err} is not installed "
              "(pip install 'tireobs-can[plot]')", file=sys.stderr)
        return EXIT_INPUT
    except Exception as err:  # a bug: one line unless --debug
        if args.debug:
            raise
        print(f"tireobs-can: internal error: {type(err).__name__}: {err} (rerun with --debug)",
              file=sys.stderr)
        return EXIT_INTERNAL


if __name__ == "__main__":
    sys.exit(main())
