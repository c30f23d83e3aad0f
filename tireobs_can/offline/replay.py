"""One log replayed into one estimate file, chunk by chunk (adapter): the one-file command line's
replay and, under :func:`~tireobs_can.offline.campaign.replay_log`, a campaign's unit of work.

    rep = replay_stream("drive.blf", "drive.parquet", ReplayOptions(vehicle="vw_mqb"))

The input is a columns file (CSV, Parquet, .npz) or a bus log (candump, python-can's formats);
memory stays bounded by the chunk, whatever the log's length; the output is made whole or not
at all (a temporary renamed at the end).
"""

from __future__ import annotations

import contextlib
import math
import os
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

from tireobs_can.config import load_config, load_profile, observer_params
from tireobs_can.core.acceleration import accel_params
from tireobs_can.core.calibration import Calibration
from tireobs_can.core.params import ObserverParams
from tireobs_can.core.types import Health
from tireobs_can.errors import ColumnsError, Reject, UsageError, writing
from tireobs_can.offline.estimation import StreamEstimator
from tireobs_can.offline.formats import COLUMN_SUFFIXES, column_chunks
from tireobs_can.offline.logs import log_chunks
from tireobs_can.offline.scoring import ForceBalance, RunningScore
from tireobs_can.offline.threads import BackgroundWriter, prefetch
from tireobs_can.offline.writers import ESTIMATE_SUFFIXES, EstimateWriter, estimate_writer
from tireobs_can.protocol.network import Network, load_database
from tireobs_can.protocol.vehicle_network import Binding, bind_profile

LOG_SUFFIXES = (".log", ".asc", ".blf", ".trc", ".mf4", ".db")
INPUT_SUFFIXES = COLUMN_SUFFIXES + LOG_SUFFIXES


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
    torque_known: int = 0  # samples whose wheel torque a car's bus gave (all on ours)
    shift: float | None = None  # s added to a log's times to meet its truth's (None: no truth)
    damage: str = ""  # a log that ended before its end (truncated): what was read of it
    observer: str = ""  # what estimated (the compiled kernel, or the float reference)
    accuracy: RunningScore = field(default_factory=RunningScore)
    balance: ForceBalance | None = None  # the forces against the accelerometer (no truth)
    calibration: Calibration | None = None  # learnt online from that balance (the daemon's)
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
def resolve(opts: ReplayOptions) -> tuple[ObserverParams, float, bool, Binding | None]:
    """Parameters and the car's binding, made once a process (a worker replays many logs)."""
    cfg = load_config(opts.config)
    params, vehicle = cfg.observer, None
    if opts.vehicle:
        profile = load_profile(opts.vehicle)
        params = observer_params(cfg.observer, profile)
        vehicle = bind_profile(profile, params.radius, cfg.brake_gain, opts.dbc)
    return params, cfg.brake_gain, opts.fixed or cfg.fixed_point, vehicle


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
    params, brake_gain, fixed, vehicle = resolve(opts)
    path, out = Path(path), Path(out)
    rolling = vehicle.profile.vehicle.rolling_resistance if vehicle is not None else 0.0
    car = accel_params(params, rolling)
    rep = Replayed(torque=vehicle is None or vehicle.has_torque,
                   plot=Sampler() if sample else None,
                   balance=ForceBalance(car))
    chunks, decoder = _input_chunks(path, opts, vehicle)
    stream = StreamEstimator(params, brake_gain, fixed=fixed, torque=rep.torque,
                             rolling=rolling)
    tmp = out.with_name(f".{out.name}.part{out.suffix}")
    if out.suffix.lower() not in ESTIMATE_SUFFIXES:  # said of the name given, not the temporary
        raise UsageError(f"{out}: unknown output format {out.suffix or '(none)'} "
                         f"(one of {', '.join(ESTIMATE_SUFFIXES)})")
    with writing(out):  # an unwritable place is said now, naming the output
        tmp.touch()
    writer: BackgroundWriter | EstimateWriter = \
        BackgroundWriter(estimate_writer(tmp)) if pipeline else estimate_writer(tmp)
    shift: float | None = None
    try:
        for cols, share in prefetch(chunks) if pipeline else chunks:
            t0 = time.perf_counter()
            est = stream.feed(cols)
            rep.seconds += time.perf_counter() - t0
            rep.observer = stream.description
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
    if stream.calibrated:
        rep.calibration = stream.calibration.calibration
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
    known = cols.get("torque_known")
    rep.torque_known += len(t) if known is None else int(np.count_nonzero(known == 1.0))
    rep.accuracy.add(est, cols)
    if rep.balance is not None:
        rep.balance.add(est, cols)
    if rep.plot is not None:
        rep.plot.add({**est, **{k: v for k, v in cols.items()
                                if "_true" in k or k.startswith("omega")}})


