"""The posterior Cramér–Rao bound (limbtrack.bound) and the placement search (limbtrack.plan).

References: the discrete Riccati equation (SciPy) for a linear system; the paper's closed
form for the elbow; finite differences of the generated observation model for the
Jacobians; the tracker itself, run on simulated readings drawn as the bound assumes.
"""

from __future__ import annotations

import itertools
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest
from conftest import HIP_BALL, ROOT, write_motion_csv
from scipy.linalg import solve_discrete_are

from limbtrack import cli
from limbtrack.analytic import elbow_forearm_imu
from limbtrack.bound import (
    assemble_factors,
    covariance_bound,
    imu_jacobians,
    joint_angle_bound,
    measurement_jacobian,
    motion_transitions,
    start_covariance,
    state_layout,
    transitions,
    true_mean,
    whitened_jacobians,
)
from limbtrack.catalog import find_urdf
from limbtrack.errors import LimbtrackError
from limbtrack.kinematics import CompiledModel
from limbtrack.limb import ImuSite, Limb
from limbtrack.measurement import MeasurementModel, SensorNoise
from limbtrack.plan import (
    filter_against_bound,
    model_motions,
    motion_from_csv,
    plan_placement,
    synthetic_motions,
)
from limbtrack.process import ProcessModel, process_params, transition
from limbtrack.simulate import imu_readings, random_trajectory
from limbtrack.tracker import FilterSettings, Tracker

HUMAN_ARM = [
    "left_shoulder_Z",
    "left_shoulder_X",
    "left_shoulder_Y",
    "left_elbow_Z",
    "left_elbow_Y",
]
ARM_JOINTS = [
    "shoulder_flexion",
    "shoulder_abduction",
    "shoulder_rotation",
    "elbow_flexion",
    "forearm_pronation",
    "wrist_flexion",
    "wrist_deviation",
]
#: Tolerance of "RMSE >= bound" on smooth random motions: the Monte-Carlo error (2-5 % of
#: the RMSE here) plus the model mismatch: these motions are smoother than the process
#: model's random acceleration, which the tracker then tracks better than its model (and the
#: bound) predict (measured, bench_bound.py: ratios 0.83-1.04).
MISMATCH_TOLERANCE = 0.8


def _limbs() -> dict[str, Limb]:
    return {
        "elbow": Limb("elbow_forearm", imus={"wrist": "wrist_imu"}),
        "arm": Limb("arm", imus={"u": "upper_arm_imu", "w": "wrist_imu", "h": "hand_imu"}),
        "leg": Limb("leg", imus={"t": "thigh_imu", "s": "shank_imu", "f": "foot_imu"}),
        "human": Limb(
            find_urdf("human"),
            imus={
                "upper": ImuSite("left_upperarm", (0.0, -0.15, 0.05)),
                "fore": ImuSite("left_lowerarm", (0.0, -0.2, 0.03), (0.4, -0.3, 1.1)),
            },
            joints=HUMAN_ARM,
            gravity=(0, -9.81, 0),
        ),
    }


LIMBS = _limbs()


# ---------------------------------------------------------------------- recursion
def test_bound_equals_the_steady_state_kalman_covariance_of_a_linear_system():
    rng = np.random.default_rng(0)
    n, r = 5, 2
    F = np.eye(n) + 0.05 * rng.normal(size=(n, n))
    A = rng.normal(size=(n, n))
    Q = 1e-3 * A @ A.T + 1e-6 * np.eye(n)
    H = rng.normal(size=(r, n))
    R = np.diag([0.04, 0.25])
    L = np.diag(1 / np.sqrt(np.diag(R))) @ H  # whitened: L^T L = H^T R^-1 H
    _, P = covariance_bound(10 * np.eye(n), np.broadcast_to(L, (4000, r, n)), F, Q)
    P_prior = solve_discrete_are(F.T, H.T, Q, R)
    P_post = P_prior - P_prior @ H.T @ np.linalg.solve(H @ P_prior @ H.T + R, H @ P_prior)
    assert np.abs(P - P_post).max() <= 1e-6 * np.abs(P_post).max()


def test_covariance_form_equals_the_information_form_where_both_exist():
    """J_{k+1} = (Q + F J_k^-1 F^T)^-1 + H^T R^-1 H, Tichavský's linear-Gaussian recursion."""
    rng = np.random.default_rng(1)
    n, r, steps = 4, 3, 30
    F = np.eye(n) + 0.1 * rng.normal(size=(n, n))
    Q = 0.01 * np.eye(n)
    Ls = rng.normal(size=(steps, r, n)) * 0.3
    J = np.linalg.inv(np.eye(n)) + Ls[0].T @ Ls[0]
    for k in range(1, steps):
        J = np.linalg.inv(Q + F @ np.linalg.inv(J) @ F.T) + Ls[k].T @ Ls[k]
    _, P = covariance_bound(np.eye(n), Ls, F, Q)
    assert np.allclose(P, np.linalg.inv(J), rtol=1e-10, atol=1e-14)


