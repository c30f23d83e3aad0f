"""``tireobs-can replay``: the estimator over a recorded CSV, column file or bus log."""

from __future__ import annotations

import argparse
import contextlib
import sys
import threading
import time
from pathlib import Path

import numpy as np

from tireobs_can.errors import EXIT_INPUT, InterruptError, UsageError, writing
from tireobs_can.offline.calibration import online_line
from tireobs_can.offline.campaign import (
    discover,
    format_table,
    merge_previous,
    output_paths,
    replay_log,
    up_to_date,
    write_summary,
)
from tireobs_can.offline.columns import read_columns
from tireobs_can.offline.formats import need
from tireobs_can.offline.replay import Replayed, ReplayOptions, replay_stream
from tireobs_can.offline.writers import ESTIMATE_SUFFIXES
from tireobs_can.protocol.inputs import format_rejections


def add_subparser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("replay", help="run the estimator over recorded runs: one file, or a "
                       "campaign of many on Dask")
    p.add_argument("inputs", nargs="+", metavar="PATH",
                   help="CSV, .npz or Parquet columns (t, omega[_w], torque[_w] or "
                   "brake_pressure[_w]), or bus logs: candump -L .log, .asc, .blf, .mf4 (any "
                   "python-can format); several files, directories or globs make a campaign")
    p.add_argument("-o", "--output", required=True, metavar="FILE|OUTDIR",
                   help="one input: the estimates' file (.parquet, .csv, .npz, .mf4); a "
                   "campaign: the directory of one estimate file a log and the summary")
    p.add_argument("--config", help="YAML overriding observer parameters")
    p.add_argument("--fixed", action="store_true",
                   help="the compiled kernel or an error (no slow fallback)")
    p.add_argument("--dbc", help="DBC to decode a bus log with (default: the shipped one)")
    p.add_argument("--vehicle", metavar="NAME|FILE",
                   help="a car's logs: the vehicle profile that maps its frames "
                   "(tireobs-can vehicles lists the shipped ones)")
    p.add_argument("--truth", help="plant truth CSV to score a bus log against (t_bus column)")
    p.add_argument("--plot", nargs="?", const="", metavar="PNG",
                   help="figures (needs matplotlib): one input, its estimates against the truth "
                   "(default <output>.png); a campaign, one beside each log's estimates and "
                   "the campaign's overview (default OUTDIR/campaign.png)")
    c = p.add_argument_group("campaign (several inputs, or -o a directory)")
    c.add_argument("--format", choices=[s[1:] for s in ESTIMATE_SUFFIXES], default="parquet",
                   help="the estimate files' format (default parquet)")
    c.add_argument("--workers", type=int, metavar="N",
                   help="worker processes of the local Dask cluster (default: one a core)")
    c.add_argument("--scheduler", metavar="ADDRESS",
                   help="an existing Dask cluster's scheduler (tcp://host:8786) instead")
    c.add_argument("--force", action="store_true",
                   help="redo logs whose outputs are newer than their inputs")
    c.add_argument("--quiet", action="store_true", help="no progress bar: one line a log")
    p.set_defaults(func=run)


def _options(args: argparse.Namespace) -> ReplayOptions:
    return ReplayOptions(config=args.config, fixed=args.fixed, dbc=args.dbc,
                         vehicle=args.vehicle, fmt=args.format, force=args.force)


def _accuracy_line(rep: Replayed) -> str | None:
    a = rep.accuracy
    if not a.scored:  # no truth in the input
        return None
    speed = (f"v RMSE (all samples) {a.v_rmse:.3f} m/s (max {a.v_max:.2f} m/s), "
             f"(VALID samples) {a.v_rmse_valid:.3f} m/s")
    if np.isnan(a.f_rmse):  # no force estimated (a car without torque)
        return f"accuracy after 0.5 s: {speed}; no force estimated"
    return (f"accuracy after 0.5 s: F RMSE (all samples) {a.f_rmse:.1f} N (max "
            f"{a.f_max:.0f} N), (VALID samples) {a.f_rmse_valid:.1f} N; {speed}")


