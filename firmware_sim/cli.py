"""``tireobs-plant``: the plant emulator's command line (offline run to CSV for now).

Exit codes: 0 success, 2 bad command line, 3 bad scenario.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from firmware_sim.scenario import ScenarioError, load_scenario, shipped_scenarios
from firmware_sim.simulate import run
from tireobs_can.csvio import write_columns


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="tireobs-plant", description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="paper_braking", help="YAML file or shipped name")
    ap.add_argument("-o", "--output", help="CSV for measurements and truth")
    ap.add_argument("--list", action="store_true", help="list the shipped scenarios")
    args = ap.parse_args(argv)
    if args.list:
        for p in shipped_scenarios():
            print(p.stem)
        return 0
    try:
        sc = load_scenario(args.scenario)
    except ScenarioError as err:
        print(f"tireobs-plant: error: {err}", file=sys.stderr)
        return 3
    cols = run(sc)
    if args.output:
        write_columns(args.output, cols)
    print(f"{sc.name}: {len(cols['t'])} samples, final speed {cols['v_true'][-1]:.2f} m/s"
          + (f" -> {args.output}" if args.output else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