def test_smoothed_bound_equals_the_rts_smoother_and_the_whole_motions_information():
    """Two references for the smoother's bound of a linear system with time-varying,
    partly blind measurements: filterpy's Kalman filter and RTS smoother, and the inverse
    of the information of the whole trajectory (block tridiagonal) taken at once."""
    from filterpy.kalman import KalmanFilter

    rng = np.random.default_rng(2)
    n, r, steps = 4, 2, 25
    F = np.eye(n) + 0.1 * rng.normal(size=(n, n))
    Q = 0.01 * np.eye(n) + 0.002 * np.ones((n, n))
    P0 = 2.0 * np.eye(n)
    Ls = rng.normal(size=(steps, r, n)) * 0.5
    kf = KalmanFilter(dim_x=n, dim_z=r)
    kf.F, kf.Q, kf.R, kf.P = F, Q, np.eye(r), P0.copy()
    Ps, Xs = [], []
    for k in range(steps):
        if k:
            kf.predict()
        kf.H = Ls[k]
        kf.update(np.zeros(r))
        Ps.append(kf.P.copy())
        Xs.append(kf.x.copy())
    _, P_rts, _, _ = kf.rts_smoother(np.array(Xs), np.array(Ps), [F] * steps, [Q] * steps)
    # the whole motion's information: prior, process steps, measurements
    Qi, P0i = np.linalg.inv(Q), np.linalg.inv(P0)
    info = np.zeros((steps * n, steps * n))
    for k in range(steps):
        b = slice(k * n, (k + 1) * n)
        info[b, b] += Ls[k].T @ Ls[k] + (P0i if k == 0 else Qi)
        if k + 1 < steps:
            c = slice((k + 1) * n, (k + 2) * n)
            info[b, b] += F.T @ Qi @ F
            info[b, c] -= F.T @ Qi
            info[c, b] -= Qi @ F
    whole = np.diagonal(np.linalg.inv(info)).reshape(steps, n)
    smoothed, P_last = covariance_bound(P0, Ls, F, Q, smoothed=True)
    filtered, _ = covariance_bound(P0, Ls, F, Q)
    assert np.allclose(smoothed, np.diagonal(P_rts, axis1=1, axis2=2), rtol=1e-9, atol=1e-14)
    assert np.allclose(smoothed, whole, rtol=1e-9, atol=1e-14)
    assert np.all(smoothed <= filtered * (1 + 1e-12)) and np.allclose(smoothed[-1], filtered[-1])
    assert np.allclose(P_last, Ps[-1])


# ---------------------------------------------------------------------- Jacobians
@pytest.mark.parametrize("name", list(LIMBS))
def test_analytic_jacobians_equal_finite_differences_of_the_measurement_model(name):
    limb = LIMBS[name]
    h = MeasurementModel(limb)
    rng = np.random.default_rng(3)
    for _ in range(4):
        theta = rng.uniform(-1.2, 1.2, limb.nv)
        dtheta, ddtheta = rng.normal(0, 2, limb.nv), rng.normal(0, 10, limb.nv)
        analytic = measurement_jacobian(limb, theta, dtheta, ddtheta)
        numeric = h.jacobian(theta, dtheta, ddtheta, eps=1e-6)
        assert np.abs(analytic - numeric).max() <= 1e-6 * np.abs(numeric).max(), name


def test_paper_elbow_bound_from_the_closed_form_equals_the_pinocchio_bound():
    limb = LIMBS["elbow"]
    noise, process = SensorNoise(0.01, 0.05), ProcessModel()
    motion = random_trajectory(limb, 3.0, 100.0, seed=4)
    pin_bound = joint_angle_bound(limb, motion, noise, process)
    # The same recursion, with Jacobians of the paper's closed form (central differences).
    eps, nv = 1e-6, 2
    rows = []
    for th, d, a in zip(motion.theta, motion.dtheta, motion.ddtheta):
        x = np.concatenate([th, d, a])
        cols = []
        for i in range(3 * nv):
            step = np.zeros(3 * nv)
            step[i] = eps
            hi, lo = x + step, x - step
            cols.append(
                (
                    elbow_forearm_imu(hi[:2], hi[2:4], hi[4:])
                    - elbow_forearm_imu(lo[:2], lo[2:4], lo[4:])
                )
                / (2 * eps)
            )
        H = np.column_stack(cols + [np.vstack([np.eye(3), np.zeros((3, 3))])])
        rows.append(H / np.sqrt(noise.variances(1))[:, None])
    F, Q = transitions(motion.time, nv, 1, process, True)
    variances, _ = covariance_bound(start_covariance(nv, 1, process), np.array(rows), F, Q)
    assert np.allclose(variances, pin_bound.variances, rtol=1e-6, atol=0)


# ---------------------------------------------------------------------- properties
def test_adding_an_imu_never_raises_the_bound_on_any_joint_at_any_time():
    limb = Limb(
        "arm", imus={"u": "upper_arm_imu", "w": "wrist_imu", "h": "hand_imu"}, joints=ARM_JOINTS
    )
    motion = synthetic_motions(limb, 6.0, 100.0, n_motions=1, seed=5)[0]
    white = whitened_jacobians(limb, motion, SensorNoise())
    process = ProcessModel()

    def angle_var(imus):
        F, Q = transitions(motion.time, limb.nv, len(imus), process, True)
        P0 = start_covariance(limb.nv, len(imus), process)
        var, _ = covariance_bound(P0, assemble_factors(white, imus, limb.nv), F, Q)
        return var[:, : limb.nv]

    three = angle_var((0, 1, 2))
    for two in [(0, 1), (0, 2), (1, 2)]:
        assert np.all(three <= angle_var(two) * (1 + 1e-9)), two
    assert np.all(angle_var((0, 1)) <= angle_var((0,)) * (1 + 1e-9))


def test_unobservable_directions_show_as_a_bound_that_grows():
    # A joint no IMU sees: the wrist without the hand IMU.
    limb = Limb("arm", imus={"u": "upper_arm_imu", "w": "wrist_imu"}, joints=ARM_JOINTS)
    motion = random_trajectory(limb, 8.0, 100.0, seed=6)
    std = joint_angle_bound(limb, motion, known_start=True).angle_std
    wrist = ARM_JOINTS.index("wrist_flexion")
    assert np.all(np.diff(std[:, wrist]) > 0)
    assert std[-1, wrist] > 100 * std[0, wrist]
    # A heading with an unknown start (the UR5's vertical base joint): never below its prior.
    ur5 = Limb(
        "ur5",
        imus={
            "f": ImuSite("forearm_link", (0, 0, 0.2)),
            "w": ImuSite("wrist_3_link", (0, 0.06, 0)),
        },
    )
    motion = random_trajectory(ur5, 4.0, 100.0, seed=7)
    pan = joint_angle_bound(ur5, motion).angle_std[:, 0]
    assert np.all(pan >= 0.99) and pan[-1] > pan[0]  # start-up prior: 1 rad
    # With a known start (0.01 rad) the heading never gets better than that and drifts away
    # from it with the integrated gyro noise (0.03 rad/s x sqrt(0.01 s x 4 s) = 0.006 rad).
    pan = joint_angle_bound(ur5, motion, known_start=True).angle_std[:, 0]
    assert np.all(pan >= 0.01 * (1 - 1e-9)) and pan[-1] > 1.1 * 0.01


