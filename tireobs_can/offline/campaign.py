"""A validation campaign: many logs replayed, one estimate file and one summary row each.

:func:`replay_log` is the unit of work (plain arguments in, a plain row out, never raises: a log
that fails gets its row with the reason), so that :mod:`~tireobs_can.offline.fleet` can hand it
to Dask workers; :func:`replay_stream`, under it, is the same replay for the one-file command
line.
"""

from __future__ import annotations

import contextlib
import glob
import hashlib
import math
import os
import queue
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

from tireobs_can import __version__
from tireobs_can.config import load_config, load_profile, observer_params
from tireobs_can.core.observer import ObserverParams
from tireobs_can.core.types import Health
from tireobs_can.core.vehicle import WHEELS
from tireobs_can.errors import ColumnsError, Reject, TireobsError, UsageError, writing
from tireobs_can.offline.formats import (
    COLUMN_SUFFIXES,
    ESTIMATE_SUFFIXES,
    EstimateWriter,
    column_chunks,
)
from tireobs_can.offline.logs import log_chunks
from tireobs_can.offline.replay import StreamEstimator
from tireobs_can.offline.scoring import RunningScore
from tireobs_can.protocol.network import Network, load_database
from tireobs_can.protocol.vehicle_network import Binding, bind_profile

LOG_SUFFIXES = (".log", ".asc", ".blf", ".trc", ".mf4", ".db")
INPUT_SUFFIXES = COLUMN_SUFFIXES + LOG_SUFFIXES
SUMMARY_NAME = "campaign"  # OUTDIR/campaign.parquet and campaign.csv


@dataclass(frozen=True)
class ReplayOptions:
    """What every log of a campaign is replayed with (plain values: sent to the workers)."""

    config: str | None = None  # YAML of observer parameters
    fixed: bool = False
    dbc: str | None = None
    vehicle: str | None = None  # a profile name or file: the logs are that car's
    fmt: str = "parquet"  # the estimate files' suffix, without the dot
    force: bool = False  # redo logs whose outputs are newer than their inputs


@dataclass
class Replayed:
    """One log's replay, gathered chunk by chunk: what its summary row and the command line
    report (the estimates themselves went to the output file)."""

    samples: int = 0  # estimate rows: one per wheel-speed sample
    wheels: int = 4
    t_first: float = math.nan
    t_last: float = math.nan
    frames: int = 0  # frames in the log (0 for columns)
    rejected: dict[str, int] = field(default_factory=dict)
    lost: int = 0
    other: int = 0
    torque: bool = True
    seconds: float = 0.0  # the estimation alone
    valid: dict[str, int] = field(default_factory=dict)  # VALID samples by wheel suffix
    v_valid: int = 0  # samples with the fused speed VALID
    shift: float | None = None  # s added to a log's times to meet its truth's (None: no truth)
    damage: str = ""  # a log that ended before its end (truncated): what was read of it
    accuracy: RunningScore = field(default_factory=RunningScore)
    plot: Sampler | None = None  # a thinned copy of the estimates and the truth, for figures


class Sampler:
    """Every ``step``-th row of a run's columns, at most ``cap`` rows (the step doubles as the
    run grows): what a figure of an hour-long run needs, in bounded memory."""

    def __init__(self, cap: int = 100_000) -> None:
        self.cap, self.step, self.seen = cap, 1, 0
        self.parts: list[dict[str, np.ndarray]] = []

    def add(self, cols: dict[str, np.ndarray]) -> None:
        n = len(cols["t"])
        idx = np.arange(self.seen, self.seen + n)
        keep = idx % self.step == 0
        self.parts.append({k: np.asarray(v)[keep] for k, v in cols.items()})
        self.seen += n
        while sum(len(p["t"]) for p in self.parts) > self.cap:
            self.step *= 2
            joined = self.columns()
            start = np.arange(len(joined["t"])) % 2 == 0
            self.parts = [{k: v[start] for k, v in joined.items()}]

    def columns(self) -> dict[str, np.ndarray]:
        keys = self.parts[0] if self.parts else {}
        return {k: np.concatenate([p[k] for p in self.parts]) for k in keys}


