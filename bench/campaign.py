"""Fleet replay figures: file to file per format, a one-hour log's peak memory, and a campaign of
20 logs on one and on two Dask workers.

    PYTHONPATH=. python3 bench/campaign.py [--minutes 10] [--logs 20] [--log-minutes 2]
                                           [--repeat 3] [--hour]

File to file is :func:`replay_stream` as ``tireobs-can replay`` runs it (read, check, estimate,
write), median of ``--repeat`` runs, in wheel-steps per second. ``--hour`` replays a one-hour
four-wheel log (candump and CSV) in a fresh process each and prints its peak RSS. The campaign
runs on a LocalCluster started beforehand (its start is not in the figure), the same code path
as ``--scheduler``.
"""

from __future__ import annotations

import argparse
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from tireobs_can.offline.campaign import output_paths
from tireobs_can.offline.candump import write_input_log
from tireobs_can.offline.columns import write_columns
from tireobs_can.offline.fleet import run_campaign
from tireobs_can.offline.replay import ReplayOptions, replay_stream
from tireobs_can.offline.writers import write_estimates
from tireobs_can.tools.bench.replay import _long_run


def tiled_log(short: Path, path: Path, seconds: float) -> None:
    """A long candump log: a short one's lines again and again, times moved on."""
    lines = short.read_bytes().splitlines()
    stamps = np.array([float(x[1:x.index(b")")]) for x in lines])
    rest = [x[x.index(b")"):] for x in lines]
    lap = stamps[-1] - stamps[0] + 0.001
    with open(path, "wb") as fh:
        k = 0
        while k * lap < seconds:
            t = stamps + k * lap
            fh.write(b"\n".join(b"(%.6f" % s + r for s, r in zip(t.tolist(), rest)) + b"\n")
            k += 1


def file_to_file(src: Path, dst: Path, repeat: int) -> tuple[float, int]:
    times, steps = [], 0
    for _ in range(repeat):
        t0 = time.perf_counter()
        rep = replay_stream(src, dst, ReplayOptions())
        times.append(time.perf_counter() - t0)
        steps = rep.samples * rep.wheels
    return steps / statistics.median(times), steps


def peak_rss(src: Path, dst: Path) -> float:
    """MiB of the replay's peak resident memory, in a fresh process (VmHWM: getrusage's
    maxrss would carry this process's own peak across the fork)."""
    code = ("import sys; from tireobs_can.offline.replay import ReplayOptions, "
            "replay_stream; replay_stream(sys.argv[1], sys.argv[2], ReplayOptions()); "
            "print([x for x in open('/proc/self/status') if x.startswith('VmHWM')][0])")
    out = subprocess.run([sys.executable, "-c", code, str(src), str(dst)], check=True,
                         capture_output=True, text=True).stdout
    return int(out.split()[-2]) / 1024


def campaign(logs: list[Path], outdir: Path, workers: int, repeat: int) -> float:
    from distributed import LocalCluster

    outdir.mkdir()
    outs = output_paths(logs, outdir, "parquet")
    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                      dashboard_address=None, scheduler_kwargs={"dashboard": False}) as cluster:
        times = []
        for _ in range(repeat):
            t0 = time.perf_counter()
            rows = run_campaign(logs, outs, ReplayOptions(force=True),
                                scheduler=cluster.scheduler_address)
            times.append(time.perf_counter() - t0)
            assert all(r["status"] == "ok" for r in rows), rows
    return sum(r["samples"] * 4 for r in rows) / statistics.median(times)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--minutes", type=float, default=10.0, help="file-to-file run length")
    ap.add_argument("--logs", type=int, default=20)
    ap.add_argument("--log-minutes", type=float, default=2.0)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--hour", action="store_true", help="peak RSS of one-hour logs")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp_dir:
        tmp = Path(tmp_dir)
        cols = _long_run(args.minutes * 60)
        print(f"file to file, {args.minutes:g} min at 1 kHz, four wheels "
              f"(median of {args.repeat}):")
        write_columns(tmp / "run.csv", cols)
        write_estimates(tmp / "run.parquet", cols)
        short = tmp / "lap.log"
        write_input_log(short, {k: v[:60_000] for k, v in cols.items()})
        tiled_log(short, tmp / "run.log", args.minutes * 60)
        for src, dst in (("run.csv", "est.csv"), ("run.parquet", "est.parquet"),
                         ("run.log", "est.parquet"), ("run.log", "est.csv")):
            rate, steps = file_to_file(tmp / src, tmp / dst, args.repeat)
            print(f"  {src:12s} -> {dst:12s} {rate / 1e6:6.2f} M wheel-steps/s "
                  f"({steps / 1e6:.1f} M wheel-steps)")
        if args.hour:
            hour = _long_run(3600)
            write_columns(tmp / "hour.csv", hour)
            tiled_log(short, tmp / "hour.log", 3600)
            for src in ("hour.log", "hour.csv"):
                size = (tmp / src).stat().st_size / 2**20
                print(f"  one hour, {src} ({size:.0f} MiB) -> Parquet: peak RSS "
                      f"{peak_rss(tmp / src, tmp / 'hour.est.parquet'):.0f} MiB")
        logs = []
        lap = _long_run(args.log_minutes * 60)
        for k in range(args.logs):
            logs.append(tmp / f"log{k:02d}.csv")
            write_columns(logs[-1], lap)
        rates = {w: campaign(logs, tmp / f"out{w}", w, args.repeat) for w in (1, 2)}
        print(f"campaign of {args.logs} CSV logs of {args.log_minutes:g} min, Parquet out "
              f"(median of {args.repeat}, cluster start excluded):")
        for w, rate in rates.items():
            print(f"  {w} worker{'s' if w > 1 else ' '}: {rate / 1e6:6.2f} M wheel-steps/s")
        print(f"  scaling, 2 workers against 1: {rates[2] / rates[1]:.2f}x")
        print(f"(this process's peak RSS: "
              f"{resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MiB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
