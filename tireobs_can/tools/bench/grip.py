"""How well the road's grip is known: the replay's mu columns against the plant's peak (pure).

Scored on the wheel samples after ``settle``: the share of each state, mu_max's error where
MEASURED, the truth inside the interval where ESTIMATED, the intervals no wider than 0.3 among
the braking or traction samples, the surface class's misclassification, and the time from a
road change to an estimate that holds the new road's peak (counted from the first sample the
wheel is excited on the new road).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from tireobs_can.core.friction import MuState, surface_of
from tireobs_can.core.vehicle import WHEELS

EXCITED = 0.05  # |F| of Fz: a braking or traction sample
NARROW = 0.3  # an interval this wide or less is narrow
MEASURED_TOL = 0.05  # the target of a MEASURED mu_max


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
    jump_delay: float  # s, the longest from a road change's excitation to a right estimate
    jumps: int  # road changes under an excited wheel


def grip_score(est: dict[str, np.ndarray], truth: dict[str, np.ndarray], normal_load: float,
               settle: float = 0.5) -> GripScore:
    t = est["t"]
    after = t >= settle
    st, err, inside, narrow, excited, cls, cls_ok = [], [], [], [], [], [], []
    delays: list[float] = []
    for w in WHEELS:
        state = est[f"mu_state_{w}"].astype(int)
        mu_max, lo, hi = est[f"mu_max_{w}"], est[f"mu_max_lo_{w}"], est[f"mu_max_hi_{w}"]
        peak = truth[f"mu_true_{w}"]
        exc = np.abs(truth[f"F_true_{w}"]) > EXCITED * normal_load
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
        cls_ok.append(np.array([surface_of(p, p) for p in peak[c]], dtype=int) == surface[c])
        for j in np.nonzero(np.diff(peak) != 0.0)[0] + 1:
            if t[j] < settle:
                continue
            later = np.nonzero(exc[j:])[0]
            if not len(later):
                continue
            k0 = j + later[0]
            end = np.nonzero(np.diff(peak[k0:]) != 0.0)[0]
            k1 = k0 + (end[0] + 1 if len(end) else len(peak) - k0)
            right = np.nonzero(holds[k0:k1])[0]
            delays.append(float(t[k0 + right[0]] - t[k0]) if len(right) else math.inf)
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
        jump_delay=max(delays) if delays else math.nan,
        jumps=len(delays))
