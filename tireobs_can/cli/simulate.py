"""``tireobs-can simulate``: a scenario through the plant emulator, truth and measurements."""

from __future__ import annotations

import argparse

from tireobs_can.errors import UsageError


def add_subparser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("simulate", help="run a scenario through the plant: truth + measurements")
    p.add_argument("scenario", nargs="?",
                   help="scenario YAML file, or the name of a shipped scenario (--list)")
    p.add_argument("--scenario", dest="scenario_opt", metavar="SCENARIO",
                   help="the same, as demo and tireobs-plant take it")
    p.add_argument("-o", "--output", help="CSV (or .npz) to write")
    p.add_argument("--list", action="store_true", help="list the shipped scenarios and exit")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from firmware_sim.scenario import load_scenario, shipped_scenarios  # never the daemon's
    from firmware_sim.simulate import run as simulate_run
    from tireobs_can.offline.columns import write_columns

    if args.list:
        for path in shipped_scenarios():
            sc = load_scenario(path)
            print(f"{sc.name:20s} {sc.duration:5g} s  {' '.join(sc.description.split())}")
        return 0
    if args.scenario and args.scenario_opt and args.scenario != args.scenario_opt:
        raise UsageError(f"two scenarios: {args.scenario} and --scenario {args.scenario_opt}")
    name = args.scenario or args.scenario_opt
    if not name or not args.output:
        raise UsageError("simulate needs a scenario and -o OUTPUT (tireobs-can simulate --list "
                         "shows the shipped scenarios)")
    sc = load_scenario(name)
    cols = simulate_run(sc)
    write_columns(args.output, cols)
    print(f"{sc.name}: {len(cols['t'])} samples ({sc.duration:g} s) -> {args.output}")
    return 0
