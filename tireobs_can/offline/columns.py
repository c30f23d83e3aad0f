"""Column CSV files: a header row of names, then numbers (an empty cell is a missing value).

Long files (an hour at 1 kHz is 3.6 million rows) are read with numpy's C parser and written a
block of rows per call; a file the fast reader refuses is read again cell by cell, which names
the line and column at fault.
"""

from __future__ import annotations

import contextlib
import csv
import ctypes
import io
import math
import warnings
from pathlib import Path
from typing import IO

import numpy as np

from tireobs_can import build_id
from tireobs_can.errors import ColumnsError, writing

BLOCK = 8192  # rows formatted per write


def read_columns(path: str | Path) -> dict[str, np.ndarray]:
    """Columns of a CSV file, or of a ``.npz`` archive (one 1-D array per name: the format for
    long runs, read and written at disk speed)."""
    if Path(path).suffix.lower() == ".npz":
        return _read_npz(path)
    fast = _read_fast(path)
    return fast if fast is not None else _read_checked(path)


def _read_npz(path: str | Path) -> dict[str, np.ndarray]:
    try:
        with np.load(path, allow_pickle=False) as archive:
            cols = {name: archive[name] for name in archive.files}
    except (OSError, ValueError, EOFError) as err:
        raise ColumnsError(f"{path}: not a readable .npz archive ({err})") from err
    lengths = {len(a) if a.ndim == 1 else -1 for a in cols.values()}
    if not cols or len(lengths) != 1 or -1 in lengths:
        raise ColumnsError(f"{path}: expected 1-D arrays of one length, got "
                       f"{ {k: a.shape for k, a in cols.items()} }")
    for name, a in cols.items():
        if a.dtype.kind not in "fiub":
            raise ColumnsError(f"{path}: column {name!r}: {a.dtype} is not numeric")
    return {k: a.astype(np.float64, copy=False) if a.dtype.kind == "f" else a
            for k, a in cols.items()}


def _read_fast(path: str | Path) -> dict[str, np.ndarray] | None:
    """numpy's parser on the file with every empty cell spelled ``nan``; None if it refuses."""
    try:
        raw = Path(path).read_bytes()
    except OSError:
        return None
    head, _, body = raw.replace(b"\r\n", b"\n").partition(b"\n")
    body = body.rstrip(b"\n")
    if not body or b"#" in body or b'"' in body:
        return None  # no rows, or text the strict reader must judge
    body = b"\n" + body + b"\n"
    body = body.replace(b"\n,", b"\nnan,").replace(b",\n", b",nan\n")
    body = body.replace(b",,", b",nan,").replace(b",,", b",nan,")
    names = [h.strip() for h in head.decode("utf-8", "replace").split(",")]
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            data = np.loadtxt(io.BytesIO(body), delimiter=",", comments=None, ndmin=2,
                              dtype=np.float64)
    except (ValueError, UserWarning):
        return None
    if data.shape[1] != len(names):
        return None
    return {name: data[:, j] for j, name in enumerate(names)}


def _read_checked(path: str | Path) -> dict[str, np.ndarray]:
    try:
        with open(path, newline="") as fh:
            rows = list(csv.reader(fh))
    except OSError as err:
        raise ColumnsError(f"{path}: cannot read ({err.strerror})") from err
    except (csv.Error, UnicodeDecodeError) as err:
        raise ColumnsError(f"{path}: not a CSV file ({err})") from err
    if not rows:
        raise ColumnsError(f"{path}: empty file")
    header = [h.strip() for h in rows[0]]
    data = np.full((len(rows) - 1, len(header)), np.nan)
    for i, row in enumerate(rows[1:], start=2):
        if len(row) != len(header):
            raise ColumnsError(f"{path}:{i}: {len(row)} fields, the header has {len(header)}")
        for j, cell in enumerate(row):
            cell = cell.strip()
            if cell:
                try:
                    data[i - 2, j] = float(cell)
                except ValueError:
                    raise ColumnsError(f"{path}:{i}: column {header[j]!r}: {cell!r} is not a number"
                                   ) from None
    return {name: data[:, j] for j, name in enumerate(header)}


def write_columns(path: str | Path, cols: dict[str, np.ndarray]) -> None:
    """CSV: integers as integers; floats with 6 significant digits, except epoch timestamps
    (bus times, |x| >= 1e5), which keep their microseconds; NaN as an empty cell. A ``.npz``
    path writes the arrays as they are. A path that cannot be written is an OutputError."""
    with writing(path):
        _write(path, cols)


def _write(path: str | Path, cols: dict[str, np.ndarray]) -> None:
    names = list(cols)
    arrays = [np.asarray(cols[k]) for k in names]
    if Path(path).suffix.lower() == ".npz":
        np.savez(path, **dict(zip(names, arrays)))  # type: ignore[arg-type]
        return
    n = len(arrays[0]) if arrays else 0
    with open(path, "w", newline="") as fh:
        csv.writer(fh).writerow(names)
        if all(_fmt(a) for a in arrays):
            fmt = ",".join(_fmt(a) for a in arrays) + "\n"  # type: ignore[misc]
            table = np.column_stack([a.astype(np.float64) for a in arrays]) if arrays else None
            for start in range(0, n, BLOCK):
                rows = table[start:start + BLOCK].tolist()  # type: ignore[index]
                fh.write("".join([fmt % tuple(r) for r in rows]).replace("nan", ""))
            return
        w = csv.writer(fh)  # a column that mixes magnitudes: formatted value by value
        for i in range(n):
            w.writerow(["" if isinstance(x, float) and math.isnan(x) else
                        (repr(int(x)) if a.dtype.kind in "iu" else _number(x))
                        for a, x in ((a, a[i].item()) for a in arrays)])


