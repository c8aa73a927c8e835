"""Tracking known trajectories: accuracy, start-up from an unknown pose, chunking, errors."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import rmse_deg

from limbtrack.demo import PAPER_RMSE_DEG, run_demo
from limbtrack.errors import JointNotFound, LimbtrackError
from limbtrack.limb import ImuSite, Limb
from limbtrack.measurement import ACCEL_NOISE_FIXED, ACCEL_NOISE_FLOATING, SensorNoise
from limbtrack.process import ProcessModel
from limbtrack.simulate import imu_readings, random_trajectory
from limbtrack.tracker import FilterSettings, Tracker


def test_paper_experiment_beats_paper_rmse_from_far_start():
    """5 minutes at 100 Hz, one wrist IMU, start 43 deg / -60 deg away from zero, unknown."""
    result = run_demo(duration=300.0, seed=0)
    assert abs(result.trajectory.theta[0, 0]) > 0.7 and abs(result.trajectory.theta[0, 1]) > 1.0
    # Stated bounds: a quarter of the paper's RMSE (2.1 / 3.1 deg).
    assert result.rmse_deg["elbow_flexion"] < PAPER_RMSE_DEG["elbow_flexion"] / 4
    assert result.rmse_deg["forearm_pronation"] < PAPER_RMSE_DEG["forearm_pronation"] / 4
    # The reported 1-sigma is honest: the RMSE is within a factor 3 of the mean std.
    est = result.estimates
    for j, name in enumerate(est.joint_names):
        mean_std = np.degrees(est.angle_std[:, j].mean())
        assert mean_std / 3 < result.rmse_deg[name] < 3 * mean_std


@pytest.mark.parametrize("seed", [21, 22, 23])
def test_unknown_start_converges_within_a_second(elbow, seed):
    rng = np.random.default_rng(seed)
    start = {"elbow_flexion": rng.uniform(-1.3, 0.8), "forearm_pronation": rng.uniform(-1.2, 1.2)}
    truth = random_trajectory(elbow, 10.0, 100.0, seed=seed, start=start)
    rec = imu_readings(elbow, truth, SensorNoise(0.01, 0.05), seed=seed + 100)
    est = Tracker(elbow).track(rec)
    assert np.all(rmse_deg(est.angle, truth.theta, skip=100) < 0.5)


def test_known_start_pose_is_used(elbow, elbow_recording):
    rec, truth = elbow_recording
    start = dict(zip(elbow.joint_names, truth.theta[0]))
    est = Tracker(elbow, initial_pose=start).track(rec)
    assert np.allclose(est.angle[0], truth.theta[0], atol=np.radians(1.0))
    with pytest.raises(
        JointNotFound, match="no movable joint 'elbow'.*elbow_flexion, forearm_pronation"
    ):
        Tracker(elbow, initial_pose={"elbow": 0.1})


def test_two_halves_equal_one_run(elbow, elbow_recording):
    rec, _ = elbow_recording
    # (the mounting is fitted on the first chunk a tracker gets: held as given here, so
    # that both runs track with the same sites)
    settings = FilterSettings(mounting=False)
    whole = Tracker(elbow, settings).track(rec)
    tracker = Tracker(elbow, settings)
    a = tracker.process(rec.slice(0, 777))
    b = tracker.process(rec.slice(777, len(rec)))
    assert np.allclose(np.concatenate([a.angle, b.angle]), whole.angle, atol=1e-12)
    assert np.allclose(np.concatenate([a.angle_std, b.angle_std]), whole.angle_std, atol=1e-12)


def test_state_can_be_saved_and_restored(elbow, elbow_recording):
    rec, _ = elbow_recording
    tracker = Tracker(elbow)
    tracker.process(rec.slice(0, 500))
    saved = tracker.state.copy()
    first = tracker.process(rec.slice(500, 900))
    tracker.state = saved
    again = tracker.process(rec.slice(500, 900))
    assert np.array_equal(first.angle, again.angle)
    # the mounting's sensitivities are part of the state
    assert np.array_equal(first.angle_std, again.angle_std)
    assert np.array_equal(first.mounting_std, again.mounting_std)


def test_uncertainty_shrinks_after_start(elbow, elbow_recording):
    rec, _ = elbow_recording
    est = Tracker(elbow).track(rec)
    assert np.all(est.angle_std[-1] < est.angle_std[0])
    assert np.all(est.angle_std[-1] > 0)


def test_time_gaps_use_actual_dt(elbow):
    truth = random_trajectory(elbow, 10.0, 100.0, seed=31)
    keep = np.ones(len(truth.time), bool)
    keep[300:340] = False  # a 0.4 s gap
    keep[::7] = False  # jitter: irregular sampling
    from limbtrack.simulate import Trajectory

    sub = Trajectory(
        truth.time[keep],
        truth.joint_names,
        truth.theta[keep],
        truth.dtheta[keep],
        truth.ddtheta[keep],
    )
    rec = imu_readings(elbow, sub, SensorNoise(0.01, 0.05), seed=32)
    est = Tracker(elbow).track(rec)
    assert np.all(rmse_deg(est.angle, sub.theta, skip=100) < 0.5)


def test_settings_validate_themselves():
    with pytest.raises(ValueError, match="limit_margin must be >= 0"):
        FilterSettings(limit_margin=-1.0)
    with pytest.raises(ValueError, match="SensorNoise.gyro must be a positive number"):
        SensorNoise(gyro=0.0)
    with pytest.raises(ValueError, match="accel_time_constant must be a positive"):
        ProcessModel(accel_time_constant=-1)
    with pytest.raises(TypeError):
        FilterSettings(gyro_biass=False)  # a misspelled setting raises


def test_the_accelerometer_noise_defaults_by_the_limbs_root():
    """Unset, the accelerometer noise is the root's default, and the tracker says which."""
    fixed = Limb("elbow_forearm", {"wrist": "wrist_imu"})
    floating = Limb("arm", {"trunk": "trunk_imu", "wrist": "wrist_imu"}, base="floating")
    # a UR5 with IMUs beyond both the lift and the elbow: only lever arms split them
    lever = Limb("ur5", {"fore": ImuSite("forearm_link"), "tool": ImuSite("wrist_3_link")})
    for limb, noise, source in [
        (fixed, SensorNoise(), "fixed root"),
        (floating, SensorNoise(), "floating root"),
        (lever, SensorNoise(), "lever arms"),
        (floating, SensorNoise(accel=0.7), "given"),
    ]:
        tracker = Tracker(limb, FilterSettings(noise=noise))
        expected = {"fixed root": ACCEL_NOISE_FIXED, "given": 0.7}.get(source, ACCEL_NOISE_FLOATING)
        assert tracker.settings.noise.accel == expected
        assert tracker.accel_noise_source == source
        assert noise.for_limb(limb).accel == expected  # the same without a tracker
    assert (ACCEL_NOISE_FIXED, ACCEL_NOISE_FLOATING) == (2.0, 0.3)
    with pytest.raises(ValueError, match=r"SensorNoise.accel is None .*call for_limb"):
        SensorNoise().variances(1)


