"""The machine's own floor: what it is, a Python loop with no work, and cyclictest (C)."""

from __future__ import annotations

import contextlib
import os
import platform
import shutil
import subprocess
import threading
import time
from pathlib import Path
from typing import Any

from tireobs_can.core import kernel
from tireobs_can.runtime.timing import Histogram, Pacer
from tireobs_can.tools.bench.measure import PERCENTILES, figures, rt_context, thread_cpu


def machine() -> dict[str, Any]:
    cpu = "unknown"
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    return {"cpu": cpu, "cores": os.cpu_count(), "kernel": platform.release(),
            "python": platform.python_version(), "compiled_kernel": kernel.available(),
            "date": time.strftime("%Y-%m-%d %H:%M")}


def bare_loop(realtime: bool, duration: float) -> dict[str, Any]:
    """The floor of any Python loop here: the same Pacer with no work at all."""
    out: dict[str, Any] = {}

    def target() -> None:
        tid = threading.get_native_id()
        with rt_context(realtime) as granted:
            pacer = Pacer(1e-3)
            cpu0, t0 = thread_cpu(tid), time.monotonic()
            while time.monotonic() - t0 < duration:
                pacer.wait()
            wall = time.monotonic() - t0
            out.update(figures(pacer.lateness, Histogram(), pacer.ticks, wall,
                                thread_cpu(tid) - cpu0, 1e-3, pacer.missed))
        out["realtime"] = granted
    th = threading.Thread(target=target, name="bare-loop")
    th.start()
    th.join()
    return out


def cyclictest(realtime: bool, duration: float) -> dict[str, Any] | None:
    """The kernel's own timer wake-up latency at 1 kHz (rt-tests' cyclictest, C), if installed:
    what no program on this machine can beat."""
    exe = shutil.which("cyclictest")
    if exe is None:
        return None
    loops = int(duration * 1000)
    cmd = [exe, "-q", "-m", "-i", "1000", "-l", str(loops), "-h", "10000"] + (
        ["-p", "50"] if realtime else [])
    try:
        text = subprocess.run(cmd, capture_output=True, text=True, timeout=duration + 30).stdout
    except (OSError, subprocess.SubprocessError):
        return None
    hist = Histogram(bin_width=1e-6, span=0.01)
    worst = 0.0
    for line in text.splitlines():
        parts = line.split()
        if line.startswith("# Max Latencies"):
            worst = float(parts[-1]) * 1e-6
        elif len(parts) == 2 and parts[0].isdigit():
            for _ in range(int(parts[1])):
                hist.add(int(parts[0]) * 1e-6)
    if not hist.count:
        return None
    late = int(sum(hist.bins[1000:]))  # woke a whole period late or later
    return {**hist.figures_us("jitter_", "_us", PERCENTILES), "jitter_max_us": worst * 1e6,
            "miss_pct": 100.0 * late / hist.count, "ticks": hist.count}