def test_an_unknown_heading_that_depends_on_the_pose_stays_weak():
    """The shoulder triple's heading: a joint-space process model alone would credit it
    (0.8 deg, while the tracker's RMSE from an unknown start was 30 deg); on the rotation it
    is (:mod:`limbtrack.spherical`, bounded as a ball joint: ``shoulder_x..z``, its error in
    the thorax's axes) the heading keeps the start's prior and stays weak, its tilt is
    found, and a known start makes the heading strong."""
    limb = Limb("arm", imus={"u": "upper_arm_imu", "w": "wrist_imu", "h": "hand_imu"})
    motion = synthetic_motions(limb, 4.0, 100.0, 1, seed=0)[0]
    unknown = joint_angle_bound(limb, motion)
    known = joint_angle_bound(limb, motion, known_start=True)
    assert unknown.joint_names[:4] == ["shoulder_x", "shoulder_y", "shoulder_z", "elbow_flexion"]
    heading, tilt = unknown.root_rms_deg()
    assert heading > 57.0 and tilt < 2.0  # the heading keeps its 1 rad prior
    assert known.root_rms_deg()[0] < 2.0
    assert unknown.rms_deg()[3] < 2  # gravity fixes the elbow: no heading there
    result = plan_placement(limb, motion)
    assert result.root == "shoulder" and result.joint_names == unknown.joint_names
    assert "shoulder's heading keeps the start's uncertainty" in "\n".join(result.lines())


def test_averaged_information_is_never_above_the_averaged_bound():
    """Jensen: E[P] >= (E[J])^-1, on a chain of hinges (the UR5: a rotation's transition
    depends on the motion, and there is no averaged information to run it through)."""
    limb = UR5
    motions = synthetic_motions(limb, 3.0, 100.0, n_motions=2, seed=8)
    noise = SensorNoise(0.005, 0.03)
    per_motion = joint_angle_bound(limb, motions, noise, known_start=True)
    textbook = joint_angle_bound(limb, motions, noise, known_start=True, average="information")
    assert np.all(
        textbook.variances[:, : limb.nv] <= per_motion.variances[:, : limb.nv] * (1 + 1e-9)
    )
    assert np.any(per_motion.rms_deg() > 1.05 * textbook.rms_deg())


# ---------------------------------------------------------------------- filter vs bound
def test_bound_is_below_the_filter_rmse_when_the_motion_follows_the_process_model():
    """The bound's own assumptions: motions drawn from the process model. RMSE >= bound
    within 3 Monte-Carlo standard errors."""
    limb = LIMBS["elbow"]
    process = ProcessModel(accel_std=3.0, accel_time_constant=0.3)
    motions = model_motions(limb, 10.0, 100.0, process, n_motions=8, seed=3)
    c = filter_against_bound(limb, motions, SensorNoise(0.01, 0.05), process, joint_limits=False)
    print(
        "model-drawn elbow: RMSE",
        c.rmse_deg.round(4),
        "+-",
        c.rmse_se_deg.round(4),
        "bound",
        c.bound_deg.round(4),
        "ratio",
        c.ratio.round(2),
    )
    assert c.restarts == 0
    assert np.all(c.rmse_deg + 3 * c.rmse_se_deg >= c.bound_deg)


#: A chain whose reference pose is no kinematic singularity, and the UR5, whose stretched
#: reference has its lift and elbow and its wrist 1 and 3 axes parallel.
UR5 = Limb(
    "ur5",
    imus={
        "forearm": ImuSite("forearm_link", xyz=(0.0, 0.0, 0.2)),
        "wrist": ImuSite("wrist_3_link", xyz=(0.0, 0.06, 0.0)),
    },
)


