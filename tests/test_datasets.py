"""The OpenAXES UR5 loader and a real-data tracking check (limbtrack.datasets).

The first tests need no data: they hold the joint-angle extraction and the mounting
estimate against Pinocchio's forward kinematics on synthetic motion. The rest run on
../shared/data/openaxes_ur5 (or $LIMBTRACK_SHARED_DATA) and skip cleanly when it is absent.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest
from conftest import shared_data_dir

from limbtrack import FilterSettings, SensorNoise, Tracker
from limbtrack.catalog import find_urdf
from limbtrack.datasets import (
    IMU_SEGMENTS,
    JOINTS,
    NOMINAL_R_LINK_IMU,
    R_WORLD_BASE,
    SEGMENT_LINKS,
    START_POSE,
    OpenAxesTrial,
    body_rate,
    default_data_root,
    estimate_mounting,
    load_openaxes,
    openaxes_limb,
    quat_wxyz_to_matrix,
    ur5_joint_angles,
    wahba,
)
from limbtrack.errors import LimbtrackError, RecordingError

# Measured with the settings of ``track`` below (fast engine; the filterpy engine agrees):
# wrist_1_joint RMSE 0.51 deg (circle-100), 0.32 deg (circle-250) with the estimated
# mounting; 0.88 / 0.45 deg with the nominal (quarter-turn) mounting; 36 / 121 deg with
# the identity. The bounds leave about 50 % margin.
WRIST1_RMSE_BOUND_DEG = {"circle-100": 0.75, "circle-250": 0.5}
NOMINAL_RMSE_BOUND_DEG = {"circle-100": 1.3, "circle-250": 0.7}


def _ur5() -> tuple[pin.Model, pin.Data]:
    model = pin.buildModelFromUrdf(str(find_urdf("ur5")))
    return model, model.createData()


def _fk_link_rotations(q: np.ndarray) -> dict[str, np.ndarray]:
    """R_world_link (N, 3, 3) per segment for UR5 joint angles q (N, 5), in the data's world."""
    model, data = _ur5()
    out = {s: np.empty((len(q), 3, 3)) for s in SEGMENT_LINKS}
    for k, qk in enumerate(q):
        pin.framesForwardKinematics(model, data, np.append(qk, 0.0))
        for s, link in SEGMENT_LINKS.items():
            out[s][k] = R_WORLD_BASE @ data.oMf[model.getFrameId(link)].rotation
    return out


def _start() -> np.ndarray:
    return np.array([START_POSE[j] for j in JOINTS])


# --- no data needed --------------------------------------------------------------------------


def test_quaternion_convention_matches_pinocchio():
    rng = np.random.default_rng(0)
    q = rng.normal(size=(20, 4))
    R = quat_wxyz_to_matrix(q)
    for qk, Rk in zip(q, R, strict=True):
        w, x, y, z = qk / np.linalg.norm(qk)
        np.testing.assert_allclose(Rk, pin.Quaternion(w, x, y, z).matrix(), atol=1e-12)


def test_start_pose_puts_every_link_frame_on_the_base():
    rot = _fk_link_rotations(_start()[None, :])
    for s in SEGMENT_LINKS:
        np.testing.assert_allclose(rot[s][0], R_WORLD_BASE, atol=1e-9)


def test_joint_angles_invert_pinocchio_forward_kinematics():
    t = np.linspace(0.0, 5.0, 250)
    amp = np.array([2.0, 1.2, 2.0, 2.5, 1.5])  # wrist 1 passes -pi: unwrapping is tested
    freq = np.array([0.1, 0.17, 0.13, 0.21, 0.3])  # [Hz]
    q = _start() + amp * np.sin(2 * np.pi * freq * t[:, None])  # starts at the start pose
    got = ur5_joint_angles(_fk_link_rotations(q))
    for i, name in enumerate(JOINTS):
        np.testing.assert_allclose(got[name], q[:, i], atol=1e-9, err_msg=name)


def test_wahba_recovers_a_rotation():
    rng = np.random.default_rng(2)
    R = pin.exp3(rng.normal(size=3))
    b = rng.normal(size=(50, 3))
    np.testing.assert_allclose(wahba(b @ R.T, b), R, atol=1e-12)