@cache
def _setup(opts: ReplayOptions) -> tuple[ObserverParams, float, bool, Binding | None]:
    """Parameters and the car's binding, made once a process (a worker replays many logs)."""
    cfg = load_config(opts.config)
    params, vehicle = cfg.observer, None
    if opts.vehicle:
        profile = load_profile(opts.vehicle)
        params = observer_params(cfg.observer, profile)
        vehicle = bind_profile(profile, params.radius, cfg.brake_gain, opts.dbc)
    return params, cfg.brake_gain, opts.fixed or cfg.fixed_point, vehicle


@cache
def recipe(opts: ReplayOptions) -> str:
    """A digest of everything that makes a log's estimates besides the log: the parameters as
    resolved (config, vehicle profile, fixed point), the DBC's bytes, the format, the package's
    version and the estimator's sources (Python and C). An output made another way is redone."""
    params, brake_gain, fixed, vehicle = _setup(opts)
    h = hashlib.sha256(repr((params, brake_gain, fixed, opts.fmt, __version__,
                             vehicle.profile if vehicle is not None else None)).encode())
    if opts.dbc:
        h.update(Path(opts.dbc).read_bytes())
    core = Path(__file__).parents[1] / "core"
    for src in sorted([*core.glob("*.py"), *core.glob("*.c"), *core.glob("*.h")]):
        h.update(src.read_bytes())
    return h.hexdigest()[:20]


def made_file(out: Path) -> Path:
    """Beside an estimate file: how it was made (the recipe, the log's size and mtime)."""
    return out.with_name(f".{out.name}.made")


def _made(log: Path, opts: ReplayOptions) -> str:
    st = log.stat()
    return f"{recipe(opts)} {st.st_size} {st.st_mtime_ns}\n"


def up_to_date(log: Path, out: Path, opts: ReplayOptions) -> bool:
    """The output exists and was made from this very log the way ``opts`` would make it."""
    try:
        return out.is_file() and made_file(out).read_text() == _made(log, opts)
    except OSError:
        return False


@cache
def _network(dbc: str | None) -> Network:
    """Our network's codecs, made once a process (the DBC is parsed once)."""
    return Network(load_database(dbc))


def _input_chunks(path: Path, opts: ReplayOptions, vehicle: Binding | None
                  ) -> tuple[Iterator[tuple[dict[str, np.ndarray], float]], Any]:
    """The log's input chunks with the share read, and the frame decoder of a bus log."""
    suffix = path.suffix.lower()
    if suffix not in INPUT_SUFFIXES:
        raise UsageError(f"{path}: unknown format {suffix or '(no suffix)'} "
                         f"(one of {', '.join(INPUT_SUFFIXES)})")
    if suffix in LOG_SUFFIXES:
        network = vehicle if vehicle is not None else _network(opts.dbc)
        chunks, decoder = log_chunks(path, network)
        return chunks, decoder
    if vehicle is not None:
        raise UsageError(f"{path}: --vehicle maps a bus log's frames, not columns")
    return column_chunks(path), None