@pytest.mark.parametrize("smooth", [False, True], ids=["filtered", "smoothed"])
@pytest.mark.parametrize("name", ["human", "leg", "ur5"])
def test_filter_rmse_is_at_least_the_bound_on_the_process_models_motion(name, smooth):
    """Every fixed-base case under the bound's own assumptions: motions drawn from the process
    model (from a pose inside the limits), readings with the noise and gyro biases it assumes,
    a start given with the tracker's error; RMSE and bounds after the start-up's transient
    (3 s: in the first second the UR5's start-up still splits the rates of its parallel
    axes, at up to 5x the bound).

    - RMSE >= Tichavsky's bound (the information averaged over the motions) within 3
      Monte-Carlo standard errors: the Bayesian lower bound of the mean square error (for
      the UR5's chain of hinges; a rotation's transition depends on the motion, the human's
      shoulder and the leg's hip are one each, :mod:`limbtrack.spherical`, and there is no
      averaged information to run it through).
    - RMSE <= 1.5 x the per-motion bound that plan reports (the default average), and for
      a chain with a rotation at least half of it.

    Filtered: the filter against the filter's bound (measured 0.53-1.41); smoothed: the
    tracker's smoothed estimates against the smoother's bound (measured 0.79-1.19; with
    bench_bound.py's seed 0.88-1.44).

    The per-motion bound is not below the RMSE everywhere: these motions are random walks of
    the rates, and one whose hip or shoulder passes X = 90 deg (gimbal lock) has its
    per-motion bound rise at the singularity further than a filter's error does (measured,
    leg: hip 0.37-0.45 deg against an RMSE of 0.07-0.12 deg on that motion)."""
    limb = UR5 if name == "ur5" else LIMBS[name]
    process = ProcessModel(accel_std=3.0, accel_time_constant=0.3)
    noise = SensorNoise(0.005, 0.03)
    start = synthetic_motions(limb, 1.0, 100.0, n_motions=1, seed=0)[0].q[0]
    motions = model_motions(limb, 10.0, 100.0, process, n_motions=8, seed=3, start=start)
    c = filter_against_bound(
        limb,
        motions,
        noise,
        process,
        known_start=True,
        joint_limits=False,
        skip_s=3.0,
        smooth=smooth,
    )
    print(
        f"model-drawn {name}, smooth={smooth}: RMSE/bound",
        dict(zip(c.joint_names, c.ratio.round(2))),
    )
    assert c.restarts == 0
    assert np.all(c.ratio <= 1.5)
    if limb.spherical:
        assert np.all(c.ratio >= 0.5)
        return
    textbook = joint_angle_bound(
        limb, motions, noise, process, known_start=True, average="information", smoothed=smooth
    ).rms_deg(3.0)
    print("  RMSE/Tichavsky bound", (c.rmse_deg / textbook).round(2))
    assert np.all(c.rmse_deg + 3 * c.rmse_se_deg >= textbook)


def test_model_motions_start_where_they_are_told_and_refuse_a_wrong_start():
    start = synthetic_motions(UR5, 1.0, 100.0, n_motions=1, seed=0)[0].q[0]
    process = ProcessModel(accel_std=3.0, accel_time_constant=0.3)
    (m,) = model_motions(UR5, 1.0, 100.0, process, n_motions=1, start=start)
    assert np.array_equal(m.q[0], start)
    with pytest.raises(LimbtrackError, match="start must be 6 finite configuration values"):
        model_motions(UR5, 1.0, 100.0, process, start=np.zeros(5))


@pytest.mark.parametrize(
    "name, noise, known, n_motions, duration",
    [
        ("elbow", SensorNoise(0.01, 0.05), False, 8, 20.0),
        ("leg", SensorNoise(0.005, 0.03), True, 6, 30.0),
    ],
)
def test_filter_rmse_against_the_bound_on_simulated_motion(name, noise, known, n_motions, duration):
    limb = LIMBS[name]
    motions = synthetic_motions(limb, duration, 100.0, n_motions=n_motions, seed=0)
    c = filter_against_bound(limb, motions, noise, known_start=known)
    print(f"{name}: RMSE/bound", dict(zip(c.joint_names, c.ratio.round(2))))
    assert c.restarts == 0
    assert np.all(c.ratio >= MISMATCH_TOLERANCE)
    if name == "elbow":  # well excited: the UKF reaches the bound
        assert np.all(c.ratio <= 1.5)


# ---------------------------------------------------------------------- motions
def test_synthetic_motion_keeps_the_given_ranges_with_exact_derivatives():
    limb = LIMBS["elbow"]
    (m,) = synthetic_motions(
        limb, 10.0, 200.0, 1, seed=2, ranges={"elbow_flexion": (0.2, 0.6)}, bandwidth=0.4
    )
    assert 0.2 < m.theta[:, 0].min() and m.theta[:, 0].max() < 0.6
    assert np.ptp(m.theta[:, 0]) > 0.2  # uses the range
    assert np.allclose(np.gradient(m.theta[:, 0], m.time)[1:-1], m.dtheta[1:-1, 0], atol=2e-3)
    assert np.allclose(np.gradient(m.dtheta[:, 0], m.time)[1:-1], m.ddtheta[1:-1, 0], atol=2e-2)
    with pytest.raises(Exception, match="no joint 'knee'|knee"):
        synthetic_motions(limb, 1.0, ranges={"knee": (0, 1)})


def test_motion_from_an_estimates_csv_gives_the_same_bound(tmp_path):
    limb = LIMBS["elbow"]
    truth = random_trajectory(limb, 4.0, 100.0, seed=9)
    path = tmp_path / "est.csv"
    write_motion_csv(path, limb, truth)
    motion = motion_from_csv(path, limb)
    a = joint_angle_bound(limb, truth).rms_deg()
    b = joint_angle_bound(limb, motion).rms_deg()
    assert np.allclose(a, b, rtol=0.02)
    other = Limb("arm", imus={"w": "wrist_imu"})
    with pytest.raises(Exception, match="missing column"):
        motion_from_csv(path, other)


# ---------------------------------------------------------------------- the plan
def test_plan_ranks_three_imus_at_least_as_good_as_any_two_of_them():
    limb = Limb("arm", imus={"upper": "upper_arm_imu", "fore": "wrist_imu", "hand": "hand_imu"})
    result = plan_placement(limb, synthetic_motions(limb, 5.0, 100.0, 2, seed=0), known_start=True)
    assert "exhaustive" in result.method and len(result.sets) == 7
    by_name = {s.imus: (rank, s) for rank, s in enumerate(result.sets)}
    rank3, three = by_name[("upper", "fore", "hand")]
    for pair in [("upper", "fore"), ("upper", "hand"), ("fore", "hand")]:
        rank2, two = by_name[pair]
        assert rank3 < rank2 and three.key <= two.key
        assert np.all(three.rms_deg <= two.rms_deg * (1 + 1e-9))


