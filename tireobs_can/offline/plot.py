"""Truth-vs-estimate plots (optional: needs matplotlib, the ``plot`` extra)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from tireobs_can.core.types import Health

WHEELS = ("fl", "fr", "rl", "rr")
SHADE = "0.88"  # where the estimate is not VALID: the bus carries none there


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _shade(ax: Any, t: np.ndarray, invalid: np.ndarray | None) -> None:
    if invalid is not None and invalid.any():
        ax.fill_between(t, 0, 1, where=invalid, color=SHADE, step="mid", linewidth=0,
                        transform=ax.get_xaxis_transform(), label="not VALID")


def _line(ax: Any, t: np.ndarray, y: np.ndarray | None, style: str, label: str) -> None:
    """A series, left out (and out of the legend) when it holds no number at all."""
    if y is not None and np.isfinite(y).any():
        ax.plot(t, y, style, label=label, linewidth=1.0)


def _invalid(health: np.ndarray | None) -> np.ndarray | None:
    if health is None:
        return None
    return (np.asarray(health).astype(np.int64) & int(Health.VALID)) == 0


def plot_run(est: dict[str, np.ndarray], truth: dict[str, np.ndarray], path: str | Path,
             title: str = "") -> None:
    """Wheel speeds, the vehicle speed and every wheel's force, estimate against truth, each
    panel shaded where its estimate is not VALID, and where the replay knows it the road's grip
    (mu_max in its interval, the friction used, the road's peak); ``title``: the run and the
    vehicle."""
    plt = _pyplot()
    suffixes = [f"_{w}" for w in WHEELS if f"F_hat_{w}" in est] or [""]
    t = est["t"]
    fig = plt.figure(figsize=(11, 11), layout="constrained")
    grip = any(np.isfinite(est.get(f"mu_max{s}", np.full(1, np.nan))).any() for s in suffixes)
    grid = fig.add_gridspec(2 + math.ceil(len(suffixes) / 2) + grip, 2)
    ax_w, ax_v = fig.add_subplot(grid[0, :]), fig.add_subplot(grid[1, :])
    for s in suffixes:
        om = truth.get(f"omega_true{s}", truth.get(f"omega{s}"))
        _line(ax_w, t, om, "-", f"wheel{s.replace('_', ' ')}")
    ax_w.set_ylabel("wheel speed (rad/s)")
    v_ok = est.get("v_valid")
    _shade(ax_v, t, (np.asarray(v_ok) == 0) if v_ok is not None else None)
    _line(ax_v, t, truth.get("v_true"), "k-", "actual")
    _line(ax_v, t, est.get("v_hat"), "r-.", "estimated")
    ax_v.set_ylabel("vehicle speed (m/s)")
    axes = [ax_w, ax_v]
    for k, s in enumerate(suffixes):
        ax = fig.add_subplot(grid[2 + k // 2, k % 2], sharex=ax_v)
        _shade(ax, t, _invalid(est.get(f"health{s}")))
        _line(ax, t, truth.get(f"F_true{s}"), "k-", "actual")
        _line(ax, t, est.get(f"F_hat{s}"), "r-.", "estimated")
        if not np.isfinite(est.get(f"F_hat{s}", np.full(1, np.nan))).any():
            ax.text(0.5, 0.5, "no force estimated (no torque on this bus)", ha="center",
                    transform=ax.transAxes, color="0.4")
        ax.set_ylabel(f"force{s.replace('_', ' ')} (N)")
        ax.set_xlabel("time (s)")
        axes.append(ax)
    if grip:  # each wheel's friction potential: the interval, the estimate, the road's peak
        ax = fig.add_subplot(grid[-1, :], sharex=ax_v)
        for k, s in enumerate(suffixes):
            c = f"C{k}"
            ax.fill_between(t, est[f"mu_max_lo{s}"], est[f"mu_max_hi{s}"], color=c, alpha=0.15,
                            linewidth=0)
            _line(ax, t, truth.get(f"mu_true{s}"), f"{c}-", f"peak{s.replace('_', ' ')}")
            ax.plot(t, est[f"mu_max{s}"], color=c, linestyle="-.", linewidth=1.0)
            ax.plot(t, np.abs(est[f"mu_used{s}"]), color=c, linestyle=":", linewidth=0.8)
        ax.set_ylabel("mu: peak -, mu_max -., used :")
        ax.set_xlabel("time (s)")
        axes.append(ax)
    for ax in axes:
        ax.grid(True, alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="best", fontsize="small")
    fig.suptitle(title)
    fig.savefig(path, dpi=90)
    plt.close(fig)


def plot_campaign(rows: list[dict], path: str | Path, title: str = "") -> None:
    """The campaign at a glance: each log's share of VALID samples (wheels and speed), and its
    F and v RMSE over all samples where its input carried the truth, on log axes when they
    span decades; logs without truth say so, failed or partial logs are marked, not coloured
    like a figure."""
    plt = _pyplot()
    names = [Path(r["log"]).name + ("" if r["status"] in ("ok", "skipped")
                                    else f"  [{r['status']}]") for r in rows]
    y = np.arange(len(rows))
    wheels = np.array([np.nanmean([r[f"valid_{w}"] for w in WHEELS])
                       if r["status"] != "failed" else np.nan for r in rows], dtype=float)
    speed = np.array([r["v_valid"] for r in rows], dtype=float)
    height = max(3.5, 0.32 * len(rows) + 2.0)
    fig, axes = plt.subplots(1, 3, figsize=(15, height), sharey=True, layout="constrained")
    axes[0].barh(y - 0.2, 100 * wheels, 0.4, label="wheels (mean)", color="tab:blue")
    axes[0].barh(y + 0.2, 100 * speed, 0.4, label="speed", color="tab:cyan")
    axes[0].set_xlabel("samples VALID (%)")
    axes[0].set_xlim(0, 100)
    axes[0].legend(loc="lower center", bbox_to_anchor=(0.5, 1.0), ncol=2, fontsize="small")
    for ax, key, what, colour in ((axes[1], "f_rmse", "F RMSE, all samples (N)", "tab:purple"),
                                  (axes[2], "v_rmse", "v RMSE, all samples (m/s)", "tab:green")):
        values = np.array([r[key] for r in rows], dtype=float)
        known = np.isfinite(values) & (values > 0)
        ax.barh(y[known], values[known], color=colour)
        if known.any() and values[known].max() > 20 * values[known].min():
            ax.set_xscale("log")  # 1.6 N beside 756 N
        for k in np.flatnonzero(~known):
            ax.text(0.02, y[k], "no truth" if rows[k]["status"] != "failed" else "-",
                    va="center", transform=ax.get_yaxis_transform(), color="0.45",
                    fontsize="small")
        for k in np.flatnonzero(known):
            ax.text(values[k], y[k], f" {values[k]:.3g}", va="center", fontsize="small")
        ax.set_xlabel(what)
        ax.margins(x=0.15)
    axes[0].set_yticks(y, names)
    for label, r in zip(axes[0].get_yticklabels(), rows):
        if r["status"] in ("failed", "partial"):
            label.set_fontweight("bold")
    axes[0].invert_yaxis()
    for ax in axes:
        ax.grid(True, axis="x", alpha=0.3)
    fig.suptitle(title or f"campaign: {len(rows)} logs")
    fig.savefig(path, dpi=90)
    plt.close(fig)
