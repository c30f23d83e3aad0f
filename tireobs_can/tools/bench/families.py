"""What VALID is worth over a generated family of cases (firmware_sim.family).

Each member's plant run (stepped in batches) goes on the bus at the member's input period and
jitter, through the estimator with the member's model errors, and is scored against the truth:
the share of its wheel samples VALID and wrong (the force off by more than 10 % of the wheel
load, or the speed by more than 1 m/s), and the share of the samples where the force is
observable that are VALID.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, replace

import numpy as np

from firmware_sim.family import Member, batches
from firmware_sim.simulate import run_batch
from tireobs_can.core.estimator import Backend
from tireobs_can.core.params import ObserverParams
from tireobs_can.core.tire import SURFACES, peak_slip
from tireobs_can.core.types import Health
from tireobs_can.core.vehicle import WHEELS
from tireobs_can.offline.estimation import estimate_columns
from tireobs_can.tools.bench.grip import CORRECTED_IN, MEASURED_TOL, GripScore, grip_score
from tireobs_can.tools.bench.rates import FORCE_BOUND, SPEED_BOUND, as_on_the_bus

SETTLE = 0.5  # s: samples before are not scored
FALSE_VALID_LIMIT = 0.002  # share of a member's samples VALID and wrong: the target
OBSERVABLE_SPEED = 3.0  # m/s: slower, the force is not asked for
# the peak slip of each surface, by its peak friction (the truth's mu column)
_PEAK_SLIP = {m.D: abs(peak_slip(m)) for m in SURFACES.values()}


@dataclass(frozen=True)
class MemberScore:
    member: Member
    false_valid: float  # share of the scored wheel samples VALID and wrong
    coverage: float  # share of the observable wheel samples that are VALID (nan: none)
    f_rmse: float  # N, every scored wheel sample
    f_rmse_valid: float  # N, the VALID ones (nan: none)
    v_rmse: float  # m/s
    samples: int  # the scored wheel samples (the false-valid share's denominator)
    finite: bool  # every estimate of the run (speed, forces) a finite number
    grip: GripScore  # the road's grip against the plant's peak (tools/bench/grip.py)

    @property
    def command(self) -> str:
        """The one command that scores this member alone."""
        return (f"python -m tireobs_can.tools.bench.families --seed {self.member.seed} "
                f"--member {self.member.index}")

    def line(self) -> str:
        m = self.member
        return (f"seed {m.seed} member {m.index}: false VALID {100 * self.false_valid:.2f} %, "
                f"VALID {100 * self.coverage:.0f} % of observable, F RMSE {self.f_rmse:.0f} N "
                f"({self.f_rmse_valid:.0f} N VALID), v {self.v_rmse:.2f} m/s; {m.label}")


def observer_params(m: Member) -> ObserverParams:
    """The default observer with the member's model errors (factors on the car's values)."""
    p = ObserverParams()
    return replace(p, **{k: getattr(p, k) * f for k, f in m.model_error.items()})


def observable(cols: dict[str, np.ndarray], w: str) -> np.ndarray:
    """Where the wheel's force is observable: rolling, on the stable side of its road's peak."""
    return ((cols["t"] >= SETTLE) & (cols["v_true"] >= OBSERVABLE_SPEED)
            & (np.abs(cols[f"slip_true_{w}"]) <= _peak(cols, w)))


def _peak(cols: dict[str, np.ndarray], w: str) -> np.ndarray:
    """The peak slip of the wheel's road at each sample."""
    return np.vectorize(lambda d: _PEAK_SLIP.get(float(d), 0.1))(cols[f"mu_true_{w}"])


@dataclass(frozen=True)
class _Wheel:
    """One wheel of a scored member: masks over the run's rows, and the force's error."""

    after: np.ndarray  # scored: a wheel-speed sample after SETTLE
    ok: np.ndarray  # VALID
    wrong: np.ndarray  # the force off by FORCE_BOUND of the load, or the speed by SPEED_BOUND
    f_err: np.ndarray  # N, |F^ - F|