def test_plan_says_what_the_unstated_mounting_adds_as_the_tracker_carries_it():
    """A turn of an IMU about its own hinge reads as that joint's angle: the bound cannot
    show it, so plan reports what the tracker's std carries for it (its mounting prior),
    per set, by the tracker's own equation; with a stated start a hinge's turn is
    calibrated and nothing is added."""
    limb = Limb(
        "elbow_forearm", imus={"wrist": "wrist_imu", "mid": ImuSite("forearm", (0, 0, -0.1))}
    )
    motion = random_trajectory(limb, 20.0, 100.0, seed=3)
    noise = SensorNoise(0.01, 0.05)
    result = plan_placement(limb, motion, noise)
    prior = np.degrees(ProcessModel().mount_std)
    sets = {s.imus: s for s in result.sets}
    pronation = limb.joint_names.index("forearm_pronation")
    alone = sets[("wrist",)].mounting_deg
    assert np.isclose(alone[pronation], prior, rtol=1e-3) and alone[1 - pronation] < 1e-6
    both = sets[("wrist", "mid")].mounting_deg  # two IMUs on one segment share the turn
    assert np.isclose(both[pronation], prior / np.sqrt(2), rtol=0.01)
    # the tracker, run on the set's readings, carries the same std
    tracker = Tracker(limb, FilterSettings(noise=noise))
    est = tracker.track(imu_readings(limb, motion, noise, seed=4))
    tracked = np.degrees(np.sqrt((est.mounting_std[100:, pronation] ** 2).mean()))
    assert np.isclose(tracked, both[pronation], rtol=1e-3)
    text = "\n".join(result.lines())
    assert "unstated mounting" in text and "--initial in track" in text
    stated = plan_placement(limb, motion, noise, known_start=True)
    assert all(s.mounting_deg is None for s in stated.sets)
    assert "unstated mounting" not in "\n".join(stated.lines())


def test_plan_bounds_a_smoother_by_default_on_the_command_line_and_never_above_a_filter(
    capsys,
):
    limb = Limb("arm", imus={"upper": "upper_arm_imu", "fore": "wrist_imu"})
    motion = synthetic_motions(limb, 4.0, 100.0, 1, seed=1)
    filtered = plan_placement(limb, motion, known_start=True)
    smoothed = plan_placement(limb, motion, known_start=True, smoothed=True)
    by_set = {s.imus: s for s in filtered.sets}
    for s in smoothed.sets:
        f = by_set[s.imus]
        assert np.all(s.angle_std_deg <= f.angle_std_deg * (1 + 1e-9))
        assert np.allclose(s.angle_std_deg[-1], f.angle_std_deg[-1])
    both = smoothed.sets[0]
    # the samples after help, but for the heading about gravity (the shoulder's z, world
    # up), which only the start and the gyros' integral tell
    tilt_and_joints = [n != "shoulder_z" for n in smoothed.joint_names]
    assert np.all(both.rms_deg[tilt_and_joints] < 0.8 * by_set[both.imus].rms_deg[tilt_and_joints])
    args = ["plan", "--urdf", "arm", "--candidate", "u=upper_arm_imu", "--known-start"]
    args += ["--duration", "2", "--motions", "1"]
    assert cli.main(args) == 0
    assert "bound per joint [deg] (a smoother's;" in capsys.readouterr().out
    assert cli.main([*args, "--no-smooth"]) == 0
    assert "bound per joint [deg] (a filter's;" in capsys.readouterr().out


def test_plan_with_a_budget_searches_greedily_when_the_subsets_are_many():
    sites = {
        f"s{i}": ImuSite(link, (0.0, 0.0, z))
        for i, (link, z) in enumerate(
            [
                ("upper_arm", -0.1),
                ("upper_arm", -0.2),
                ("upper_arm", -0.3),
                ("forearm", -0.1),
                ("forearm", -0.2),
                ("hand", -0.05),
                ("hand", -0.1),
                ("hand", -0.15),
                ("forearm", -0.25),
            ]
        )
    }
    limb = Limb("arm", imus=sites)
    motion = random_trajectory(limb, 2.0, 50.0, seed=1)
    result = plan_placement(limb, motion, budget=4, known_start=True)
    assert result.method.startswith("greedy") and [len(s.imus) for s in result.sets] == [4, 3, 2, 1]
    exhaustive = plan_placement(limb, motion, budget=1, known_start=True)
    assert exhaustive.method.startswith("exhaustive") and len(exhaustive.sets) == 9


def _plan(*args: str) -> list[str]:
    return ["plan", "--urdf", "arm", *args]


def test_cli_plan_answers_two_or_three_imus(tmp_path):
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "limbtrack",
            *_plan(
                "--candidate",
                "upper=upper_arm_imu",
                "--candidate",
                "fore=wrist_imu",
                "--candidate",
                "hand=hand_imu",
                "--duration",
                "5",
                "--motions",
                "2",
                "--known-start",
                "--figure",
                str(tmp_path / "plan.png"),
            ),
        ],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=ROOT,
    )
    assert res.returncode == 0, res.stderr
    out = res.stdout
    print(out)
    ranked = [
        line.split(None, 1)[1].split("  score")[0].strip()
        for line in out.splitlines()
        if line.startswith("  #")
    ]
    assert ranked[0] == "upper + fore + hand"
    assert ranked.index("upper + fore + hand") < min(
        ranked.index(p) for p in ("upper + fore", "upper + hand", "fore + hand")
    )
    assert "exhaustive" in out and "wall time" in out and (tmp_path / "plan.png").stat().st_size > 0


def test_cli_plan_figure_shows_the_filter_error_along_a_truth_file(tmp_path, capsys):
    limb = Limb("elbow_forearm", imus={"w": "wrist_imu"})
    truth = random_trajectory(limb, 3.0, 100.0, seed=2)
    path = tmp_path / "truth.csv"
    write_motion_csv(path, limb, truth)
    code = cli.main(
        [
            "plan",
            "--urdf",
            "elbow_forearm",
            "--candidate",
            "w=wrist_imu",
            "--candidate",
            "mid=forearm@0,0,-0.1",
            "--truth",
            str(path),
            "--gyro-noise",
            "0.01",
            "--accel-noise",
            "0.05",
            "--figure",
            str(tmp_path / "f.png"),
        ]
    )
    out = capsys.readouterr().out
    assert code == 0 and "motion " + str(path) in out and (tmp_path / "f.png").is_file()


