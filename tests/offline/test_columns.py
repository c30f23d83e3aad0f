"""Column files: the fast CSV path reads and writes exactly what the cell-by-cell one does."""

from __future__ import annotations

import numpy as np
import pytest

from tireobs_can.errors import ColumnsError
from tireobs_can.offline.columns import _read_checked, read_columns, write_columns


def _cols(n: int = 500) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(3)
    x = rng.normal(0, 300, n)
    x[::7] = np.nan  # lost samples: empty cells, first column too
    t = np.arange(n) * 1e-3
    t[0] = np.nan
    return {"t": t, "force": x, "tiny": rng.normal(0, 1e-7, n),
            "t_bus": 1.797e9 + np.arange(n) * 1e-3, "health": rng.integers(0, 64, n),
            "last": np.where(np.arange(n) % 5 == 0, np.nan, 1.0)}


def test_csv_round_trip_fast_equals_checked(tmp_path):
    path = tmp_path / "a.csv"
    cols = _cols()
    write_columns(path, cols)
    fast, slow = read_columns(path), _read_checked(path)
    assert fast.keys() == slow.keys() == cols.keys()
    for k in cols:
        assert np.array_equal(fast[k], slow[k], equal_nan=True), k
        np.testing.assert_allclose(fast[k], cols[k], rtol=1e-5, atol=1e-6)  # 6 digits
    assert fast["t_bus"][1] - fast["t_bus"][0] == pytest.approx(1e-3, abs=1e-6)  # us kept
    text = path.read_text().splitlines()
    assert text[1].startswith(",")  # NaN in the first column is an empty cell
    assert text[1].endswith(",")


def test_mixed_magnitude_column_keeps_per_value_format(tmp_path):
    path = tmp_path / "m.csv"
    write_columns(path, {"x": np.array([1.23456789, 123456.789])})
    assert path.read_text().splitlines()[1:] == ["1.23457", "123456.789000"]


def test_bad_cell_is_reported_by_line_and_column(tmp_path):
    path = tmp_path / "bad.csv"
    path.write_text("t,omega\n0,1\n1,\n2,abc\n")
    with pytest.raises(ColumnsError, match=r"bad.csv:4: column 'omega': 'abc'"):
        read_columns(path)


def test_npz_round_trip_and_errors(tmp_path):
    cols = _cols()
    write_columns(tmp_path / "a.npz", cols)
    back = read_columns(tmp_path / "a.npz")
    for k in cols:
        assert np.array_equal(back[k], cols[k], equal_nan=True), k
    np.savez(tmp_path / "bad.npz", t=np.zeros((3, 2)))
    with pytest.raises(ColumnsError, match="1-D arrays"):
        read_columns(tmp_path / "bad.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(ColumnsError, match="not a readable"):
        read_columns(tmp_path / "junk.npz")
