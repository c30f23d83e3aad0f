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
    axes[2].set_ylabel(f"tire force{suffix.replace('_', ' ')} (N)")
    axes[2].set_xlabel("time (s)")
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best")
    axes[0].set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