def _fmt(a: np.ndarray) -> str | None:
    """One printf format for a whole column, or None if its values need different ones."""
    if a.dtype.kind in "iub":
        return "%d" if a.size == 0 or np.max(np.abs(a)) < 2**53 else None  # exact as float
    with contextlib.suppress(ValueError, TypeError):
        big = np.abs(a[np.isfinite(a)]) >= 1e5
        if not big.any():
            return "%.6g"
        if big.all():
            return "%.6f"
    return None


def _number(x: float) -> str:
    # 6 significant digits, but epoch timestamps (bus times) keep their microseconds
    return f"{x:.6f}" if abs(x) >= 1e5 else f"{x:.6g}"


def append_columns(fh: IO[str], cols: dict[str, np.ndarray]) -> None:
    """Rows of columns appended to an open CSV file, formatted by whole columns (the estimate
    writer's CSV: ten times faster than a format per value). Each column has a fixed count of
    decimals: ``t`` and ``t_bus`` 6 (microseconds), integers none, others the fewest that keep
    7 significant digits of the chunk's largest value (at most 9); NaN is an empty cell."""
    fh.write(format_rows(cols).decode("ascii"))


def _decimals(name: str, a: np.ndarray) -> int:
    if a.dtype.kind in "iub":
        return 0
    finite = a[np.isfinite(a)]
    biggest = float(np.max(np.abs(finite))) if finite.size else 0.0
    if name in ("t", "t_bus"):
        d = 6
    elif biggest == 0.0 or bool(np.all(finite == np.rint(finite))):
        d = 0
    else:
        d = int(np.clip(6 - math.floor(math.log10(biggest)), 0, 9))
    while d and biggest * 10.0**d >= 2.0**62:
        d -= 1
    if biggest >= 2.0**62:
        raise ValueError(f"column {name!r}: {biggest:g} is too large for the CSV formatter")
    return d


def format_rows(cols: dict[str, np.ndarray]) -> bytes:
    """The CSV rows of columns (no header), by the compiled formatter when it was built."""
    arrays = [np.asarray(a) for a in cols.values()]
    n = len(arrays[0]) if arrays else 0
    if not n:
        return b""
    decimals = [_decimals(k, a) for k, a in zip(cols, arrays)]
    if _CSVFMT is None:
        return _format_rows_numpy(arrays, decimals)
    data = np.ascontiguousarray(np.stack([a.astype(np.float64, copy=False) for a in arrays]))
    dec = np.array(decimals, dtype=np.int32)
    out = np.empty(n * (len(arrays) * 22 + 1), dtype=np.uint8)
    size = _CSVFMT.csv_format(data.ctypes.data, len(arrays), n, dec.ctypes.data,
                              out.ctypes.data)
    return out[:size].tobytes()


def _format_rows_numpy(arrays: list[np.ndarray], decimals: list[int]) -> bytes:
    n = len(arrays[0])
    sep = np.full((n, 1), ord(","), dtype=np.uint8)
    end = np.full((n, 1), ord("\n"), dtype=np.uint8)
    parts, keeps = [], []
    for k, (a, d) in enumerate(zip(arrays, decimals)):
        chars, keep = _format_cells(a, d)
        parts += [chars, sep if k < len(arrays) - 1 else end]
        keeps += [keep, np.ones((n, 1), dtype=bool)]
    return np.concatenate(parts, axis=1)[np.concatenate(keeps, axis=1)].tobytes()


def _format_cells(a: np.ndarray, d: int) -> tuple[np.ndarray, np.ndarray]:
    """A column as a character matrix (rows, width) and the mask of the characters to keep:
    csv_format's characters (``_csvfmt.c``), by whole arrays."""
    n = len(a)
    finite = np.isfinite(a) if a.dtype.kind == "f" else np.ones(n, dtype=bool)
    x = np.where(finite, a, 0).astype(np.float64)
    scaled = np.rint(np.abs(x) * 10.0**d).astype(np.uint64)
    ndig = max(len(str(int(scaled.max()))), d + 1)
    digits = np.empty((n, ndig), dtype=np.uint8)
    rest = scaled.copy()
    for j in range(ndig - 1, -1, -1):
        digits[:, j] = rest % 10 + ord("0")
        rest //= 10
    whole = ndig - d  # digits before the point; the leading zeros but the last are dropped
    lead = np.cumsum(digits[:, :whole - 1] != ord("0"), axis=1) > 0
    keep_digits = np.concatenate([lead, np.ones((n, ndig - whole + 1), dtype=bool)], axis=1)
    sign = np.full((n, 1), ord("-"), dtype=np.uint8)
    negative = ((x < 0) & (scaled != 0))[:, None]
    if d:
        chars = np.concatenate([sign, digits[:, :whole], np.full((n, 1), ord("."), np.uint8),
                                digits[:, whole:]], axis=1)
        keep = np.concatenate([negative, keep_digits[:, :whole], np.ones((n, 1), bool),
                               keep_digits[:, whole:]], axis=1)
    else:
        chars = np.concatenate([sign, digits], axis=1)
        keep = np.concatenate([negative, keep_digits], axis=1)
    keep &= finite[:, None]
    return chars, keep


def _load_formatter() -> ctypes.CDLL | None:
    """The compiled formatter, or None (the numpy one then formats: the same characters)."""
    lib, _ = build_id.load("offline/_csvfmt")
    if lib is not None:
        lib.csv_format.restype = ctypes.c_int64
        lib.csv_format.argtypes = [ctypes.c_void_p, ctypes.c_int64, ctypes.c_int64,
                                   ctypes.c_void_p, ctypes.c_void_p]
    return lib


_CSVFMT = _load_formatter()
