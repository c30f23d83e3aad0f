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


VM_TESTS = ("tests/vcan/test_vcan.py::test_vcan_in_vm", "tests/systemd/")


def pytest_collection_modifyitems(config, items):
    """Under pytest-xdist (``-n 2 --dist loadgroup``, the README's command): a file's tests
    stay on one worker, so that its module fixtures are made once; the two VM boots go first
    and one after the other on one worker (each VM uses the machine's cores), the rest of the
    suite on the other worker meanwhile."""
    def vm(item) -> bool:
        return any(item.nodeid.startswith(p) for p in VM_TESTS)

    for item in items:
        item.add_marker(pytest.mark.xdist_group("vm" if vm(item) else item.nodeid.split("::")[0]))
    items.sort(key=lambda item: not vm(item))  # stable: the rest keeps its order
