"""``tireobs-can simulate``: a scenario through the plant emulator, truth and measurements."""

from __future__ import annotations

import argparse


def add_subparser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("simulate", help="run a scenario through the plant: truth + measurements")
    p.add_argument("scenario", help="scenario YAML file, or the name of a shipped scenario")
    p.add_argument("-o", "--output", required=True, help="CSV (or .npz) to write")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from firmware_sim.scenario import load_scenario  # the plant: never on the daemon's path
    from firmware_sim.simulate import run as simulate_run
    from tireobs_can.offline.columns import write_columns

    sc = load_scenario(args.scenario)
    cols = simulate_run(sc)
    write_columns(args.output, cols)
    print(f"{sc.name}: {len(cols['t'])} samples ({sc.duration:g} s) -> {args.output}")
    return 0
