"""``tireobs-can busload``: the worst-case bus load of the DBC's cyclic messages."""

from __future__ import annotations

import argparse

from tireobs_can.cli.common import parse_periods
from tireobs_can.protocol.busload import bus_load_table
from tireobs_can.protocol.network import load_database


def add_subparser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("busload", help="worst-case bus load of the DBC's cyclic messages")
    p.add_argument("--dbc", help="DBC (default: the shipped one)")
    p.add_argument("--period", action="append", default=[], metavar="NAME=MS",
                   help="cycle time override for one message (repeatable)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    periods = parse_periods(args.period)
    print(bus_load_table(load_database(args.dbc), {k: s * 1e3 for k, s in periods.items()}))
    return 0
