"""The replay's threads: reading ahead of the estimator and writing behind it (adapter)."""

from __future__ import annotations

import queue
import threading
from collections.abc import Iterator
from typing import Any

import numpy as np

from tireobs_can.offline.writers import EstimateWriter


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


