"""Real-time requests of the daemon: SCHED_FIFO and locked memory, each granted or not (the log
says which; a refusal is never an error, the loop runs either way)."""

from __future__ import annotations

import ctypes
import ctypes.util
import os


def request_realtime(priority: int, lock_memory: bool) -> str:
    """Ask for SCHED_FIFO and locked memory; returns what was granted, for the log."""
    granted = []
    if priority > 0 and hasattr(os, "sched_setscheduler"):
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            granted.append(f"SCHED_FIFO priority {priority}")
        except OSError as err:
            granted.append(f"normal scheduling (SCHED_FIFO {priority} refused: {err.strerror})")
    else:
        granted.append("normal scheduling (real-time not requested)")
    if lock_memory:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or None, use_errno=True)
        if libc.mlockall(3) == 0:  # MCL_CURRENT | MCL_FUTURE
            granted.append("memory locked")
        else:
            granted.append(f"memory not locked ({os.strerror(ctypes.get_errno())})")
    return ", ".join(granted)
