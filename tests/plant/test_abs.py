"""The bench ECU's ABS cycles as its scenarios say: through and past the peak, a few Hz."""

import itertools

import numpy as np
import pytest

from firmware_sim.abs import Phase
from firmware_sim.scenario import load_scenario
from firmware_sim.simulate import Simulation
from tireobs_can.core.tire import SURFACES, peak_slip


@pytest.mark.parametrize("name, surface", [("abs_cycling", "dry"), ("wet_abs", "wet")])
def test_the_abs_scenarios_cycle_through_and_past_the_peak(name, surface):
    sc = load_scenario(name)
    sim = Simulation(sc)
    rows = [(s.t, s.v, s.slip[0], s.force[0], int(sim.abs.phase[0])) for s in sim]
    t, v, slip, force, phase = map(np.array, zip(*rows, strict=True))
    cycling = v > sc.abs.cut_out_speed
    # a cycle's first dump comes from the hold (later pulses of the same dump from RECOVER)
    dumps = np.flatnonzero((phase[1:] == Phase.DUMP) & (phase[:-1] == Phase.HOLD) & cycling[1:])
    span = t[dumps[-1]] - t[dumps[0]]
    assert len(dumps) >= 8 and 2.0 <= (len(dumps) - 1) / span <= 12.0  # cycles per second
    # every cycle passes the peak, and between dumps the wheel comes back to stable slip
    tire = SURFACES[surface]
    for a, b in itertools.pairwise(dumps):
        assert slip[a:b].min() < peak_slip(tire), t[a]
        assert slip[a:b].max() > sc.abs.reapply_slip - 0.02, t[a]
    assert np.max(np.abs(force[cycling])) > 0.97 * tire.D * sc.vehicle.normal_load