def replay_stream(path: str | Path, out: str | Path, opts: ReplayOptions, *,
                  progress: Callable[[float], None] | None = None,
                  truth: dict[str, np.ndarray] | None = None, sample: bool = False,
                  pipeline: bool = True) -> Replayed:
    """The estimator over one columns file or bus log, a chunk of rows at a time, its
    estimates written to ``out`` (under a temporary name until complete: a log that fails
    leaves no output that looks up to date). ``truth``: the plant's truth of a bus log, on bus
    time (``t_bus``). ``sample``: keep a thinned copy for figures. ``pipeline``: read ahead
    and write behind on threads (a campaign's worker, one core's worth, does not).
    TireobsError if it cannot be used; memory stays bounded by the chunk, whatever the log's
    length."""
    params, brake_gain, fixed, vehicle = _setup(opts)
    path, out = Path(path), Path(out)
    rep = Replayed(torque=vehicle is None or vehicle.has_torque,
                   plot=Sampler() if sample else None)
    chunks, decoder = _input_chunks(path, opts, vehicle)
    stream = StreamEstimator(params, brake_gain, fixed=fixed, torque=rep.torque)
    tmp = out.with_name(f".{out.name}.part{out.suffix}")
    if out.suffix.lower() not in ESTIMATE_SUFFIXES:  # said of the name given, not the temporary
        raise UsageError(f"{out}: unknown output format {out.suffix or '(none)'} "
                         f"(one of {', '.join(ESTIMATE_SUFFIXES)})")
    with writing(out):  # an unwritable place is said now, naming the output
        tmp.touch()
    writer: BackgroundWriter | EstimateWriter = \
        BackgroundWriter(EstimateWriter(tmp)) if pipeline else EstimateWriter(tmp)
    shift: float | None = None
    try:
        for cols, share in prefetch(chunks) if pipeline else chunks:
            t0 = time.perf_counter()
            est = stream.feed(cols)
            rep.seconds += time.perf_counter() - t0
            if "wheel_speed_row" in cols:  # a bus log: one estimate row per wheel-speed frame
                keep = cols["wheel_speed_row"] == 1.0
                est = {k: v[keep] for k, v in est.items()}
                cols = {k: v[keep] for k, v in cols.items()}
            if truth is not None and "t_bus" in cols and len(cols["t_bus"]):
                if shift is None:  # a log with times from its start (.asc): the first frames
                    t_bus = cols["t_bus"]
                    outside = t_bus[-1] < truth["t_bus"][0] or t_bus[0] > truth["t_bus"][-1]
                    shift = truth["t_bus"][0] - t_bus[0] if outside else 0.0
                cols = {**cols, **{k: np.interp(cols["t_bus"] + shift, truth["t_bus"], v)
                                   for k, v in truth.items() if "_true" in k}}
            _gather(rep, est, cols)
            if vehicle is None:  # the columns as before vehicle profiles; a car's adds v_valid
                est = {k: v for k, v in est.items() if k != "v_valid"}
            writer.write(est)
            if progress is not None:
                progress(share)
        writer.close()
        if not rep.samples:
            raise ColumnsError(f"{path}: no rows")
        os.replace(tmp, out)
    except ColumnsError as err:  # a column's error names the file too
        if str(err).startswith(str(path)):
            raise
        raise ColumnsError(f"{path}: {err}") from None
    finally:
        writer.close()
        with contextlib.suppress(OSError):  # the cleanup never hides the error itself
            tmp.unlink(missing_ok=True)
    if decoder is not None:
        inputs = decoder.inputs
        rep.rejected = {r.name.lower(): int(inputs.rejected[r]) for r in Reject}
        rep.lost, rep.other = int(inputs.lost), int(inputs.other)
        rep.frames = int(sum(inputs.accepted.values()) + sum(inputs.rejected) + inputs.other)
        rep.damage = decoder.damage
    rep.shift = shift
    return rep


def _gather(rep: Replayed, est: dict[str, np.ndarray], cols: dict[str, np.ndarray]) -> None:
    t = est["t"]
    if not len(t):
        return
    if not rep.samples:
        rep.t_first = float(t[0])
    rep.t_last = float(t[-1])
    rep.samples += len(t)
    suffixes = [k[len("health"):] for k in est if k.startswith("health")]
    rep.wheels = len(suffixes)
    for s in suffixes:
        h = est[f"health{s}"].astype(np.int64)
        rep.valid[s] = rep.valid.get(s, 0) + int(np.count_nonzero(h & int(Health.VALID)))
    rep.v_valid += int(np.count_nonzero(est["v_valid"]))
    rep.accuracy.add(est, cols)
    if rep.plot is not None:
        rep.plot.add({**est, **{k: v for k, v in cols.items()
                                if "_true" in k or k.startswith("omega")}})


