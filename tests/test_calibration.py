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
def test_mounting_calibrated_from_a_stated_pose_and_motion_by_default(seed):
    """The IMU 5 deg off about each axis and 2 cm away, gyro bias up to 0.02 rad/s, the
    starting pose stated and no other flag: the default calibrates the mounting from the
    first 120 s, keeps it and tracks with it held. Elbow <= 1 deg, forearm <= 1.5 deg,
    with or without accelerometer biases estimated too (measured 0.11-0.15 / 0.07-0.08
    deg); the sites as given are 5 deg off; estimating the mounting throughout
    (--calibrate-mounting) still meets the bounds."""
    limb, truth, rec = _mounting_case(seed)
    start = dict(zip(limb.joint_names, truth.q[0]))
    for extra in ({}, {"accel_bias": True}, {"mounting": True}):
        tracker = Tracker(limb, FilterSettings(**extra), start)
        err = rmse_deg(tracker.track(rec).angle, truth.q, skip=500)
        cal = tracker.mounting_calibration
        print(seed, extra, np.round(err, 2), cal and cal.describe())
        assert err[0] <= 1.0 and err[1] <= 1.5, (extra, err)
        if extra.get("mounting") is True:
            assert tracker.calibrates_mounting and cal is None
        else:
            assert cal.kept and "fits the readings better" in cal.reason
            # the 5 deg about each axis is a turn of 8.7 deg; the calibration finds it
            assert 7.7 < np.degrees(np.linalg.norm(cal.rotation[0])) < 9.7
            assert tracker.limb is not limb and tracker.given_limb is limb
    off = Tracker(limb, FilterSettings(mounting=False), start)
    assert rmse_deg(off.track(rec).angle, truth.q, 500).max() > 3.0
    assert off.mounting_calibration is None


def test_exact_sites_are_kept_as_given(elbow):
    """An IMU where the URDF puts it: the calibration finds nothing significant, and the
    angles are those of the sites as given, bit for bit (a mounting frozen from noise made
    a simulated UR5's wrist 25 std wrong)."""
    truth = random_trajectory(elbow, 30.0, 100.0, seed=31)
    rec = imu_readings(elbow, truth, NOISE, seed=32, gyro_bias=np.full((1, 3), 0.01))
    start = dict(zip(elbow.joint_names, truth.q[0]))
    auto = Tracker(elbow, FilterSettings(noise=NOISE), start)
    est = auto.track(rec)
    cal = auto.mounting_calibration
    print(cal.reason)
    assert not cal.kept and "no significant mounting error" in cal.reason
    assert auto.limb is elbow
    given = Tracker(elbow, FilterSettings(noise=NOISE, mounting=False), start).track(rec)
    np.testing.assert_array_equal(est.angle, given.angle)
    # without a stated pose there is nothing to calibrate from
    assert Tracker(elbow, FilterSettings(noise=NOISE)).calibrates_at_start is False


def test_a_mounting_that_absorbs_a_misfit_is_not_kept(elbow):
    """A site 30 deg off: the calibration turns the IMU beyond 3 prior stds (15 deg), as
    soft tissue does on a real knee, and is not kept; the reason names the IMU."""
    import pinocchio as pin

    T = elbow.imus[0].T_joint_imu
    R = T.rotation @ pin.rpy.rpyToMatrix(np.radians(30.0), 0.0, 0.0)
    actual = Limb("elbow_forearm", {"wrist": ImuSite("forearm", tuple(T.translation),
                                                     tuple(pin.rpy.matrixToRpy(R)))})  # fmt: skip
    truth = random_trajectory(actual, 60.0, 100.0, seed=21)
    rec = imu_readings(actual, truth, NOISE, seed=22)
    tracker = Tracker(elbow, FilterSettings(noise=NOISE), dict(zip(elbow.joint_names, truth.q[0])))
    tracker.track(rec)
    cal = tracker.mounting_calibration
    print(cal.describe())
    assert not cal.kept and tracker.limb is elbow
    assert "turned IMU 'wrist'" in cal.reason and "beyond 3 prior stds (15 deg)" in cal.reason