def test_estimate_mounting_recovers_rotation_and_delay():
    rng = np.random.default_rng(3)
    time = np.arange(0.0, 8.0, 1 / 125)
    rate = np.column_stack([np.sin(1.3 * time), 0.7 * np.cos(0.9 * time), 0.4 * np.sin(2.1 * time)])
    R_wl = np.empty((len(time), 3, 3))
    R_wl[0] = np.eye(3)
    for k in range(1, len(time)):  # integrate the body rate exactly per step
        R_wl[k] = R_wl[k - 1] @ pin.exp3(rate[k - 1] * (time[k] - time[k - 1]))
    omega = body_rate(R_wl, time)
    R_link_imu = pin.exp3(np.array([-math.pi / 2, 0.02, -0.01]))
    delay = 0.012  # [s] the gyro lags
    gyro = np.column_stack([np.interp(time - delay, time, omega[:, i]) for i in range(3)])
    gyro = gyro @ R_link_imu + rng.normal(0, 1e-3, size=gyro.shape)
    R, resid, tau = estimate_mounting(R_wl, gyro, time)
    assert np.degrees(np.linalg.norm(pin.log3(R.T @ R_link_imu))) < 0.1
    assert tau == pytest.approx(delay, abs=1.5e-3)
    assert resid < 5e-3


def test_default_data_root_honours_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("LIMBTRACK_SHARED_DATA", str(tmp_path))
    assert default_data_root() == tmp_path
    monkeypatch.delenv("LIMBTRACK_SHARED_DATA")
    assert default_data_root().parts[-2:] == ("shared", "data")


def test_loader_errors_name_the_fix(tmp_path):
    with pytest.raises(RecordingError, match=r"no OpenAXES data at .*LIMBTRACK_SHARED_DATA"):
        load_openaxes(tmp_path)
    (tmp_path / "openaxes_ur5" / "synced_imu" / "circle-100").mkdir(parents=True)
    with pytest.raises(RecordingError, match=r"no OpenAXES trial 'square-1'.*trials: circle-100"):
        load_openaxes(tmp_path, "square-1")


def test_limb_errors():
    with pytest.raises(LimbtrackError, match=r"unknown mounting 'cad'; give 'nominal', 'identity'"):
        openaxes_limb("cad")
    with pytest.raises(LimbtrackError, match=r"R_link_imu of 'radius' is not a rotation"):
        openaxes_limb({"radius": 2 * np.eye(3), "carpus": np.eye(3)})
    with pytest.raises(LimbtrackError, match=r"no rotation for IMU 'carpus'"):
        openaxes_limb({"radius": np.eye(3)})


def test_limb_places_imus_on_forearm_and_wrist_1():
    limb = openaxes_limb("nominal")
    assert limb.joint_names == ["shoulder_pan_joint", "shoulder_lift_joint", "wrist_1_joint"]
    assert limb.imu_names == ["radius", "carpus"]
    theta = np.array([START_POSE[j] for j in limb.joint_names])
    T_radius, T_carpus = limb.T_world_imu(theta)
    # At the start pose every link frame is the base frame, so R_world_imu = R_link_imu.
    np.testing.assert_allclose(T_radius.rotation, NOMINAL_R_LINK_IMU["radius"], atol=1e-9)
    np.testing.assert_allclose(T_carpus.rotation, NOMINAL_R_LINK_IMU["carpus"], atol=1e-9)


# --- the recordings ---------------------------------------------------------------------------


@pytest.fixture(scope="module", params=["circle-100", "circle-250"])
def trial(request) -> OpenAxesTrial:
    root = shared_data_dir() or default_data_root()
    if not (root / "openaxes_ur5" / "synced_imu" / request.param).is_dir():
        pytest.skip(f"OpenAXES recording {request.param} not available under {root}")
    return load_openaxes(root, request.param)


def _relative_rotvec(trial: OpenAxesTrial, a: str, b: str) -> np.ndarray:
    """Rotation vectors of R_a^T R_b [rad] in the segment frames, shape (N, 3)."""
    Ra, Rb = quat_wxyz_to_matrix(trial.quat_wxyz[a]), quat_wxyz_to_matrix(trial.quat_wxyz[b])
    return np.array([pin.log3(x.T @ y) for x, y in zip(Ra, Rb, strict=True)])


def test_loader_shapes_and_time_base(trial):
    n = {"circle-100": 5858, "circle-250": 3759}[trial.name]
    assert len(trial) == n and len(trial.recording) == n
    assert trial.recording.imu_names == list(IMU_SEGMENTS)
    assert trial.recording.rate_hz == pytest.approx(125.0)
    np.testing.assert_allclose(np.diff(trial.time), 1 / 125, atol=1e-9)
    np.testing.assert_allclose(trial.recording.time, trial.time, atol=1e-9)
    for seg in SEGMENT_LINKS:
        assert trial.quat_wxyz[seg].shape == (n, 4)
    if trial.name == "circle-100":
        assert trial.time[-1] == pytest.approx(46.856)