@pytest.mark.parametrize(
    "args, message",
    [
        (["--candidate", "x=no_such_link"], "no frame 'no_such_link'"),
        (["--candidate", "u=upper_arm_imu", "--budget", "2"], "--budget 2"),
        ([], "no candidate IMU sites"),
        (["--candidate", "u=upper_arm_imu", "--ranges", "elbow_flexion=1"], "--ranges"),
        (["--candidate", "u=upper_arm_imu", "--motion", "missing.csv"], "does not exist"),
    ],
)
def test_cli_plan_bad_input_is_one_error_line_and_exit_1(args, message, capsys):
    assert cli.main(_plan(*args)) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err[0].startswith("limbtrack: error:") and message in err[0], err
    assert all(line.startswith("limbtrack:") for line in err), err  # a long list goes below


def test_at_rest_the_gyro_sees_only_rates_and_the_accelerometer_no_rates():
    limb = LIMBS["arm"]
    zero = np.zeros(limb.nv)
    jac = imu_jacobians(limb, np.full(limb.nv, 0.3), zero, zero)
    nv = limb.nv
    assert jac.shape == (3, 6, 3 * nv)
    assert np.allclose(jac[:, :3, :nv], 0) and np.allclose(jac[:, :3, 2 * nv :], 0)
    assert np.allclose(jac[:, 3:, nv : 2 * nv], 0)  # centripetal and Coriolis terms vanish
    assert np.abs(jac[:, 3:, :nv]).max() > 1  # gravity tilts


def test_a_tighter_start_prior_never_raises_the_bound_and_plan_has_help():
    limb = LIMBS["elbow"]
    motion = random_trajectory(limb, 2.0, 100.0, seed=1)
    default = joint_angle_bound(limb, motion)
    P0 = start_covariance(2, 1, ProcessModel()) * 0.01
    tight = joint_angle_bound(limb, motion, initial_covariance=P0)
    assert np.all(tight.variances <= default.variances * (1 + 1e-9))
    with pytest.raises(SystemExit) as done:
        cli.main(["plan", "--help"])
    assert done.value.code == 0


# ---------------------------------------------------------------------- rotations

#: The moving-base arm of tests/test_moving_base.py: a trunk IMU on the free-flyer root.
ARM_ON_TRUNK = {"trunk": "trunk_imu", "upper": "upper_arm_imu", "wrist": "wrist_imu"}
MOVING_NOISE = SensorNoise(0.005, 0.03)


def _rotation_limbs() -> dict[str, Limb]:
    return {
        "ball_hip": Limb(HIP_BALL, {"thigh": "thigh_imu", "shank": "shank_imu"}),
        "floating_arm": Limb("arm", ARM_ON_TRUNK, base="floating"),
    }


ROTATION_LIMBS = _rotation_limbs()


@pytest.mark.parametrize("name", list(ROTATION_LIMBS))
def test_tangent_jacobian_of_the_bound_equals_finite_differences_through_integrate(name):
    """H of the bound (Pinocchio's analytic derivatives, mapped to the limb's tangent)
    against central differences (eps 1e-6) of the compiled observation model, the
    configuration moved by ``limb.integrate`` and a floating root's linear velocity
    (which no reading sees) and acceleration by themselves: equal within 1e-7 of
    the largest entry (measured: 3e-10)."""
    limb = ROTATION_LIMBS[name]
    h = CompiledModel(limb)
    nv, nb = limb.nv, 6 if limb.floating else 0
    rng = np.random.default_rng(3)
    for _ in range(4):
        q = limb.random_configuration(rng)
        v, a = rng.normal(0, 2, nv), rng.normal(0, 10, nv)
        base = rng.normal(0, 3, 3)
        analytic = measurement_jacobian(limb, q, v, a, base if nb else None)
        assert analytic.shape == (6 * len(limb.imus), 3 * nv + nb)
        eps, cols = 1e-6, []
        for i in range(3 * nv + nb):
            d = np.zeros(3 * nv + 6)
            d[i] = eps
            dq, dv, da, db = d[:nv], d[nv : 2 * nv], d[2 * nv : 3 * nv], d[3 * nv + 3 :]
            hi = h(limb.retract(q, dq), v + dv, a + da, base + db)
            lo = h(limb.retract(q, -dq), v - dv, a - da, base - db)
            cols.append((hi - lo) / (2 * eps))
        numeric = np.column_stack(cols)
        assert np.abs(analytic - numeric).max() <= 1e-7 * np.abs(numeric).max(), name
        if nb:  # no reading sees the root's velocity
            assert not analytic[:, 3 * nv : 3 * nv + 3].any()
        # and the Pinocchio oracle's own tangent Jacobian (no base acceleration there)
        oracle = MeasurementModel(limb).jacobian(q, v, a) if not nb else None
        if oracle is not None:
            assert np.abs(analytic - oracle).max() <= 1e-7 * np.abs(oracle).max()


