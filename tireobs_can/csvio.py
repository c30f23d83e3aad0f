"""Column CSV files: a header row of names, then numbers (an empty cell is a missing value)."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np


class CsvError(ValueError):
    """A CSV input that cannot be used; the message says where."""


def read_columns(path: str | Path) -> dict[str, np.ndarray]:
    try:
        with open(path, newline="") as fh:
            rows = list(csv.reader(fh))
    except OSError as err:
        raise CsvError(f"{path}: cannot read ({err.strerror})") from err
    except (csv.Error, UnicodeDecodeError) as err:
        raise CsvError(f"{path}: not a CSV file ({err})") from err
    if not rows:
        raise CsvError(f"{path}: empty file")
    header = [h.strip() for h in rows[0]]
    data = np.full((len(rows) - 1, len(header)), np.nan)
    for i, row in enumerate(rows[1:], start=2):
        if len(row) != len(header):
            raise CsvError(f"{path}:{i}: {len(row)} fields, the header has {len(header)}")
        for j, cell in enumerate(row):
            cell = cell.strip()
            if cell:
                try:
                    data[i - 2, j] = float(cell)
                except ValueError:
                    raise CsvError(f"{path}:{i}: column {header[j]!r}: {cell!r} is not a number"
                                   ) from None
    return {name: data[:, j] for j, name in enumerate(header)}


def write_columns(path: str | Path, cols: dict[str, np.ndarray]) -> None:
    names = list(cols)
    n = len(next(iter(cols.values()))) if cols else 0
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(names)
        arrays = [np.asarray(cols[k]) for k in names]
        for i in range(n):
            w.writerow(["" if isinstance(x, float) and math.isnan(x) else
                        (repr(int(x)) if a.dtype.kind in "iu" else _number(x))
                        for a, x in ((a, a[i].item()) for a in arrays)])


def _number(x: float) -> str:
    # 6 significant digits, but epoch timestamps (bus times) keep their microseconds
    return f"{x:.6f}" if abs(x) >= 1e5 else f"{x:.6g}"
