"""limbtrack plot and track --plot: the figure read back as an image — one panel per joint,
each with its +-2 sigma band, the flagged rows shaded where they are, and nothing else."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import HIP_BALL, write_estimates
from conftest import run_cli as run

from limbtrack.errors import RecordingError
from limbtrack.limb import Limb
from limbtrack.plot import plot_estimates
from limbtrack.simulate import random_trajectory

Image = pytest.importorskip("PIL.Image", reason="Pillow reads the figure back")

#: The colours plot_estimates draws over white: the band (tab:blue at alpha 0.25) and the
#: flagged rows (tab:red at alpha 0.15) [RGB].
BAND_RGB = np.array([198, 217, 236])
FLAG_RGB = np.array([248, 219, 219])
FLAGGED = (1.0, 1.5)  # [s]


def write_flagged(path: Path, limb: Limb, seconds: float = 3.0) -> Path:
    """A known motion as an estimates CSV, its rows between FLAGGED[0] and FLAGGED[1] flagged."""
    truth = random_trajectory(limb, seconds, 50.0, seed=9)
    flags = ((truth.time >= FLAGGED[0]) & (truth.time < FLAGGED[1])).astype(int)
    return write_estimates(path, limb, truth, np.radians(2.0), flags)


def panels(png: Path) -> list[tuple[int, int, int, int]]:
    """The axes of a figure as (top, bottom, left, right) pixels: between the long black
    rows of their frames (matplotlib's spines)."""
    rgb = np.asarray(Image.open(png).convert("RGB"), dtype=int)
    dark = rgb.sum(axis=2) < 150
    width = rgb.shape[1]
    rows = []
    for y in range(rgb.shape[0]):
        run = best = 0
        for x in np.flatnonzero(dark[y]).tolist() + [None]:
            run = run + 1 if x is not None and run and dark[y, x - 1] else 1
            best = max(best, run)
        if best > 0.6 * width:
            rows.append(y)
    groups: list[list[int]] = []
    for y in rows:
        if groups and y - groups[-1][-1] <= 2:
            groups[-1].append(y)
        else:
            groups.append([y])
    edges = [g[len(g) // 2] for g in groups]
    assert len(edges) % 2 == 0, edges
    out = []
    for top, bottom in zip(edges[::2], edges[1::2]):
        columns = np.flatnonzero(dark[top])
        out.append((top, bottom, int(columns.min()), int(columns.max())))
    return out


def near(rgb: np.ndarray, colour: np.ndarray, tol: int = 14) -> np.ndarray:
    return np.abs(rgb - colour).max(axis=2) <= tol


def test_one_panel_per_joint_with_its_band_and_the_flagged_rows(tmp_path):
    limb = Limb("arm", imus={"h": "hand_imu"})
    estimates = write_flagged(tmp_path / "arm.csv", limb)
    figure = plot_estimates(estimates, tmp_path / "arm.png")
    found = panels(figure)
    assert len(found) == len(limb.joints) == 7
    rgb = np.asarray(Image.open(figure).convert("RGB"), dtype=int)
    for top, bottom, left, right in found:
        inside = rgb[top + 3 : bottom - 2, left + 3 : right - 2]
        assert near(inside, BAND_RGB).sum() > 200, "no +-2 sigma band"
        flag_columns = np.flatnonzero(near(inside, FLAG_RGB).sum(axis=0) > 0.5 * len(inside))
        # the shading spans the flagged 0.5 s of 3 s (axes run from about -0.15 s to 3.15 s)
        assert 0.10 < len(flag_columns) / inside.shape[1] < 0.2
        centre = (flag_columns.mean() + 3) / (right - left)
        assert (FLAGGED[0] + 0.15) / 3.3 < centre < (FLAGGED[1] + 0.15) / 3.3


def test_a_ball_joint_is_one_panel_and_joints_can_be_chosen(tmp_path):
    limb = Limb(HIP_BALL, imus={"t": "thigh_imu", "s": "shank_imu"})
    estimates = write_flagged(tmp_path / "leg.csv", limb)
    assert len(panels(plot_estimates(estimates, tmp_path / "all.png"))) == 2  # hip, knee
    assert len(panels(plot_estimates(estimates, tmp_path / "knee.png", joints=["knee"]))) == 1
    with pytest.raises(RecordingError, match=r"has no joint ankle; joints: hip, knee"):
        plot_estimates(estimates, tmp_path / "x.png", joints=["ankle"])
    assert not (tmp_path / "x.png").exists()


def test_plot_command_with_truth_and_joints(tmp_path):
    limb = Limb("elbow_forearm", imus={"w": "wrist_imu"})
    write_flagged(tmp_path / "est.csv", limb)
    done = run("plot", "est.csv", "--truth", "est.csv", "--joints", "elbow_flexion", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "wrote est.png" and len(panels(tmp_path / "est.png")) == 1


def test_track_plot_writes_the_figure_beside_the_estimates(tmp_path, elbow_recording):
    rec, _ = elbow_recording
    rec.slice(0, 300).to_csv(tmp_path / "rec.csv")
    base = ["track", "rec.csv", "--urdf", "elbow_forearm", "--imu", "wrist=wrist_imu", "--plot"]
    for out in ("a.csv", "b.mot"):
        done = run(*base, "--out", out, cwd=tmp_path)
        assert done.returncode == 0, done.stderr
        figure = Path(out).with_suffix(".png").name
        assert f"  figure: {figure}" in done.stdout.splitlines()
        assert len(panels(tmp_path / figure)) == 2
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporaries
