"""Any limb: multi-joint arms, legs and a robot arm with several IMUs, from a known start.

Realistic noise per sample at 100 Hz: gyro 0.005 rad/s, accelerometer 0.03 m/s^2. Every
case must track each joint below 1 deg RMSE over 30 s of smooth random motion, counted
after the first 0.5 s (the joint rates at the start are not given and settle by then) and,
for a spherical triple (the human shoulder), away from its gimbal lock, where only a sum
of two of its angles is defined (there its std says so).
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from conftest import away_from_gimbal_lock, rmse_deg

from limbtrack.catalog import find_urdf
from limbtrack.limb import ImuSite, Limb
from limbtrack.measurement import SensorNoise
from limbtrack.simulate import imu_readings, random_trajectory
from limbtrack.tracker import UNKNOWN_HEADING_STD, FilterSettings, Tracker

NOISE = SensorNoise(gyro=0.005, accel=0.03)
HUMAN_ARM = [
    "left_shoulder_Z",
    "left_shoulder_X",
    "left_shoulder_Y",
    "left_elbow_Z",
    "left_elbow_Y",
]


def human_arm() -> Limb:
    return Limb(
        find_urdf("human"),
        imus={
            "upper": ImuSite("left_upperarm", (0.0, -0.15, 0.05)),
            "fore": ImuSite("left_lowerarm", (0.0, -0.2, 0.03)),
        },
        joints=HUMAN_ARM,
        gravity=(0, -9.81, 0),
    )


def leg() -> Limb:
    return Limb("leg", imus={"thigh": "thigh_imu", "shank": "shank_imu", "foot": "foot_imu"})


def ur5() -> Limb:
    return Limb(
        "ur5",
        imus={
            "fore": ImuSite("forearm_link", (0.1, 0.0, 0.05)),
            "tool": ImuSite("wrist_3_link", (0.0, 0.05, 0.03)),
        },
    )


CASES = {
    "human_left_arm_5_joints": (human_arm, 5, 2),
    "leg_6_joints": (leg, 6, 3),
    "ur5_6_joints": (ur5, 6, 2),
}


@pytest.mark.parametrize("name", list(CASES))
@pytest.mark.parametrize("seed", [0, 2])
def test_known_start_tracks_every_joint_below_one_degree(name, seed):
    make, nv, n_imu = CASES[name]
    limb = make()
    assert limb.nv == nv and len(limb.imus) == n_imu
    truth = random_trajectory(limb, 30.0, 100.0, seed=seed)
    rec = imu_readings(limb, truth, NOISE, seed=seed + 50)
    tracker = Tracker(
        limb, FilterSettings(noise=NOISE), initial_pose=dict(zip(limb.joint_names, truth.theta[0]))
    )
    est = tracker.track(rec)
    away = away_from_gimbal_lock(limb, truth.theta)
    away[:50] = False
    assert away.mean() > 0.5
    rmse = rmse_deg(est.angle[away], truth.theta[away])
    print(name, seed, dict(zip(limb.joint_names, rmse.round(3))))
    assert np.all(rmse < 1.0), dict(zip(limb.joint_names, rmse))
    assert not tracker.restarts
    # and the std covers the error: at most 6 std anywhere after 0.5 s (measured 3.0-4.1;
    # UR5 seed 2 was 12.7 while the start-up claimed rates it could not tell apart)
    z = np.abs(est.angle - truth.theta)[50:] / est.angle_std[50:]
    assert z.max() < 6.0, z.max()


def test_parallel_hinges_moving_at_the_start_are_told_apart():
    """UR5 shoulder lift and elbow are parallel: the gyros see only the sum of their rates,
    the accelerometers the split, quadratically (two solutions). A motion that starts
    fast, with large gyro biases: the start-up tries both sides and the tracker follows
    (before the rate multi-start: lift and elbow 34 deg RMSE, error 114 times the std)."""
    from limbtrack.plan import synthetic_motions
    from limbtrack.startup import KNOWN_ANGLE_STD

    limb = CASES["ur5_6_joints"][0]()
    motion = synthetic_motions(limb, 10.0, 100.0, n_motions=6, seed=0)[5]
    rng = np.random.default_rng(5017)
    bias = rng.normal(0.0, 0.05, (len(limb.imus), 3))
    rec = imu_readings(limb, motion, NOISE, seed=5018, gyro_bias=bias)
    start = motion.q[0] + rng.normal(0.0, KNOWN_ANGLE_STD, limb.nv)
    tracker = Tracker(limb, FilterSettings(noise=NOISE), dict(zip(limb.joint_names, start)))
    L = tracker.layout
    x0 = tracker.initial(rec).x
    rate_error = x0[L.mean(L.v)] - motion.dtheta[0]
    print("start rates", motion.dtheta[0].round(2), "error", rate_error.round(2))
    assert abs(motion.dtheta[0, 1] - motion.dtheta[0, 2]) > 2.0  # lift and elbow differ
    assert np.abs(rate_error).max() < 0.5
    est = tracker.track(rec)
    err = np.abs(est.angle - motion.q)[50:]
    print("RMSE", rmse_deg(est.angle, motion.q, skip=50).round(2))
    assert np.all(rmse_deg(est.angle, motion.q, skip=50) < 1.0)
    assert (err / est.angle_std[50:]).max() < 6.0


@pytest.mark.parametrize("seed", [0, 2])
def test_an_unknown_heading_does_not_leak_into_the_joints_that_are_seen(seed):
    """The 7-joint arm from an unknown start: its shoulder triple holds a heading no reading
    fixes, and the start-up picks one. The motion turned about gravity is what the filter
    then follows; the shoulder's joint limits must not cut it off (they did: elbow 36 deg
    and forearm 28 deg off, with a std of 2-4 deg)."""
    limb = Limb("arm", imus={"upper": "upper_arm_imu", "wrist": "wrist_imu", "hand": "hand_imu"})
    truth = random_trajectory(limb, 20.0, 100.0, seed=100 + seed)
    bias = np.random.default_rng(seed).normal(0, 0.01, (len(limb.imus), 3))
    rec = imu_readings(limb, truth, NOISE, seed=200 + seed, gyro_bias=bias)
    tracker = Tracker(limb, FilterSettings())
    heading = np.isin(limb.joint_names, tracker.observability.heading_joints)
    assert list(np.array(limb.joint_names)[heading]) == [
        "shoulder_flexion", "shoulder_abduction", "shoulder_rotation"
    ]  # fmt: skip
    tracker.record = True
    est = tracker.track(rec)
    seen = rmse_deg(est.angle, truth.theta, skip=100)[~heading]
    print("seen joints RMSE", seen.round(2))
    assert np.all(seen < 1.0)
    # the heading keeps the variance of its prior (a turn's), whatever the readings: in
    # the estimator's tangent, along the shoulder's turn about gravity
    d = tracker._heading_direction
    nv = len(d)
    out = tracker.last_out
    prior = float(d @ out["P_start"][:nv, :nv] @ d)
    along = np.einsum("i,nij,j->n", d, out["P"][:, :nv, :nv], d)
    print(
        "heading std deg: prior",
        np.degrees(np.sqrt(prior)),
        "least",
        np.degrees(np.sqrt(along.min())),
    )
    assert np.sqrt(prior) >= 0.99 * UNKNOWN_HEADING_STD
    assert (along >= 0.999 * prior).all()


def test_several_imus_enter_one_update():
    """Dropping the foot IMU loses the ankle: its readings were used in the same update."""
    limb = leg()
    truth = random_trajectory(limb, 10.0, 100.0, seed=3)
    rec = imu_readings(limb, truth, NOISE, seed=4)
    start = dict(zip(limb.joint_names, truth.theta[0]))
    full = Tracker(limb, FilterSettings(noise=NOISE), initial_pose=start).track(rec)
    rec.gyro[:, 2] = np.nan
    rec.accel[:, 2] = np.nan
    partial = Tracker(limb, FilterSettings(noise=NOISE), initial_pose=start).track(rec)
    ankle = limb.joint_names.index("ankle_dorsiflexion")
    assert rmse_deg(full.angle, truth.theta)[ankle] < 1.0
    assert (
        rmse_deg(partial.angle, truth.theta)[ankle] > 3 * rmse_deg(full.angle, truth.theta)[ankle]
    )


def test_observability_warning_fires_for_vertical_first_joint_and_not_for_the_elbow():
    assert Tracker(ur5()).observability.heading_joints == ["shoulder_pan_joint"]
    assert Tracker(Limb("elbow_forearm", imus={"w": "wrist_imu"})).observability.ok


def _cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "limbtrack", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=300,
    )


def test_cli_warns_naming_the_joint_and_the_remedy(tmp_path):
    limb = ur5()
    truth = random_trajectory(limb, 3.0, 100.0, seed=5)
    imu_readings(limb, truth, NOISE, seed=6).to_csv(tmp_path / "rec.csv")
    imus = ["--imu", "fore=forearm_link@0.1,0,0.05", "--imu", "tool=wrist_3_link@0,0.05,0.03"]
    res = _cli("track", tmp_path / "rec.csv", "--urdf", "ur5", *imus, "--out", tmp_path / "e.csv")
    assert res.returncode == 0, res.stderr
    warning = [line for line in res.stderr.splitlines() if line.startswith("limbtrack: warning:")]
    assert len(warning) == 3
    # lift and elbow are parallel hinges before both IMUs: their split turns no IMU
    lever = [w for w in warning if "turns none of the IMUs" in w]
    assert len(lever) == 1 and "'shoulder_lift_joint', 'elbow_joint'" in lever[0]
    heading = [w for w in warning if "about gravity" in w]
    assert len(heading) == 1 and "shoulder_pan_joint" in heading[0] and "--initial" in heading[0]
    # two IMUs at rest fix 3 of the 6 angles: the start itself is ambiguous
    ambiguous = [w for w in warning if "starting pose is ambiguous" in w]
    assert len(ambiguous) == 1 and "fix only 3 of the 6 degrees of freedom" in ambiguous[0]
    # With the starting pose given, the heading is known and the start is not ambiguous.
    initial = ",".join(f"{n}={v}" for n, v in zip(limb.joint_names, truth.theta[0]))
    res = _cli(
        "track",
        tmp_path / "rec.csv",
        "--urdf",
        "ur5",
        *imus,
        "--initial",
        initial,
        "--out",
        tmp_path / "e.csv",
    )
    assert res.returncode == 0
    # only the split of lift and elbow remains: a starting pose does not tell it apart
    assert [line for line in res.stderr.splitlines() if "warning" in line] == lever


def test_cli_is_silent_when_nothing_is_hidden(tmp_path, elbow_recording):
    rec, _ = elbow_recording
    rec.to_csv(tmp_path / "rec.csv")
    res = _cli(
        "track",
        tmp_path / "rec.csv",
        "--urdf",
        "elbow_forearm",
        "--imu",
        "wrist=wrist_imu",
        "--out",
        tmp_path / "e.csv",
    )
    assert res.returncode == 0 and "warning" not in res.stderr


def test_cli_scales_the_model_to_the_subject(tmp_path):
    from limbtrack.scaling import scale_urdf

    small = Limb(scale_urdf("elbow_forearm", height=1.5), imus={"wrist": "wrist_imu"})
    truth = random_trajectory(small, 10.0, 100.0, seed=8)
    imu_readings(small, truth, SensorNoise(0.01, 0.05), seed=9).to_csv(tmp_path / "rec.csv")
    base = ["track", tmp_path / "rec.csv", "--urdf", "elbow_forearm", "--imu", "wrist=wrist_imu"]
    assert _cli(*base, "--height", "1.5", "--out", tmp_path / "scaled.csv").returncode == 0
    from limbtrack.io import read_estimates_csv

    est = read_estimates_csv(tmp_path / "scaled.csv")
    angle = np.column_stack([est["elbow_flexion"], est["forearm_pronation"]])
    assert np.all(rmse_deg(angle, truth.theta, skip=100) < 0.5)
    res = _cli(*base, "--segment", "forearm=abc", "--out", tmp_path / "x.csv")
    assert res.returncode == 1 and "--segment must look like LINK=M" in res.stderr