def test_the_bound_takes_process_transition_at_the_true_state():
    """F of the bound is process.transition's F at the true state; a 1-DoF chain's F is
    the state-independent one of :func:`transitions`. The root's error, in the world's
    axes, is carried unchanged (F_qq = I: its heading about gravity stays where it was),
    while its rate error enters turned into the world by the root's orientation
    (F_qv = R' J_r dt, not dt I)."""
    limb = ROTATION_LIMBS["floating_arm"]
    motion = random_trajectory(limb, 1.0, 100.0, seed=2)
    process = ProcessModel()
    F, Q = motion_transitions(limb, motion, 3, process, True)
    layout = state_layout(limb, 3, True)
    assert F.shape == (100, layout.size, layout.size)
    assert layout.block("base_velocity") == slice(24, 27)
    assert layout.block("base_accel") == slice(27, 30)
    pp = process_params(layout, process)
    chain = (limb.kind_codes, limb.iq, limb.iv)
    for k in (0, 37, 99):
        x = true_mean(limb, layout, motion, k)
        F_core, Q_core = np.empty_like(F[k]), np.empty_like(Q[k])
        transition(*chain, layout.compiled(), pp, x, 0.01, F_core, Q_core)
        assert np.allclose(F[k], F_core, rtol=1e-12, atol=1e-15)
        assert np.allclose(Q[k], Q_core, rtol=1e-9, atol=1e-300)
        assert np.array_equal(F_core[:3, :3], np.eye(3))
        nv = limb.nv
        assert np.abs(F_core[:3, nv : nv + 3] - 0.01 * np.eye(3)).max() > 1e-4  # R' J_r dt
    elbow = LIMBS["elbow"]
    m = random_trajectory(elbow, 1.0, 100.0, seed=2)
    F1, Q1 = motion_transitions(elbow, m, 1, process, True)
    F0, Q0 = transitions(m.time, elbow.nv, 1, process, True)
    assert F1.shape == (9, 9) and np.array_equal(F1, F0) and np.array_equal(Q1, Q0)


def test_floating_root_heading_bound_never_shrinks_below_the_start_and_grows():
    """No reading and no step of the model tell the trunk's heading about gravity: its
    bound starts at the start-up prior (1 rad), never goes below it, and grows at least by
    half of the integrated gyro noise (gyro^2 dt T); the tilt is found (gravity against the
    trunk's random acceleration: below 4 deg after 10 s)."""
    limb = ROTATION_LIMBS["floating_arm"]
    motion = random_trajectory(limb, 10.0, 100.0, seed=0)
    walk = MOVING_NOISE.gyro**2 * 0.01 * 10.0  # [rad^2]
    for gyro_bias in (False, True):
        b = joint_angle_bound(limb, motion, MOVING_NOISE, known_start=True, gyro_bias=gyro_bias)
        h = b.heading_variance
        assert np.all(h >= 1.0 * (1 - 1e-12)), gyro_bias
        assert h[-1] - h[0] > 0.5 * walk, (gyro_bias, h[-1] - h[0], walk)
        heading, tilt = b.root_rms_deg()
        assert heading > 57.0 and tilt < 8.0
        assert np.degrees(np.sqrt(b.tilt_variance[-1])) < 4.0
    assert b.joint_names[:3] == ["root_joint_x", "root_joint_y", "root_joint_z"]
    rms = dict(zip(b.joint_names, b.rms_deg()))
    assert max(rms[n] for n in ("elbow_flexion", "forearm_pronation")) < 0.5
    # the error is in the world's axes: the heading is the root's z, its x and y the tilt,
    # however the trunk turns
    assert rms["root_joint_z"] > 57.0 and max(rms["root_joint_x"], rms["root_joint_y"]) < 8.0


def test_adding_an_imu_never_raises_any_coordinate_of_the_moving_base_arm():
    limb = ROTATION_LIMBS["floating_arm"]
    motion = synthetic_motions(limb, 4.0, 100.0, n_motions=1, seed=5)[0]
    result = plan_placement(limb, motion, MOVING_NOISE, known_start=True)
    assert "exhaustive" in result.method and len(result.sets) == 7
    by_set = {s.imus: s for s in result.sets}
    names = ["trunk", "upper", "wrist"]
    for size in (2, 3):
        for bigger in itertools.combinations(names, size):
            for smaller in itertools.combinations(bigger, size - 1):
                big, small = by_set[bigger], by_set[smaller]
                below = big.angle_std_deg <= small.angle_std_deg * (1 + 1e-9)
                assert np.all(below), (bigger, smaller)
                assert big.root_deg[1] <= small.root_deg[1] * (1 + 1e-9)
    assert result.sets[0].imus == ("trunk", "upper", "wrist")
    lines = "\n".join(result.lines())
    assert "root_joint heading" in lines and "root_joint's heading keeps" in lines


def test_a_ball_joint_bound_is_per_coordinate_and_its_heading_is_the_prior():
    """A ball hip on a fixed pelvis: three coordinates, the heading kept by the recursion
    (turning the thigh about gravity changes no reading), the knee sharp."""
    limb = ROTATION_LIMBS["ball_hip"]
    motion = random_trajectory(limb, 6.0, 100.0, seed=3)
    b = joint_angle_bound(limb, motion, MOVING_NOISE, known_start=True)
    assert b.joint_names == ["hip_x", "hip_y", "hip_z", "knee"]
    assert b.rms_deg()[3] < 0.5 and np.all(b.heading_variance >= 1 - 1e-12)
    assert b.root_rms_deg()[1] < 2.0


def test_model_motions_of_a_moving_base_follow_the_process_model():
    limb = ROTATION_LIMBS["floating_arm"].estimation()  # the shoulder one rotation
    process = ProcessModel(accel_std=3.0, accel_time_constant=0.3)
    (m,) = model_motions(limb, 20.0, 100.0, process, n_motions=1, seed=1)
    assert m.q.shape == (2001, limb.nq) and m.base_accel.shape == (2001, 3)
    assert limb.nq == 10 and limb.joints[1].kind == "ball"
    root = m.q[:, :4]
    assert np.allclose(np.linalg.norm(root, axis=1), 1.0)
    # the rates are the steps of the configuration (q_k = q_k-1 exp(dt v + dt^2/2 a + w))
    steps = np.array([limb.displacement(a, b) for a, b in zip(m.q[:-1], m.q[1:])]) / 0.01
    assert np.sqrt(np.mean((steps - m.v[:-1]) ** 2)) < 0.05 * np.sqrt(np.mean(m.v**2))
    # the accelerations and the root's linear acceleration keep their stationary std
    assert 0.6 < m.a.std() / process.accel_std < 1.4
    assert 0.6 < m.base_accel.std() / process.base_accel_std < 1.4