def test_process_model_from_paper_round_trip():
    pm = ProcessModel.from_paper(alpha=0.9, u_std=2.0, rate_hz=100.0)
    assert np.isclose(pm.alpha(0.01), 0.9)
    assert np.isclose(pm.u_std(0.01), 2.0)


def test_recording_without_finite_start_is_refused(elbow, elbow_recording):
    rec, _ = elbow_recording
    bad = rec.slice(0, 50)
    bad.gyro[:10] = np.nan
    bad.accel[:10] = np.nan
    with pytest.raises(LimbtrackError, match="no finite reading"):
        Tracker(elbow).track(bad)


SLIDER_URDF = """<robot name="slider">
  <link name="base"/>
  <joint name="slide" type="prismatic"><parent link="base"/><child link="carriage"/>
    <axis xyz="1 0 0"/><limit lower="-0.5" upper="0.5" effort="1" velocity="1"/></joint>
  <link name="carriage"/>
  <joint name="hinge" type="revolute"><parent link="carriage"/><child link="arm"/>
    <axis xyz="0 1 0"/><limit lower="-1.5" upper="1.5" effort="1" velocity="1"/></joint>
  <link name="arm"/>
  <joint name="imu_fixed" type="fixed"><parent link="arm"/><child link="imu"/>
    <origin xyz="0 0 -0.3"/></joint>
  <link name="imu"/>
</robot>"""


def _slider_run(mounting):
    from limbtrack.limb import Limb

    limb = Limb(SLIDER_URDF, imus={"imu": "imu"})
    truth = random_trajectory(limb, 5.0, 100.0, seed=3)
    rec = imu_readings(limb, truth, SensorNoise(0.005, 0.03), seed=4)
    tracker = Tracker(
        limb,
        FilterSettings(noise=SensorNoise(0.005, 0.03), mounting=mounting),
        initial_pose={n: (v, 1e-4) for n, v in zip(limb.joint_names, truth.theta[0])},
    )
    return tracker, tracker.track(rec), truth