def _estimated(m: Member, cols: dict[str, np.ndarray], backend: Backend = "auto"
               ) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """The member's plant run on the bus at its rate and jitter, and its estimates with the
    member's model errors: (bus columns, estimate columns)."""
    bus = as_on_the_bus(cols, m.period, m.jitter, m.scenario.seed, m.together)
    return bus, estimate_columns(bus, observer_params(m), m.scenario.brake_gain,
                                 backend=backend)


def _scored(m: Member, cols: dict[str, np.ndarray], backend: Backend
            ) -> tuple[np.ndarray, dict[str, _Wheel], bool, GripScore]:
    """The member on the bus, estimated: the speed's error (m/s, signed), each wheel's,
    whether every estimate is finite, and the grip's score."""
    bus, est = _estimated(m, cols, backend)
    v_err = est["v_hat"] - cols["v_true"]
    speed_off = np.abs(v_err) > SPEED_BOUND
    bound = FORCE_BOUND * m.scenario.vehicle.normal_load
    wheels = {}
    for w in WHEELS:
        f_err = np.abs(est[f"F_hat_{w}"] - cols[f"F_true_{w}"])
        wheels[w] = _Wheel((cols["t"] >= SETTLE) & np.isfinite(bus[f"omega_{w}"]),
                           (est[f"health_{w}"].astype(np.int64) & Health.VALID) != 0,
                           (f_err > bound) | speed_off, f_err)
    finite = all(bool(np.all(np.isfinite(est[k])))
                 for k in ("v_hat", *(f"F_hat_{w}" for w in WHEELS)))
    return v_err, wheels, finite, grip_score(est, cols, m.scenario.vehicle.normal_load, SETTLE)


def score_member(m: Member, cols: dict[str, np.ndarray], backend: Backend = "auto"
                 ) -> MemberScore:
    """The member's scores at the instants its wheel speeds arrive (what VALID claims: the
    estimate corrected with a sample; between two, it is a prediction with the held torque)."""
    v_err, wheels, finite, grip = _scored(m, cols, backend)
    false = valid_obs = obs = 0
    sq, sq_valid = [], []
    n = 0
    for w, s in wheels.items():
        n += int(s.after.sum())
        false += int(np.sum(s.ok & s.wrong & s.after))
        o = observable(cols, w) & s.after
        obs += int(o.sum())
        valid_obs += int(np.sum(o & s.ok))
        sq.append(s.f_err[s.after] ** 2)
        sq_valid.append(s.f_err[s.after & s.ok] ** 2)
    valid_sq = np.concatenate(sq_valid)
    return MemberScore(m, false / n, valid_obs / obs if obs else float("nan"),
                       float(np.sqrt(np.mean(np.concatenate(sq)))),
                       float(np.sqrt(np.mean(valid_sq))) if valid_sq.size else float("nan"),
                       float(np.sqrt(np.mean(v_err[cols["t"] >= SETTLE] ** 2))), n, finite,
                       grip)


ROAD_CHANGE_TIME = 0.3  # s after a road change whose wrong samples it takes the blame for
WRONG_CLASSES = ("speed", "road change", "past peak", "near peak", "elsewhere")


def wrong_by_class(m: Member, cols: dict[str, np.ndarray], backend: Backend = "auto"
                   ) -> dict[str, int]:
    """The member's samples VALID and wrong, by where they fall: the speed off (whatever the
    force), within ROAD_CHANGE_TIME of a change of the wheel's road, past the road's peak slip,
    beyond 0.6 of it, elsewhere (the stable side: the input's or the monitor's share)."""
    v_err, wheels, _, _ = _scored(m, cols, backend)
    t = cols["t"]
    counts = dict.fromkeys(WRONG_CLASSES, 0)
    speed_off = np.abs(v_err) > SPEED_BOUND
    for w, s in wheels.items():
        bad = s.after & s.ok & s.wrong
        road = np.zeros_like(bad)
        for c in m.scenario.road:
            if c.t > 0.0 and w in c.wheels:
                road |= (t >= c.t) & (t < c.t + ROAD_CHANGE_TIME)
        peak = _peak(cols, w)
        slip = np.abs(cols[f"slip_true_{w}"])
        left = bad.copy()
        for name, where in (("speed", speed_off), ("road change", road),
                            ("past peak", slip > peak), ("near peak", slip > 0.6 * peak),
                            ("elsewhere", left)):
            hit = left & where
            counts[name] += int(hit.sum())
            left &= ~hit
    return counts


