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


def run_cli(*args: object, cwd: Path | None = None, timeout: float = 300):
    """``python -m limbtrack ARGS`` in a subprocess, importing this checkout's limbtrack from
    any working folder; the CompletedProcess (text)."""
    import subprocess
    import sys

    env = dict(
        os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])
    )
    return subprocess.run(
        [sys.executable, "-m", "limbtrack", *map(str, args)],
        capture_output=True,
        text=True,
        cwd=cwd,
        env=env,
        timeout=timeout,
    )


def import_opensim():
    """The ``opensim`` package (skipping the test module where it has no wheel), imported in
    a scratch folder (importing it creates ./opensim.log), logging errors only."""
    import tempfile

    here = os.getcwd()
    with tempfile.TemporaryDirectory() as scratch:
        os.chdir(scratch)
        try:
            module = pytest.importorskip("opensim", reason="pip install 'limbtrack[opensim]'")
            module.Logger.removeFileSink()
            module.Logger.setLevelString("error")
        finally:
            os.chdir(here)
    return module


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


def away_from_gimbal_lock(limb: Limb, q: np.ndarray, margin_deg: float = 15.0) -> np.ndarray:
    """Rows (N,) of URDF joint angles q (N, nq) where every spherical triple of ``limb`` is
    at least ``margin_deg`` from gimbal lock (its three axes at least that far from lying
    in one plane). At gimbal lock a triple's rotation fixes only a sum of two of its
    angles, so their split is not an error of the tracked rotation."""
    ok = np.ones(len(q), dtype=bool)
    index = {j.name: j for j in limb.joints}
    for group in limb.spherical:
        cols = [index[n].idx_q for n in group.names]
        for k, angles in enumerate(q[:, cols]):
            M = group.jacobian(angles)
            ok[k] &= np.linalg.svd(M, compute_uv=False)[-1] >= np.sin(np.radians(margin_deg))
    return ok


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


def write_estimates(
    path: Path, limb: Limb, trajectory, std_rad: float = 0.01, flags: np.ndarray | None = None
) -> Path:
    """A known motion of any chain written as an estimates CSV: 1-DoF joints as angles, ball
    joints and moving roots as quaternions (w first), every 1-sigma ``std_rad``."""
    from limbtrack.io import EstimatesWriter
    from limbtrack.tracker import Estimates

    values = []
    for joint in limb.joints:
        q = trajectory.q[:, joint.idx_q : joint.idx_q + joint.nq]
        values.append(np.roll(q, 1, axis=1) if joint.is_rotation else q)  # xyzw -> wxyz
    n = len(trajectory.time)
    flags = np.zeros(n, dtype=int) if flags is None else flags
    with EstimatesWriter(path, Estimates.column_names(limb.joints)) as writer:
        writer.write(trajectory.time, np.hstack([*values, np.full((n, limb.nv), std_rad)]), flags)
    return path


#: A leg whose hip is one ball joint (URDF type="ball") and a knee hinge, an IMU on
#: each segment: tests/test_moving_base.py and tests/test_bound.py.
HIP_BALL = """<robot name="ball_leg">
  <link name="pelvis"/>
  <joint name="hip" type="ball"><parent link="pelvis"/><child link="thigh"/></joint>
  <link name="thigh"/>
  <joint name="thigh_imu_fixed" type="fixed"><parent link="thigh"/><child link="thigh_imu"/>
    <origin xyz="0.07 0 -0.2" rpy="0 1.5708 0"/></joint>
  <link name="thigh_imu"/>
  <joint name="knee" type="revolute"><parent link="thigh"/><child link="shank"/>
    <origin xyz="0 0 -0.43"/><axis xyz="0 1 0"/>
    <limit lower="-0.1" upper="2.3" effort="1" velocity="1"/></joint>
  <link name="shank"/>
  <joint name="shank_imu_fixed" type="fixed"><parent link="shank"/><child link="shank_imu"/>
    <origin xyz="0.03 0 -0.18" rpy="0 1.5708 0"/></joint>
  <link name="shank_imu"/>
</robot>"""
