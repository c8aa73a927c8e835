"""Moving roots and ball joints: an arm on a moving, turning trunk; a hip as one ball joint;
the --base choices; the quaternion output."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest
from conftest import HIP_BALL

from limbtrack.errors import LimbtrackError, UnsupportedJoint
from limbtrack.io import read_estimates_csv
from limbtrack.limb import ImuSite, Limb
from limbtrack.measurement import SensorNoise
from limbtrack.observability import analyze_observability
from limbtrack.simulate import imu_readings, random_trajectory
from limbtrack.tracker import FilterSettings, Tracker

NOISE = SensorNoise(0.005, 0.03)
ARM_ON_TRUNK = {"trunk": "trunk_imu", "upper": "upper_arm_imu", "wrist": "wrist_imu"}


def rmse_deg(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.degrees(np.sqrt(np.mean((a - b) ** 2))))


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1])
def test_arm_on_a_moving_turning_trunk(seed):
    """120 s, the trunk turning and tilting by up to 75 deg and accelerating, gyro biases in
    the data and the filter: the shoulder relative to the trunk and the elbow within 1 deg
    from a known start (the trunk's own orientation is found by start-up), away from the
    shoulder's gimbal lock (abduction 90 deg, where flexion and rotation turn about one axis
    and only their sum is defined: there their std grows to cover it), and the std covering
    the errors everywhere."""
    limb = Limb("arm", ARM_ON_TRUNK, base="floating")
    assert limb.floating and limb.joints[0].kind == "floating"
    truth = random_trajectory(limb, 120.0, 100.0, seed=seed)
    bias = np.random.default_rng(seed).uniform(-0.02, 0.02, (3, 3))
    rec = imu_readings(limb, truth, NOISE, seed=seed + 10, gyro_bias=bias)
    start = {j.name: truth.q[0, j.idx_q] for j in limb.joints if not j.is_rotation}
    tracker = Tracker(limb, FilterSettings(noise=NOISE), start)
    est = tracker.track(rec)
    abduction = truth.q[:, limb.joints[limb.joint_names.index("shoulder_abduction")].idx_q]
    away = np.abs(abduction - np.pi / 2) > np.radians(10.0)
    away[:50] = False
    errors = {
        j.name: rmse_deg(est.q[away, j.idx_q], truth.q[away, j.idx_q])
        for j in limb.joints
        if not j.is_rotation
    }
    print(seed, {k: round(v, 2) for k, v in errors.items()})
    assert max(errors.values()) < 1.0, errors
    for j in limb.joints:
        if not j.is_rotation:
            err = np.abs(est.q[50:, j.idx_q] - truth.q[50:, j.idx_q])
            assert np.mean(err < 2.0 * est.q_std[50:, j.idx_v]) > 0.95, j.name
    assert not tracker.restarts
    # the root's linear acceleration is tracked too (in the trunk's axes)
    err_acc = est.sensors["base_accel"][200:, 0] - truth.base_accel[200:]
    assert np.sqrt(np.mean(err_acc**2)) < 0.5  # [m/s^2], amplitude about 3
    # only the trunk's heading is unobservable
    assert [d.joints for d in tracker.observability.absolute_unobservable] == [["root_joint"]]


def _doublets(t: np.ndarray, seed: int, peak: float = 15.0, width: float = 0.12) -> np.ndarray:
    """World-frame accelerations [m/s^2] (N, 3): every 1.5 s a push of ``peak`` and a pull
    back along a random axis (one sine period of 2 ``width`` s), so the velocity returns to
    zero after each (it peaks at 2 peak width / pi = 1.1 m/s)."""
    rng = np.random.default_rng(seed)
    a = np.zeros((len(t), 3))
    for t0 in np.arange(1.0, t[-1] - 1.0, 1.5):
        u = rng.normal(size=3)
        s = (t - t0) / width
        a += peak * (u / np.linalg.norm(u)) * (np.sin(np.pi * s) * ((s >= 0) & (s < 2)))[:, None]
    return a


@pytest.mark.parametrize("seed", [0, 1])
def test_a_floating_body_keeps_its_tilt_through_brief_large_accelerations(seed):
    """One IMU on a free body (as BROAD's) turning at up to 3 rad/s and pushed back and forth
    at +-15 m/s^2 while its velocity stays bounded: with the defaults the tilt stays within
    0.6 deg RMS and 4 deg at worst after 5 s (measured 0.25 / 0.30 RMS, 2.0 / 2.7 max; with
    the root's acceleration a Gauss-Markov process of 1 m/s^2 in its own axes, before the
    bounded-velocity model, 1.5 / 1.3 RMS and 11.5 / 8.4 max)."""
    limb = Limb("ring_chain", joints=["seg1_free"], imus={"imu1": ImuSite("seg1")})
    truth = random_trajectory(limb, 60.0, 100.0, seed=seed, max_frequency=0.5)
    R_world_root = np.stack([limb.T_world_imu(q)[0].rotation for q in truth.q])  # IMU = root
    a_world = _doublets(truth.time, seed)
    truth = replace(truth, base_accel=np.einsum("nji,nj->ni", R_world_root, a_world))
    rec = imu_readings(limb, truth, NOISE, seed=seed + 10)
    est = Tracker(limb, FilterSettings()).track(rec)
    R_est = np.stack([limb.T_world_imu(q)[0].rotation for q in est.q])
    up = np.einsum("nij,nij->n", R_est[:, 2:3, :], R_world_root[:, 2:3, :])  # world z in body
    tilt = np.degrees(np.arccos(np.clip(up, -1, 1)))[truth.time > 5.0]
    print(seed, f"tilt RMSE {np.sqrt(np.mean(tilt**2)):.2f} deg, max {tilt.max():.2f} deg")
    assert np.sqrt(np.mean(tilt**2)) < 0.6 and tilt.max() < 4.0


def test_a_hip_as_one_ball_joint_has_no_gimbal_lock():
    """A ball hip swinging through what a flexion-abduction-rotation triple would call its
    gimbal lock: the knee stays within 1 deg and the hip orientation within 2 deg."""
    limb = Limb(HIP_BALL, {"thigh": "thigh_imu", "shank": "shank_imu"})
    assert [j.kind for j in limb.joints] == ["ball", "revolute"]
    truth = random_trajectory(limb, 60.0, 100.0, seed=3)
    rec = imu_readings(limb, truth, NOISE, seed=4)
    est = Tracker(limb, FilterSettings(noise=NOISE), {"knee": truth.q[0, 4]}).track(rec)
    assert rmse_deg(est.joint("knee")[50:], truth.q[50:, 4]) < 1.0
    # hip orientation error: the angle of q_true^-1 q_est, about any axis but vertical
    # (its heading about gravity is not observable): tilt error of the thigh's axis
    R = [limb.T_world_imu(q)[0].rotation for q in est.q[50::50]]
    R_true = [limb.T_world_imu(q)[0].rotation for q in truth.q[50::50]]
    tilt = [np.degrees(np.arccos(np.clip(a[2] @ b[2], -1, 1))) for a, b in zip(R, R_true)]
    assert np.sqrt(np.mean(np.square(tilt))) < 2.0


def test_base_choices_override_the_root():
    for base, kind in (("ball", "ball"), ("floating", "floating")):
        limb = Limb("leg", {"pelvis": "pelvis_imu", "thigh": "thigh_imu"}, base=base)
        assert limb.joints[0].kind == kind, base
    assert Limb("leg", {"thigh": "thigh_imu"}, base="fixed").joints[0].name == "hip_flexion"
    with pytest.raises(LimbtrackError, match="IMU 'pelvis' is on frame 'pelvis_imu', which no"):
        Limb("leg", {"pelvis": "pelvis_imu", "thigh": "thigh_imu"}, base="fixed")
    # a root joint written floating in the URDF, fixed again
    limb = Limb("ring_chain", {"seg2": "imu2"}, base="fixed")
    assert [j.kind for j in limb.joints] == ["ball"]
    with pytest.raises(LimbtrackError, match="base must be one of urdf, fixed, ball, floating"):
        Limb("leg", {"thigh": "thigh_imu"}, base="free")


def test_floating_joint_away_from_the_root_is_refused():
    xml = HIP_BALL.replace('name="knee" type="revolute"', 'name="knee" type="floating"')
    with pytest.raises(UnsupportedJoint, match="'knee'.*must be the root of the chain"):
        Limb(xml, {"shank": "shank_imu"})


def test_floating_root_only_its_heading_is_unobservable():
    report = analyze_observability(Limb("ring_chain", {f"seg{k}": f"imu{k}" for k in range(1, 6)}))
    assert report.heading_joints == ["seg1_free"] and len(report.absolute_unobservable) == 1
    assert "rotation of 'seg1_free' about gravity" in report.messages()[0]


def test_cli_writes_quaternions_for_rotations(tmp_path):
    limb = Limb("leg", {"pelvis": "pelvis_imu", "thigh": "thigh_imu"}, base="ball")
    truth = random_trajectory(limb, 4.0, 100.0, seed=1)
    rec = imu_readings(limb, truth, NOISE, seed=2)
    rec.to_csv(tmp_path / "rec.csv")
    out = tmp_path / "est.csv"
    res = subprocess.run(
        [sys.executable, "-m", "limbtrack", "track", str(tmp_path / "rec.csv"), "--urdf", "leg",
         "--base", "ball", "--imu", "pelvis=pelvis_imu", "--imu", "thigh=thigh_imu",
         "--out", str(out)],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    cols = read_estimates_csv(out)
    names = list(cols)
    assert names[:5] == ["time", "root_joint_qw", "root_joint_qx", "root_joint_qy", "root_joint_qz"]
    assert {"root_joint_std_x", "root_joint_std_y", "root_joint_std_z", "hip_flexion_std"} <= set(
        names
    )
    q = np.column_stack([cols[f"root_joint_q{a}"] for a in "wxyz"])
    assert np.allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-6)