def test_a_remounted_limb_reads_as_one_built_with_that_site(elbow):
    """Limb.remounted puts the IMU where an ImuSite with the same placement would."""
    from limbtrack.errors import LimbtrackError
    from limbtrack.measurement import MeasurementModel

    true_limb, mount = mis_mounted(elbow, seed=7)
    rot, off, _ = mount["wrist"]
    T = elbow.imus[0].T_joint_imu
    moved = elbow.remounted({"wrist": pin.SE3(T.rotation @ pin.exp3(rot), T.translation + off)})
    assert elbow.imus[0].T_joint_imu.isApprox(T)  # the original is untouched
    q, dq, ddq = np.array([0.7, -0.4]), np.array([1.1, 0.3]), np.array([-2.0, 4.0])
    np.testing.assert_allclose(
        MeasurementModel(moved)(q, dq, ddq), MeasurementModel(true_limb)(q, dq, ddq), atol=1e-12
    )
    with pytest.raises(LimbtrackError, match="no IMU named ankle; IMUs: wrist"):
        elbow.remounted({"ankle": T})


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


def test_the_cli_calibrates_from_a_stated_pose_and_says_so(tmp_path):
    """`limbtrack track --initial ...` with no mounting flag: the summary and fit.json say
    the mounting was calibrated and held; --no-calibrate-mounting takes the sites as given;
    the two mounting flags together are refused by name."""
    import json
    import subprocess
    import sys

    from limbtrack.io import read_estimates_csv

    limb, truth, rec = _mounting_case(0)
    rec.slice(0, 6001).to_csv(tmp_path / "rec.csv")  # 60 s
    start = ",".join(f"{j}={float(v)!r}" for j, v in zip(limb.joint_names, truth.q[0]))

    def track(out, *flags):
        return subprocess.run(
            [sys.executable, "-m", "limbtrack", "track", str(tmp_path / "rec.csv"), "--urdf",
             "elbow_forearm", "--imu", "wrist=wrist_imu", "--initial", start, *flags,
             "--out", str(tmp_path / out)],
            capture_output=True, text=True, timeout=300,
        )  # fmt: skip

    res = track("auto.csv")
    assert res.returncode == 0, res.stderr
    line = next(x for x in res.stdout.splitlines() if x.startswith("  mounting:"))
    assert "calibrated over the first 60 s and held (wrist 8." in line, line
    used = json.loads((tmp_path / "auto.fit.json").read_text())["settings_used"]
    assert used["mounting_calibrated"] is True and used["mounting"]["kept"] is True
    assert 7.7 < np.linalg.norm(used["mounting"]["rotation_deg"]["wrist"]) < 9.7
    est = read_estimates_csv(tmp_path / "auto.csv")
    angles = np.column_stack([est[j] for j in limb.joint_names])
    assert rmse_deg(angles, truth.q[:6001], skip=500).max() < 1.0

    res = track("given.csv", "--no-calibrate-mounting")
    assert res.returncode == 0, res.stderr
    assert "  mounting: taken as given (--no-calibrate-mounting)" in res.stdout
    est = read_estimates_csv(tmp_path / "given.csv")
    angles = np.column_stack([est[j] for j in limb.joint_names])
    assert rmse_deg(angles, truth.q[:6001], skip=500).max() > 3.0

    res = track("both.csv", "--calibrate-mounting", "--no-calibrate-mounting")
    assert res.returncode == 1 and "not allowed with argument" in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1  # one line, no usage dump
    assert not (tmp_path / "both.csv").exists()


