"""``tireobs-can busload``: the worst-case bus load of the DBC's cyclic messages; with
``--vehicle``, the load the estimates add to that car's bus at the profile's cycles."""

from __future__ import annotations

import argparse

from tireobs_can.cli.common import parse_periods
from tireobs_can.config import load_profile
from tireobs_can.protocol.busload import bus_load_table
from tireobs_can.protocol.network import load_database
from tireobs_can.protocol.profile import ESTIMATES


def add_subparser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("busload", help="worst-case bus load of the DBC's cyclic messages")
    p.add_argument("--dbc", help="DBC (default: the shipped one)")
    p.add_argument("--period", action="append", default=[], metavar="NAME=MS",
                   help="cycle time override for one message (repeatable)")
    p.add_argument("--vehicle", help="a vehicle profile: the estimates it sends on its bus")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    periods = {k: s * 1e3 for k, s in parse_periods(args.period).items()}
    db = load_database(args.dbc)
    if args.vehicle:
        profile = load_profile(args.vehicle)
        periods = {**{n: s * 1e3 for n, s in profile.estimate_cycles}, **periods}
        print(f"the estimates on {profile.name}'s bus (the daemon computes at 1 kHz):")
        print(bus_load_table(db, periods, only=ESTIMATES))
        return 0
    print(bus_load_table(db, periods))
    return 0
