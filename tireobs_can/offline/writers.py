"""Estimate files, written a chunk of rows at a time: one writer a format, chosen by suffix
(adapter; python-can's ``can.io`` registry is the model).

    with estimate_writer("run.parquet") as out:   # ESTIMATE_WRITERS[".parquet"]
        out.write(cols)                            # every chunk, ``t`` first

Parquet is the campaign's default: typed columns, compressed, read back at disk speed. MF4 puts
the estimates in the format calibration tools (the asammdf GUI and the like) show beside the bus
signals: one channel group, a channel a column on the time ``t``, with units. Parquet and MF4
come from the ``fleet`` extra. OutputError if the path is unwritable.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import IO, Any

import numpy as np

from tireobs_can.core.types import Health
from tireobs_can.errors import UsageError, writing
from tireobs_can.offline.columns import append_columns, write_columns
from tireobs_can.offline.formats import need

UNITS = {"t": "s", "v_hat": "m/s", "F_hat": "N", "slip_hat": "", "health": "", "v_valid": ""}
# the bits of every health column (docs/can.md#health-bits), kept with the estimate files
HEALTH_BITS = ("bits: " + ", ".join(f"{int(h)} {h.name}" for h in Health
                                    if h.name and h.value & (h.value - 1) == 0))


def unit(column: str) -> str:
    return UNITS.get(re.sub(r"_(fl|fr|rl|rr)$", "", column), "")


class EstimateWriter:
    """A format's writer: ``write`` each chunk, then ``close`` (or use it as a context)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)

    def write(self, cols: dict[str, np.ndarray]) -> None:
        if len(cols["t"]):
            with writing(self.path):
                self._write(cols)

    def _write(self, cols: dict[str, np.ndarray]) -> None:
        raise NotImplementedError

    def close(self) -> None:
        with writing(self.path):
            self._close()

    def _close(self) -> None:
        """Nothing to finish (a format that keeps a file open closes it)."""

    def __enter__(self) -> EstimateWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class ParquetWriter(EstimateWriter):
    """A row group a chunk; units in the fields' metadata, the health bits in the schema's."""

    def __init__(self, path: str | Path) -> None:
        super().__init__(path)
        self._pq = need("pyarrow.parquet", "Parquet output")
        self._sink: Any = None

    def _write(self, cols: dict[str, np.ndarray]) -> None:
        import pyarrow as pa

        # health bits fit a byte; the float columns are written plain: dictionary encoding
        # of measured values costs 60 % of the write and saves nothing
        table = pa.table({k: np.asarray(v).astype(np.uint8) if k.startswith("health")
                          else np.asarray(v) for k, v in cols.items()})
        table = table.cast(pa.schema(
            [f.with_metadata({"unit": unit(f.name)}) for f in table.schema],
            metadata={"health_bits": HEALTH_BITS}))
        if self._sink is None:
            self._sink = self._pq.ParquetWriter(
                str(self.path), table.schema, compression="lz4",
                use_dictionary=[k for k in cols if k.startswith("health")])
        self._sink.write_table(table)

    def _close(self) -> None:
        if self._sink is not None:
            self._sink.close()
            self._sink = None


class CsvWriter(EstimateWriter):
    """The header once, then each chunk appended (columns.py's formatter)."""

    _sink: IO[str] | None = None

    def _write(self, cols: dict[str, np.ndarray]) -> None:
        if self._sink is None:
            self._sink = open(self.path, "w", newline="")  # noqa: SIM115  # closed in _close
            self._sink.write(",".join(cols) + "\n")
        append_columns(self._sink, cols)

    def _close(self) -> None:
        if self._sink is not None:
            self._sink.close()
            self._sink = None


class Mf4Writer(EstimateWriter):
    """One channel group on ``t``, extended a chunk at a time, saved at close."""

    def __init__(self, path: str | Path) -> None:
        super().__init__(path)
        self._asammdf = need("asammdf", "MF4 output")
        self._sink: Any = None

    @staticmethod
    def _samples(column: str, values: np.ndarray) -> np.ndarray:
        """Health as the byte of bits it is (a calibration tool shows 192, not 192.0)."""
        return np.asarray(values).astype(np.uint8) if column.startswith("health") else \
            np.asarray(values)

    def _write(self, cols: dict[str, np.ndarray]) -> None:
        t = np.asarray(cols["t"], dtype=np.float64)
        if self._sink is None:
            signals = [self._asammdf.Signal(
                samples=self._samples(k, v), timestamps=t, name=k, unit=unit(k),
                comment=HEALTH_BITS if k.startswith("health") else "")
                for k, v in cols.items() if k != "t"]
            self._sink = self._asammdf.MDF(version="4.10")
            self._sink.append(signals, comment="tireobs-can estimates", common_timebase=True)
        else:
            self._sink.extend(0, [(t, None), *((self._samples(k, v), None)
                                               for k, v in cols.items() if k != "t")])

    def _close(self) -> None:
        if self._sink is not None:
            self._sink.save(str(self.path), overwrite=True)
            self._sink.close()
            self._sink = None


class NpzWriter(EstimateWriter):
    """The chunks kept and written at close: an archive cannot grow."""

    def __init__(self, path: str | Path) -> None:
        super().__init__(path)
        self._parts: list[dict[str, np.ndarray]] = []

    def _write(self, cols: dict[str, np.ndarray]) -> None:
        self._parts.append(cols)

    def _close(self) -> None:
        if self._parts:
            write_columns(self.path, {k: np.concatenate([p[k] for p in self._parts])
                                      for k in self._parts[0]})
        self._parts = []


ESTIMATE_WRITERS: dict[str, type[EstimateWriter]] = {
    ".parquet": ParquetWriter, ".csv": CsvWriter, ".npz": NpzWriter, ".mf4": Mf4Writer}
ESTIMATE_SUFFIXES = tuple(ESTIMATE_WRITERS)


def estimate_writer(path: str | Path) -> EstimateWriter:
    """The writer the suffix names; UsageError for one no writer has."""
    suffix = Path(path).suffix.lower()
    if suffix not in ESTIMATE_WRITERS:
        raise UsageError(f"{path}: unknown output format {suffix or '(none)'} "
                         f"(one of {', '.join(ESTIMATE_SUFFIXES)})")
    return ESTIMATE_WRITERS[suffix](path)


def write_estimates(path: str | Path, cols: dict[str, np.ndarray]) -> None:
    """The estimates (``t`` first) as the suffix says, in one go."""
    with estimate_writer(path) as writer:
        writer.write(cols)