def test_a_turn_about_the_imus_own_hinge_is_reported_and_avoidable(elbow):
    """A turn of the IMU about its own hinge (forearm pronation) is told from that joint's
    angle by the stated starting angle alone. Stated 5 deg off, the calibration takes the
    difference as mounting and the pronation stays 5 deg off: that cannot be told from a
    real 5 deg turn, so the summary says so, naming the IMU and the joint. Stating only the
    joint that is known (the elbow) leaves that turn out, and the pronation is right."""
    truth = random_trajectory(elbow, 60.0, 100.0, seed=3)
    rec = imu_readings(elbow, truth, SensorNoise(), seed=4)
    wrong = dict(zip(elbow.joint_names, truth.q[0] + np.radians([0.0, 5.0])))
    tracker = Tracker(elbow, FilterSettings(), wrong)
    err = rmse_deg(tracker.track(rec).angle, truth.q, 500)
    cal = tracker.mounting_calibration
    print("pronation stated 5 deg off:", err.round(2), cal.warnings)
    assert cal.kept and err[1] > 4.0  # the trade-off itself, as measured (5.2 deg)
    (note,) = cal.warnings
    assert "IMU 'wrist' calibrated -5." in note and "'forearm_pronation'" in note
    assert "state only the joints you know" in note
    known = Tracker(elbow, FilterSettings(), {"elbow_flexion": float(truth.q[0, 0])})
    err = rmse_deg(known.track(rec).angle, truth.q, 500)
    print("only the elbow stated:", err.round(2), known.mounting_calibration.describe())
    assert err.max() < 1.0


def _turned_about_pronation(deg: float) -> Limb:
    """The elbow/forearm with its wrist IMU turned ``deg`` about its own hinge (pronation)."""
    nominal = Limb("elbow_forearm", {"wrist": "wrist_imu"})
    imu = nominal.imus[0]
    axis = imu.T_joint_imu.rotation.T @ np.array([0.0, 0.0, 1.0])  # the URDF's pronation z
    T = imu.T_joint_imu
    turned = pin.SE3(T.rotation @ pin.exp3(np.radians(deg) * axis), T.translation)
    return nominal.remounted({"wrist": turned})


def test_held_turns_are_the_directions_no_reading_tells_from_an_angle():
    """The directions the tracker holds at the site: the pronation hinge's axis for the
    wrist IMU (reading as +-1 rad of pronation per rad), none once its angle is stated; on
    the RING chain three for the IMU on the moving root, three on the ball joint, one on
    each hinge."""
    from limbtrack.calibration import held_turns

    limb = Limb("elbow_forearm", {"wrist": "wrist_imu"})
    ((k, t),) = held_turns(Tracker(limb))
    assert k == 0 and np.allclose(np.abs(t), [0.0, 1.0])
    assert held_turns(Tracker(limb, initial_pose={"forearm_pronation": 0.0})) == []
    ring = Limb("ring_chain", imus={f"seg{k}": ImuSite(f"imu{k}") for k in range(1, 6)})
    held = held_turns(Tracker(ring))
    assert [k for k, _ in held] == [0, 0, 0, 1, 1, 1, 2, 3, 4]
    assert np.allclose(sum(np.abs(t) for _, t in held), 1.0)  # each tangent coordinate once


@pytest.mark.parametrize("seed", [0, 1])
def test_a_turn_about_the_imus_own_hinge_is_in_the_std_without_a_stated_pose(seed):
    """Without a starting pose, an IMU turned 6 deg about its own hinge reads as 6 deg of
    that joint's angle, and nothing shows it. With the defaults the pronation's std carries
    the mounting prior (the IMU alone on the hinge: all of it, 5.2 deg) and covers the
    error; with the sites vouched for (``mounting=False``) the same error stands at many
    std. The elbow, whose axis the turn is not about, is tracked as before."""
    true_limb = _turned_about_pronation(6.0)
    nominal = Limb("elbow_forearm", {"wrist": "wrist_imu"})
    truth = random_trajectory(true_limb, 60.0, 100.0, seed=seed)
    noise = SensorNoise(0.01, 0.05)
    rec = imu_readings(true_limb, truth, noise, seed=10 + seed)
    est = Tracker(nominal, FilterSettings(noise=noise)).track(rec)
    vouched = Tracker(nominal, FilterSettings(noise=noise, mounting=False)).track(rec)
    err = np.abs(np.angle(np.exp(1j * (est.angle - truth.q))))[500:]
    std = est.angle_std[500:]
    print("error (deg)", np.degrees(err.mean(axis=0)).round(2), "std", np.degrees(std.mean(axis=0)))
    assert 5.0 < np.degrees(err[:, 1].mean()) < 7.0  # the turn, read as pronation
    prior = FilterSettings().process.mount_std
    assert np.allclose(est.mounting_std[:, 1], prior, rtol=1e-6)  # one IMU: all of it
    assert np.all(est.mounting_std[:, 0] < 0.01 * prior)
    assert np.mean(err[:, 1] < 2 * std[:, 1]) > 0.95
    assert np.mean(err[:, 1] < 3 * vouched.angle_std[500:, 1]) < 0.05  # the lie it was
    assert vouched.mounting_std is None
    assert np.allclose(est.angle, vouched.angle)  # only the std changes


