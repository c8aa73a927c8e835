"""The observation model against finite differences of frame placements.

For a state (theta, dtheta, ddtheta) the joints follow the smooth trajectory
``theta(t) = theta + dtheta t + ddtheta t^2 / 2``, whose velocity and acceleration at t = 0
are exactly dtheta and ddtheta. The IMU placements ``T_world_imu(t) = (R(t), p(t))`` are
computed at t = 0, +-h, +-2h on a Pinocchio model built here straight from the URDF file
(no joint reduction, IMU sites composed here with SciPy's Euler angles), so the check is
independent of Limb's reduction and of MeasurementModel's Pinocchio calls. Then

* gyro: ``omega_imu = log3(R(-h)^T R(h)) / (2h) + O(h^2)``; the error is even in h, so the
  Richardson combination ``(4 w(h) - w(2h)) / 3`` is O(h^4);
* accelerometer: ``f_imu = R(0)^T (p'' - g)`` with the fourth-order central difference
  ``p'' = (-p(2h) + 16 p(h) - 30 p(0) + 16 p(-h) - p(-2h)) / (12 h^2)``.

With h = 1e-3 s the truncation error is about h^4 |p^(6)| and the rounding error about
eps_machine |p| / h^2 ~ 1e-10 m/s^2, so readings agree to ~1e-9; the tolerance is
TOL = 1e-7 relative to max(1, |reading|), about 100 times the largest error measured
(1.3e-9 on the arm; 1e-10 to 1e-9 on the other models).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin
import pytest
from scipy.spatial.transform import Rotation

from limbtrack.catalog import find_urdf
from limbtrack.limb import ImuSite, Limb
from limbtrack.measurement import MeasurementModel

H_STEP = 1e-3  # [s] finite-difference step
TOL = 1e-7  # relative to max(1, |reading|)
N_STATES = 25


@dataclass(frozen=True)
class Case:
    urdf: str
    imus: dict[str, str | ImuSite]
    joints: list[str] | None = None
    gravity: tuple[float, float, float] = (0.0, 0.0, -9.81)
    reference_pose: dict[str, float] = field(default_factory=dict)
    seed: int = 0


CASES = {
    "elbow_forearm": Case(
        "elbow_forearm",
        {
            "wrist": "wrist_imu",
            "site": ImuSite("forearm", (0.01, 0.03, 0.2), (0.3, -0.2, 1.0)),
        },
        seed=1,
    ),
    "arm": Case(
        "arm",
        {"upper_arm": "upper_arm_imu", "wrist": "wrist_imu", "hand": "hand_imu"},
        seed=2,
    ),
    "leg": Case(
        "leg",
        {"thigh": "thigh_imu", "shank": "shank_imu", "foot": "foot_imu"},
        seed=3,
    ),
    "human_left_arm": Case(
        "human",
        {
            "upper_arm": ImuSite("left_upperarm", (0.04, -0.14, 0.03), (0.2, 1.3, -0.4)),
            "forearm": ImuSite("left_lowerarm", (-0.02, -0.24, 0.025), (-1.2, 0.1, 2.8)),
            # distal of the locked wrist: its placement goes through the reduction
            "hand": ImuSite("left_hand", (0.01, -0.08, 0.02), (0.5, 0.0, -0.3)),
        },
        joints=[
            "left_shoulder_Z",
            "left_shoulder_X",
            "left_shoulder_Y",
            "left_elbow_Z",
            "left_elbow_Y",
        ],
        gravity=(0.0, -9.81, 0.0),
        # Locked joints away from zero, so that the reduction is exercised too.
        reference_pose={
            "middle_lumbar_Z": 0.2,
            "middle_thoracic_X": -0.15,
            "left_clavicle_joint_X": 0.1,
            "left_wrist_Z": 0.4,
            "left_wrist_X": -0.3,
        },
        seed=4,
    ),
    "ur5": Case(
        "ur5",
        {
            "forearm": ImuSite("forearm_link", (0.05, -0.02, 0.2), (0.4, -0.7, 1.2)),
            "wrist": ImuSite("wrist_2_link", (0.01, 0.06, -0.03), (-1.1, 0.3, 2.5)),
        },
        seed=5,
    ),
}


class Reference:
    """IMU placements on the full model, built independently of Limb."""

    def __init__(self, case: Case, limb: Limb) -> None:
        self.model = pin.buildModelFromUrdf(str(find_urdf(case.urdf)))
        self.data = self.model.createData()
        self.q0 = pin.neutral(self.model)
        for name, value in case.reference_pose.items():
            self.q0[self.model.joints[self.model.getJointId(name)].idx_q] = value
        self.idx_q = []
        for name in limb.joint_names:
            joint = self.model.joints[self.model.getJointId(name)]
            assert joint.nq == 1, f"{name}: the reference handles 1-DoF revolute joints only"
            self.idx_q.append(joint.idx_q)
        self.sites: list[tuple[int, pin.SE3]] = []
        for spec in case.imus.values():
            if isinstance(spec, ImuSite):
                R = Rotation.from_euler("xyz", spec.rpy).as_matrix()  # Rz Ry Rx
                T_parent_imu = pin.SE3(R, np.array(spec.xyz))
                self.sites.append((self.model.getFrameId(spec.parent), T_parent_imu))
            else:
                self.sites.append((self.model.getFrameId(spec), pin.SE3.Identity()))

    def placements(self, theta: np.ndarray) -> list[pin.SE3]:
        q = self.q0.copy()
        q[self.idx_q] = theta
        pin.framesForwardKinematics(self.model, self.data, q)
        return [self.data.oMf[fid] * T for fid, T in self.sites]


def fd_readings(
    placements, theta: np.ndarray, dtheta: np.ndarray, ddtheta: np.ndarray, g: np.ndarray
) -> np.ndarray:
    """[omega_imu, f_imu] per IMU from finite differences of ``placements(theta(t))``."""
    h = H_STEP
    times = (-2 * h, -h, 0.0, h, 2 * h)
    T = [placements(theta + dtheta * t + 0.5 * ddtheta * t * t) for t in times]
    out = []
    for k in range(len(T[0])):
        R = [Tt[k].rotation for Tt in T]
        p = [Tt[k].translation for Tt in T]
        w1 = pin.log3(R[1].T @ R[3]) / (2 * h)
        w2 = pin.log3(R[0].T @ R[4]) / (4 * h)
        omega = (4 * w1 - w2) / 3
        acc = (-p[0] + 16 * p[1] - 30 * p[2] + 16 * p[3] - p[4]) / (12 * h * h)
        out.extend([omega, R[2].T @ (acc - g)])
    return np.concatenate(out)


def random_state(limb: Limb, rng: np.random.Generator) -> tuple[np.ndarray, ...]:
    lower = np.maximum(limb.lower, -np.pi)
    upper = np.minimum(limb.upper, np.pi)
    theta = rng.uniform(lower, upper)
    dtheta = rng.normal(0.0, 2.0, limb.nv)  # [rad/s]
    ddtheta = rng.normal(0.0, 10.0, limb.nv)  # [rad/s^2]
    return theta, dtheta, ddtheta


def relative_errors(z: np.ndarray, z_ref: np.ndarray) -> np.ndarray:
    """Per 3-axis sensor: |z - z_ref| / max(1, |z_ref|), shape (2 n_imu,)."""
    diff = (z - z_ref).reshape(-1, 3)
    scale = np.maximum(1.0, np.linalg.norm(z_ref.reshape(-1, 3), axis=1))
    return np.linalg.norm(diff, axis=1) / scale


def build(case: Case) -> tuple[Limb, Reference]:
    limb = Limb(
        case.urdf,
        imus=case.imus,
        joints=case.joints,
        reference_pose=case.reference_pose,
        gravity=case.gravity,
    )
    return limb, Reference(case, limb)


@pytest.fixture(params=list(CASES), scope="module")
def case(request: pytest.FixtureRequest) -> Case:
    return CASES[request.param]


def test_limb_placements_match_the_full_model(case: Case) -> None:
    """Limb's reduced model puts the IMUs where the unreduced URDF model does."""
    limb, ref = build(case)
    rng = np.random.default_rng(case.seed + 100)
    for _ in range(N_STATES):
        theta = random_state(limb, rng)[0]
        for T, T_ref in zip(limb.T_world_imu(theta), ref.placements(theta)):
            np.testing.assert_allclose(T.homogeneous, T_ref.homogeneous, rtol=0, atol=1e-12)