class BackgroundWriter:
    """An estimate writer on its own thread: a chunk is written (pyarrow and the CSV formatter
    release the GIL) while the next is estimated. Its errors come out of the next call."""

    def __init__(self, writer: EstimateWriter, depth: int = 2) -> None:
        self.writer = writer
        self.q: queue.Queue[dict[str, np.ndarray] | None] = queue.Queue(maxsize=depth)
        self.error: BaseException | None = None
        self.thread = threading.Thread(target=self._run, name="tireobs-writer", daemon=True)
        self.thread.start()
        self.closed = False

    def _run(self) -> None:
        while (cols := self.q.get()) is not None:
            if self.error is None:
                try:
                    self.writer.write(cols)
                except BaseException as err:  # raised in the replay's thread
                    self.error = err

    def _raise(self) -> None:
        if self.error is not None:
            err, self.error = self.error, None
            raise err

    def write(self, cols: dict[str, np.ndarray]) -> None:
        self._raise()
        self.q.put(cols)

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self.q.put(None)
            self.thread.join()
            self.writer.close()
        self._raise()


def prefetch(items: Iterator[Any], depth: int = 2) -> Iterator[Any]:
    """The items of an iterator read ahead on a thread: the next chunk is parsed (pyarrow and
    the readers release the GIL) while this one is estimated and written."""
    q: queue.Queue[tuple[str, Any]] = queue.Queue(maxsize=depth)
    stop = threading.Event()

    def run() -> None:
        try:
            for item in items:
                if stop.is_set():
                    return
                q.put(("item", item))
            q.put(("end", None))
        except BaseException as err:  # handed to the consumer, raised there
            q.put(("error", err))

    thread = threading.Thread(target=run, name="tireobs-prefetch", daemon=True)
    thread.start()
    try:
        while True:
            kind, value = q.get()
            if kind == "end":
                return
            if kind == "error":
                raise value
            yield value
    finally:
        stop.set()
        while thread.is_alive():  # unblock a producer waiting on a full queue
            try:
                q.get_nowait()
            except queue.Empty:
                thread.join(0.05)


def discover(patterns: list[str]) -> list[Path]:
    """The logs named by files, directories (their inputs, recursively) and globs, in order,
    each once. A file that does not exist stays in (its row will say so); a directory or glob
    with no input is a UsageError."""
    logs: list[Path] = []
    for p in patterns:
        if any(ch in p for ch in "*?["):
            found = [Path(m) for m in sorted(glob.glob(p, recursive=True)) if Path(m).is_file()]
        elif Path(p).is_dir():
            found = sorted(f for f in Path(p).rglob("*")
                           if f.is_file() and f.suffix.lower() in INPUT_SUFFIXES)
        else:
            found = [Path(p)]
        if not found:
            raise UsageError(f"{p}: no logs or column files there "
                             f"({', '.join(INPUT_SUFFIXES)})")
        logs += found
    return list(dict.fromkeys(logs))


def output_paths(logs: list[Path], outdir: Path, fmt: str) -> list[Path]:
    """OUTDIR/<name>.est.<fmt> a log; logs of the same name in different directories get their
    directory's name in front."""
    if f".{fmt}" not in ESTIMATE_SUFFIXES:
        raise UsageError(f"--format {fmt}: one of {', '.join(s[1:] for s in ESTIMATE_SUFFIXES)}")
    out, seen = [], set()
    for log in logs:
        name = log.stem
        if name in seen:
            name = f"{log.parent.name}__{log.stem}"
        k = 2
        while name in seen:
            name, k = f"{log.parent.name}__{log.stem}_{k}", k + 1
        seen.add(name)
        out.append(outdir / f"{name}.est.{fmt}")
    return out


