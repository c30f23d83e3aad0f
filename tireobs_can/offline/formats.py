"""Column files read by suffix: CSV and .npz (columns.py) and Parquet (pyarrow, from the
``fleet`` extra), whole or in chunks; and the optional modules' install hints (adapter). The
estimate files are written by :mod:`tireobs_can.offline.writers`.
"""

from __future__ import annotations

import importlib
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from tireobs_can.errors import ColumnsError, UsageError
from tireobs_can.offline.columns import read_columns

COLUMN_SUFFIXES = (".csv", ".npz", ".parquet")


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
