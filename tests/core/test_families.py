"""A generated family of cases (firmware_sim.family: torque and pressure profiles, roads, wheels,
sensors, input periods 1-50 ms with jitter, the observer's mass, inertia and radius off), each
member on the bus at its own rate and scored against the plant's truth
(tireobs_can.tools.bench.families; docs/accuracy.md#generated-families).

The issue's property, that no member has more than 0.2 % of its samples VALID and wrong, does
not hold yet: it is a strict xfail that prints the worst members, each with the one command
that reproduces it. What holds is tested as measured, so a change that makes VALID less honest
over the family fails here."""

from __future__ import annotations

import numpy as np
import pytest

import firmware_sim.family as generator
from firmware_sim.family import BY_GRIP, RAMP, family
from tireobs_can.tools.bench.families import (
    FALSE_VALID_LIMIT,
    MemberScore,
    pool_grip,
    score_family,
    worst,
)

SEED, MEMBERS = 1, 300
# measured on this family (kernel; the float reference within a member): 9 members over the
# limit, a mean share VALID and wrong of 0.022 %, VALID on a median 79.8 % of the observable
# samples; the bounds leave a little room for a change that trades one member for another
MEMBERS_OVER = 11
MEAN_FALSE_VALID = 0.0004
MEDIAN_COVERAGE = 0.79


@pytest.fixture(scope="module")
def scores() -> list[MemberScore]:
    return score_family(family(SEED, MEMBERS))


def _report(scores: list[MemberScore], n: int = 10) -> str:
    return "\n".join(f"{s.line()}\n    {s.command}" for s in worst(scores, n))


def test_the_family_draws_slow_road_changes_aside_from_the_rest(monkeypatch):
    """Some members' one road turns into the next surface up or down over 0.3-1.5 s (a road
    drying, a film of water); their draws come from a stream of their own, so every other
    member is the one drawn without them."""
    members = family(SEED, MEMBERS)
    slow = [m for m in members if any(c.ramp > 0.0 for c in m.scenario.road)]
    assert 0.05 * MEMBERS <= len(slow) <= 0.2 * MEMBERS
    for m in slow:
        first, change = m.scenario.road[0], m.scenario.road[-1]
        assert abs(BY_GRIP.index(first.surface) - BY_GRIP.index(change.surface)) == 1
        assert RAMP[0] <= change.ramp <= RAMP[1] and "~>" in m.label
    monkeypatch.setattr(generator, "SLOW_SHARE", 0.0)
    assert all(generator.member(SEED, m.index) == m for m in members if m not in slow)


def test_every_member_scored_and_every_estimate_finite(scores):
    assert [s.member.index for s in scores] == list(range(MEMBERS))
    assert all(s.samples > 0 for s in scores)
    bad = [s.command for s in scores if not s.finite]
    assert not bad, f"estimates not finite: {bad}"


def test_the_family_is_no_less_honest_than_measured(scores):
    over = [s for s in scores if s.false_valid > FALSE_VALID_LIMIT]
    mean = float(np.mean([s.false_valid for s in scores]))
    coverage = float(np.nanmedian([s.coverage for s in scores]))
    assert len(over) <= MEMBERS_OVER and mean <= MEAN_FALSE_VALID, \
        f"{len(over)} members over, mean {100 * mean:.3f} %:\n{_report(scores)}"
    assert coverage >= MEDIAN_COVERAGE


def test_the_roads_grip_over_the_family_holds_the_peak_where_it_says_it_knows(scores):
    """The grip's promises pooled over the members (docs/accuracy.md#the-roads-grip): the
    plant's peak inside the interval on >= 95 % of the ESTIMATED samples (measured 95.1 %:
    the slow road changes' are the hardest), a MEASURED mu_max within 0.05 of it on all but a
    few road changes (measured 0.9 %), the surface class right on >= 95 % of the classified
    samples (measured 98.5 %), and on the mild braking or traction samples (to 0.4 Fz, where
    Mueller et al. classify with 20 % wrong) classified on a few (measured 9.2 %) and wrong on
    <= 5 % of those (2.0 %); the old road's estimate known and wrong no longer than the
    recent-misfit test takes after a jump (measured 0.20 s)."""
    p = pool_grip(scores)
    assert p.known - p.measured > 0.05 and p.measured > 0 and p.classified > 0
    assert p.inside >= 0.95
    assert p.measured_wrong <= 0.01
    assert p.misclassified <= 0.05
    assert p.mild_classified > 0.02 and p.mild_wrong <= 0.05
    assert p.jumps > 50 and p.wrong_after_jump <= 0.3


@pytest.mark.xfail(strict=True, reason="9 members of 300 over 0.2 % VALID and wrong: the "
                   "speed with no free wheel (a mass or radius off), road changes, the peak, "
                   "a torque frame's first flank unseen (docs/accuracy.md#generated-families)")
def test_no_member_is_valid_and_wrong_on_more_than_0_2_percent_of_its_samples(scores):
    over = [s for s in scores if s.false_valid > FALSE_VALID_LIMIT]
    assert not over, f"{len(over)} members over:\n{_report(scores)}"


def test_one_member_is_scored_and_plotted_by_its_command(tmp_path, capsys):
    """The command a failure prints scores that member alone, and ``--plot`` draws it as
    scored (a member's plot is how one checks that it does what its label says)."""
    pytest.importorskip("matplotlib")
    from tireobs_can.tools.bench.families import main

    png = tmp_path / "member.png"
    code = main(["--seed", "1", "--member", "175", "--plot", str(png)])
    out = capsys.readouterr().out
    assert "seed 1 member 175: false VALID" in out and f"wrote {png}" in out
    assert code == 1  # (over the limit: an ABS stop onto ice, the jump's first samples)
    assert png.stat().st_size > 10_000 and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(SystemExit):
        main(["--seed", "3", "--plot", str(png)])  # (a family is not one plot)
