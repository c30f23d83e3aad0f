"""Long runs in chunks: the estimates, the decoded logs and the written files of a run fed a
piece at a time are those of the whole run, and the CSV formatter writes what it reads back."""

from __future__ import annotations

import io
import itertools

import can
import numpy as np
import pytest

from tireobs_can.offline import columns
from tireobs_can.offline.candump import write_input_log
from tireobs_can.offline.estimation import StreamEstimator, estimate_columns
from tireobs_can.offline.formats import column_chunks, read_table
from tireobs_can.offline.logs import input_columns, log_chunks, read_log
from tireobs_can.offline.writers import estimate_writer

EDGES = (0, 1, 777, 2000, 2001)


def _chunked(cols: dict[str, np.ndarray], **kw) -> dict[str, np.ndarray]:
    stream = StreamEstimator(**kw)
    n = len(cols["t"])
    edges = [*EDGES, n]
    parts = [stream.feed({k: v[a:b] for k, v in cols.items()})
             for a, b in itertools.pairwise(edges)]
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


@pytest.mark.parametrize("kw", [{}, {"fixed": True}, {"backend": "python"},
                                {"torque": False}])
def test_a_run_in_chunks_is_the_whole_run(scenario_run, kw):
    cols = scenario_run("noisy_dropouts")
    if kw.get("backend") == "python":  # the Python reference is slow: its first second
        cols = {k: v[:2500] for k, v in cols.items()}
    whole = estimate_columns(cols, **kw)
    chunked = _chunked(cols, **kw)
    for k in whole:
        np.testing.assert_array_equal(chunked[k], whole[k], err_msg=k)


def test_time_going_back_across_chunks_is_refused(scenario_run):
    cols = scenario_run("paper_braking")
    stream = StreamEstimator()
    stream.feed({k: v[1000:2000] for k, v in cols.items()})
    with pytest.raises(ValueError, match="non-decreasing"):
        stream.feed({k: v[:1000] for k, v in cols.items()})


def test_a_candump_log_in_small_blocks_with_other_lines_midway(tmp_path, scenario_run):
    """Blocks of 4 KB, and an FD frame and a comment in the middle: the vectorised blocks, then
    python-can from that block on, give the whole log's rows and counts."""
    log = tmp_path / "run.log"
    write_input_log(log, {k: v[:3000] for k, v in scenario_run("abs_cycling").items()})
    lines = log.read_text().splitlines(keepends=True)
    lines.insert(2500, "(1800000002.4999) vcan0 123##1112233\n")
    log.write_text("".join(lines))
    chunks, decoder = log_chunks(log, block=4096, frames=333)
    parts = [c for c, _ in chunks]
    fast = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    slow, inputs = input_columns(read_log(log))
    assert len(parts) > 10
    for k in slow:
        np.testing.assert_array_equal(fast[k], slow[k], err_msg=k)
    assert list(decoder.inputs.rejected) == list(inputs.rejected)
    assert decoder.inputs.lost == inputs.lost and decoder.inputs.other == inputs.other == 1


def test_an_mf4_log_replays_as_its_candump_twin(tmp_path, scenario_run):
    pytest.importorskip("asammdf")
    log = tmp_path / "run.log"
    write_input_log(log, {k: v[:2000] for k, v in scenario_run("paper_braking").items()})
    with can.MF4Writer(str(tmp_path / "run.mf4")) as writer:
        for msg in read_log(log):
            writer.on_message_received(msg)
    a, _ = input_columns(read_log(log))
    b, _ = input_columns(read_log(tmp_path / "run.mf4"))
    np.testing.assert_allclose(b["omega_fl"], a["omega_fl"])
    np.testing.assert_allclose(b["t_bus"], a["t_bus"], atol=1e-6)


@pytest.mark.parametrize("suffix", [".parquet", ".csv", ".npz", ".mf4"])
def test_estimates_written_in_chunks_read_back(tmp_path, scenario_run, suffix):
    if suffix == ".mf4":
        asammdf = pytest.importorskip("asammdf")
    est = estimate_columns(scenario_run("abs_cycling"))
    writer = estimate_writer(tmp_path / f"e{suffix}")
    for a in range(0, len(est["t"]), 1500):
        writer.write({k: v[a:a + 1500] for k, v in est.items()})
    writer.close()
    if suffix == ".mf4":
        mdf = asammdf.MDF(str(tmp_path / "e.mf4"))
        back = {"t": mdf.get("F_hat_fl").timestamps, "F_hat_fl": mdf.get("F_hat_fl").samples,
                "health_fl": mdf.get("health_fl").samples}
        mdf.close()
    else:
        back = read_table(tmp_path / f"e{suffix}")
    assert len(back["t"]) == len(est["t"])
    tol = 5e-7 * np.max(np.abs(est["F_hat_fl"])) if suffix == ".csv" else 0.0
    np.testing.assert_allclose(back["F_hat_fl"], est["F_hat_fl"], atol=tol, rtol=0)
    np.testing.assert_array_equal(back["health_fl"], est["health_fl"])


def test_csv_formatter_compiled_and_numpy_write_the_same(tmp_path):
    rng = np.random.default_rng(5)
    n = 3000
    cols = {"t": np.cumsum(rng.random(n)) * 1e-3, "F": rng.normal(0, 3000, n),
            "h": rng.integers(0, 255, n), "s": rng.normal(0, 0.05, n), "z": np.zeros(n),
            "nan": np.where(rng.random(n) < 0.2, np.nan, rng.normal(0, 30, n)),
            "tiny": -rng.random(n) * 1e-9, "inf": np.where(rng.random(n) < 0.1, np.inf, 1.5)}
    text = columns.format_rows(cols)
    arrays = [np.asarray(v) for v in cols.values()]
    assert text == columns._format_rows_numpy(arrays, [columns._decimals(k, v)
                                                       for k, v in cols.items()])
    fh = io.StringIO()
    fh.write(",".join(cols) + "\n")
    columns.append_columns(fh, cols)
    (tmp_path / "f.csv").write_text(fh.getvalue())
    back = read_table(tmp_path / "f.csv")
    for k, v in cols.items():
        finite = np.isfinite(v)
        assert np.all(np.isnan(back[k][~finite]))
        # 7 significant digits of the column's largest value, at most 9 decimals
        atol = max(5e-7 * float(np.max(np.abs(v[finite]))), 5e-10) if k != "t" else 5e-7
        np.testing.assert_allclose(back[k][finite], v[finite], rtol=0, atol=atol)


def test_csv_chunks_are_the_whole_file(tmp_path, scenario_run):
    cols = scenario_run("mu_jump")
    columns.write_columns(tmp_path / "r.csv", cols)
    whole = read_table(tmp_path / "r.csv")
    parts = list(column_chunks(tmp_path / "r.csv", rows=700))
    assert len(parts) > 3 and parts[-1][1] == 1.0
    assert all(a[1] <= b[1] for a, b in itertools.pairwise(parts))
    for k in whole:
        np.testing.assert_array_equal(np.concatenate([p[0][k] for p in parts]), whole[k])
