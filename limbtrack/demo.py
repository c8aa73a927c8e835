"""The paper's synthetic experiment, end to end: ``limbtrack demo``.

El-Gohary & McNames track elbow flexion/extension and forearm pronation/supination from one
wrist IMU over five minutes of synthetic motion (RMSE 2.1 deg elbow, 3.1 deg forearm). Here
the motion is a smooth random trajectory within the joint limits of
``urdf/elbow_forearm.urdf`` at 100 Hz, starting far from the zero pose (the tracker is not
told where); the readings come from the Pinocchio observation model plus white noise; the
tracker runs with its default settings (gyro bias estimated, joint limits on), told only the
noise levels.
"""

from __future__ import annotations

import json
import shlex
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from limbtrack import writer
from limbtrack.catalog import find_urdf
from limbtrack.errors import OutputError
from limbtrack.io import Recording
from limbtrack.limb import Limb
from limbtrack.measurement import SensorNoise
from limbtrack.simulate import Trajectory, imu_readings, random_trajectory
from limbtrack.tracker import Estimates, FilterSettings, Tracker

#: The paper's reported RMSE [deg].
PAPER_RMSE_DEG = {"elbow_flexion": 2.1, "forearm_pronation": 3.1}
#: Where the demo's motion starts [rad] (the tracker must find it).
START_POSE = {"elbow_flexion": 0.75, "forearm_pronation": -1.05}
#: Simulated sensor noise per sample (a consumer MEMS IMU at 100 Hz).
DEMO_NOISE = SensorNoise(gyro=0.01, accel=0.05)


@dataclass
class DemoResult:
    """The trajectory, the estimates and the figures of merit of one demo run."""

    trajectory: Trajectory
    estimates: Estimates
    rmse_deg: dict[str, float]
    seconds: float
    rate_hz: float
    recording: Recording | None = None
    #: Seconds to compile the filter (the first run after installing) or load it from
    #: numba's cache, before the timed run.
    warm_up: float = 0.0

    @property
    def us_per_step(self) -> float:
        return 1e6 * self.seconds / len(self.estimates)

    @property
    def realtime_factor(self) -> float:
        return (len(self.estimates) / self.rate_hz) / self.seconds


def rmse_deg(estimates: Estimates, truth: Trajectory, skip_s: float = 0.0) -> dict[str, float]:
    """RMSE per joint [deg] of estimates against the true trajectory, after ``skip_s``."""
    keep = truth.time >= truth.time[0] + skip_s
    err = estimates.angle[keep] - truth.theta[keep]
    return {
        name: float(np.degrees(np.sqrt(np.mean(err[:, j] ** 2))))
        for j, name in enumerate(estimates.joint_names)
    }


def mean_std_deg(estimates: Estimates) -> dict[str, float]:
    """Mean reported 1-sigma per joint [deg]."""
    return {
        n: float(np.degrees(estimates.angle_std[:, j].mean()))
        for j, n in enumerate(estimates.joint_names)
    }


def report(estimates: Estimates, truth: Trajectory, heading: str) -> tuple[dict, dict]:
    """Print RMSE and mean 1-sigma per joint [deg] under ``heading``; return both dicts."""
    rmse, std = rmse_deg(estimates, truth), mean_std_deg(estimates)
    width = max(18, *(len(n) + 2 for n in estimates.joint_names))
    print(f"\n{heading}")
    print(f"{'joint':<{width}}{'RMSE [deg]':>12}{'mean 1-sigma [deg]':>20}")
    for name in estimates.joint_names:
        print(f"{name:<{width}}{rmse[name]:>12.2f}{std[name]:>20.2f}")
    return rmse, std


def save_figure(
    truth: Trajectory, estimates: Estimates, out_dir: str | Path | None, title: str
) -> Path | None:
    """``out_dir/figure.png`` (true solid, estimate dashed, 1-sigma band); None without out_dir."""
    if out_dir is None:
        return None
    from limbtrack.plot import plot_angles

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = plot_angles(
        truth.time,
        truth.theta,
        estimates.angle,
        estimates.joint_names,
        out / "figure.png",
        title=title,
        std_rad=estimates.angle_std,
    )
    print(f"figure: {path}")
    return path


def run_demo(
    duration: float = 300.0,
    rate_hz: float = 100.0,
    seed: int = 0,
    noise: SensorNoise = DEMO_NOISE,
) -> DemoResult:
    """Simulate and track the paper's elbow/forearm experiment.

    Args:
        duration: length of the synthetic recording [s] (the paper: 5 minutes).
        rate_hz: sampling rate [Hz].
        seed: seed of the motion and the noise.
        noise: simulated white sensor noise, also given to the filter.
    """
    limb = Limb(DEMO_URDF, imus={"wrist": "wrist_imu"})
    truth = random_trajectory(limb, duration, rate_hz, seed=seed, start=START_POSE)
    recording = imu_readings(limb, truth, noise, seed=seed + 1)
    # the simulated IMU sits exactly at its site: vouched for, its turn adds nothing
    tracker = Tracker(limb, FilterSettings(noise=noise, mounting=False))
    start = time.perf_counter()
    tracker.track(recording.slice(0, 10))  # compiles the filter (first run) or loads it
    warm_up = time.perf_counter() - start
    start = time.perf_counter()
    estimates = tracker.track(recording)
    seconds = time.perf_counter() - start
    return DemoResult(
        truth, estimates, rmse_deg(estimates, truth), seconds, rate_hz, recording, warm_up
    )


