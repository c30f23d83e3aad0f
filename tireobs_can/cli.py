"""``tireobs-can``: the estimator's command line (adapter; logging configured only here).

Exit codes: 0 success, 2 bad command line, 3 bad configuration, scenario or input file,
4 unexpected internal error (``--debug`` shows the traceback).
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from firmware_sim.scenario import ScenarioError, load_scenario
from firmware_sim.simulate import run as simulate_run
from tireobs_can.config import Config, ConfigError, load_config
from tireobs_can.csvio import CsvError, read_columns, write_columns
from tireobs_can.observer_fixed import FixedPointObserver
from tireobs_can.replay import InputError, estimate_columns
from tireobs_can.scoring import score

log = logging.getLogger("tireobs_can")
EXIT_USAGE, EXIT_INPUT, EXIT_INTERNAL = 2, 3, 4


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


def cmd_replay(args: argparse.Namespace) -> int:
    cfg = load_config(args.config)
    cols = read_columns(args.input)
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


def cmd_demo(args: argparse.Namespace) -> int:
    cfg = load_config(args.config)
    sc = load_scenario(args.scenario)
    print(f"scenario {sc.name}: {sc.description.strip()}")
    cols = simulate_run(sc)
    est = _estimate(cols, cfg, args.fixed)
    for t in np.arange(0.0, sc.duration + 1e-9, 0.5):
        k = round(t / sc.sample_period)
        print(f"t={cols['t'][k]:4.1f} s  v {cols['v_true'][k]:5.2f} m/s"
              f" (est {est['v_hat'][k]:5.2f})"
              f"  F_fl {cols['F_true_fl'][k]:7.0f} N (est {est['F_hat_fl'][k]:7.0f})"
              f"  slip_fl {cols['slip_true_fl'][k]:+.3f} (est {est['slip_hat_fl'][k]:+.3f})")
    print(_summary(est, cols))
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="tireobs-can", description=__doc__.splitlines()[0])
    ap.add_argument("--debug", action="store_true", help="show tracebacks and debug logs")
    sub = ap.add_subparsers(dest="command", required=True)
    p = sub.add_parser("simulate", help="run a scenario through the plant: truth + measurements")
    p.add_argument("scenario", help="scenario YAML file, or the name of a shipped scenario")
    p.add_argument("-o", "--output", required=True, help="CSV to write")
    p.set_defaults(func=cmd_simulate)
    p = sub.add_parser("replay", help="run the estimator over a recorded CSV")
    p.add_argument("input", help="CSV with t, omega[_w], torque[_w] or brake_pressure[_w]")
    p.add_argument("-o", "--output", required=True, help="estimates CSV to write")
    p.add_argument("--config", help="YAML overriding observer parameters")
    p.add_argument("--fixed", action="store_true", help="use the fixed-point observer")
    p.add_argument("--plot", help="PNG of estimates against the truth (needs matplotlib)")
    p.set_defaults(func=cmd_replay)
    p = sub.add_parser("demo", help="the paper's braking run, simulated and estimated offline")
    p.add_argument("--scenario", default="paper_braking")
    p.add_argument("--config")
    p.add_argument("--fixed", action="store_true")
    p.set_defaults(func=cmd_demo)
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.debug else logging.INFO,
                        format="%(levelname)s %(name)s: %(message)s")
    try:
        return int(args.func(args))
    except (ConfigError, ScenarioError, CsvError, InputError) as err:
        if args.debug:
            raise
        print(f"tireobs-can: error: {err}", file=sys.stderr)
        return EXIT_INPUT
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
