"""Shared fixtures: limbs, simulated recordings, and the real data folder (optional)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from limbtrack.limb import Limb
from limbtrack.measurement import SensorNoise
from limbtrack.simulate import imu_readings, random_trajectory

ROOT = Path(__file__).resolve().parents[1]


def shared_data_dir() -> Path | None:
    """``../shared/data`` beside the project, or $LIMBTRACK_SHARED_DATA; None if absent."""
    env = os.environ.get("LIMBTRACK_SHARED_DATA")
    path = Path(env) if env else ROOT.parent / "shared" / "data"
    return path if path.is_dir() else None


@pytest.fixture
def shared_data() -> Path:
    path = shared_data_dir()
    if path is None:
        pytest.skip("real recordings (../shared/data) are not available")
    return path


@pytest.fixture(scope="session")
def elbow() -> Limb:
    return Limb("elbow_forearm", imus={"wrist": "wrist_imu"})


@pytest.fixture(scope="session")
def elbow_recording(elbow):
    """20 s of synthetic elbow/forearm motion with noise, and its true trajectory."""
    truth = random_trajectory(
        elbow, 20.0, 100.0, seed=11, start={"elbow_flexion": 0.6, "forearm_pronation": -0.9}
    )
    rec = imu_readings(elbow, truth, SensorNoise(0.01, 0.05), seed=12)
    return rec, truth


def rmse_deg(estimate: np.ndarray, truth: np.ndarray, skip: int = 0) -> np.ndarray:
    """RMSE per column [deg] of angle arrays [rad], after ``skip`` rows."""
    return np.degrees(np.sqrt(np.mean((estimate[skip:] - truth[skip:]) ** 2, axis=0)))


def write_motion_csv(path: Path, limb: Limb, trajectory, std: np.ndarray | None = None) -> Path:
    """A known motion of a 1-DoF chain written as an estimates CSV (angles, their 1-sigma
    [rad], zero flags): the input of ``plan --motion/--truth`` and ``view`` in the tests."""
    from limbtrack.io import EstimatesWriter
    from limbtrack.tracker import Estimates

    std = np.zeros_like(trajectory.theta) if std is None else std
    with EstimatesWriter(path, Estimates.column_names(limb.joints)) as writer:
        writer.write(
            trajectory.time,
            np.hstack([trajectory.theta, std]),
            np.zeros(len(trajectory.time), dtype=int),
        )
    return path
