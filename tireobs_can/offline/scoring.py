"""Accuracy of estimates against the plant's truth (pure): of replayed columns (:func:`score`)
and of the estimate frames of a recorded run (:func:`score_frames`)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from tireobs_can.core.acceleration import AccelParams
from tireobs_can.core.types import Health
from tireobs_can.core.vehicle import WHEELS
from tireobs_can.errors import LogError
from tireobs_can.protocol.network import WHEEL_SUFFIXES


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
    if not len(t):  # no rows to score
        nan = float("nan")
        return Accuracy(nan, nan, nan, nan, nan)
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
    if not after.any():  # nothing after the settle time: no figure (a run too short)
        nan = float("nan")
        return Accuracy(nan, nan, nan, nan, t_band)
    return Accuracy(
        f_rmse=float(np.sqrt(np.mean(f_err[:, after] ** 2))),
        f_max=float(np.max(np.abs(f_err[:, after]))),
        v_rmse=float(np.sqrt(np.mean(v_err[after] ** 2))),
        v_max=float(np.max(np.abs(v_err[after]))),
        t_band=t_band,
    )


def score_frames(frames: dict[str, dict[str, np.ndarray]], truth: dict[str, np.ndarray],
                 settle: float = 0.5) -> tuple[Accuracy, float]:
    """Accuracy of the estimate frames against the plant's truth (interpolated at each frame's
    bus time), over frames sent valid; also the fraction of frames sent valid after ``settle``."""
    forces, speed = frames["TireForces"], frames["VehicleSpeedEst"]
    if not len(forces.get("t_bus", ())) or not len(speed.get("t_bus", ())):
        raise LogError("no TireForces / VehicleSpeedEst frames to score")
    t0 = truth["t_bus"][0]
    if not any(np.isfinite(forces[f"TireForce_{s}"]).any() for s in WHEEL_SUFFIXES):
        return _score_speed(speed, truth, settle)  # a car without torque: no force at all
    tf = forces["t_bus"]
    est = {"t": tf - t0}
    tr: dict[str, np.ndarray] = {}
    for w, s in zip(WHEELS, WHEEL_SUFFIXES):
        est[f"F_hat_{w}"] = forces[f"TireForce_{s}"]
        tr[f"F_true_{w}"] = np.interp(tf, truth["t_bus"], truth[f"F_true_{w}"])
    est["v_hat"] = np.interp(tf, speed["t_bus"], speed["VehicleSpeed"])
    tr["v_true"] = np.interp(tf, truth["t_bus"], truth["v_true"])
    inside = (tf >= truth["t_bus"][0]) & (tf <= truth["t_bus"][-1])
    valid = inside & np.all([np.isfinite(est[f"F_hat_{w}"]) for w in WHEELS], axis=0) \
        & np.isfinite(est["v_hat"])
    after = inside & (est["t"] >= settle)
    frac = float(np.mean(valid[after])) if np.any(after) else 0.0
    keep = valid
    acc = score({k: v[keep] for k, v in est.items()}, {k: v[keep] for k, v in tr.items()},
                settle)
    return acc, frac


def _score_speed(speed: dict[str, np.ndarray], truth: dict[str, np.ndarray], settle: float
                 ) -> tuple[Accuracy, float]:
    """The speed frames alone (the forces NaN): accuracy over the frames sent valid."""
    ts = speed["t_bus"]
    inside = (ts >= truth["t_bus"][0]) & (ts <= truth["t_bus"][-1])
    after = inside & (ts - truth["t_bus"][0] >= settle)
    ok = after & np.isfinite(speed["VehicleSpeed"])
    err = speed["VehicleSpeed"][ok] - np.interp(ts[ok], truth["t_bus"], truth["v_true"])
    nan = float("nan")
    acc = Accuracy(nan, nan, float(np.sqrt(np.mean(err ** 2))) if err.size else nan,
                   float(np.max(np.abs(err))) if err.size else nan, nan)
    return acc, float(np.mean(ok[after])) if np.any(after) else 0.0


class RunningScore:
    """:func:`score`'s RMSEs and maxima accumulated chunk by chunk (a log longer than memory),
    over all samples after the settle time and over the VALID ones alone (a wheel's force where
    its health has VALID, the speed where ``v_valid``); ``t_band`` needs the whole run and is
    not kept."""

    def __init__(self, settle: float = 0.5) -> None:
        self.settle = settle
        self.f_sq = self.v_sq = 0.0
        self.f_n = self.v_n = 0
        self.f_max = self.v_max = 0.0
        self.f_sq_valid = self.v_sq_valid = 0.0
        self.f_n_valid = self.v_n_valid = 0
        self.scored = False

    def add(self, est: dict[str, np.ndarray], truth: dict[str, np.ndarray]) -> None:
        pairs = [(est[k], truth[k.replace("F_hat", "F_true")]) for k in est
                 if k.startswith("F_hat") and k.replace("F_hat", "F_true") in truth]
        if not pairs or "v_true" not in truth:
            return
        self.scored = True
        after = est["t"] >= self.settle
        if not after.any():
            return
        f_err = np.stack([fh[after] - ft[after] for fh, ft in pairs])
        v_err = est["v_hat"][after] - truth["v_true"][after]
        self.f_sq += float(np.sum(f_err**2))
        self.v_sq += float(np.sum(v_err**2))
        self.f_n += f_err.size
        self.v_n += v_err.size
        self.f_max = max(self.f_max, float(np.max(np.abs(f_err))))
        self.v_max = max(self.v_max, float(np.max(np.abs(v_err))))
        for k in est:  # the VALID samples: each wheel's own flag
            health = est.get(k.replace("F_hat", "health")) if k.startswith("F_hat") else None
            if health is None or k.replace("F_hat", "F_true") not in truth:
                continue
            ok = after & ((health.astype(np.int64) & int(Health.VALID)) != 0)
            e = est[k][ok] - truth[k.replace("F_hat", "F_true")][ok]
            self.f_sq_valid += float(np.sum(e**2))
            self.f_n_valid += e.size
        v_ok = after & (est["v_valid"] != 0) if "v_valid" in est else after & np.isfinite(
            est["v_hat"])
        e = est["v_hat"][v_ok] - truth["v_true"][v_ok]
        self.v_sq_valid += float(np.sum(e**2))
        self.v_n_valid += e.size

    @property
    def f_rmse(self) -> float:
        return float(np.sqrt(self.f_sq / self.f_n)) if self.f_n else float("nan")

    @property
    def v_rmse(self) -> float:
        return float(np.sqrt(self.v_sq / self.v_n)) if self.v_n else float("nan")

    @property
    def f_rmse_valid(self) -> float:
        return float(np.sqrt(self.f_sq_valid / self.f_n_valid)) if self.f_n_valid else math.nan

    @property
    def v_rmse_valid(self) -> float:
        return float(np.sqrt(self.v_sq_valid / self.v_n_valid)) if self.v_n_valid else math.nan


class ForceBalance:
    """A drive scored without truth: the four estimated forces' sum against what the car's
    accelerometer says they are, M a + Cx v^2 + F_roll (core.acceleration), accumulated chunk
    by chunk over the rows with a reading and the car moving (``min_speed``). Where all four
    forces are VALID: the residual's bias and rms, the slope of the sum against M a + drag
    (least squares through the origin's offset: y = slope x + c), and the share of those rows
    off by more than ``off`` N."""

    def __init__(self, car: AccelParams, off: float = 800.0, min_speed: float = 2.0) -> None:
        self.car = car
        self.off, self.min_speed = off, min_speed
        self.moving = 0  # rows with a reading, the car moving
        self.defined = 0  # ... and the wheel torque defined by the bus (no unseen braking)
        self.n = 0  # ... and all four forces VALID
        self.n_off = 0
        self.sx = self.sy = self.sxx = self.sxy = self.sr = self.srr = 0.0

    def add(self, est: dict[str, np.ndarray], cols: dict[str, np.ndarray]) -> None:
        keys = [f"F_hat_{w}" for w in WHEELS]
        if "accel" not in cols or any(k not in est for k in keys):
            return
        a, v = np.asarray(cols["accel"], dtype=np.float64), est["v_hat"]
        moving = np.isfinite(a) & (v >= self.min_speed)
        valid = moving.copy()
        for w in WHEELS:
            valid &= (est[f"health_{w}"].astype(np.int64) & int(Health.VALID)) != 0
        defined = cols.get("torque_defined")
        self.moving += int(moving.sum())
        self.defined += int((moving & (defined == 1.0)).sum()) if defined is not None \
            else int(moving.sum())
        x = self.car.tire_force(a[valid], v[valid])
        y = np.sum([est[k][valid] for k in keys], axis=0)
        r = y - x
        self.n += int(valid.sum())
        self.n_off += int(np.count_nonzero(np.abs(r) > self.off))
        self.sx += float(x.sum())
        self.sy += float(y.sum())
        self.sxx += float((x * x).sum())
        self.sxy += float((x * y).sum())
        self.sr += float(r.sum())
        self.srr += float((r * r).sum())

    @property
    def bias(self) -> float:
        return self.sr / self.n if self.n else math.nan

    @property
    def rms(self) -> float:
        return math.sqrt(self.srr / self.n) if self.n else math.nan

    @property
    def slope(self) -> float:
        den = self.n * self.sxx - self.sx * self.sx
        return (self.n * self.sxy - self.sx * self.sy) / den if self.n > 1 and den > 0 \
            else math.nan

    @property
    def valid_share(self) -> float:
        """VALID (all four) of the moving rows where the bus defines the wheel torque."""
        return self.n / self.defined if self.defined else math.nan

    @property
    def off_share(self) -> float:
        return self.n_off / self.n if self.n else math.nan

    def line(self) -> str:
        if not self.moving:
            return "force balance: no accelerometer reading while the car moved"
        return (f"force balance (the four forces against M a + drag, no truth needed): bias "
                f"{self.bias:+.0f} N, rms {self.rms:.0f} N, slope {self.slope:.3f} over "
                f"{self.n} samples with every force VALID ({100 * self.valid_share:.1f} % of "
                f"the moving ones outside unseen braking); {100 * self.off_share:.2f} % of "
                f"them off by more than {self.off:.0f} N")