def _campaign_mode(args: argparse.Namespace) -> bool:
    """Several inputs, a directory or a glob, or an output that names a directory (no suffix,
    a trailing /, an existing one); one file into a file otherwise (whose suffix must then be
    an estimate format: ``-o est.txt`` is an error, not a directory)."""
    out = Path(args.output)
    return (len(args.inputs) > 1 or out.is_dir() or not out.suffix
            or args.output.endswith(("/", "\\"))
            or any(Path(p).is_dir() or any(ch in p for ch in "*?[") for p in args.inputs))


def run(args: argparse.Namespace) -> int:
    if args.workers is not None and args.workers < 1:
        raise UsageError(f"--workers {args.workers}: at least 1")
    if args.plot is not None:  # said before the replay, not after it
        need("matplotlib", "--plot")
    if _campaign_mode(args):
        return run_campaign_command(args)
    path = args.inputs[0]
    truth = read_columns(args.truth) if args.truth else None
    bar = LogBar(Path(path).name, quiet=args.quiet)
    t0 = time.perf_counter()
    try:
        rep = replay_stream(path, args.output, _options(args), progress=bar.update, truth=truth,
                            sample=args.plot is not None)
    except KeyboardInterrupt:
        raise InterruptError(f"{args.output} not written (made whole or not at all)") from None
    finally:
        bar.close()
    if rep.frames:
        print(f"{path}: {rep.samples} wheel-speed frames decoded, rejected frames: "
              f"{format_rejections({k.upper(): v for k, v in rep.rejected.items()})}"
              + (f", {rep.other} frames of other IDs ignored" if args.vehicle else ""))
    if rep.shift:
        print(f"{path}: its times are not the truth's bus times; aligned on the first frame")
    print(f"{path}: {rep.samples} rows x {rep.wheels} wheel(s), estimated by the "
          f"{rep.observer or 'estimator'} in {rep.seconds:.2f} s of "
          f"{time.perf_counter() - t0:.2f} s in all (reading, decoding and writing the rest) "
          f"-> {args.output}")
    line = _accuracy_line(rep)
    if line:
        print(line)
    if args.vehicle:
        forces = ("; forces: none (this bus carries no wheel torque)" if not rep.torque else
                  f"; wheel torque known on {100 * rep.torque_known / rep.samples:.1f} %, "
                  "forces VALID on " + ", ".join(
                      f"{100 * n / rep.samples:.1f} %" for n in rep.valid.values()))
        print(f"vehicle speed VALID {100 * rep.v_valid / rep.samples:.1f} % of the wheel-speed "
              "frames" + forces)
    if rep.balance is not None and rep.balance.moving and rep.torque:
        print(rep.balance.line())
        if rep.calibration is not None:
            print(online_line(rep.calibration))
    if args.plot is not None and rep.plot is not None:
        from tireobs_can.offline.plot import plot_run

        figure = args.plot or str(Path(args.output).with_suffix(".png"))
        cols = rep.plot.columns()
        with writing(figure):
            plot_run(cols, cols, figure,
                     title=f"{Path(path).name}, vehicle {args.vehicle or 'tireobs'}")
        print(f"plot -> {figure}")
    if rep.damage:  # the estimates of what was read are out, but the log was not whole
        print(f"tireobs-can: error: {path}: partial: {rep.damage}", file=sys.stderr)
        return EXIT_INPUT
    return 0


