"""Real-sensor effects: gyro bias, IMU mounting 5 deg off and 2 cm away, rest detection."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from conftest import rmse_deg

from limbtrack.limb import ImuSite, Limb
from limbtrack.measurement import SensorNoise, still_gyro_noise
from limbtrack.simulate import imu_readings, random_trajectory
from limbtrack.tracker import FilterSettings, Flag, Tracker

NOISE = SensorNoise(gyro=0.005, accel=0.03)


def mis_mounted(nominal: Limb, seed: int, angle_deg: float = 5.0, offset_m: float = 0.02):
    """The same limb with every IMU rotated angle_deg about a random axis and moved offset_m."""
    rng = np.random.default_rng(seed)
    sites, truth = {}, {}
    for imu in nominal.imus:
        axis = rng.normal(size=3)
        rot = np.radians(angle_deg) * axis / np.linalg.norm(axis)
        off = rng.normal(size=3)
        off = offset_m * off / np.linalg.norm(off)
        T = imu.T_joint_imu
        R = T.rotation @ pin.exp3(rot)
        parent = nominal.model.names[imu.parent_joint]
        # the parent joint's child link carries the joint's frame
        link = [
            f.name
            for f in nominal.model.frames
            if f.parentJoint == imu.parent_joint and f.type == pin.FrameType.BODY
        ][0]
        T_link = nominal.model.frames[nominal.model.getFrameId(link)].placement
        T_link_imu = T_link.inverse() * pin.SE3(R, T.translation + off)
        sites[imu.name] = ImuSite(
            link, tuple(T_link_imu.translation), tuple(pin.rpy.matrixToRpy(T_link_imu.rotation))
        )
        truth[imu.name] = (rot, off, parent)
    true_limb = Limb(nominal.urdf_path or "elbow_forearm", imus=sites, joints=nominal.joint_names)
    return true_limb, truth


CASES = {
    "elbow_forearm": lambda: Limb("elbow_forearm", imus={"wrist": "wrist_imu"}),
    "arm": lambda: Limb("arm", imus={"upper": "upper_arm_imu", "wrist": "wrist_imu"}),
}


@pytest.mark.parametrize("name", list(CASES))
def test_bias_and_mounting_error_are_estimated(name):
    nominal = CASES[name]()
    true_limb, true_mount = mis_mounted(nominal, seed=1)
    truth = random_trajectory(true_limb, 60.0, 100.0, seed=2)
    bias = np.random.default_rng(3).normal(0.0, 0.02, (len(nominal.imus), 3))
    rec = imu_readings(true_limb, truth, NOISE, seed=4, gyro_bias=bias)
    start = dict(zip(nominal.joint_names, truth.theta[0]))
    plain = Tracker(nominal, FilterSettings(noise=NOISE, mounting=False), initial_pose=start)
    plain = plain.track(rec)
    tracker = Tracker(nominal, FilterSettings(noise=NOISE, mounting=True), initial_pose=start)
    est = tracker.track(rec)
    after = 500  # the mounting is learnt over the first seconds of motion
    rmse = dict(zip(nominal.joint_names, rmse_deg(est.angle, truth.theta, skip=after)))
    print(name, "calibrated", rmse, "nominal only", rmse_deg(plain.angle, truth.theta, skip=after))
    assert rmse.get("elbow_flexion", 0) <= 1.0
    assert rmse.get("forearm_pronation", 0) <= 1.5
    assert all(v <= 1.5 for v in rmse.values())
    # Without calibration the same recording is tracked worse: the error is real.
    assert rmse_deg(plain.angle, truth.theta, skip=after).max() > 2 * max(rmse.values())
    # What was estimated: the mounting rotation to 1 deg, the offset to 5 mm, the bias.
    for k, imu in enumerate(nominal.imus):
        rot, off, _ = true_mount[imu.name]
        assert np.degrees(np.linalg.norm(est.sensors["mount_rotation"][-1, k] - rot)) < 1.0
        assert np.linalg.norm(est.sensors["mount_offset"][-1, k] - off) < 0.005
        assert np.abs(est.sensors["gyro_bias"][-1, k] - bias[k]).max() < 0.005


def test_every_sensor_state_with_rest_at_the_start(elbow):
    """Biases, mounting and rest detection together: the rest is flagged, the filter holds."""
    truth = random_trajectory(elbow, 4.0, 100.0, seed=5)
    rec = imu_readings(elbow, truth, NOISE, seed=6, gyro_bias=np.full((1, 3), 0.01))
    hold = np.arange(len(rec)) < 60  # at rest for the first 0.6 s: zero-velocity updates
    from limbtrack.measurement import MeasurementModel

    still = MeasurementModel(elbow)(truth.theta[60], np.zeros(2), np.zeros(2))
    rec.gyro[hold] = 0.01 + np.random.default_rng(0).normal(0, 0.002, rec.gyro[hold].shape)
    rec.accel[hold] = still[3:] + np.random.default_rng(1).normal(0, 0.03, rec.accel[hold].shape)
    settings = FilterSettings(noise=NOISE, accel_bias=True, mounting=True)
    est = Tracker(elbow, settings).track(rec)
    assert est.flags[40] & Flag.REST and not est.flags[200] & Flag.REST
    assert set(est.sensors) == {"gyro_bias", "accel_bias", "mount_rotation", "mount_offset"}
    assert np.degrees(np.abs(est.angle[100:] - truth.theta[100:]).max()) < 3.0


def test_rest_is_detected_and_zero_velocity_helps_the_bias(elbow):
    """A still limb: the zero-velocity update pins the rates; the gyro then reads its bias."""
    n = 1000
    truth = random_trajectory(elbow, (n - 1) / 100.0, 100.0, seed=7)
    truth.theta[:] = truth.theta[0]
    truth.dtheta[:] = 0.0
    truth.ddtheta[:] = 0.0
    bias = np.array([[0.02, -0.015, 0.01]])
    rec = imu_readings(elbow, truth, NOISE, seed=8, gyro_bias=bias)
    est = Tracker(elbow, FilterSettings(noise=NOISE)).track(rec)
    assert np.all(est.flags[100:] & Flag.REST)
    assert not est.flags[0] & Flag.REST  # needs rest_duration of stillness first
    assert np.abs(est.sensors["gyro_bias"][-1, 0] - bias[0]).max() < 0.003
    # a still start reads the bias at once: five samples in, it is known to a few mrad/s
    assert np.abs(est.sensors["gyro_bias"][5, 0] - bias[0]).max() < 0.006
    off = Tracker(elbow, FilterSettings(noise=NOISE, zupt=False)).track(rec)
    assert not np.any(off.flags & Flag.REST)


def test_adaptive_noise_learns_an_underestimated_noise(elbow):
    """Told 5x less noise than the sensors have, covariance matching scales R up to it."""
    true_noise = SensorNoise(0.05, 0.25)
    truth = random_trajectory(elbow, 20.0, 100.0, seed=9)
    rec = imu_readings(elbow, truth, true_noise, seed=10)
    told = SensorNoise(0.01, 0.05)
    tracker = Tracker(elbow, FilterSettings(noise=told, adaptive_noise=True))
    fast, scale_fast = tracker.track(rec), tracker.noise_scale
    gyro_factor, accel_factor = np.sqrt(scale_fast)  # on the standard deviations
    assert 3.0 < gyro_factor < 7.0 and 3.0 < accel_factor < 7.0
    fixed = Tracker(elbow, FilterSettings(noise=told)).track(rec)
    raw = Tracker(elbow, FilterSettings(noise=told, honest_std=False)).track(rec)

    def coverage(est):
        return np.mean(np.abs(est.angle - truth.theta)[500:] < 2 * est.angle_std[500:])

    # the adapted filter's 1-sigma is honest; so is the fixed one's, widened by its misfit
    # (honest_std); the filter's own covariance, told too little noise, claims far too much
    covered, covered_fixed, covered_raw = coverage(fast), coverage(fixed), coverage(raw)
    print("2-sigma coverage: adaptive", covered, "fixed", covered_fixed, "raw", covered_raw)
    assert covered > covered_raw + 0.2 and covered_fixed > covered_raw + 0.2
    assert covered > 0.85 and covered_fixed > 0.85
    assert fixed.misfit[500:].mean() > 3.0  # about the 5x the noise was underestimated


def _mounting_case(seed: int):
    """Elbow/forearm, 300 s, gyro bias up to 0.02 rad/s, the IMU 5 deg off about each axis
    and 2 cm away from where the URDF puts it."""
    import pinocchio as pin

    from limbtrack.limb import ImuSite

    nominal = Limb("elbow_forearm", {"wrist": "wrist_imu"})
    T = nominal.imus[0].T_joint_imu
    R_off = pin.rpy.rpyToMatrix(*np.radians([5.0, 5.0, 5.0]))
    site = ImuSite(
        "forearm",
        tuple(T.translation + np.full(3, 0.02 / np.sqrt(3))),
        tuple(pin.rpy.matrixToRpy(T.rotation @ R_off)),
    )
    actual = Limb("elbow_forearm", {"wrist": site})
    truth = random_trajectory(actual, 300.0, 100.0, seed=seed)
    bias = np.random.default_rng(seed).uniform(-0.02, 0.02, (1, 3))
    rec = imu_readings(actual, truth, SensorNoise(0.01, 0.05), seed=seed + 5, gyro_bias=bias)
    return nominal, truth, rec


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1])
def test_mounting_calibrated_from_a_stated_pose_and_motion(seed):
    """The documented workflow for sensors placed by hand: --calibrate-mounting with the
    starting pose stated (--initial). Elbow <= 1 deg, forearm <= 1.5 deg, with or without
    accelerometer biases estimated too; the nominal mounting alone is 5 deg off."""
    limb, truth, rec = _mounting_case(seed)
    start = dict(zip(limb.joint_names, truth.q[0]))
    for extra in ({}, {"accel_bias": True}):
        tracker = Tracker(limb, FilterSettings(mounting=True, **extra), start)
        assert tracker.calibrates_mounting
        err = rmse_deg(tracker.track(rec).angle, truth.q, skip=500)
        print(seed, extra, np.round(err, 2))
        assert err[0] <= 1.0 and err[1] <= 1.5, (extra, err)
    off = Tracker(limb, FilterSettings(mounting=False), start)
    assert rmse_deg(off.track(rec).angle, truth.q, 500).max() > 3.0


def test_a_mounting_calibrated_far_from_its_site_is_reported(elbow):
    """A site 5 deg off ends within its prior: no warning. One 30 deg off (beyond 3 prior
    stds) is calibrated, and the warning names the IMU and how far it went."""
    import pinocchio as pin

    from limbtrack.fit import mounting_drift
    from limbtrack.limb import ImuSite

    T = elbow.imus[0].T_joint_imu
    for off_deg, warned in ((5.0, False), (30.0, True)):
        R = T.rotation @ pin.rpy.rpyToMatrix(np.radians(off_deg), 0.0, 0.0)
        site = ImuSite("forearm", tuple(T.translation), tuple(pin.rpy.matrixToRpy(R)))
        actual = Limb("elbow_forearm", {"wrist": site})
        truth = random_trajectory(actual, 60.0, 100.0, seed=21)
        rec = imu_readings(actual, truth, NOISE, seed=22)
        tracker = Tracker(elbow, FilterSettings(noise=NOISE, mounting=True),
                          dict(zip(elbow.joint_names, truth.q[0])))  # fmt: skip
        tracker.track(rec)
        lines = mounting_drift(tracker)
        L = tracker.layout
        turn = np.linalg.norm(tracker.state.x[L.mean(L.block("mount_rotation"))])
        print(off_deg, "deg off, calibrated to", np.degrees(turn), lines)
        assert bool(lines) is warned
        if warned:
            assert "IMU 'wrist'" in lines[0] and "prior 5 deg" in lines[0]


def test_still_periods_give_the_gyro_noise_at_rest():
    """Two still periods with a bias each and 1 mrad/s of noise, motion between them."""
    rng = np.random.default_rng(3)
    n, rate = 1500, 100.0
    time = np.arange(n) / rate
    gyro = np.zeros((n, 2, 3))
    gyro[:500] = [0.01, -0.02, 0.005]  # still, biased
    gyro[500:1000] = 0.8  # moving
    gyro[1000:] = [0.012, -0.018, 0.004]  # still, another bias
    noise = np.array([0.001, 0.002])
    gyro += rng.normal(size=gyro.shape) * noise[None, :, None]
    accel = np.zeros((n, 2, 3))
    accel[..., 2] = 9.81
    found, used = still_gyro_noise(gyro, accel, time, 9.81, 0.05, 0.4, 0.3)
    assert used == 998  # both periods, less the two means
    np.testing.assert_allclose(found, noise, rtol=0.06)
    # too short or too little stillness: not measured
    found, used = still_gyro_noise(gyro[:40], accel[:40], time[:40], 9.81, 0.05, 0.4, 0.3)
    assert found is None and used == 39
    assert still_gyro_noise(gyro[:100], accel[:100], time[:100], 9.81, 0.05, 0.4, 2.0)[0] is None


def test_a_still_start_calibrates_the_bias_with_the_noise_measured_at_rest(elbow):
    """Two still seconds, then motion. The gyro at rest reads its bias with the sensor's
    own noise (1 mrad/s here), far below the motion noise (0.03 default): measured from the
    recording, the still start pins the bias several times tighter than the motion noise."""
    truth = random_trajectory(elbow, 30.0, 100.0, seed=11)
    still = 200
    truth.theta[:still] = truth.theta[still]
    truth.dtheta[:still] = 0.0
    truth.ddtheta[:still] = 0.0
    bias = np.array([[0.01, -0.008, 0.006]])
    rec = imu_readings(elbow, truth, SensorNoise(0.001, 0.02), seed=12, gyro_bias=bias)
    learnt = Tracker(elbow, FilterSettings())
    learnt.record = True  # keeps the per-row variances (last_out)
    est = learnt.track(rec)
    assert learnt.rest_gyro_samples > 150
    assert learnt.rest_gyro_noise[0] == pytest.approx(0.003)  # 1 mrad/s, floored at 0.03/10
    told = Tracker(elbow, FilterSettings(noise=SensorNoise(gyro_rest=0.03)))
    told.record = True
    ref = told.track(rec)
    assert told.rest_gyro_samples == 0
    L = learnt.layout
    std = np.sqrt(learnt.last_out["var"][still - 1, L.bias]).max()
    std_ref = np.sqrt(told.last_out["var"][still - 1, L.bias]).max()
    err = np.abs(est.sensors["gyro_bias"][still - 1, 0] - bias[0]).max()
    late = np.abs(est.sensors["gyro_bias"][-1, 0] - bias[0]).max()
    late_ref = np.abs(ref.sensors["gyro_bias"][-1, 0] - bias[0]).max()
    print("bias std after the still start [rad/s]:", std, "with the motion noise", std_ref)
    print("bias error at the end:", late, "with the motion noise", late_ref)
    assert err < 3 * std  # the claim holds
    assert std_ref > 4 * std  # and is several times tighter


def test_mounting_turn_about_an_unstated_hinge_is_not_estimated():
    """Without a stated starting angle, a turn of the IMU about its own hinge axis is the
    joint's angle offset: its prior is pinned along the axis, free across it."""
    limb = Limb("elbow_forearm", {"wrist": "wrist_imu"})
    axis = limb.imus[0].T_joint_imu.rotation.T @ np.array([0.0, 0.0, 1.0])
    free = Tracker(limb, FilterSettings(mounting=True)).mount_rotation_prior()[0]
    stated = Tracker(limb, FilterSettings(mounting=True), {"forearm_pronation": 0.0})
    std = FilterSettings().process.mount_std
    assert axis @ free @ axis < 1e-6 * std**2
    assert np.isclose(axis @ stated.mount_rotation_prior()[0] @ axis, std**2)
    other = np.cross(axis, [1.0, 0.0, 0.0])
    other /= np.linalg.norm(other)
    assert np.isclose(other @ free @ other, std**2)
