"""Each IMU's mounting as constant parameters of the recording (``limbtrack.mounting``).

What no reading tells (an IMU turned about its own joint) is held at its prior unless a
stated start fixes it; the rest is fitted on the recording's start and kept only when it
predicts the span after it better. Simulated elbow/forearm, 40 s at 100 Hz, sensor noise
as the filter is told: the fit is judged on readings it was not fitted on, so an exact
mounting must come out unchanged and a wrong one recovered within its reported std.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import limbtrack as lt
from limbtrack.mounting import structural_directions
from limbtrack.simulate import imu_readings, random_trajectory

NOISE = lt.SensorNoise(0.01, 0.05)
ELBOW = {"wrist": "wrist_imu"}


@pytest.mark.parametrize(
    ("urdf", "imus", "held"),
    [
        ("elbow_forearm", ELBOW, [(("forearm_pronation",), ("wrist",))]),
        (
            "leg",
            {"thigh": "thigh_imu", "shank": "shank_imu", "foot": "foot_imu"},
            [(("ankle_inversion",), ("foot",))],
        ),
        (
            "arm",
            {"upper": "upper_arm_imu", "wrist": "wrist_imu", "hand": "hand_imu"},
            [(("wrist_deviation",), ("hand",))],
        ),
    ],
)
def test_the_turn_about_an_imus_own_joint_is_the_one_direction_no_reading_tells(urdf, imus, held):
    """Turning the last IMU about the last joint's axis reads as that joint's angle; every
    other IMU has a joint beyond it whose motion tells its turn apart. Stating the joints'
    start fixes it."""
    limb = lt.Limb(urdf, imus)
    dirs = structural_directions(limb, set())
    assert [(d.joints, d.imus) for d in dirs] == held
    g = dirs[0].g.reshape(-1, 6)
    k = limb.imu_names.index(held[0][1][0])
    assert np.allclose(np.delete(g, k, axis=0), 0.0)  # it moves that IMU alone
    assert structural_directions(limb, set(limb.joint_names)) == []


def _mounted(limb: lt.Limb, turn_deg: float, offset_m: float, seed: int):
    """The limb with its wrist IMU turned about a random axis and shifted along another."""
    rng = np.random.default_rng(seed)
    axis = rng.normal(size=3)
    shift = rng.normal(size=3)
    turn = np.radians(turn_deg) * axis / np.linalg.norm(axis)
    offset = offset_m * shift / np.linalg.norm(shift)
    T = limb.imus[0].T_joint_imu
    placed = pin.SE3(T.rotation @ pin.exp3(turn), T.translation + offset)
    return limb.remounted({"wrist": placed}), np.r_[turn, offset]


def _run(turn_deg: float, offset_m: float, seed: int, pose_error_deg=(0.0, 0.0), stated=True):
    limb = lt.Limb("elbow_forearm", ELBOW)
    true_limb, truth_mount = _mounted(limb, turn_deg, offset_m, seed)
    truth = random_trajectory(limb, 40.0, 100.0, seed=seed)
    rec = imu_readings(true_limb, truth, NOISE, seed=seed + 100)
    start = {
        j: (float(truth.q[0, i] + np.radians(pose_error_deg[i])), np.radians(5.0))
        for i, j in enumerate(limb.joint_names)
    }
    tracker = lt.Tracker(limb, lt.FilterSettings(noise=NOISE), start if stated else {})
    est = tracker.track(rec)
    return tracker, est, truth, truth_mount


@pytest.mark.parametrize("seed", [1, 2])
def test_an_exact_mounting_comes_out_unchanged(seed):
    tracker, est, truth, _ = _run(0.0, 0.0, seed)
    m = tracker.mounting
    print(m.reason)
    # whether the fit is kept or not, it lies within its own std of the exact sites
    assert (np.abs(m.value) <= 3.0 * m.std + 1e-9).all(), (m.value, m.std)
    exact = lt.Tracker(
        tracker.user_limb,
        lt.FilterSettings(noise=NOISE, mounting=False),
        dict(zip(tracker.limb.joint_names, truth.q[0])),
    ).track(tracker_recording(tracker, truth, seed))
    err = np.degrees(np.sqrt(np.mean((est.angle - truth.q)[100:] ** 2, axis=0)))
    err_exact = np.degrees(np.sqrt(np.mean((exact.angle - truth.q)[100:] ** 2, axis=0)))
    print("RMSE deg calibrated", err.round(2), "sites vouched for", err_exact.round(2))
    assert (err < err_exact + 0.3).all()


def tracker_recording(tracker, truth, seed):
    """The readings _run simulated (the exact sites, the same noise seed)."""
    return imu_readings(tracker.user_limb, truth, NOISE, seed=seed + 100)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_a_mounting_5_deg_and_2_cm_off_is_recovered_within_its_std(seed):
    tracker, est, truth, mount = _run(5.0, 0.02, seed)
    m = tracker.mounting
    print(m.reason)
    print("turn deg", np.degrees(m.value[0, :3]).round(2), "true", np.degrees(mount[:3]).round(2))
    print("std deg", np.degrees(m.std[0, :3]).round(2))
    print("offset mm", (1000 * m.value[0, 3:]).round(1), "true", (1000 * mount[3:]).round(1))
    print("std mm", (1000 * m.std[0, 3:]).round(1))
    assert m.fitted, m.reason
    z = np.abs(m.value[0] - mount) / m.std[0]
    assert (z < 3.0).all(), z
    # and the angles: as accurate as the mounting allows, their std covering the error
    err = np.abs(est.angle - truth.q)[100:]
    assert np.degrees(np.sqrt(np.mean(err**2, axis=0))).max() < 2.0
    assert np.mean(err < 2.0 * est.angle_std[100:]) > 0.9


@pytest.mark.parametrize("seed", [1, 2])
def test_a_stated_pose_makes_no_joint_worse_than_none(seed):
    """The start stated (to 5 deg, as by default) with the mounting 5 deg and 2 cm off: no
    joint ends worse than when the start is not stated at all."""
    _, est, truth, _ = _run(5.0, 0.02, seed)
    _, free, _, _ = _run(5.0, 0.02, seed, stated=False)
    rmse = np.degrees(np.sqrt(np.mean((est.angle - truth.q)[100:] ** 2, axis=0)))
    rmse_free = np.degrees(np.sqrt(np.mean((free.angle - truth.q)[100:] ** 2, axis=0)))
    print("RMSE stated", rmse.round(2), "unstated", rmse_free.round(2))
    assert (rmse <= rmse_free + 0.1).all()


@pytest.mark.parametrize("seed", [1, 2])
@pytest.mark.parametrize("wrong", [0, 1], ids=["flexion", "pronation"])
def test_a_pose_stated_5_deg_wrong_ends_within_its_std(seed, wrong):
    """One joint's start stated 5 deg off (its stated std: 5 deg). Pronation's start fixes
    the IMU's turn about the forearm only to the stated accuracy, so its error stays inside
    its std; flexion is told by gravity, and the wrong statement is overruled."""
    pose_error = [0.0, 0.0]
    pose_error[wrong] = 5.0
    tracker, est, truth, _ = _run(5.0, 0.02, seed, pose_error_deg=pose_error)
    print(tracker.mounting.reason)
    err = np.abs(est.angle - truth.q)[100:, wrong]
    if wrong == 0:
        print("flexion RMSE deg", np.degrees(np.sqrt(np.mean(err**2))).round(3))
        assert np.degrees(np.sqrt(np.mean(err**2))) < 0.3
        return
    inside = np.mean(err < 2.0 * est.angle_std[100:, wrong])
    print("within 2 std", round(inside, 3), "final error deg", np.degrees(err[-1]).round(2))
    assert inside > 0.95
    assert err[-1] < 2.0 * est.angle_std[-1, wrong]