def score_family(members: Iterable[Member], batch: int = 100,
                 progress: Callable[[int], None] | None = None, backend: Backend = "auto"
                 ) -> list[MemberScore]:
    """Every member's score, the plant stepped ``batch`` cars at a time."""
    out: list[MemberScore] = []
    for group in batches(list(members)):
        for i in range(0, len(group), batch):
            chunk = group[i:i + batch]
            for m, cols in zip(chunk, run_batch([m.scenario for m in chunk]), strict=True):
                out.append(score_member(m, cols, backend))
            if progress is not None:
                progress(len(chunk))
    return sorted(out, key=lambda s: (s.member.index))


def plot_member(m: Member, path: str) -> None:
    """The member as scored (on the bus at its rate, its model errors), against the truth:
    what its label says it does, and where VALID is (offline.plot.plot_run)."""
    from tireobs_can.offline.plot import plot_run

    cols = run_batch([m.scenario])[0]
    plot_run(_estimated(m, cols)[1], cols, path, f"seed {m.seed} member {m.index}: {m.label}")


@dataclass(frozen=True)
class GripPool:
    """The family's grip, pooled over its members' wheel samples."""

    known: float  # share of the wheel samples ESTIMATED or MEASURED
    measured: float  # share MEASURED
    inside: float  # of the ESTIMATED samples, the truth within the interval (NaN: none)
    members_below: int  # members whose ESTIMATED samples hold the truth on < 95 %
    measured_err: float  # the largest MEASURED error (NaN: none)
    measured_wrong: float  # of the MEASURED samples, off by more than MEASURED_TOL (NaN: none)
    classified: int  # samples with a surface class
    misclassified: float  # of them, not the truth's (NaN: none)
    mild_classified: float  # of the mild braking or traction samples, classified (NaN: none)
    mild_wrong: float  # of those, not the truth's class (NaN: none)
    jumps: int  # road jumps under a wheel excited on the new road
    corrected: float  # of them, a right estimate within CORRECTED_IN of that (NaN: none)
    wrong_after_jump: float  # s, the longest an old road's estimate stayed known and wrong


def pool_grip(scores: list[MemberScore]) -> GripPool:
    g = [s.grip for s in scores]
    n = sum(x.samples for x in g)
    est = sum(x.estimated * x.samples for x in g)
    measured = sum(x.measured * x.samples for x in g)
    classified = sum(x.classified for x in g)
    errs = [x.measured_err for x in g if x.measured]
    mild, mild_cls = sum(x.mild for x in g), sum(x.mild_classified for x in g)
    delays = [d for x in g for d in x.jump_delays]
    lingers = [d for x in g for d in x.jump_wrong]
    return GripPool(
        known=sum((1 - x.unknown) * x.samples for x in g) / n,
        measured=measured / n,
        inside=sum(x.inside * x.estimated * x.samples for x in g if x.estimated) / est
        if est else math.nan,
        members_below=sum(1 for x in g if x.estimated and x.inside < 0.95),
        measured_err=max(errs) if errs else math.nan,
        measured_wrong=sum(x.measured_wrong for x in g) / measured if measured else math.nan,
        classified=classified,
        misclassified=sum(x.misclassified * x.classified for x in g if x.classified) / classified
        if classified else math.nan,
        mild_classified=mild_cls / mild if mild else math.nan,
        mild_wrong=sum(x.mild_wrong for x in g) / mild_cls if mild_cls else math.nan,
        jumps=len(delays),
        corrected=float(np.mean(np.array(delays) <= CORRECTED_IN)) if delays else math.nan,
        wrong_after_jump=max(lingers, default=0.0))


