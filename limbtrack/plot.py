"""Figures of joint angles: the demo's (true solid, estimated dashed, as the paper's Fig. 2)
and :func:`plot_estimates`, the figure of ``limbtrack plot`` and ``track --plot``."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from limbtrack.writer import save_figure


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
    try:
        return save_figure(fig, path, dpi=110)
    finally:
        plt.close(fig)


#: Colours of the estimates figure: estimate and its band, truth, flagged rows.
ESTIMATE_COLOR = "tab:blue"
TRUTH_COLOR = "black"
FLAG_COLOR = "tab:red"
AXIS_COLORS = ("tab:blue", "tab:orange", "tab:green")  # a rotation's X, Y, Z angles


def _series(
    columns: object, table: np.ndarray, joint: str
) -> tuple[np.ndarray, np.ndarray | None, list[str]]:
    """A joint's values for the figure: (values (N, k) [rad or m], 1-sigma (N, k) or None,
    labels); a rotation as its body-fixed X-Y-Z Euler angles, unwrapped."""
    from limbtrack.opensim import QUAT_SUFFIXES, euler_xyz, euler_xyz_std

    index = {c: i for i, c in enumerate(columns.header)}  # type: ignore[attr-defined]
    if joint in columns.quaternion:  # type: ignore[attr-defined]
        quat_wxyz = table[:, [index[joint + s] for s in QUAT_SUFFIXES]]
        angles = np.unwrap(euler_xyz(quat_wxyz), axis=0)
        std = None
        if all(f"{joint}_std_{a}" in index for a in "xyz"):
            sigma = table[:, [index[f"{joint}_std_{a}"] for a in "xyz"]]
            std = euler_xyz_std(quat_wxyz, sigma)
        return angles, std, [f"{joint}_r{a}" for a in "xyz"]
    std = table[:, [index[f"{joint}_std"]]] if f"{joint}_std" in index else None
    return table[:, [index[joint]]], std, [joint]


def plot_estimates(
    estimates: str | Path,
    path: str | Path,
    truth: str | Path | None = None,
    joints: Sequence[str] | None = None,
    prismatic: Sequence[str] = (),
    title: str | None = None,
) -> Path:
    """A figure of an estimates CSV: one panel per joint, the angle [deg] with its +-2 sigma
    band, the rows the tracker flagged marked, and the truth if given.

    Args:
        estimates: an estimates CSV (:mod:`limbtrack.io`).
        path: the PNG to write (through :mod:`limbtrack.writer`).
        truth: a CSV with ``time`` [s] and the true joint angles [rad] (the demo's
            ``truth.csv``, or another estimates CSV), drawn solid black.
        joints: the joints to draw, in this order (default: every joint of the file).
        prismatic: joints that are prismatic: drawn in [mm], not [deg].
        title: the figure's title (default: the file's name).

    A ball joint or moving root is one panel with its three body-fixed X-Y-Z Euler angles
    (the motion file's ``J_rx, J_ry, J_rz``), each with its band
    (:func:`limbtrack.opensim.euler_xyz_std`). Flagged rows (a nonzero ``flags``: missing,
    rejected, restarted, saturated, ...) are shaded in red across every panel.

    Raises:
        RecordingError: a file is not an estimates CSV, or a joint asked for is not in it.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from limbtrack.errors import RecordingError
    from limbtrack.opensim import EstimateColumns, read_estimates

    columns, table = read_estimates(estimates)
    available = [  # in file order, a rotation where its _qw column is
        c if c in columns.scalar else c[: -len("_qw")]
        for c in columns.header
        if c in columns.scalar or (c.endswith("_qw") and c[: -len("_qw")] in columns.quaternion)
    ]
    chosen = list(joints) if joints else available
    missing = [j for j in chosen if j not in available]
    if missing:
        have = ", ".join(available) or "(none)"
        raise RecordingError(f"{estimates} has no joint {', '.join(missing)}; joints: {have}")
    if not chosen:
        raise RecordingError(f"{estimates} has no joint columns (J with J_std)")
    time = table[:, columns.header.index("time")]
    flagged = (
        table[:, columns.header.index("flags")] != 0
        if "flags" in columns.header
        else np.zeros(len(time), dtype=bool)
    )
    reference = None
    if truth is not None:
        from limbtrack.io import read_header

        header = read_header(truth)
        truth_columns = EstimateColumns.from_header(header)
        rows = np.atleast_2d(np.loadtxt(truth, delimiter=",", skiprows=1, ndmin=2))
        if "time" not in header:
            raise RecordingError(f"truth {truth} has no 'time' column")
        reference = (header, truth_columns, rows)

    n = len(chosen)
    fig, axes = plt.subplots(n, 1, figsize=(10, 2.3 * n + 0.8), sharex=True, squeeze=False)
    for ax, joint in zip(axes[:, 0], chosen):
        values, std, labels = _series(columns, table, joint)
        scale, unit = (1000.0, "mm") if joint in prismatic else (180 / np.pi, "deg")
        colors = AXIS_COLORS if values.shape[1] > 1 else (ESTIMATE_COLOR,)
        if flagged.any():
            ax.fill_between(time, 0, 1, where=flagged, color=FLAG_COLOR, alpha=0.15, lw=0,
                            transform=ax.get_xaxis_transform(), label="flagged rows")  # fmt: skip
        for k, (label, color) in enumerate(zip(labels, colors)):
            ax.plot(time, scale * values[:, k], color=color, lw=1.0, label=f"{label} estimated")
            if std is not None:
                lo = scale * (values[:, k] - 2 * std[:, k])
                hi = scale * (values[:, k] + 2 * std[:, k])
                band = "±2σ" if k == 0 else None
                ax.fill_between(time, lo, hi, color=color, alpha=0.25, lw=0, label=band)
        if reference is not None:
            header, truth_columns, rows = reference
            if joint in truth_columns.quaternion or joint in header:
                t_true = rows[:, header.index("time")]
                if joint in truth_columns.quaternion:
                    true_values, _, _ = _series(truth_columns, rows, joint)
                else:
                    true_values = rows[:, [header.index(joint)]]
                for k in range(true_values.shape[1]):
                    ax.plot(t_true, scale * true_values[:, k], color=TRUTH_COLOR, lw=0.8,
                            ls="--", label="true" if k == 0 else None)  # fmt: skip
        ax.set_ylabel(f"{joint}\n[{unit}]")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=7, ncol=4)
    axes[-1, 0].set_xlabel("time [s]")
    fig.suptitle(title if title is not None else Path(estimates).name)
    fig.tight_layout()
    try:
        return save_figure(
            fig, path, [(estimates, "estimates")] + ([(truth, "truth")] if truth else []), dpi=100
        )
    finally:
        plt.close(fig)
