"""``tireobs-can bench``: the 1 kHz path and the replay, each against the naive path."""

from __future__ import annotations

import argparse
import json

from tireobs_can.cli.common import positive


def add_subparser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="measure the 1 kHz path and the replay against the "
                       "naive path (table and JSON)")
    p.add_argument("--duration", type=positive, default=60.0, metavar="S",
                   help="seconds of each live run (default 60)")
    p.add_argument("--replay-hours", type=positive, default=1.0, metavar="H",
                   help="hours of driving in the replayed run (default 1)")
    p.add_argument("--repeat", type=int, default=5, metavar="N",
                   help="runs per micro-benchmark, their median reported (default 5)")
    p.add_argument("--interface", choices=("virtual", "socketcan"), default="virtual",
                   help="live runs on socketcan (--channel) instead of the stand-ins: plant and "
                   "estimator as two processes linked by AF_UNIX sockets, and as two threads "
                   "on the in-process virtual bus")
    p.add_argument("--channel", default="vcan0",
                   help="SocketCAN channel of the live runs (default vcan0)")
    p.add_argument("--no-live", action="store_true", help="skip the live runs")
    p.add_argument("--json", help="write every figure to this file")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from tireobs_can.errors import writing
    from tireobs_can.tools.bench import run_all, table  # the plant too: not the daemon's path

    transports = () if args.no_live else (
        ("socketcan",) if args.interface == "socketcan" else ("processes", "in-process"))
    res = run_all(args.duration, args.replay_hours, args.repeat, transports, args.channel,
                  echo=lambda line: print(line, flush=True))
    print()
    print(table(res))
    if args.json:
        with writing(args.json):
            Path(args.json).write_text(json.dumps(res, indent=1))
        print(f"figures -> {args.json}")
    return 0