SUMMARY_COLUMNS = ("log", "status", "error", "duration_s", "frames", "samples",
                   *(f"rejected_{r.name.lower()}" for r in Reject), "lost",
                   *(f"valid_{w}" for w in WHEELS), "v_valid", "f_rmse", "v_rmse",
                   "f_rmse_valid", "v_rmse_valid", "seconds",
                   "output", "figure")


def _row(log: Path, out: Path, status: str = "ok", error: str = "") -> dict[str, Any]:
    row: dict[str, Any] = {k: math.nan for k in SUMMARY_COLUMNS}
    row.update(log=str(log), status=status, error=error, output=str(out), figure="",
               frames=0, samples=0,
               lost=0, **{f"rejected_{r.name.lower()}": 0 for r in Reject})
    return row


def summary_row(log: Path, out: Path, rep: Replayed) -> dict[str, Any]:
    """The campaign's row of one replayed log: duration, frames, rejections by reason, frames
    lost, the share VALID of each wheel's samples and of the speed, accuracy where the input
    carries the truth (F_true_*, v_true)."""
    row = _row(log, out)
    n = max(rep.samples, 1)
    row.update(duration_s=rep.t_last - rep.t_first, frames=rep.frames or rep.samples,
               samples=rep.samples, lost=rep.lost, seconds=rep.seconds, v_valid=rep.v_valid / n,
               **{f"rejected_{k}": v for k, v in rep.rejected.items()})
    for w in WHEELS:
        count = rep.valid.get(f"_{w}", rep.valid.get(""))
        if count is not None:
            row[f"valid_{w}"] = count / n
    if rep.accuracy.scored:
        a = rep.accuracy  # over all samples after 0.5 s, and over the VALID ones alone
        row.update(f_rmse=a.f_rmse, v_rmse=a.v_rmse, f_rmse_valid=a.f_rmse_valid,
                   v_rmse_valid=a.v_rmse_valid)
    if rep.damage:  # usable frames, but not the whole log: never "ok"
        row.update(status="partial", error=rep.damage)
    return row


def replay_log(log: str, out: str, opts: ReplayOptions, plot: bool = False) -> dict[str, Any]:
    """One log of a campaign: its estimates written to ``out``, its summary row returned (and
    ``out``'s figure with ``plot``). Never raises: a log that cannot be replayed gets status
    ``failed`` and the reason. Progress goes to OUTDIR/.progress/<output name> for the client."""
    log_p, out_p = Path(log), Path(out)
    try:
        if not opts.force and log_p.is_file() and up_to_date(log_p, out_p, opts):
            return _row(log_p, out_p, "skipped",
                        "up to date: made from this log with these options (--force redoes)")
        if not log_p.is_file():
            return _row(log_p, out_p, "failed", "no such file")
        if log_p.stat().st_size == 0:
            return _row(log_p, out_p, "failed", "empty file")
        mark = progress_file(out_p)
        t0 = time.perf_counter()
        last = [0.0]

        def progress(share: float) -> None:
            if time.perf_counter() - last[0] > 0.2:
                last[0] = time.perf_counter()
                with contextlib.suppress(OSError):
                    mark.write_text(f"{share:.4f} {last[0] - t0:.1f}")

        made = made_file(out_p)
        made.unlink(missing_ok=True)  # until the new output is complete
        rep = replay_stream(log_p, out_p, opts, progress=progress, sample=plot, pipeline=False)
        made.write_text(_made(log_p, opts))
        mark.unlink(missing_ok=True)
        row = summary_row(log_p, out_p, rep)
        if plot and rep.plot is not None:
            from tireobs_can.offline.plot import plot_run

            figure = out_p.with_suffix(".png")
            cols = rep.plot.columns()
            plot_run(cols, cols, str(figure),
                     title=f"{log_p.name}, vehicle {opts.vehicle or 'tireobs'}")
            row["figure"] = str(figure)
        return row
    except TireobsError as err:
        return _row(log_p, out_p, "failed", str(err).removeprefix(f"{log}: "))
    except Exception as err:  # a reader's own error on a corrupt file, whatever its class
        return _row(log_p, out_p, "failed", f"{type(err).__name__}: {err}")
    finally:
        with contextlib.suppress(OSError):
            progress_file(out_p).unlink(missing_ok=True)


