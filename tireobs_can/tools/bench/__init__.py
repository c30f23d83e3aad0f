"""``tireobs-can bench``: the 1 kHz path and the replay, each against the naive path, same run.

Every figure is measured twice on the same machine in the same run: the project's path and the
naive one (Python float observers, cantools ``decode_message``/``encode_message`` with its E2E
helper, a python-can ``Notifier`` feeding a ``time.sleep``-paced loop), so the ratio holds on a
noisy machine even where the absolute figure does not. The live loops are fed by the plant
emulator over one of three links: two processes joined by AF_UNIX sockets (the deployment's
shape where the kernel has no CAN), two threads on python-can's in-process virtual bus, or a
real SocketCAN channel (``--interface socketcan --channel vcan0``) with the plant as a
``tireobs-plant`` process. Bare-loop and cyclictest runs give the machine's own floor.

    tireobs-can bench [--duration 60] [--replay-hours 1] [--json perf.json]
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

from tireobs_can.protocol.network import Network
from tireobs_can.tools.bench.baseline import bare_loop, cyclictest, machine
from tireobs_can.tools.bench.live import LIVE_RUNS, live_run
from tireobs_can.tools.bench.micro import codec_costs, observer_steps, tick_costs
from tireobs_can.tools.bench.replay import replay_figures

__all__ = ["C_TICK_TARGETS", "TARGETS", "codec_costs", "live_run", "run_all", "table"]

TARGETS = {"step_us": 20.0, "cpu_pct": 25.0, "jitter_p99_us": 200.0, "miss_pct": 0.1,
           "latency_p99_us": 1000.0, "replay_wheel_steps_s": 1e6}
# the C tick's (daemon/_tick.c), and its misses against cyclictest's in the same run
C_TICK_TARGETS = {"cpu_pct": 5.0, "jitter_p99_us": 100.0, "miss_pct": 0.1,
                  "latency_p99_us": 300.0, "miss_vs_cyclictest": 1.5}


def run_all(duration: float = 60.0, replay_hours: float = 1.0, repeat: int = 5,
            transports: tuple[str, ...] = ("processes", "in-process"), channel: str = "vcan0",
            echo: Callable[[str], None] = print) -> dict[str, Any]:
    res: dict[str, Any] = {"machine": machine(), "targets": TARGETS}
    echo(f"machine: {_figures(res['machine'])}")
    res["observer_step_us"] = observer_steps(repeat)
    echo(f"observer step (us): {_figures(res['observer_step_us'])}")
    res["codec_us"] = codec_costs(Network(), repeat)
    echo(f"codec (us): {_figures(res['codec_us'])}")
    res["tick_us"] = tick_costs(Network(), repeat)
    echo(f"tick (us): {_figures(res['tick_us'])}")
    res["baseline"] = {}
    if transports:
        for rt in (True, False):
            sched = "SCHED_FIFO" if rt else "normal scheduling"
            echo(f"baselines, {sched}: {duration:g} s each ...")
            res["baseline"][f"bare Python loop, {sched}"] = bare_loop(rt, duration)
            echo(f"  bare Python loop: {_figures(res['baseline'][f'bare Python loop, {sched}'])}")
            cyc = cyclictest(rt, duration)
            if cyc is not None:
                res["baseline"][f"cyclictest (C), {sched}"] = cyc
                echo(f"  cyclictest (C): {_figures(cyc)}")
    res["live"] = {}
    for transport in transports:
        for kind, rt in LIVE_RUNS[transport]:
            key = f"{kind}, {transport}, {'SCHED_FIFO' if rt else 'normal scheduling'}"
            echo(f"live run {key}: {duration:g} s ...")
            res["live"][key] = live_run(kind, rt, duration, transport, channel)
            echo(f"  {_figures(res['live'][key])}")
    with tempfile.TemporaryDirectory() as tmp:
        echo(f"replay of {replay_hours:g} h at 1 kHz ...")
        res["replay_wheel_steps_s"] = replay_figures(replay_hours, Path(tmp))
    return res


def _figures(values: dict[str, Any]) -> str:
    """``name value, ...`` for a progress line (numbers to 3 significant digits)."""
    return ", ".join(f"{k} {v:.3g}" if isinstance(v, float) else f"{k} {v}"
                     for k, v in values.items())


def table(res: dict[str, Any]) -> str:
    """The figures as a Markdown table: project, naive, ratio, target."""
    rows = ["| figure | project | naive | ratio | target |", "|---|---|---|---|---|"]
    step = res["observer_step_us"]
    naive_step = step["python float reference"]
    for name, us in step.items():
        rows.append(f"| 4-wheel observer step, {name} (us) | {us:.1f} | {naive_step:.1f} | "
                    f"{naive_step / us:.1f}x | <= {TARGETS['step_us']:g} |")
    c = res["codec_us"]
    for what in ("decode", "encode"):
        ours = next(v for k, v in c.items() if k.startswith(f"project {what}"))
        naive = next(v for k, v in c.items() if k.startswith(f"naive {what}"))
        bare = c[f"cantools {what}_message"]
        rows.append(f"| {what} one frame, with E2E (us) | {ours:.1f} | {naive:.1f} | "
                    f"{naive / ours:.1f}x | (cantools alone, no E2E: {bare:.1f}) |")
    ticks = res.get("tick_us", {})
    for name, us in ticks.items():
        base = ticks.get("python float reference", us)
        rows.append(f"| tick without I/O, {name} (us) | {us:.1f} | {base:.1f} | "
                    f"{base / us:.1f}x | |")
    live = res.get("live", {})
    for key, r in live.items():
        transport = key.split(", ")[1]
        naive_live = next((v for k, v in live.items()
                           if k.startswith(f"naive, {transport},")), None)
        if naive_live is None or r is naive_live:
            continue
        for fig, label, target in (
                ("cpu_pct", "CPU at 1 kHz (% of a core)", "cpu_pct"),
                ("jitter_p99_us", "tick lateness p99 (us)", "jitter_p99_us"),
                ("miss_pct", "deadline misses (%)", "miss_pct"),
                ("latency_p99_us", "input-to-estimate latency p99 (us)", "latency_p99_us")):
            ours, naive = r[fig], naive_live[fig]
            ratio = f"{naive / ours:.1f}x" if ours > 0 else "-"
            goal = f"<= {(C_TICK_TARGETS if 'C tick' in key else TARGETS)[target]:g}"
            if fig == "miss_pct" and "C tick" in key:
                cyc = res.get("baseline", {}).get(f"cyclictest (C), {key.split(', ')[-1]}")
                if cyc is not None:  # (no more than 1.5 times the kernel's own in this run)
                    goal += (f" and <= {C_TICK_TARGETS['miss_vs_cyclictest']:g} x "
                             f"cyclictest's {cyc['miss_pct']:.2f}")
            rows.append(f"| {label}, {key} | {ours:.2f} | {naive:.2f} | {ratio} | {goal} |")
        rows.append(f"| latency p50 / p99.9 / max (us), {key} | {r['latency_p50_us']:.0f} / "
                    f"{r['latency_p999_us']:.0f} / {r['latency_max_us']:.0f} | "
                    f"{naive_live['latency_p50_us']:.0f} / {naive_live['latency_p999_us']:.0f} "
                    f"/ {naive_live['latency_max_us']:.0f} | | |")
    for key, r in res.get("baseline", {}).items():
        rows.append(f"| baseline {key}: lateness p50 / p99 / p99.9 / max (us), misses (%) | "
                    f"{r['jitter_p50_us']:.0f} / {r['jitter_p99_us']:.0f} / "
                    f"{r['jitter_p999_us']:.0f} / {r['jitter_max_us']:.0f}, "
                    f"{r['miss_pct']:.2f} | | | |")
    rp = res["replay_wheel_steps_s"]
    base = rp["python loop (columns in memory)"]
    for name, rate in rp.items():
        if name in ("rows", "wheel_steps"):
            continue
        rows.append(f"| replay {name} (wheel-steps/s) | {rate:,.0f} | {base:,.0f} | "
                    f"{rate / base:.1f}x | >= {TARGETS['replay_wheel_steps_s']:,.0f} |")
    return "\n".join(rows)
