"""A campaign on Dask: the logs of :mod:`~tireobs_can.offline.campaign` spread over the workers
of a local cluster (``workers`` processes on this machine, the default) or of an existing
cluster (``scheduler``: its address), the same code path for both (adapter).

The client sends each worker the log's path and the options; the worker reads the log, writes
its estimates next to the others in OUTDIR (a directory every worker sees) and returns the
summary row. Rows come back as logs finish, for the progress display.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

from tireobs_can.errors import BusError
from tireobs_can.offline.campaign import ReplayOptions, replay_log
from tireobs_can.offline.formats import need

Row = dict[str, Any]


class SchedulerError(BusError):
    """The Dask scheduler cannot be reached (exit code 5, as a bus that cannot be opened)."""


def run_campaign(logs: list[Path], outputs: list[Path], opts: ReplayOptions, *,
                 workers: int | None = None, scheduler: str | None = None,
                 on_row: Callable[[Row], None] | None = None, plot: bool = False) -> list[Row]:
    """Every log replayed on the cluster; the rows in the logs' order."""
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
        cluster = distributed.LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                           dashboard_address=None, silence_logs=logging.WARNING,
                                           scheduler_kwargs={"dashboard": False})
        client = distributed.Client(cluster)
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
        client.close()
        if cluster is not None:
            cluster.close()