def grip_line(scores: list[MemberScore]) -> str:
    """The family's grip, pooled over its members' wheel samples, on one line."""
    p = pool_grip(scores)
    return (f"grip: known on {100 * p.known:.0f} % of the wheel samples (MEASURED "
            f"{100 * p.measured:.1f} %); ESTIMATED holds the peak on {100 * p.inside:.1f} % "
            f"({p.members_below} members below 95 %); MEASURED error at most "
            f"{p.measured_err:.3f}, above {MEASURED_TOL:g} on {100 * p.measured_wrong:.1f} % of "
            f"them; class wrong on {100 * p.misclassified:.1f} % of {p.classified} classified "
            f"samples (mild braking or traction: classified on {100 * p.mild_classified:.1f} %, "
            f"wrong on {100 * p.mild_wrong:.1f} % of those); {p.jumps} road jumps: corrected "
            f"within {CORRECTED_IN:g} s on "
            f"{100 * p.corrected:.0f} %, an old road's estimate known and wrong at most "
            f"{p.wrong_after_jump:.2f} s")


def worst(scores: Iterable[MemberScore], n: int) -> list[MemberScore]:
    """The ``n`` members with the largest share of samples VALID and wrong, worst first."""
    return sorted(scores, key=lambda s: -s.false_valid)[:n]


__all__ = [
    "WRONG_CLASSES",
    "GripPool",
    "MemberScore",
    "observable",
    "observer_params",
    "plot_member",
    "pool_grip",
    "score_family",
    "score_member",
    "worst",
    "wrong_by_class",
]


def main(argv: list[str] | None = None) -> int:
    """Score a family and print its worst members, each reproducible by ``--member``."""
    import argparse

    from firmware_sim.family import family, member

    ap = argparse.ArgumentParser(prog="python -m tireobs_can.tools.bench.families",
                                 description=__doc__)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--members", type=int, default=300)
    ap.add_argument("--member", type=int, help="score this member of the family alone")
    ap.add_argument("--worst", type=int, default=10, help="members to print")
    ap.add_argument("--why", action="store_true",
                    help="count the VALID and wrong samples of the members over the limit by "
                         "where they fall (speed off, road change, at the peak, elsewhere)")
    ap.add_argument("--plot", metavar="PNG",
                    help="with --member: its wheel speeds, speed and forces, as estimated on "
                         "the bus against the plant's truth, shaded where not VALID (needs "
                         "matplotlib)")
    args = ap.parse_args(argv)
    if args.plot and args.member is None:
        ap.error("--plot needs --member")
    members = ([member(args.seed, args.member)] if args.member is not None
               else family(args.seed, args.members))
    scores = score_family(members)
    over = [s for s in scores if s.false_valid > FALSE_VALID_LIMIT]
    cov = np.array([s.coverage for s in scores])
    print(f"family {args.seed}, {len(scores)} members: {len(over)} over "
          f"{100 * FALSE_VALID_LIMIT:.1f} % false VALID (worst "
          f"{100 * max(s.false_valid for s in scores):.2f} %); VALID of observable median "
          f"{100 * np.nanmedian(cov):.0f} %, {int(np.sum(cov < 0.8))} members below 80 %")
    for s in worst(scores, args.worst):
        print("  " + s.line())
    print(grip_line(scores))
    if args.plot:
        plot_member(members[0], args.plot)
        print(f"wrote {args.plot}")
    if args.why and over:
        total = dict.fromkeys(WRONG_CLASSES, 0)
        worst_class = dict.fromkeys(WRONG_CLASSES, 0)
        for s in over:  # (each simulated again: the family is not kept)
            counts = wrong_by_class(s.member, run_batch([s.member.scenario])[0])
            for k, c in counts.items():
                total[k] += c
            worst_class[max(counts, key=lambda k: counts[k])] += 1
        print(f"the {len(over)} members over, by where their VALID and wrong samples fall "
              "(samples; members where the class is the largest):")
        for k in WRONG_CLASSES:
            print(f"  {k}: {total[k]} samples, {worst_class[k]} members")
    return 1 if over else 0


if __name__ == "__main__":
    raise SystemExit(main())