@pytest.mark.parametrize(
    ("a", "b", "axis", "range_deg"),
    [
        ("humerus", "radius", 0, 120.9),  # elbow_joint
        ("radius", "carpus", 0, 121.5),  # wrist_1_joint: the joint between the two IMUs
        ("carpus", "digitus", 1, 116.5),  # wrist_2_joint
    ],
)
def test_neighbouring_segments_turn_about_one_fixed_axis(trial, a, b, axis, range_deg):
    rv = _relative_rotvec(trial, a, b)
    off_axis = np.delete(rv, axis, axis=1)
    assert np.abs(off_axis).max() < 1e-6  # [rad]: a perfect hinge about segment axis `axis`
    assert np.degrees(np.ptp(rv[:, axis])) == pytest.approx(range_deg, abs=0.3)


def test_joint_angles_reproduce_the_ground_truth_through_pinocchio(trial):
    rows = slice(None, None, 25)
    q = np.column_stack([trial.joint_angles[j][rows] for j in JOINTS])
    fk = _fk_link_rotations(q)
    for seg in SEGMENT_LINKS:
        R_gt = trial.R_world_link(seg)[rows]
        err = [np.linalg.norm(pin.log3(x.T @ y)) for x, y in zip(fk[seg], R_gt, strict=True)]
        assert np.degrees(max(err)) < 1e-6
    # every joint starts at the UR home pose and moves
    ranges = {
        "shoulder_pan_joint": 60.5,
        "shoulder_lift_joint": 32.4,
        "elbow_joint": 120.9,
        "wrist_1_joint": 121.5,
        "wrist_2_joint": 116.5,
    }
    for name, span in ranges.items():
        a = trial.joint_angles[name]
        assert a[0] == pytest.approx(START_POSE[name], abs=1e-3)
        assert np.degrees(np.ptp(a)) == pytest.approx(span, abs=0.3), name
    w1 = trial.joint_angles["wrist_1_joint"]
    assert np.degrees(w1.min()) == pytest.approx(-90.0, abs=0.1)
    assert np.degrees(w1.max()) == pytest.approx(31.5, abs=0.1)


def test_estimated_mounting_is_a_quarter_turn_about_link_x(trial):
    for seg in IMU_SEGMENTS:
        R = trial.R_link_imu[seg]
        off = np.degrees(np.linalg.norm(pin.log3(NOMINAL_R_LINK_IMU[seg].T @ R)))
        assert 0.3 < off < 1.5, seg  # ~0.9 deg (radius) and ~0.7 deg (carpus) off nominal
        assert trial.mounting_residual[seg] < 0.02  # [rad/s], gyro rms ~0.2-0.5 rad/s
        assert abs(trial.gyro_delay[seg]) <= 0.02  # [s]: resampling left <= 13 ms
        assert trial.accel_gain[seg] == pytest.approx(0.962, abs=0.01)  # 4 % low


def test_mounting_is_the_same_in_both_trials():
    root = shared_data_dir() or default_data_root()
    if not all(
        (root / "openaxes_ur5" / "synced_imu" / t).is_dir() for t in ("circle-100", "circle-250")
    ):
        pytest.skip("both OpenAXES circle trials are needed")
    a, b = load_openaxes(root, "circle-100"), load_openaxes(root, "circle-250")
    for seg in IMU_SEGMENTS:
        diff = np.linalg.norm(pin.log3(a.R_link_imu[seg].T @ b.R_link_imu[seg]))
        assert np.degrees(diff) < 0.2


def test_gravity_is_minus_z_in_the_base_frame(trial):
    for k, seg in enumerate(trial.recording.imu_names):
        rest = np.linalg.norm(trial.recording.gyro[:, k], axis=1) < 0.01
        R_base_imu = R_WORLD_BASE.T @ trial.R_world_link(seg)[rest] @ trial.R_link_imu[seg]
        f_base = np.einsum("nij,nj->ni", R_base_imu, trial.recording.accel[rest, k]).mean(axis=0)
        tilt = np.degrees(np.arccos(f_base[2] / np.linalg.norm(f_base)))
        assert tilt < 2.0  # 1.2-1.7 deg: accelerometer misalignment/bias or a slightly tilted base


