"""What both command lines share: bus arguments, cycle-time overrides, the main wrapper that turns
the error tree into exit codes (logging is configured here only, when a command runs)."""

from __future__ import annotations

import argparse
import logging
import math
import signal
import sys
import threading
from collections.abc import Sequence
from typing import Any

from tireobs_can.errors import (
    EXIT_INPUT,
    EXIT_INTERNAL,
    EXIT_INTERRUPTED,
    EXIT_USAGE,
    ConfigError,
    InterruptError,
    TireobsError,
)
from tireobs_can.runtime.interrupts import interrupt


def add_bus_arguments(parser: argparse.ArgumentParser, *, channel_help: str,
                      default_interface: str | None = "socketcan") -> None:
    """``--interface``, ``--channel`` and ``--dbc``, alike in every program on a bus."""
    group = parser.add_argument_group("CAN bus")
    group.add_argument("--interface", default=default_interface,
                       help="python-can interface" + (f" (default {default_interface})"
                                                      if default_interface else
                                                      " (default from the config: socketcan)"))
    group.add_argument("--channel", help=channel_help)
    group.add_argument("--dbc", help="DBC overriding the shipped one")


def positive(text: str) -> float:
    """An argparse type: a finite number above 0 (a duration, a period, a timeout)."""
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not 0.0 < x < math.inf:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a number above 0")
    return x


def add_common_arguments(parser: argparse.ArgumentParser, prog: str) -> None:
    """``--version`` and ``--debug`` on a program; ``--debug`` again on each subcommand, where
    a user puts it after an error's hint (SUPPRESS: the program's own is not overwritten)."""
    from tireobs_can import __version__
    from tireobs_can.core.estimator import observer_description

    parser.add_argument("--version", action="version",
                        version=f"{prog} {__version__}; {observer_description()}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks and debug logs")


def add_debug(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                        help="show tracebacks and debug logs")


def parse_periods(items: Sequence[str], input_period_ms: float | None = None
                  ) -> dict[str, float]:
    """Cycle time overrides in s from ``NAME=MS`` options; ``input_period_ms`` sets both inputs
    of the 1 kHz path (WheelSpeeds, BrakePressures)."""
    out: dict[str, float] = {}
    if input_period_ms:
        out.update(WheelSpeeds=input_period_ms / 1e3, BrakePressures=input_period_ms / 1e3)
    for item in items:
        name, _, ms = item.partition("=")
        try:
            out[name] = float(ms) / 1e3
        except ValueError:
            raise ConfigError(f"--period {item!r}: expected NAME=MS") from None
    return out


def run_main(prog: str, parser: argparse.ArgumentParser, argv: Sequence[str] | None) -> int:
    """Parse, configure logging, run ``args.func``; every error is one line on stderr and its
    exit code (2 usage, 3 bad input or config, 4 internal, 5 bus); ``--debug`` shows tracebacks."""
    try:
        args = parser.parse_args(argv)
    except SystemExit as done:  # --help (0) or a bad command line (2, argparse's own line)
        return done.code if isinstance(done.code, int) else EXIT_USAGE
    debug = getattr(args, "debug", False)
    logging.basicConfig(level=logging.DEBUG if debug else logging.INFO,
                        format="%(levelname)s %(name)s: %(message)s")
    handlers = _interrupt_on_signals()
    try:
        return int(args.func(args))
    except KeyboardInterrupt:  # Ctrl-C or SIGTERM: one line, the shell's code
        print(f"{prog}: interrupted: nothing left under a final name that is not complete",
              file=sys.stderr)
        return EXIT_INTERRUPTED
    except InterruptError as err:
        print(f"{prog}: interrupted: {err}", file=sys.stderr)
        return err.exit_code
    except BrokenPipeError:  # the reader went away (| head): not an error of ours
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except TireobsError as err:
        if debug:
            raise
        print(f"{prog}: error: {err}", file=sys.stderr)
        return err.exit_code
    except ImportError as err:  # an optional extra that is not installed
        if debug:
            raise
        from tireobs_can.offline.formats import install_hint

        print(f"{prog}: error: {err.name or err} is not installed ({install_hint(err.name or '')})",
              file=sys.stderr)
        return EXIT_INPUT
    except Exception as err:  # a bug: one line unless --debug
        if debug:
            raise
        print(f"{prog}: internal error: {type(err).__name__}: {err} (rerun with --debug)",
              file=sys.stderr)
        return EXIT_INTERNAL
    finally:
        for sig, handler in handlers.items():
            signal.signal(sig, handler)


def _interrupt_on_signals() -> dict[int, Any]:
    """SIGINT and SIGTERM stop a command as Ctrl-C does (the daemon and the plant set their
    own, which stop their loops), with the Dask cluster's farewells silenced first; the
    handlers before, to put back. None outside the main thread."""
    if threading.current_thread() is not threading.main_thread():
        return {}

    def stop(signum: int, frame: Any) -> None:
        for name in ("distributed", "tornado", "asyncio"):  # "still alive ... killing" etc.
            logging.getLogger(name).setLevel(logging.CRITICAL)
        interrupt(signum, frame)  # now, or where a section that must not be cut ends

    return {sig: signal.signal(sig, stop) for sig in (signal.SIGINT, signal.SIGTERM)}