def test_readings_match_finite_differences(case: Case) -> None:
    """Gyro and accelerometer of every IMU equal the differentiated placements."""
    limb, ref = build(case)
    h = MeasurementModel(limb)
    g = np.asarray(case.gravity)
    rng = np.random.default_rng(case.seed)
    worst = 0.0
    for _ in range(N_STATES):
        theta, dtheta, ddtheta = random_state(limb, rng)
        z = h(theta, dtheta, ddtheta)
        z_ref = fd_readings(ref.placements, theta, dtheta, ddtheta, g)
        errors = relative_errors(z, z_ref)
        worst = max(worst, float(errors.max()))
        assert errors.max() < TOL, (
            f"{case.urdf}: readings differ from finite differences by "
            f"{errors.max():.2e} (relative) at theta={theta}, dtheta={dtheta}, "
            f"ddtheta={ddtheta}\nmodel {z}\nfd    {z_ref}"
        )
    print(f"{case.urdf}: worst relative FD error {worst:.2e}")


def test_finite_differences_detect_a_1cm_lever_arm_error() -> None:
    """The check has power: a model with the IMU 1 cm off its true site fails it."""
    true_site = ImuSite("forearm_link", (0.05, -0.02, 0.2), (0.4, -0.7, 1.2))
    wrong_site = ImuSite("forearm_link", (0.06, -0.02, 0.2), (0.4, -0.7, 1.2))
    case = Case("ur5", {"forearm": true_site})
    _, ref = build(case)
    h_wrong = MeasurementModel(Limb("ur5", imus={"forearm": wrong_site}))
    rng = np.random.default_rng(7)
    theta, dtheta, ddtheta = random_state(h_wrong.limb, rng)
    z_ref = fd_readings(ref.placements, theta, dtheta, ddtheta, np.array(case.gravity))
    errors = relative_errors(h_wrong(theta, dtheta, ddtheta), z_ref)
    assert errors[0] < TOL  # the gyro does not see a lever arm
    assert errors[1] > 1e3 * TOL  # the accelerometer does
