"""The errors this package raises on purpose: one tree, each class with its exit code.

    TireobsError                  4  (only its subclasses are raised)
    +-- UsageError                2  a command line that cannot be acted on
    +-- ConfigError               3  a configuration (YAML file or Python value) that cannot be used
    +-- InputDataError            3  input data that cannot be used
    |   +-- ColumnsError          3    a CSV or .npz column file, or columns handed in
    |   +-- LogError              3    a bus log
    |   +-- ScenarioError         3    a plant scenario
    |   +-- OutputError           3    an output path that cannot be written
    +-- DbcError                  3  a DBC that cannot carry the network
    +-- FrameError                3  a frame that fails a check; ``reason`` is a :class:`Reject`
    +-- BusError                  5  the CAN bus cannot be opened, or stayed unusable
    +-- InterruptError          130  SIGINT or SIGTERM: what was done, what a re-run finishes

Every message names what is at fault (key, file and line, message, channel) in one line; the
command lines print it and exit with ``exit_code``. Foreign errors are chained (``from err``).
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from enum import IntEnum
from pathlib import Path

EXIT_OK, EXIT_USAGE, EXIT_INPUT, EXIT_INTERNAL, EXIT_BUS = 0, 2, 3, 4, 5
EXIT_INTERRUPTED = 130  # as a shell reports a command stopped by SIGINT


class TireobsError(Exception):
    """Base of every error of this package."""

    exit_code = EXIT_INTERNAL


class UsageError(TireobsError):
    exit_code = EXIT_USAGE


class ConfigError(TireobsError, ValueError):
    """A configuration that cannot be used; the message names the key."""

    exit_code = EXIT_INPUT


class InputDataError(TireobsError, ValueError):
    """Input data that cannot be used; the message says where."""

    exit_code = EXIT_INPUT


class ColumnsError(InputDataError):
    """A column file (CSV, .npz) or a set of columns that does not describe a usable run."""


class LogError(InputDataError):
    """A bus log that cannot be read, or holds no usable frame."""


class ScenarioError(InputDataError):
    """A plant scenario that cannot be used; the message names the offending key."""


class OutputError(InputDataError):
    """An output path that cannot be written."""


class DbcError(TireobsError, ValueError):
    """A DBC that cannot carry this network (unreadable, or a message or signal missing)."""

    exit_code = EXIT_INPUT


class Reject(IntEnum):
    """Why an input frame was not used (the EstimatorDiag pages carry one count each)."""

    CRC = 0
    COUNTER = 1  # repeated or out-of-sequence alive counter
    LENGTH = 2
    RANGE = 3  # a signal outside its DBC range
    OTHER = 4  # unknown ID, remote, error or CAN FD frame


class FrameError(TireobsError, ValueError):
    """A frame that fails a check; nothing of it may be used."""

    exit_code = EXIT_INPUT

    def __init__(self, reason: Reject, detail: str) -> None:
        super().__init__(f"{reason.name.lower()}: {detail}")
        self.reason = reason


class BusError(TireobsError, RuntimeError):
    """The CAN interface cannot be opened (missing channel, no permission, no driver)."""

    exit_code = EXIT_BUS


class InterruptError(TireobsError):
    """Stopped by SIGINT or SIGTERM; the message says what was done and kept."""

    exit_code = EXIT_INTERRUPTED


@contextlib.contextmanager
def writing(path: str | Path) -> Iterator[None]:
    """Turn a failure to write ``path`` into an :class:`OutputError` that names it."""
    try:
        yield
    except OSError as err:
        raise OutputError(f"{path}: cannot write ({err.strerror or err})") from err
