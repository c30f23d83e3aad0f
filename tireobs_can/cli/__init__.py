"""``tireobs-can``: the estimator's command line, one module per subcommand (adapter).

Exit codes: 0 success, 2 bad command line, 3 bad configuration, scenario, DBC, input file or
output path, 4 unexpected internal error (``--debug`` shows the traceback), 5 the CAN bus cannot
be opened. The subcommands that need the plant emulator (simulate, demo, bench) import it when
they run, so ``tireobs-can run`` never loads it.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from tireobs_can.cli import bench, busload, calibrate, demo, replay, run, simulate, vehicles
from tireobs_can.cli.common import add_common_arguments, add_debug, run_main

SUBCOMMANDS = (simulate, bench, replay, demo, run, busload, vehicles, calibrate)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="tireobs-can", description="Tire force and vehicle speed from wheel speeds and "
        "torques (sliding-mode observer): the CAN daemon, replay of recordings, demo, bench.")
    add_common_arguments(ap, "tireobs-can")
    sub = ap.add_subparsers(dest="command", required=True)
    for module in SUBCOMMANDS:
        module.add_subparser(sub)
    for parser in sub.choices.values():  # --debug after the subcommand too
        add_debug(parser)
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    return run_main("tireobs-can", build_parser(), argv)


if __name__ == "__main__":
    sys.exit(main())
