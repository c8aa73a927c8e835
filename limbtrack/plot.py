"""Figures: true angles solid, estimates dashed, in the style of the paper's Fig. 2."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np


def plot_angles(
    time: np.ndarray,
    true_rad: np.ndarray | None,
    estimate_rad: np.ndarray,
    joint_names: Sequence[str],
    path: str | Path,
    title: str = "",
    std_rad: np.ndarray | None = None,
) -> Path:
    """Plot joint angles [deg] against time [s] into a PNG, one panel per joint.

    Args:
        time: [s], shape (N,).
        true_rad: true angles [rad], shape (N, nv), or None.
        estimate_rad: estimated angles [rad], shape (N, nv).
        joint_names: panel titles.
        path: the PNG to write.
        title: figure title.
        std_rad: optional 1-sigma band [rad], shape (N, nv).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    nv = len(joint_names)
    fig, axes = plt.subplots(nv, 1, figsize=(10, 2.4 * nv + 0.6), sharex=True, squeeze=False)
    for j, ax in enumerate(axes[:, 0]):
        if true_rad is not None:
            ax.plot(time, np.degrees(true_rad[:, j]), "-", color="k", lw=1.0, label="true")
        ax.plot(
            time, np.degrees(estimate_rad[:, j]), "--", color="tab:red", lw=1.0, label="estimated"
        )
        if std_rad is not None:
            lo = np.degrees(estimate_rad[:, j] - std_rad[:, j])
            hi = np.degrees(estimate_rad[:, j] + std_rad[:, j])
            ax.fill_between(time, lo, hi, color="tab:red", alpha=0.2, lw=0)
        ax.set_ylabel(f"{joint_names[j]}\n[deg]")
        ax.grid(alpha=0.3)
    axes[0, 0].legend(loc="upper right", ncol=2, fontsize=8)
    axes[-1, 0].set_xlabel("time [s]")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
