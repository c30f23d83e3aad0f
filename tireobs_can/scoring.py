"""Accuracy of estimates against the plant's truth (pure)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Accuracy:
    f_rmse: float  # N, after the settle time, over all wheels
    f_max: float  # N
    v_rmse: float  # m/s, fused speed
    v_max: float  # m/s
    t_band: float  # s: from then on every |F error| <= 10 % of the peak |F|; inf if never


def score(est: dict[str, np.ndarray], truth: dict[str, np.ndarray], settle: float = 0.5
          ) -> Accuracy:
    """Compare ``F_hat*``/``v_hat`` with ``F_true*``/``v_true`` columns of the same rows."""
    t = est["t"]
    after = t >= settle
    pairs = [(est[k], truth[k.replace("F_hat", "F_true")]) for k in est
             if k.startswith("F_hat") and k.replace("F_hat", "F_true") in truth]
    if not pairs or "v_true" not in truth:
        raise ValueError("truth columns F_true* and v_true are needed for scoring")
    f_err = np.stack([fh - ft for fh, ft in pairs])
    peak = max(float(np.max(np.abs(ft))) for _, ft in pairs)
    v_err = est["v_hat"] - truth["v_true"]
    outside = np.any(np.abs(f_err) > 0.1 * peak, axis=0)
    idx = np.flatnonzero(outside)
    if idx.size == 0:
        t_band = float(t[0])
    elif idx[-1] == len(t) - 1:
        t_band = float("inf")
    else:
        t_band = float(t[idx[-1] + 1])
    return Accuracy(
        f_rmse=float(np.sqrt(np.mean(f_err[:, after] ** 2))),
        f_max=float(np.max(np.abs(f_err[:, after]))),
        v_rmse=float(np.sqrt(np.mean(v_err[after] ** 2))),
        v_max=float(np.max(np.abs(v_err[after]))),
        t_band=t_band,
    )
