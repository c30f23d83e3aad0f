"""A campaign on Dask: the logs of :mod:`~tireobs_can.offline.campaign` spread over the workers
of a local cluster (``workers`` processes on this machine, the default) or of an existing
cluster (``scheduler``: its address), the same code path for both (adapter).

The client sends each worker the log's path and the options; the worker reads the log, writes
its estimates next to the others in OUTDIR (a directory every worker sees) and returns the
summary row. Rows come back as logs finish, for the progress display.
"""

from __future__ import annotations

import contextlib
import logging
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from tireobs_can.errors import BusError
from tireobs_can.offline.campaign import replay_log
from tireobs_can.offline.formats import need
from tireobs_can.offline.replay import ReplayOptions
from tireobs_can.runtime.interrupts import deferred

Row = dict[str, Any]


class SchedulerError(BusError):
    """The Dask scheduler cannot be reached (exit code 5, as a bus that cannot be opened)."""


def run_campaign(logs: list[Path], outputs: list[Path], opts: ReplayOptions, *,
                 workers: int | None = None, scheduler: str | None = None,
                 on_row: Callable[[Row], None] | None = None, plot: bool = False) -> list[Row]:
    """Every log replayed on the cluster; the rows in the logs' order. Interrupted (even while
    the local cluster starts), its clusters are closed here, quietly."""
    try:
        return _run_campaign(logs, outputs, opts, workers, scheduler, on_row, plot)
    except KeyboardInterrupt:
        _abandon_clusters()
        raise


def _abandon_clusters() -> None:
    """Close every cluster this process started, whatever state an interrupt left it in, so
    that distributed's own exit hook has nothing left to fail on (a traceback at exit)."""
    spec = sys.modules.get("distributed.deploy.spec")
    if spec is None:
        return
    for cluster in list(spec.SpecCluster._instances):
        with contextlib.suppress(BaseException):
            cluster.close(timeout=5)
    spec.SpecCluster._instances.clear()


def _run_campaign(logs: list[Path], outputs: list[Path], opts: ReplayOptions,
                  workers: int | None, scheduler: str | None,
                  on_row: Callable[[Row], None] | None, plot: bool) -> list[Row]:
    distributed = need("distributed", "a campaign on Dask")
    logging.getLogger("distributed").setLevel(logging.WARNING)  # its INFO lines are its own
    if scheduler:
        try:
            client = distributed.Client(scheduler, timeout="5s")
        except (OSError, TimeoutError, ValueError) as err:
            raise SchedulerError(f"--scheduler {scheduler}: cannot reach the Dask scheduler "
                                 f"({type(err).__name__}: {err})") from err
        cluster = None
    else:
        n = workers or os.cpu_count() or 1
        with deferred():  # a cluster half started would leave its workers printing
            # the workers' own logs: their warnings and errors are Dask's (a replay's error
            # comes back in its row), and a worker cut off at an interrupt would print them
            cluster = distributed.LocalCluster(
                n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                silence_logs=logging.CRITICAL, scheduler_kwargs={"dashboard": False})
            client = distributed.Client(cluster)
    futures: list[Any] = []
    try:
        futures = client.map(replay_log, [str(p) for p in logs], [str(p) for p in outputs],
                             opts=opts, plot=plot, pure=False)
        index = {f.key: k for k, f in enumerate(futures)}
        rows: list[Row | None] = [None] * len(logs)
        for fut in distributed.as_completed(futures):
            row = fut.result()
            rows[index[fut.key]] = row
            if on_row is not None:
                on_row(row)
        return [r for r in rows if r is not None]
    finally:
        with deferred():  # closed whole, even when a second Ctrl-C comes meanwhile
            for fut in futures:
                fut.cancel()
            client.close()
            if cluster is not None:
                cluster.close()
