"""How well the road's grip is known: the replay's mu columns against the plant's peak (pure).

Scored on the wheel samples after ``settle``: the share of each state, mu_max's error where
MEASURED, the truth inside the interval where ESTIMATED, the intervals no wider than 0.3 among
the braking or traction samples, the surface class's misclassification, and for each jump of
the road (a change of the peak by more than JUMP in one sample; a slow change is scored by the
interval alone): the time to an estimate that holds the new road's peak, counted from the
first sample the wheel is excited on the new road, and how long the old road's estimate stays
known and wrong after it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from tireobs_can.core.friction import MuState, surface_of
from tireobs_can.core.vehicle import WHEELS

EXCITED = 0.05  # |F| of Fz: a braking or traction sample
MILD = 0.4  # |F| of Fz up to which it is mild (Mueller et al.'s stops peak at 3.9 m/s^2)
NARROW = 0.3  # an interval this wide or less is narrow
MEASURED_TOL = 0.05  # the target of a MEASURED mu_max
JUMP = 0.01  # a change of the road's peak by more than this in one sample is a jump
CORRECTED_IN = 0.5  # s: the target from a jump's excitation to a right estimate


@dataclass(frozen=True)
class GripScore:
    samples: int
    unknown: float  # shares of the wheel samples
    estimated: float
    measured: float
    measured_err: float  # max |mu_max - peak| where MEASURED (NaN: none)
    measured_wrong: int  # MEASURED samples off by more than MEASURED_TOL
    inside: float  # of the ESTIMATED samples, the truth within [lo, hi] (NaN: none)
    narrow: float  # of the excited samples, known with an interval <= NARROW
    classified: int  # samples with a surface class
    misclassified: float  # of them, not the truth's class (NaN: none)
    mild: int  # mild braking or traction samples (EXCITED to MILD)
    mild_classified: int  # of them, with a surface class
    mild_wrong: int  # of those, not the truth's class
    # per jump under a wheel excited on the new road: s from that excitation to a right
    # estimate (inf: none before the road's next change or the run's end), and s from the
    # jump until the estimate is no longer known and wrong
    jump_delays: tuple[float, ...]
    jump_wrong: tuple[float, ...]

    @property
    def jumps(self) -> int:
        return len(self.jump_delays)

    @property
    def jump_delay(self) -> float:
        """s, the longest from a jump's excitation to a right estimate (NaN: no jump)."""
        return max(self.jump_delays) if self.jump_delays else math.nan


def grip_score(est: dict[str, np.ndarray], truth: dict[str, np.ndarray], normal_load: float,
               settle: float = 0.5) -> GripScore:
    t = est["t"]
    after = t >= settle
    st, err, inside, narrow, excited, cls, cls_ok = [], [], [], [], [], [], []
    mild = mild_classified = mild_wrong = 0
    delays: list[float] = []
    wrong_for: list[float] = []
    for w in WHEELS:
        state = est[f"mu_state_{w}"].astype(int)
        mu_max, lo, hi = est[f"mu_max_{w}"], est[f"mu_max_lo_{w}"], est[f"mu_max_hi_{w}"]
        peak = truth[f"mu_true_{w}"]
        force = np.abs(truth[f"F_true_{w}"])
        exc = force > EXCITED * normal_load
        mild_w = after & exc & (force <= MILD * normal_load)
        known = state != MuState.UNKNOWN
        holds = known & (lo <= peak) & (peak <= hi)
        st.append(state[after])
        m = after & (state == MuState.MEASURED)
        err.append(np.abs(mu_max - peak)[m])
        e = after & (state == MuState.ESTIMATED)
        inside.append(holds[e])
        narrow.append((known & (hi - lo <= NARROW))[after & exc])
        excited.append(exc[after])
        surface = est[f"surface_{w}"].astype(int)
        c = after & (surface != 0)
        cls.append(surface[c])
        right_class = np.array([surface_of(p, p) for p in peak[c]], dtype=int) == surface[c]
        cls_ok.append(right_class)
        mild += int(mild_w.sum())
        on = mild_w[c]  # (classified and mild)
        mild_classified += int(on.sum())
        mild_wrong += int(np.sum(on & ~right_class))
        jumps = np.nonzero(np.abs(np.diff(peak)) > JUMP)[0] + 1
        for n, j in enumerate(jumps):
            if t[j] < settle:
                continue
            k1 = jumps[n + 1] if n + 1 < len(jumps) else len(peak)
            later = np.nonzero(exc[j:k1])[0]
            if not len(later):
                continue
            k0 = j + later[0]
            right = np.nonzero(holds[k0:k1])[0]
            delays.append(float(t[k0 + right[0]] - t[k0]) if len(right) else math.inf)
            gone = np.nonzero(~(known & ~holds)[j:k1])[0]
            wrong_for.append(float(t[j + gone[0]] - t[j]) if len(gone) else float(t[k1 - 1] - t[j]))
    states = np.concatenate(st)
    errs, ins, cl = np.concatenate(err), np.concatenate(inside), np.concatenate(cls)
    ok = np.concatenate(cls_ok)
    return GripScore(
        samples=len(states),
        unknown=float(np.mean(states == MuState.UNKNOWN)),
        estimated=float(np.mean(states == MuState.ESTIMATED)),
        measured=float(np.mean(states == MuState.MEASURED)),
        measured_err=float(errs.max()) if errs.size else math.nan,
        measured_wrong=int(np.sum(errs > MEASURED_TOL)),
        inside=float(np.mean(ins)) if ins.size else math.nan,
        narrow=float(np.mean(np.concatenate(narrow))) if np.concatenate(excited).any()
        else math.nan,
        classified=len(cl),
        misclassified=float(np.mean(~ok)) if ok.size else math.nan,
        mild=mild, mild_classified=mild_classified, mild_wrong=mild_wrong,
        jump_delays=tuple(delays),
        jump_wrong=tuple(wrong_for))
