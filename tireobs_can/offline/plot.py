"""Truth-vs-estimate plots (optional: needs matplotlib, the ``plot`` extra)."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def plot_run(est: dict[str, np.ndarray], truth: dict[str, np.ndarray], path: str | Path,
             title: str = "") -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    suffix = "_fl" if "F_hat_fl" in est else ""
    t = est["t"]
    fig, axes = plt.subplots(3, 1, figsize=(8, 9), sharex=True)
    om = truth.get(f"omega_true{suffix}", truth.get(f"omega{suffix}"))
    axes[0].plot(t, om, "k-", label="wheel speed")
    axes[0].set_ylabel("omega (rad/s)")
    if "v_true" in truth:
        axes[1].plot(t, truth["v_true"], "k-", label="actual")
    axes[1].plot(t, est["v_hat"], "r-.", label="estimated")
    axes[1].set_ylabel("vehicle speed (m/s)")
    if f"F_true{suffix}" in truth:
        axes[2].plot(t, truth[f"F_true{suffix}"], "k-", label="actual")
    axes[2].plot(t, est[f"F_hat{suffix}"], "r-.", label="estimated")
    if f"health{suffix}" in est:  # where the estimate is not VALID, the bus carries none
        invalid = (np.asarray(est[f"health{suffix}"]).astype(np.int64) & 1) == 0
        axes[2].fill_between(t, 0, 1, where=invalid, color="0.85", step="mid",
                             transform=axes[2].get_xaxis_transform(), label="not VALID")
    axes[2].set_ylabel(f"tire force{suffix.replace('_', ' ')} (N)")
    axes[2].set_xlabel("time (s)")
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best")
    axes[0].set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def plot_campaign(rows: list[dict], path: str | Path, title: str = "") -> None:
    """The campaign at a glance: each log's share of VALID samples (wheels and speed), and its
    F and v RMSE where its input carried the truth; failed logs are named in red."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [Path(r["log"]).name for r in rows]
    y = np.arange(len(rows))
    wheels = np.array([np.nanmean([r[f"valid_{w}"] for w in ("fl", "fr", "rl", "rr")])
                       if r["status"] != "failed" else np.nan for r in rows], dtype=float)
    speed = np.array([r["v_valid"] for r in rows], dtype=float)
    f_rmse = np.array([r["f_rmse"] for r in rows], dtype=float)
    v_rmse = np.array([r["v_rmse"] for r in rows], dtype=float)
    height = max(3.0, 0.28 * len(rows) + 1.5)
    fig, axes = plt.subplots(1, 3, figsize=(13, height), sharey=True)
    axes[0].barh(y - 0.2, 100 * wheels, 0.4, label="wheels (mean)")
    axes[0].barh(y + 0.2, 100 * speed, 0.4, label="speed")
    axes[0].set_xlabel("samples VALID (%)")
    axes[0].set_xlim(0, 100)
    axes[0].legend(loc="lower center", bbox_to_anchor=(0.5, 1.0), ncol=2, fontsize="small")
    axes[1].barh(y, f_rmse, color="tab:red")
    axes[1].set_xlabel("F RMSE over all samples (N), where the truth is known")
    axes[2].barh(y, v_rmse, color="tab:green")
    axes[2].set_xlabel("v RMSE over all samples (m/s), where the truth is known")
    axes[0].set_yticks(y, names)
    for label, r in zip(axes[0].get_yticklabels(), rows):
        if r["status"] == "failed":
            label.set_color("red")
    axes[0].invert_yaxis()
    for ax in axes:
        ax.grid(True, axis="x", alpha=0.3)
    fig.suptitle(title or f"campaign: {len(rows)} logs")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
