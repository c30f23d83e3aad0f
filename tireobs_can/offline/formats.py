"""Estimate and column files by suffix: CSV and .npz (columns.py), Parquet (pyarrow) and MF4
(asammdf), the last two from the ``fleet`` extra (adapter).

Parquet is the campaign's default: typed columns, compressed, read back at disk speed. MF4 puts
the estimates in the format calibration tools (the asammdf GUI and the like) show beside the bus
signals: one channel group, a channel a column on the time ``t``, with units.
"""

from __future__ import annotations

import importlib
import re
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from tireobs_can.core.types import Health
from tireobs_can.errors import ColumnsError, UsageError, writing
from tireobs_can.offline.columns import read_columns, write_columns

ESTIMATE_SUFFIXES = (".parquet", ".csv", ".npz", ".mf4")
COLUMN_SUFFIXES = (".csv", ".npz", ".parquet")
UNITS = {"t": "s", "v_hat": "m/s", "F_hat": "N", "slip_hat": "", "health": "", "v_valid": ""}


EXTRAS = {"matplotlib": "plot", "opendbc": "vehicles"}  # the rest: fleet


def install_hint(module: str) -> str:
    """How to install the extra that brings ``module``, from PyPI and from a checkout."""
    extra = EXTRAS.get(module.split(".")[0], "fleet")
    return f"pip install 'tireobs-can[{extra}]' (from a checkout: pip install -e '.[{extra}]')"


def need(module: str, what: str) -> ModuleType:
    """An optional module, or a UsageError that names the extra to install."""
    try:
        return importlib.import_module(module)
    except ImportError:
        raise UsageError(f"{what} needs {module.split('.')[0]}: "
                         f"{install_hint(module)}") from None


def read_table(path: str | Path) -> dict[str, np.ndarray]:
    """Columns of a CSV, .npz or Parquet file (float64, integers as they are)."""
    if Path(path).suffix.lower() != ".parquet":
        return read_columns(path)
    pq = need("pyarrow.parquet", "a Parquet input")
    try:
        table = pq.read_table(path)
    except (OSError, ValueError) as err:  # pyarrow's errors: corrupt, truncated, not Parquet
        raise ColumnsError(f"{path}: not a readable Parquet file ({err})") from err
    cols = _numeric(path, table)
    if not cols or not len(next(iter(cols.values()))):
        raise ColumnsError(f"{path}: no rows")
    return cols


def column_chunks(path: str | Path, rows: int = 1 << 16
                  ) -> Iterator[tuple[dict[str, np.ndarray], float]]:
    """A columns file (CSV, Parquet, .npz) in chunks of about ``rows`` rows, each with the share
    of the file read so far: CSV through pyarrow's streaming reader (every column float64; a
    file it refuses is read again by :func:`read_columns`, which names the line at fault),
    Parquet a batch at a time, .npz whole (an archive is read at once)."""
    suffix = Path(path).suffix.lower()
    if suffix == ".parquet":
        pq = need("pyarrow.parquet", "a Parquet input")
        try:
            pf = pq.ParquetFile(str(path))
            total = max(pf.metadata.num_rows, 1)
            done = 0
            for batch in pf.iter_batches(batch_size=rows):
                done += batch.num_rows
                yield _numeric(path, batch), done / total
        except (OSError, ValueError) as err:
            raise ColumnsError(f"{path}: not a readable Parquet file ({err})") from err
        return
    if suffix == ".csv":
        yield from _csv_chunks(path, rows)
        return
    cols = read_columns(path)
    n = len(next(iter(cols.values())))
    for start in range(0, n, rows):
        yield {k: v[start:start + rows] for k, v in cols.items()}, min(start + rows, n) / n


def _csv_chunks(path: str | Path, rows: int) -> Iterator[tuple[dict[str, np.ndarray], float]]:
    try:
        import pyarrow as pa
        import pyarrow.csv as pcsv
    except ImportError:  # without the fleet extra: numpy's reader, the whole file at once
        yield read_columns(path), 1.0
        return
    try:
        with open(path, "rb") as fh:
            header = fh.readline().decode("utf-8", "replace").strip()
        size = max(Path(path).stat().st_size, 1)
    except OSError as err:
        raise ColumnsError(f"{path}: cannot read ({err.strerror})") from err
    names = [h.strip() for h in header.split(",")] if header else []
    if not names or len(set(names)) != len(names):
        yield from ((c, 1.0) for c in [read_columns(path)])  # its own error names the fault
        return
    with open(path, "rb") as fh:  # the share read: rows against the rows the size holds
        sample = fh.read(1 << 16)
    per_row = max(len(sample) / max(sample.count(b"\n"), 1), 1.0)
    expected = max(size / per_row - 1, 1.0)
    first, done = True, 0
    try:
        reader = pcsv.open_csv(
            str(path), read_options=pcsv.ReadOptions(
                block_size=int(min(max(rows * per_row, 1 << 16), 1 << 20))),
            convert_options=pcsv.ConvertOptions(
                column_types={n: pa.float64() for n in names}, strings_can_be_null=True))
        pending: list[Any] = []
        for batch in reader:  # 1 MB blocks (the reader's fastest), joined to about ``rows``
            pending.append(batch)
            if sum(b.num_rows for b in pending) >= rows:
                done += sum(b.num_rows for b in pending)
                yield _numeric(path, pa.Table.from_batches(pending)), min(done / expected, 1.0)
                pending, first = [], False
        if pending:
            yield _numeric(path, pa.Table.from_batches(pending)), 1.0
    except pa.ArrowInvalid as err:
        if not first:
            raise ColumnsError(f"{path}: {err}") from err
        yield read_columns(path), 1.0  # not pyarrow's CSV: the checked reader says why