def progress_file(out: Path) -> Path:
    """Where a worker leaves the share of a log it has read ("0.4210 12.3": share, seconds)."""
    d = out.parent / ".progress"
    with contextlib.suppress(OSError):  # no mark is no bar, never a failed log
        d.mkdir(exist_ok=True)
    return d / out.name


def merge_previous(rows: list[dict[str, Any]], outdir: Path) -> list[dict[str, Any]]:
    """Skipped logs keep their last results from the campaign summary already in OUTDIR."""
    old_path = outdir / f"{SUMMARY_NAME}.parquet"
    if not any(r["status"] == "skipped" for r in rows) or not old_path.is_file():
        return rows
    try:
        old = {r["log"]: r for r in _read_summary(old_path)}
    except Exception:  # an unreadable old summary: the rows say skipped, nothing more
        return rows
    return [{**old[r["log"]], "status": "skipped", "error": r["error"]}
            if r["status"] == "skipped" and r["log"] in old else r for r in rows]


def _read_summary(path: Path) -> list[dict[str, Any]]:
    import pyarrow.parquet as pq

    return list(pq.read_table(path).to_pylist())


def write_summary(rows: list[dict[str, Any]], outdir: Path) -> list[Path]:
    """OUTDIR/campaign.parquet and campaign.csv, one row a log."""
    import pyarrow as pa
    import pyarrow.csv as pcsv
    import pyarrow.parquet as pq

    from tireobs_can.errors import writing

    # a row kept from an older summary may lack a newer column: NaN there
    table = pa.Table.from_pylist([{k: r.get(k, math.nan) for k in SUMMARY_COLUMNS} for r in rows])
    paths = [outdir / f"{SUMMARY_NAME}.parquet", outdir / f"{SUMMARY_NAME}.csv"]
    with writing(paths[0]):
        pq.write_table(table, str(paths[0]))
    with writing(paths[1]):
        pcsv.write_csv(table, str(paths[1]))
    return paths


def format_table(rows: list[dict[str, Any]]) -> str:
    """The summary as a text table, a line a log."""
    def pct(x: float) -> str:
        return "-" if math.isnan(x) else f"{100 * x:.0f}"

    def num(x: float | None, fmt: str) -> str:
        return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, fmt)

    head = (f"{'log':28s} {'status':8s} {'dur s':>7s} {'frames':>9s} {'rejected':>8s} "
            f"{'lost':>5s} {'VALID % fl/fr/rl/rr':>19s} {'v %':>4s} {'F RMSE all/VALID':>16s} "
            f"{'v RMSE all/VALID':>16s}")
    lines = ["RMSE after 0.5 s: over all samples / over the VALID samples alone (N, m/s)",
             head, "-" * len(head)]
    for r in rows:
        rejected = sum(int(r[f"rejected_{x.name.lower()}"]) for x in Reject)
        valid = "/".join(pct(r[f"valid_{w}"]) for w in WHEELS)
        name = Path(r["log"]).name
        line = (f"{name[-28:]:28s} {r['status']:8s} {num(r['duration_s'], '.1f'):>7s} "
                f"{r['frames']:>9d} {rejected:>8d} {r['lost']:>5d} {valid:>19s} "
                f"{pct(r['v_valid']):>4s} "
                f"{num(r['f_rmse'], '.1f') + '/' + num(r.get('f_rmse_valid'), '.1f'):>16s} "
                f"{num(r['v_rmse'], '.3f') + '/' + num(r.get('v_rmse_valid'), '.3f'):>16s}")
        lines.append(line + (f"  {r['error']}" if r["status"] in ("failed", "partial") else ""))
    return "\n".join(lines)