def test_what_the_bound_cannot_do_for_rotations_is_refused_by_name(tmp_path):
    limb = ROTATION_LIMBS["floating_arm"]
    motions = synthetic_motions(limb, 1.0, 100.0, n_motions=2, seed=0)
    with pytest.raises(LimbtrackError, match="average='information' .*root_joint.*depends"):
        joint_angle_bound(limb, motions, average="information")
    with pytest.raises(LimbtrackError, match="'root_joint', a floating joint: .*1-DoF"):
        joint_angle_bound(limb, motions, known_start=["root_joint"])
    with pytest.raises(LimbtrackError, match="root is floating but the motion has no base_accel"):
        joint_angle_bound(limb, replace(motions[0], base_accel=None))
    with pytest.raises(LimbtrackError, match="nq=9, nv=8"):
        joint_angle_bound(limb, random_trajectory(LIMBS["elbow"], 1.0, seed=0))
    with pytest.raises(LimbtrackError, match="root_joint .*not supported yet.*synthetic motions"):
        motion_from_csv(tmp_path / "x.csv", limb)


def test_cli_plan_with_a_floating_base(capsys):
    code = cli.main(
        _plan(
            "--base", "floating",
            "--candidate", "trunk=trunk_imu",
            "--candidate", "upper=upper_arm_imu",
            "--candidate", "wrist=wrist_imu",
            "--duration", "3", "--motions", "1",
            "--gyro-noise", "0.005", "--accel-noise", "0.03",
        )
    )  # fmt: skip
    out = capsys.readouterr().out
    print(out)
    assert code == 0 and "root_joint_x" in out and "root_joint heading" in out
    ranked = [
        line.split(None, 1)[1].split("  score")[0].strip()
        for line in out.splitlines()
        if line.startswith("  #")
    ]
    assert ranked[0] == "trunk + upper + wrist"


def test_moving_base_arm_filter_against_the_bound_on_the_process_models_motion():
    """The bound's own assumptions (motions drawn from the process model, the trunk turning
    and accelerating as its Gauss-Markov states): every 1-DoF joint's RMSE >= bound within
    3 Monte-Carlo standard errors and <= 1.5 x bound (measured: 0.99-1.45).

    The root is reported apart. Its heading is the start-up's guess against a prior the
    truth is not drawn from, so only the bound's side is checked (it stays at the prior).
    Its tilt is RMSE >= bound but far above 1.5 x (measured 5.6): the start-up's tilt on a
    start that already turns at up to 2 rad/s is off by up to 58 deg, beyond the linearised
    bound's 8 deg, and the filter takes seconds to recover it (at 10 s: 1.4 vs 1.1 deg)."""
    limb = ROTATION_LIMBS["floating_arm"]
    process = ProcessModel(
        accel_std=3.0, accel_time_constant=0.3, base_accel_std=1.0, base_accel_time_constant=0.3
    )
    motions = model_motions(limb, 10.0, 100.0, process, n_motions=6, seed=3)
    c = filter_against_bound(
        limb, motions, MOVING_NOISE, process, known_start=True, joint_limits=False
    )
    print("model-drawn moving-base arm: RMSE/bound", dict(zip(c.joint_names, c.ratio.round(2))))
    print("  root (heading, tilt): RMSE", c.root_rmse_deg.round(3), "bound",
          c.root_bound_deg.round(3), "ratio", c.root_ratio.round(2))  # fmt: skip
    assert c.restarts == 0
    joints = limb.scalar_mask
    assert np.all((c.rmse_deg + 3 * c.rmse_se_deg)[joints] >= c.bound_deg[joints])
    assert np.all(c.ratio[joints] <= 1.5)
    assert c.root_rmse_deg[1] + 3 * c.root_rmse_se_deg[1] >= c.root_bound_deg[1]
    assert c.root_bound_deg[0] >= 57.29


@pytest.mark.slow
def test_moving_base_arm_filter_against_the_bound_on_smooth_motion():
    """Smooth random motion (the benchmark's), in the steady state (after 10 s of 40 s):
    the 1-DoF joints within [MISMATCH_TOLERANCE, 1.5] x bound (measured 0.91-1.16), as on
    the fixed-base limbs, and so is the trunk's tilt (measured 1.14). Its true linear
    acceleration, a few smooth sinusoids whose velocity stays bounded, is of the kind the
    model describes; with the earlier Gauss-Markov acceleration in the trunk's axes, whose
    mean over T kept a std of sqrt(2 sigma^2 tau / T), the bound counted on tilt the
    acceleration could hide and the ratio was 0.37."""
    limb = ROTATION_LIMBS["floating_arm"]
    motions = synthetic_motions(limb, 40.0, 100.0, n_motions=4, seed=0)
    c = filter_against_bound(limb, motions, MOVING_NOISE, known_start=True, skip_s=10.0)
    print("smooth moving-base arm: RMSE/bound", dict(zip(c.joint_names, c.ratio.round(2))))
    print("  root (heading, tilt) RMSE/bound", c.root_ratio.round(2))
    joints = limb.scalar_mask
    assert c.restarts == 0
    assert np.all(c.ratio[joints] >= MISMATCH_TOLERANCE) and np.all(c.ratio[joints] <= 1.5)
    assert MISMATCH_TOLERANCE <= c.root_ratio[1] <= 1.5  # the tilt