def test_the_cli_says_what_the_held_turns_add(tmp_path):
    """The summary's mounting line and fit.json say how much the held turns add per joint
    and how to avoid it; --no-calibrate-mounting vouches for the sites and adds nothing."""
    import json
    import subprocess
    import sys

    limb = Limb("elbow_forearm", {"wrist": "wrist_imu"})
    truth = random_trajectory(limb, 20.0, 100.0, seed=5)
    imu_readings(limb, truth, SensorNoise(0.01, 0.05), seed=6).to_csv(tmp_path / "rec.csv")

    def track(out, *flags):
        return subprocess.run(
            [sys.executable, "-m", "limbtrack", "track", str(tmp_path / "rec.csv"), "--urdf",
             "elbow_forearm", "--imu", "wrist=wrist_imu", *flags, "--out", str(tmp_path / out)],
            capture_output=True, text=True, timeout=300,
        )  # fmt: skip

    res = track("auto.csv")
    assert res.returncode == 0, res.stderr
    line = next(x for x in res.stdout.splitlines() if x.startswith("  mounting:"))
    assert line.startswith("  mounting: taken as given (no starting pose stated (--initial)); ")
    assert "the std carries the mounting prior (5.2 deg), forearm_pronation +5.2 deg rms" in line
    assert "elbow_flexion" not in line and "--no-calibrate-mounting if the sites" in line
    used = json.loads((tmp_path / "auto.fit.json").read_text())["settings_used"]
    assert list(used["held_turn_std_deg"]) == ["forearm_pronation"]
    assert abs(used["held_turn_std_deg"]["forearm_pronation"] - 5.157) < 0.01
    res = track("given.csv", "--no-calibrate-mounting")
    assert res.returncode == 0, res.stderr
    assert "  mounting: taken as given (--no-calibrate-mounting)\n" in res.stdout
    assert (
        "held_turn_std_deg"
        not in json.loads((tmp_path / "given.fit.json").read_text())["settings_used"]
    )


def test_a_free_body_is_its_imu_and_its_neighbours_carry_the_roots_turn():
    """One IMU on a free body: the body's axes are the IMU's site, and nothing is added to
    its orientation's std. On the RING chain the root IMU's turn reads as a turn of the
    ball joint next to it, which carries it, while the root itself carries none."""
    from limbtrack.calibration import unknown_turn_std

    body = Limb("ring_chain", joints=["seg1_free"], imus={"imu1": ImuSite("seg1")})
    truth = random_trajectory(body, 5.0, 100.0, seed=0, max_frequency=0.5)
    rec = imu_readings(body, truth, SensorNoise(0.01, 0.05), seed=1)
    tracker = Tracker(body)
    est = tracker.track(rec)
    assert np.all(est.mounting_std == 0.0) and tracker.held_turn_std == {}
    ring = Limb("ring_chain", imus={f"seg{k}": ImuSite(f"imu{k}") for k in range(1, 6)})
    truth = random_trajectory(ring, 5.0, 100.0, seed=0, max_frequency=0.5)
    rec = imu_readings(ring, truth, SensorNoise(0.01, 0.05), seed=1)
    tracker = Tracker(ring, FilterSettings(model_check=False))
    est = tracker.track(rec)
    added = unknown_turn_std(tracker, est)
    root, ball = ring.joints[0], ring.joints[1]
    assert np.all(added[:, root.idx_v : root.idx_v + 3] == 0.0)
    prior = FilterSettings().process.mount_std
    assert np.all(added[:, ball.idx_v : ball.idx_v + 3].max(axis=1) > 0.3 * prior)
    assert set(tracker.held_turn_std) == {"seg2_ball", "seg3_rx", "seg4_ry", "seg5_rz"}
