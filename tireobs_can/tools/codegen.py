"""Write the files generated from one table: the kernel's C headers from core/abi.py.

    python -m tireobs_can.tools.codegen          # rewrite what is not current
    python -m tireobs_can.tools.codegen --check  # exit 1 when a generated file is not current

CI runs ``--check``; the kernel must be rebuilt (``pip install -e .``) after a rewrite.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path

from tireobs_can.core import abi

PACKAGE = Path(__file__).resolve().parents[1]
GENERATED: dict[str, Callable[[], str]] = {"core/fxp_abi.h": abi.header,
                                           "core/host_abi.h": abi.host_header}


def stale() -> list[str]:
    """The generated files whose text is not what the table gives now."""
    out = []
    for name, make in GENERATED.items():
        path = PACKAGE / name
        if not path.is_file() or path.read_text() != make():
            out.append(name)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tireobs_can.tools.codegen",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="only say whether they are current")
    args = ap.parse_args(argv)
    names = stale()
    if args.check:
        for name in names:
            print(f"tireobs_can/{name} is not current: run python -m tireobs_can.tools.codegen",
                  file=sys.stderr)
        return 1 if names else 0
    for name in names:
        (PACKAGE / name).write_text(GENERATED[name]())
        print(f"wrote tireobs_can/{name}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