def _numeric(path: str | Path, batch: Any) -> dict[str, np.ndarray]:
    cols: dict[str, np.ndarray] = {}
    for name, column in zip(batch.schema.names, batch.columns):
        if hasattr(column, "combine_chunks"):
            column = column.combine_chunks()
        a = column.to_numpy(zero_copy_only=False)
        if a.dtype.kind not in "fiub":
            raise ColumnsError(f"{path}: column {name!r}: {a.dtype} is not numeric")
        cols[name] = a.astype(np.float64) if a.dtype.kind == "f" else a
    return cols


def write_estimates(path: str | Path, cols: dict[str, np.ndarray]) -> None:
    """The estimates (``t`` first) as the suffix says; OutputError if the path is unwritable."""
    writer = EstimateWriter(path)
    try:
        writer.write(cols)
    finally:
        writer.close()


# the bits of every health column (docs/can.md#health-bits), kept with the estimate files
HEALTH_BITS = ("bits: " + ", ".join(f"{int(h)} {h.name}" for h in Health
                                    if h.name and h.value & (h.value - 1) == 0))


def _unit(column: str) -> str:
    return UNITS.get(re.sub(r"_(fl|fr|rl|rr)$", "", column), "")


def _mf4_samples(column: str, values: np.ndarray) -> np.ndarray:
    """Health as the byte of bits it is (a calibration tool shows 192, not 192.0)."""
    return np.asarray(values).astype(np.uint8) if column.startswith("health") else \
        np.asarray(values)


class EstimateWriter:
    """Estimates written a chunk of rows at a time, in the format the suffix names: Parquet (a
    row group a chunk), CSV (appended), MF4 (one channel group, extended), .npz (kept and
    written at close: an archive cannot grow). OutputError if the path is unwritable."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.suffix = self.path.suffix.lower()
        if self.suffix not in ESTIMATE_SUFFIXES:
            raise UsageError(f"{path}: unknown output format {self.suffix or '(none)'} "
                             f"(one of {', '.join(ESTIMATE_SUFFIXES)})")
        if self.suffix == ".parquet":
            need("pyarrow.parquet", "Parquet output")
        if self.suffix == ".mf4":
            need("asammdf", "MF4 output")
        self._sink: Any = None
        self._parts: list[dict[str, np.ndarray]] = []

    def write(self, cols: dict[str, np.ndarray]) -> None:
        if not len(cols["t"]):
            return
        with writing(self.path):
            if self.suffix == ".parquet":
                self._parquet(cols)
            elif self.suffix == ".csv":
                self._csv(cols)
            elif self.suffix == ".mf4":
                self._mf4(cols)
            else:
                self._parts.append(cols)

    def _parquet(self, cols: dict[str, np.ndarray]) -> None:
        import pyarrow as pa
        import pyarrow.parquet as pq

        # health bits fit a byte; the float columns are written plain: dictionary encoding
        # of measured values costs 60 % of the write and saves nothing
        table = pa.table({k: np.asarray(v).astype(np.uint8) if k.startswith("health")
                          else np.asarray(v) for k, v in cols.items()})
        # each column's unit in its field's metadata, the health bits' names in the schema's
        table = table.cast(pa.schema(
            [f.with_metadata({"unit": _unit(f.name)}) for f in table.schema],
            metadata={"health_bits": HEALTH_BITS}))
        if self._sink is None:
            self._sink = pq.ParquetWriter(
                str(self.path), table.schema, compression="lz4",
                use_dictionary=[k for k in cols if k.startswith("health")])
        self._sink.write_table(table)

    def _csv(self, cols: dict[str, np.ndarray]) -> None:
        from tireobs_can.offline.columns import append_columns

        if self._sink is None:
            self._sink = open(self.path, "w", newline="")  # noqa: SIM115  # closed in close()
            self._sink.write(",".join(cols) + "\n")
        append_columns(self._sink, cols)

    def _mf4(self, cols: dict[str, np.ndarray]) -> None:
        import asammdf

        t = np.asarray(cols["t"], dtype=np.float64)
        if self._sink is None:
            signals = [asammdf.Signal(samples=_mf4_samples(k, v), timestamps=t, name=k,
                                      unit=_unit(k),
                                      comment=HEALTH_BITS if k.startswith("health") else "")
                       for k, v in cols.items() if k != "t"]
            self._sink = asammdf.MDF(version="4.10")
            self._sink.append(signals, comment="tireobs-can estimates", common_timebase=True)
        else:
            self._sink.extend(0, [(t, None), *((_mf4_samples(k, v), None)
                                                for k, v in cols.items() if k != "t")])

    def close(self) -> None:
        with writing(self.path):
            if self.suffix == ".npz" and self._parts:
                write_columns(self.path, {k: np.concatenate([p[k] for p in self._parts])
                                          for k in self._parts[0]})
            elif self.suffix == ".mf4" and self._sink is not None:
                self._sink.save(str(self.path), overwrite=True)
                self._sink.close()
            elif self._sink is not None:
                self._sink.close()
        self._sink, self._parts = None, []