@pytest.mark.parametrize(
    "joints",
    [
        ("shoulder_pan_joint", "shoulder_lift_joint", "wrist_1_joint"),  # elbow locked
        ("shoulder_pan_joint", "elbow_joint", "wrist_1_joint"),  # lift locked
        ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint"),
    ],
)
def test_truth_for_a_reduced_limb_keeps_the_imu_orientations(trial, joints):
    limb = openaxes_limb(trial.R_link_imu, joints=joints)
    truth = trial.truth_for(limb)
    R_world_link = {seg: trial.R_world_link(seg) for seg in limb.imu_names}
    for k in range(0, len(trial), 97):
        for T_imu, seg in zip(limb.T_world_imu(truth[k]), limb.imu_names, strict=True):
            R_gt = R_WORLD_BASE.T @ R_world_link[seg][k] @ trial.R_link_imu[seg]
            assert np.linalg.norm(pin.log3(T_imu.rotation.T @ R_gt)) < 1e-9


def track(trial: OpenAxesTrial, mounting, fit="auto") -> tuple[float, int]:
    """wrist_1_joint RMSE [deg] of the default reduced UR5 limb (filtered), and the number
    of restarts; ``fit``: the tracker's mounting setting."""
    limb = openaxes_limb(mounting)
    settings = FilterSettings(
        noise=SensorNoise(gyro=0.02, accel=1.0), gyro_bias=False, mounting=fit
    )
    tracker = Tracker(limb, settings, initial_pose={j: START_POSE[j] for j in limb.joint_names})
    est = tracker.track(trial.scaled_recording())
    truth = trial.truth_for(limb)
    i = limb.joint_names.index("wrist_1_joint")
    rmse = float(np.degrees(np.sqrt(np.mean((est.angle[:, i] - truth[:, i]) ** 2))))
    return rmse, len(tracker.restarts)


@pytest.mark.slow
def test_tracking_wrist_1_with_estimated_mounting(trial):
    """The mounting the ground truth shows, vouched for (nothing fitted). Measured: 0.53 /
    0.28 deg."""
    rmse, restarts = track(trial, trial.R_link_imu, fit=False)
    assert rmse < WRIST1_RMSE_BOUND_DEG[trial.name] and restarts == 0


@pytest.mark.slow
def test_a_kept_mounting_fit_makes_wrist_1_no_worse_than_the_true_mounting(trial, request):
    if trial.name == "circle-100":
        request.applymarker(
            pytest.mark.xfail(
                strict=True,
                reason="open (issue 20): the mounting fit, kept because it predicts the "
                "held-out readings better, takes the filtered wrist 1 from 0.53 to 0.83 deg",
            )
        )
    vouched, _ = track(trial, trial.R_link_imu, fit=False)
    fitted, _ = track(trial, trial.R_link_imu)
    print(trial.name, "true mounting", vouched, "fitted from it", fitted)
    assert fitted < vouched + 0.05


@pytest.mark.slow
def test_tracking_with_nominal_mounting_and_identity_fails(trial):
    rmse, restarts = track(trial, "nominal")
    assert rmse < NOMINAL_RMSE_BOUND_DEG[trial.name] and restarts == 0
    assert track(trial, "identity")[0] > 10.0  # the mounting matters: a 90 deg error ruins it


def track_calibrated(trial: OpenAxesTrial, **settings_kw) -> tuple[float, np.ndarray]:
    """wrist_1_joint RMSE [deg], smoothed, with the mounting fitted from the nominal one
    (the default: kept when it predicts the span after better), and its turns [rad]
    (n_imu, 3)."""
    limb = openaxes_limb("nominal")
    settings = FilterSettings(
        noise=SensorNoise(gyro=0.02, accel=1.0), gyro_bias=False, **settings_kw
    )
    tracker = Tracker(limb, settings, initial_pose={j: START_POSE[j] for j in limb.joint_names})
    est = tracker.track(trial.scaled_recording(), smooth=True)
    truth = trial.truth_for(limb)
    i = limb.joint_names.index("wrist_1_joint")
    rmse = float(np.degrees(np.sqrt(np.mean((est.angle[:, i] - truth[:, i]) ** 2))))
    return rmse, tracker.mounting.value[:, :3]


@pytest.mark.slow
def test_tracking_with_in_filter_mounting_calibration(trial):
    rmse, mount = track_calibrated(trial)
    nominal, _ = track(trial, "nominal", fit=False)
    print(trial.name, "calibrated", rmse, "nominal", nominal, "mount [deg]", np.degrees(mount))
    # never worse than the nominal sites vouched for, filtered (measured: 0.77 against
    # 0.91 deg on circle-100, 0.33 against 0.47 on circle-250)
    assert rmse < nominal + 0.05
    # the estimated correction is of the size the ground truth shows (about 1 deg)
    assert np.all(np.degrees(np.linalg.norm(mount, axis=1)) < 3.0)


