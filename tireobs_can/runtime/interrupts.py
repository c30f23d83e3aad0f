"""SIGINT and SIGTERM as a clean stop of a command, with sections that must not be cut (adapter).

A command's handler raises KeyboardInterrupt where the signal lands, except inside
:func:`deferred`: there the signal is noted and raised when the section ends (a Dask cluster
half started or half closed leaves worker processes that print tracebacks on their own).
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from typing import Any

_depth = 0  # sections open
_pending = False  # a signal came inside one


def interrupt(signum: int, frame: Any) -> None:
    """The signal handler: KeyboardInterrupt now, or at the end of a deferred section."""
    global _pending
    if _depth:
        _pending = True
        return
    raise KeyboardInterrupt


@contextlib.contextmanager
def deferred() -> Iterator[None]:
    """A section an interrupt does not cut: it is raised once the section is done."""
    global _depth, _pending
    _depth += 1
    try:
        yield
    finally:
        _depth -= 1
        if not _depth and _pending:
            _pending = False
            raise KeyboardInterrupt