#: The URDF the demo tracks, and the name of its copy in the output folder.
DEMO_URDF = "elbow_forearm"


def check_output_folder(out_dir: str | Path) -> Path:
    """Create ``out_dir`` if needed and check that files can be written in it, before any
    computing starts.

    Raises:
        OutputError: ``out_dir`` is a file, a file is in the way of its folders, or it
            cannot be written (read-only, full).
    """
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise OutputError(f"--out {out} is a file; the demo writes a folder of files")
    ancestor = out
    while not ancestor.exists() and ancestor != ancestor.parent:
        ancestor = ancestor.parent
    if ancestor.exists() and not ancestor.is_dir():
        raise OutputError(f"cannot create the folder {out}: {ancestor} is a file")
    try:
        out.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=out) as probe:
            probe.write(b"limbtrack")
            probe.flush()
    except OSError as e:
        raise OutputError(f"cannot write into the folder {out}: {e.strerror or e}") from None
    return out


def next_command(paths: dict[str, Path]) -> str:
    """The ``limbtrack track`` command that tracks the demo's recording from its files."""
    out = paths["recording"].parent
    return shlex.join(
        [
            "limbtrack",
            "track",
            str(paths["recording"]),
            "--urdf",
            str(paths["urdf"]),
            "--imu",
            "wrist=wrist_imu",
            "--gyro-noise",
            f"{DEMO_NOISE.gyro:g}",
            "--accel-noise",
            f"{DEMO_NOISE.accel:g}",
            "--no-calibrate-mounting",
            "--out",
            str(out / "estimates.csv"),
        ]
    )


def output_paths(out_dir: str | Path) -> dict[str, Path]:
    """What the demo writes into ``out_dir``, by kind."""
    out = Path(out_dir)
    return {
        "summary": out / "summary.json",
        "angles": out / "angles.csv",
        "figure": out / "figure.png",
        "truth": out / "truth.csv",
        "urdf": out / f"{DEMO_URDF}.urdf",
        "recording": out / "recording.csv",
    }


def write_outputs(result: DemoResult, out_dir: str | Path) -> dict[str, Path]:
    """Write ``summary.json``, ``angles.csv``, ``figure.png`` and the data to try into out_dir.

    The data to try: ``recording.csv`` (the synthetic readings that were tracked, in the
    recording CSV format), ``truth.csv`` (``time`` [s] and the true joint angles [rad]) and
    ``elbow_forearm.urdf`` (a copy of the URDF), so that ``limbtrack track`` can be run on
    them (:func:`next_command`).
    """
    out = check_output_folder(out_dir)
    est, truth = result.estimates, result.trajectory
    summary = {
        "rmse_deg": result.rmse_deg,
        "paper_rmse_deg": PAPER_RMSE_DEG,
        "duration_s": float(truth.time[-1] - truth.time[0]),
        "rate_hz": result.rate_hz,
        "samples": len(est),
        "start_pose_rad": START_POSE,
        "initial_error_deg": {
            n: float(np.degrees(est.angle[0, j] - truth.theta[0, j]))
            for j, n in enumerate(est.joint_names)
        },
        "mean_std_deg": mean_std_deg(est),
        "us_per_step": result.us_per_step,
        "realtime_factor": result.realtime_factor,
    }
    paths = output_paths(out)
    if result.recording is not None:
        result.recording.to_csv(paths["recording"])
    else:
        del paths["recording"]
    writer.write_bytes(paths["urdf"], find_urdf(DEMO_URDF).read_bytes(), what="URDF")
    with writer.atomic_text(paths["truth"], what="truth") as f:
        np.savetxt(
            f,
            np.column_stack([truth.time, truth.theta]),
            delimiter=",",
            header=",".join(["time", *truth.joint_names]),
            comments="",
            fmt="%.10g",
        )
    writer.write_text(paths["summary"], json.dumps(summary, indent=2) + "\n", what="summary")
    header = ["time"]
    for n in est.joint_names:
        header += [f"{n}_true", n, f"{n}_std"]
    cols = [truth.time]
    for j in range(len(est.joint_names)):
        cols += [truth.theta[:, j], est.angle[:, j], est.angle_std[:, j]]
    with writer.atomic_text(paths["angles"], what="angles") as f:
        np.savetxt(
            f,
            np.column_stack(cols),
            delimiter=",",
            header=",".join(header),
            comments="",
            fmt="%.6f",
        )
    from limbtrack.plot import plot_angles

    plot_angles(
        truth.time,
        truth.theta,
        est.angle,
        est.joint_names,
        paths["figure"],
        title="Synthetic elbow/forearm (El-Gohary & McNames, Fig. 2)",
    )
    return paths