def run_campaign_command(args: argparse.Namespace) -> int:
    """Every log to OUTDIR on Dask, the summary printed and written; exit 3 if any failed."""
    from tireobs_can.offline.fleet import run_campaign

    outdir = Path(args.output)
    with writing(outdir):
        outdir.mkdir(parents=True, exist_ok=True)
        probe = outdir / ".tireobs-write-test"
        probe.write_bytes(b"")
        probe.unlink()
    logs = discover(args.inputs)
    outputs = output_paths(logs, outdir, args.format)
    opts = _options(args)
    show = Progress(len(logs), args.quiet, outdir)
    t0 = time.perf_counter()
    try:
        # the logs already up to date are said here, without starting a cluster for them
        fresh = [not opts.force and up_to_date(log, out, opts)
                 for log, out in zip(logs, outputs)]
        done = {k: replay_log(str(logs[k]), str(outputs[k]), opts)
                for k in range(len(logs)) if fresh[k]}
        for row in done.values():
            show.row(row)
        todo = [k for k in range(len(logs)) if not fresh[k]]
        redone = run_campaign([logs[k] for k in todo], [outputs[k] for k in todo], opts,
                              workers=args.workers, scheduler=args.scheduler,
                              on_row=show.row, plot=args.plot is not None) if todo else []
        done.update(zip(todo, redone))
        rows = [done[k] for k in range(len(logs))]
    except KeyboardInterrupt:
        raise InterruptError(f"{show.done} of {len(logs)} logs done and kept; re-run to finish "
                          "(the done ones are skipped)") from None
    finally:
        show.close()
        with contextlib.suppress(OSError):
            (outdir / ".progress").rmdir()  # empty once every worker is done
    rows = merge_previous(rows, outdir)
    summary = write_summary(rows, outdir)
    print(format_table(rows))
    if args.plot is not None:
        from tireobs_can.offline.plot import plot_campaign

        overview = Path(args.plot or outdir / "campaign.png")
        with writing(overview):
            plot_campaign(rows, overview)
        print(f"figures -> {overview} and one beside each log's estimates")
    failed = sum(r["status"] in ("failed", "partial") for r in rows)
    steps = sum(int(r["samples"]) * 4 for r in rows if r["status"] == "ok")
    elapsed = time.perf_counter() - t0
    print(f"{len(rows)} logs: {len(rows) - failed} replayed or up to date, {failed} failed "
          "or partial; "
          f"{steps / 1e6:.2f} M wheel-steps in {elapsed:.1f} s, the cluster's start included; "
          f"summary -> {summary[0]}, {summary[1].name}")
    return EXIT_INPUT if failed else 0


def _bars(quiet: bool) -> bool:
    """Progress bars on a terminal (tqdm), unless --quiet."""
    return not quiet and sys.stderr.isatty()


class LogBar:
    """One replay's bar: the share of its file read, shown once it has run two seconds."""

    def __init__(self, name: str, quiet: bool, position: int = 0, leave: bool = True) -> None:
        self.bar = None
        if _bars(quiet):
            from tqdm import tqdm

            self.bar = tqdm(total=100, desc=name[-32:], position=position, leave=leave,
                            delay=2.0, file=sys.stderr, bar_format=BAR)

    def update(self, share: float) -> None:
        if self.bar is not None:
            self.bar.n = round(100 * share, 1)
            self.bar.refresh()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


BAR = "{desc:32s} {percentage:3.0f}%|{bar}| {elapsed}<{remaining}"


class Progress:
    """A campaign's bars on a terminal: one over its logs and one for each log a worker is
    replaying (the share the worker leaves in OUTDIR/.progress, polled); one line a log
    otherwise (or with --quiet)."""

    def __init__(self, total: int, quiet: bool, outdir: Path) -> None:
        self.bar = None
        self.done = 0  # logs whose row came back
        self.logs: dict[str, LogBar] = {}
        self.marks = outdir / ".progress"
        self.stop = threading.Event()
        self.thread: threading.Thread | None = None
        if _bars(quiet):
            from tqdm import tqdm

            self.bar = tqdm(total=total, unit="log", desc="campaign", delay=2.0,
                            file=sys.stderr, position=0)
            self.thread = threading.Thread(target=self._poll, name="tireobs-progress",
                                           daemon=True)
            self.thread.start()

    def _poll(self) -> None:
        while not self.stop.wait(0.5):
            live = set()
            for mark in sorted(self.marks.glob("*")):
                try:
                    share = float(mark.read_text().split()[0])
                except (OSError, ValueError, IndexError):
                    continue  # written or removed just now
                live.add(mark.name)
                if mark.name not in self.logs:
                    self.logs[mark.name] = LogBar(mark.name.split(".est.")[0], False,
                                                  position=len(self.logs) + 1, leave=False)
                self.logs[mark.name].update(share)
            for name in set(self.logs) - live:
                self.logs.pop(name).close()

    def row(self, row: dict) -> None:
        self.done += 1
        if self.bar is not None:
            self.bar.update(1)
            return
        detail = row["error"] if row["status"] != "ok" else \
            f"{int(row['samples'])} samples in {row['seconds']:.2f} s -> {row['output']}"
        print(f"{row['log']}: {row['status']}: {detail}", file=sys.stderr, flush=True)

    def close(self) -> None:
        self.stop.set()
        if self.thread is not None:
            self.thread.join()
        for bar in self.logs.values():
            bar.close()
        if self.bar is not None:
            self.bar.close()
