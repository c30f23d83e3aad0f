from __future__ import annotations

from functools import cache

import numpy as np
import pytest

from firmware_sim.scenario import load_scenario
from firmware_sim.simulate import run


@cache
def _run(name: str) -> dict[str, np.ndarray]:
    return run(load_scenario(name))


@pytest.fixture(scope="session")
def scenario_run():
    """Simulated columns of a shipped scenario (cached: each scenario is simulated once)."""
    return _run
