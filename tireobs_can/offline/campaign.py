"""A validation campaign: many logs replayed, one estimate file and one summary row each.

:func:`replay_log` is the unit of work (plain arguments in, a plain row out, never raises: a log
that fails gets its row with the reason), so that :mod:`~tireobs_can.offline.fleet` can hand it
to Dask workers; under it is :func:`~tireobs_can.offline.replay.replay_stream`, the one-file
replay. A log whose output was made with the same recipe (``.made`` beside it) is skipped.
"""

from __future__ import annotations

import contextlib
import glob
import hashlib
import math
import time
from pathlib import Path
from typing import Any

from tireobs_can import __version__
from tireobs_can.core.vehicle import WHEELS
from tireobs_can.errors import Reject, TireobsError, UsageError, writing
from tireobs_can.offline.replay import (
    INPUT_SUFFIXES,
    Replayed,
    ReplayOptions,
    replay_stream,
    resolve,
)
from tireobs_can.offline.writers import ESTIMATE_SUFFIXES

SUMMARY_NAME = "campaign"  # OUTDIR/campaign.parquet and campaign.csv


def recipe(opts: ReplayOptions) -> str:
    """A digest of everything that makes a log's estimates besides the log: the parameters as
    resolved (config, vehicle profile, fixed point), the DBC's bytes, the format, the package's
    version and the estimator's sources (Python and C). An output made another way is redone."""
    params, brake_gain, fixed, vehicle = resolve(opts)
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
