"""The replay of recorded columns: inputs at their own rates are held between their samples."""

from __future__ import annotations

import numpy as np
import pytest

from firmware_sim.scenario import load_scenario
from firmware_sim.simulate import run
from tireobs_can.offline.estimation import estimate_columns, held
from tireobs_can.offline.scoring import score


def test_held_keeps_the_last_value_and_starts_at_zero():
    col = np.array([np.nan, 1.0, np.nan, np.nan, 3.0, np.nan])
    assert held(col).tolist() == [0.0, 1.0, 1.0, 1.0, 3.0, 3.0]


def test_brake_pressure_every_20_ms_is_held_not_zeroed():
    """The paper's run with its pressures present only every 20 ms: holding them gives the same
    accuracy as the full columns; reading a missing pressure as 0 bar (no brake) did not."""
    sc = load_scenario("paper_braking")
    cols = run(sc)
    sparse = dict(cols)
    missing = np.arange(len(cols["t"])) % 20 != 0
    for w in ("fl", "fr", "rl", "rr"):
        p = cols[f"brake_pressure_{w}"].copy()
        p[missing] = np.nan
        sparse[f"brake_pressure_{w}"] = p
    full = score(estimate_columns(cols), cols)
    held_run = score(estimate_columns(sparse), cols)
    assert held_run.f_rmse < full.f_rmse + 20.0
    assert held_run.v_rmse == pytest.approx(full.v_rmse, abs=0.05)