def test_prismatic_chain_is_tracked():
    """A slider rig, its IMU's site vouched for (machined)."""
    tracker, est, truth = _slider_run(False)
    # The hinge is seen by gravity; the slide's position only through its double-integrated
    # acceleration (no reading depends on where the carriage is), so check its velocity.
    assert np.abs(est.angle[50:, 1] - truth.theta[50:, 1]).max() < np.radians(1.0)
    assert np.sqrt(np.mean((est.velocity[50:, 0] - truth.dtheta[50:, 0]) ** 2)) < 0.05  # [m/s]
    assert any(
        d.kind != "heading" and "slide" in d.joints
        for d in tracker.observability.absolute_unobservable
    )


@pytest.mark.xfail(
    strict=True,
    reason="open (issue 20): the default fits the IMU's turn about the hinge from the start "
    "stated to 1e-4 rad as +0.3 +- 0.5 deg (noise), and the filter's gain, which does not "
    "weigh the mounting's uncertainty (consider analysis, not Schmidt), puts the conflict "
    "into the slide: its velocity 0.098 m/s RMSE against 0.041 with the site vouched for",
)
def test_the_default_mounting_fit_does_not_make_the_slider_worse():
    _, est, truth = _slider_run("auto")
    assert np.sqrt(np.mean((est.velocity[50:, 0] - truth.dtheta[50:, 0]) ** 2)) < 0.05


@pytest.fixture(scope="module")
def arm3():
    from limbtrack.limb import Limb

    return Limb("arm", imus={"upper": "upper_arm_imu", "wrist": "wrist_imu", "hand": "hand_imu"})


@pytest.mark.parametrize("seed", [2, 9])
def test_unknown_start_of_a_multi_imu_arm_finds_the_pose(arm3, seed):
    """The 7-joint arm from an unknown start: a few samples of gravity may fit several poses
    about as well (seed 2: the start-up fit once took the forearm 64 deg off at a std of
    1.3 deg, until candidates came from distinct basins). Each distinct local solution is
    tracked over the first 5 s and the best taken; the joints the IMUs see end accurate and
    covered by their std, whichever seed."""
    truth = random_trajectory(arm3, 20.0, 100.0, seed=seed)
    rec = imu_readings(arm3, truth, SensorNoise(0.01, 0.05), seed=seed + 50)
    tracker = Tracker(arm3)
    est = tracker.track(rec)
    if seed == 2:
        assert tracker.start_alternatives >= 1
    if tracker.start_alternatives:
        assert len(tracker.start_scores) == tracker.start_alternatives + 1
        assert tracker.start_choice == int(np.argmin(tracker.start_scores))
    seen = [
        i
        for i, j in enumerate(arm3.joint_names)
        if j not in set(tracker.observability.heading_joints)
    ]
    assert seen == [3, 4, 5, 6]  # elbow, forearm, wrist: the shoulder is the heading
    err = np.abs(est.angle - truth.q)[200:, seen]
    assert np.degrees(np.sqrt(np.mean(err**2, axis=0))).max() < 0.5
    assert (err < 3.0 * est.angle_std[200:, seen]).all()
    # the shoulder's angles (of the heading no reading fixes) are reported within a turn of
    # the middle of each one's URDF range
    for i in range(3):
        j = arm3.joints[i]
        mid = 0.5 * (j.lower + j.upper)
        assert (np.abs(est.angle[:, i] - mid) <= np.pi + 1e-9).all(), j.name


def test_start_poses_a_turn_apart_are_one_pose():
    from limbtrack.datasets import openaxes_limb
    from limbtrack.startup import _pose_distance

    limb = openaxes_limb("nominal")  # UR5 joints range over +-2 pi
    q = np.array([0.3, -1.0, 0.5])
    assert _pose_distance(limb, q, q + np.array([0.0, 2 * np.pi, -2 * np.pi])) < 1e-9
    assert _pose_distance(limb, q, q + np.array([0.0, 0.0, 0.2])) == pytest.approx(0.2)


def test_unknown_start_of_a_joint_with_more_than_a_turn_takes_the_nearest_turn():
    """The UR5's joints range over +-2 pi: q and q + 2 pi read the same, and the start-up
    took the lift a turn away, against its limit; the filter then fought the limit (379
    deg off at 809 std). Of the turn-equivalent angles it now takes the one nearest the
    prior (the reference pose at the start, the prediction at a restart)."""
    from limbtrack.datasets import openaxes_limb

    limb = openaxes_limb("nominal")
    truth = random_trajectory(limb, 20.0, 100.0, seed=6)
    rec = imu_readings(limb, truth, SensorNoise(0.01, 0.05), seed=56)
    est = Tracker(limb).track(rec)
    seen = [limb.joint_names.index(n) for n in ("shoulder_lift_joint", "wrist_1_joint")]
    err = np.abs(est.angle - truth.q)[200:, seen]
    assert np.degrees(np.sqrt(np.mean(err**2, axis=0))).max() < 0.5
    assert (err < 3.0 * est.angle_std[200:, seen]).all()