# Through the CLI with the documented workflow for sensors placed by hand: the starting
# pose stated (--initial), the defaults otherwise, the nominal mounting as IMU sites, the
# elbow locked (lift and elbow are parallel hinges). The default fits the mounting on the
# start and keeps it when it predicts the span after better, and smooths. Measured: wrist_1
# 0.34 deg (circle-100), 0.30 deg (circle-250), 100 % of the rows within 2 std (the turn of
# the carpus IMU about wrist 1 is known only to the stated start's default 5 deg); filtered
# (--no-smooth) 0.52 / 0.36. The defaults must be at least as accurate as the settings
# tuned for the rig (filtered, 0.35 / 0.42); the filter alone stays within the bound it had.
TUNED_DEG = {"circle-100": 0.35, "circle-250": 0.42}
CLI_WORKFLOW_BOUND_DEG = {
    "smoothed": TUNED_DEG,
    "filtered": {"circle-100": 0.55, "circle-250": 0.5},
}


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["smoothed", "filtered"])
def test_cli_with_the_documented_workflow(trial, mode, tmp_path):
    import subprocess
    import sys

    from limbtrack.datasets import IMU_POSITIONS, IMU_SEGMENTS, NOMINAL_R_LINK_IMU, SEGMENT_LINKS
    from limbtrack.io import read_estimates_csv

    trial.scaled_recording().to_csv(tmp_path / "rec.csv")
    imus = []
    for seg in IMU_SEGMENTS:
        xyz = ",".join(f"{v:.6f}" for v in IMU_POSITIONS[seg])
        rpy = ",".join(f"{v:.9f}" for v in pin.rpy.matrixToRpy(NOMINAL_R_LINK_IMU[seg]))
        imus += ["--imu", f"{seg}={SEGMENT_LINKS[seg]}@{xyz},{rpy}"]
    joints = ["shoulder_pan_joint", "shoulder_lift_joint", "wrist_1_joint"]
    initial = ",".join(f"{j}={START_POSE[j]}" for j in joints)
    res = subprocess.run(
        [sys.executable, "-m", "limbtrack", "track", str(tmp_path / "rec.csv"), "--urdf", "ur5",
         "--joints", ",".join(joints), *imus, "--initial", initial,
         "--out", str(tmp_path / "est.csv"), *(["--no-smooth"] if mode == "filtered" else [])],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    [mounting] = [line for line in res.stdout.splitlines() if line.startswith("  mounting: ")]
    print(mounting)
    assert f"  estimates: {mode} (" in res.stdout, res.stdout
    est = read_estimates_csv(tmp_path / "est.csv")
    limb = openaxes_limb("nominal")
    truth = trial.truth_for(limb)[:, limb.joint_names.index("wrist_1_joint")]
    err = est["wrist_1_joint"] - truth
    rmse = float(np.degrees(np.sqrt(np.mean(err**2))))
    inside = float(np.mean(np.abs(err) < 2.0 * est["wrist_1_joint_std"]))
    print(trial.name, mode, "CLI, documented workflow: wrist_1", round(rmse, 2), "deg", inside)
    assert rmse < CLI_WORKFLOW_BOUND_DEG[mode][trial.name]
    assert inside > 0.9  # the std covers the error


@pytest.mark.slow
@pytest.mark.xfail(
    strict=True,
    reason="open (issue 20): with the default joints and settings the lift/elbow split "
    "drifts 40-100 deg at a std of 7-26 deg (22-62 % within 2 std) and leaks into wrist 1: "
    "1.05 / 0.91 deg against <= 0.4",
)
def test_the_default_joints_leave_wrist_1_unaffected_by_the_lift_elbow_ambiguity(trial):
    """The README's workflow with the default joints (pan, lift, elbow, wrist 1) and the
    default settings: lift and elbow are parallel hinges only lever arms tell apart; their
    std must say what lever arms alone tell, and wrist 1 must not pay for it."""
    joints = ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint"]
    limb = openaxes_limb("nominal", joints=joints)
    tracker = Tracker(limb, FilterSettings(), initial_pose={j: START_POSE[j] for j in joints})
    est = tracker.track(trial.scaled_recording(), smooth=True)
    truth = trial.truth_for(limb)
    err = est.angle - truth
    rmse = np.degrees(np.sqrt(np.mean(err**2, axis=0)))
    inside = np.mean(np.abs(err) < 2.0 * est.angle_std, axis=0)
    print(trial.name, "default joints: RMSE deg", rmse.round(2), "within 2 std", inside.round(2))
    assert (inside >= 0.9).all()
    assert rmse[joints.index("wrist_1_joint")] <= 0.4
