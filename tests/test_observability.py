"""Tests of limbtrack.observability: which joint angles gyro + accelerometer cannot see."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from limbtrack.catalog import find_urdf
from limbtrack.limb import ImuSite, Limb
from limbtrack.measurement import MeasurementModel
from limbtrack.observability import analyze_observability, analyze_states

HUMAN_GRAVITY = (0.0, -9.81, 0.0)  # example-robot-data's human is y-up
LEFT_ARM = ["left_shoulder_Z", "left_shoulder_X", "left_shoulder_Y", "left_elbow_Z", "left_elbow_Y"]
UR5_JOINTS = [
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
]


def two_joint_urdf(
    first_axis: str, second_axis: str = "0 1 0", second_xyz: str = "0.05 0 0.2"
) -> str:
    """A base joint about ``first_axis``, a hinge about ``second_axis``, an IMU beyond."""
    return f"""<?xml version="1.0"?>
<robot name="two_joint">
  <link name="base"/>
  <joint name="base_turn" type="revolute">
    <parent link="base"/><child link="link1"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/><axis xyz="{first_axis}"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/>
  </joint>
  <link name="link1"/>
  <joint name="hinge" type="revolute">
    <parent link="link1"/><child link="link2"/>
    <origin xyz="{second_xyz}" rpy="0 0 0"/><axis xyz="{second_axis}"/>
    <limit lower="-2" upper="2" effort="1" velocity="1"/>
  </joint>
  <link name="link2"/>
  <joint name="imu_mount" type="fixed">
    <parent link="link2"/><child link="imu"/>
    <origin xyz="0.3 0 0" rpy="0.1 0.2 0.3"/>
  </joint>
  <link name="imu"/>
</robot>
"""


@pytest.fixture(scope="module")
def human_arm() -> Limb:
    imus = {
        "upperarm": ImuSite("left_upperarm", (0.0, -0.15, 0.0)),
        "forearm": ImuSite("left_lowerarm", (0.0, -0.15, 0.0)),
    }
    return Limb("human", imus=imus, joints=LEFT_ARM, gravity=HUMAN_GRAVITY)


def ur5(imus: dict[str, ImuSite], joints: list[str] | None = None) -> Limb:
    return Limb(find_urdf("ur5"), imus=imus, joints=joints)


def test_elbow_forearm_is_fully_observable() -> None:
    report = analyze_observability(Limb("elbow_forearm", imus={"wrist": "wrist_imu"}))
    assert report.ok
    assert report.messages() == []
    assert report.unseen_joints == ()
    assert report.absolute_unobservable == ()


def test_ur5_shoulder_pan_is_a_heading() -> None:
    limb = ur5({"forearm": ImuSite("forearm_link"), "tool": ImuSite("wrist_3_link")})
    report = analyze_observability(limb)
    assert not report.ok
    assert report.unseen_joints == ()
    (direction,) = report.absolute_unobservable
    assert direction.about_gravity and not direction.pose_dependent
    assert direction.joints == ["shoulder_pan_joint"]
    # The pan axis is +z, gravity -z: a positive pan angle turns the arm about +up.
    assert direction.weights["shoulder_pan_joint"] == pytest.approx(1.0, abs=1e-6)
    message, lever = report.messages()
    assert "heading" in message and "shoulder_pan_joint" in message
    assert lever.startswith("joints 'shoulder_lift_joint', 'elbow_joint': a combination")
    assert "--initial shoulder_pan_joint=RAD" in message
    assert "initial_pose={'shoulder_pan_joint': RAD}" in message
    assert "static calibration pose" in message


def test_parallel_hinges_before_every_imu_are_seen_by_their_lever_arms_alone() -> None:
    """Shoulder lift and elbow of the UR5 turn about parallel axes and both IMUs sit beyond
    them: lift + elbow turns the IMUs, lift - elbow only moves them (on the real OpenAXES
    UR5 that split came out 90-130 deg off, the sum within 1.5 deg)."""
    four = ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint"]
    imus = {
        "radius": ImuSite("forearm_link", (0.01, 0.045, 0.33)),
        "carpus": ImuSite("wrist_1_link"),
    }
    report = analyze_observability(ur5(imus, four))
    (lever,) = report.lever_arm_only
    assert lever.kind == "lever_arm" and lever.joints == ["shoulder_lift_joint", "elbow_joint"]
    w = lever.weights
    assert w["shoulder_lift_joint"] == pytest.approx(-w["elbow_joint"], abs=1e-6)
    assert abs(w["shoulder_pan_joint"]) < 1e-6 and abs(w["wrist_1_joint"]) < 1e-6
    message = report.messages()[-1]
    assert "turns none of the IMUs (radius, carpus), only moves them." in message
    assert "add an IMU on 'upper_arm_link' (the segment after 'shoulder_lift_joint')" in message
    # the same chain with the elbow locked, and an IMU on every segment, have none
    three = [j for j in four if j != "elbow_joint"]
    assert analyze_observability(ur5(imus, three)).lever_arm_only == ()
    imus["upper"] = ImuSite("upper_arm_link", (0.0, 0.1, 0.2))
    assert analyze_observability(ur5(imus, four)).lever_arm_only == ()


def test_ur5_with_one_imu_at_the_tool_prefers_the_fixed_heading() -> None:
    """Six joints, one IMU: many joint mixes turn the tool about the vertical; the one that
    works at every pose with the same weights (the pan joint) is reported, and only it."""
    limb = ur5({"tool": ImuSite("wrist_3_link", (0.05, 0.02, 0.1))})
    report = analyze_observability(limb)
    (direction,) = report.absolute_unobservable
    assert direction.about_gravity and not direction.pose_dependent
    assert direction.joints == ["shoulder_pan_joint"]


def test_ur5_heading_direction_turns_the_imus_about_gravity() -> None:
    """Independent check of the reported direction: moving along it rotates every IMU about
    the world vertical and leaves every reading unchanged."""
    limb = ur5({"forearm": ImuSite("forearm_link"), "tool": ImuSite("wrist_3_link")})
    (direction,) = analyze_observability(limb).absolute_unobservable
    d = np.array([direction.weights[n] for n in limb.joint_names])
    rng = np.random.default_rng(3)
    h = MeasurementModel(limb)
    step = 0.7  # [rad]: a large turn, the invariance is exact, not only first order
    for _ in range(5):
        theta, dtheta, ddtheta = rng.uniform(-3, 3, 6), rng.normal(size=6), rng.normal(size=6)
        before, after = limb.T_world_imu(theta), limb.T_world_imu(theta + step * d)
        for t0, t1 in zip(before, after):
            turn = Rotation.from_matrix(t1.rotation @ t0.rotation.T).as_rotvec()
            np.testing.assert_allclose(turn, [0.0, 0.0, step], atol=1e-9)
        np.testing.assert_allclose(
            h(theta + step * d, dtheta, ddtheta), h(theta, dtheta, ddtheta), atol=1e-9
        )


def test_vertical_first_joint_warns_horizontal_is_silent() -> None:
    vertical = Limb(two_joint_urdf("0 0 1"), imus={"imu": "imu"})
    report = analyze_observability(vertical)
    (direction,) = report.absolute_unobservable
    assert direction.about_gravity and direction.joints == ["base_turn"]
    assert any("base_turn" in m and "heading" in m for m in report.messages())

    horizontal = Limb(two_joint_urdf("1 0 0"), imus={"imu": "imu"})
    quiet = analyze_observability(horizontal)
    assert quiet.ok, quiet.messages()


def test_joint_beyond_the_imu_is_unseen() -> None:
    text = find_urdf("elbow_forearm").read_text()
    hand = """
  <joint name="wrist_flexion" type="revolute">
    <parent link="wrist_imu"/><child link="hand"/>
    <origin xyz="0 0 0.02" rpy="0 0 0"/><axis xyz="1 0 0"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/>
  </joint>
  <link name="hand"/>
</robot>"""
    text = text.replace("</robot>", hand)
    limb = Limb(
        text,
        imus={"wrist": "wrist_imu"},
        joints=["elbow_flexion", "forearm_pronation", "wrist_flexion"],
    )
    report = analyze_observability(limb)
    assert report.unseen_joints == ("wrist_flexion",)
    assert report.absolute_unobservable == ()
    (message,) = report.messages()
    assert "'wrist_flexion'" in message and "no IMU sees it" in message
    assert "'hand'" in message  # where an IMU would help


def test_ur5_with_one_imu_on_the_upper_arm() -> None:
    limb = ur5({"upper": ImuSite("upper_arm_link", (0.2, 0.0, 0.1))}, joints=UR5_JOINTS)
    report = analyze_observability(limb)
    assert report.unseen_joints == (
        "elbow_joint",
        "wrist_1_joint",
        "wrist_2_joint",
        "wrist_3_joint",
    )
    assert report.heading_joints == ["shoulder_pan_joint"]
    messages = report.messages()
    assert len(messages) == 5
    for joint in report.unseen_joints:
        assert any(f"'{joint}'" in m and "no IMU sees it" in m for m in messages)
    # One IMU at the end of the chain would see all four.
    assert all("wrist_3_link" in m for m in messages if "no IMU sees it" in m)


def test_human_arm_heading_is_a_pose_dependent_mix_of_the_shoulder(human_arm: Limb) -> None:
    """The human is y-up: the shoulder's first axis (Z) is horizontal, so no single joint
    turns the arm about gravity, but the 3-DoF shoulder (Z, X, Y) can, with a mix of its
    three angles that depends on the pose. The heading of the arm is not observable."""
    report = analyze_observability(human_arm)
    assert report.unseen_joints == ()
    (direction,) = report.absolute_unobservable
    assert direction.about_gravity and direction.pose_dependent
    assert direction.joints == ["left_shoulder_Z", "left_shoulder_X", "left_shoulder_Y"]
    assert abs(direction.weights["left_elbow_Z"]) < 1e-6
    assert abs(direction.weights["left_elbow_Y"]) < 1e-6
    (message,) = report.messages()
    assert "pose-dependent" in message
    assert "--initial left_shoulder_Z=RAD,left_shoulder_X=RAD,left_shoulder_Y=RAD" in message
    assert "elbow" not in message


def test_human_arm_rotated_about_vertical_reads_the_same(human_arm: Limb) -> None:
    """Independent of the analysis: turn a whole arm trajectory about the world y axis through
    the shoulder (re-solving the shoulder's Z-X-Y angles with SciPy) and compare readings
    (equal up to the O(dt^2) error of the differentiated velocities); turning it about the
    horizontal x axis, or turning shoulder_Z alone, changes them."""
    h = MeasurementModel(human_arm)
    t = np.linspace(0.0, 1.0, 401)
    dt = t[1] - t[0]
    base = np.array([0.3, 0.5, 0.4, 1.0, 0.6])
    theta = base + 0.3 * np.sin(2 * np.pi * np.outer(t, [1.0, 0.7, 1.3, 0.9, 1.1]))

    def readings(angles: np.ndarray) -> np.ndarray:
        dtheta = np.gradient(angles, dt, axis=0, edge_order=2)
        ddtheta = np.gradient(dtheta, dt, axis=0, edge_order=2)
        return h.batch(angles, dtheta, ddtheta)[5:-5]

    def turned(rotvec: list[float]) -> np.ndarray:
        # Shoulder: R = Rz(z) Rx(x) R_{-y}(y), the URDF's Y axis being (0, -1, 0).
        z, x, y = theta[:, 0], theta[:, 1], theta[:, 2]
        shoulder = Rotation.from_euler("ZXY", np.column_stack([z, x, -y]))
        zxy = (Rotation.from_rotvec(rotvec) * shoulder).as_euler("ZXY")
        out = theta.copy()
        out[:, 0], out[:, 1], out[:, 2] = zxy[:, 0], zxy[:, 1], -zxy[:, 2]
        out[:, :3] = theta[:, :3] + np.angle(np.exp(1j * (out[:, :3] - theta[:, :3])))  # unwrap
        return out

    z_ref = readings(theta)
    np.testing.assert_allclose(readings(turned([0.0, 0.8, 0.0])), z_ref, atol=1e-3)
    assert np.abs(readings(turned([0.8, 0.0, 0.0])) - z_ref).max() > 1.0
    shifted = theta.copy()
    shifted[:, 0] += 0.8
    assert np.abs(readings(shifted) - z_ref).max() > 1.0


def test_human_arm_with_z_up_gravity_blames_shoulder_z() -> None:
    """With gravity along -z (wrong for this y-up model) shoulder_Z would be vertical and be
    the heading on its own: the analysis follows the gravity vector."""
    imus = {
        "upperarm": ImuSite("left_upperarm", (0.0, -0.15, 0.0)),
        "forearm": ImuSite("left_lowerarm", (0.0, -0.15, 0.0)),
    }
    limb = Limb("human", imus=imus, joints=LEFT_ARM)
    (direction,) = analyze_observability(limb).absolute_unobservable
    assert direction.about_gravity and not direction.pose_dependent
    assert direction.joints == ["left_shoulder_Z"]


def test_human_leg_heading_and_unseen_ankle() -> None:
    leg = ["left_hip_Z", "left_hip_X", "left_hip_Y", "left_knee_Z", "left_ankle_Z", "left_ankle_X"]
    imus = {
        "thigh": ImuSite("left_upperleg", (0.0, -0.2, 0.0)),
        "shank": ImuSite("left_lowerleg", (0.0, -0.2, 0.0)),
    }
    report = analyze_observability(Limb("human", imus=imus, joints=leg, gravity=HUMAN_GRAVITY))
    assert report.unseen_joints == ("left_ankle_Z", "left_ankle_X")
    (direction,) = report.absolute_unobservable
    assert direction.about_gravity and direction.pose_dependent
    assert direction.joints == ["left_hip_Z", "left_hip_X", "left_hip_Y"]


def test_rank_lost_at_an_isolated_pose_does_not_warn() -> None:
    """base_turn = pi/2 makes the hinge axis vertical: at rest there the hinge changes no
    reading. That one state alone shows it; among generic states it must not warn."""
    limb = Limb(two_joint_urdf("1 0 0"), imus={"imu": "imu"})
    singular = (np.array([[np.pi / 2, 0.4]]), np.zeros((1, 2)), np.zeros((1, 2)))
    alone = analyze_states(limb, *singular)
    assert [d.joints for d in alone.absolute_unobservable] == [["hinge"]]

    rng = np.random.default_rng(1)
    theta = np.vstack([singular[0], rng.uniform(-2, 2, (10, 2))])
    dtheta = np.vstack([singular[1], rng.normal(size=(10, 2))])
    ddtheta = np.vstack([singular[2], rng.normal(size=(10, 2))])
    mixed = analyze_states(limb, theta, dtheta, ddtheta)
    assert mixed.ok, mixed.messages()


def test_coincident_hinges_are_more_than_the_imu_can_constrain() -> None:
    """Two hinges on one axis: only their sum moves the IMU."""
    urdf = two_joint_urdf("1 0 0", second_axis="1 0 0", second_xyz="0 0 0")
    limb = Limb(urdf, imus={"imu": "imu"})
    report = analyze_observability(limb)
    (direction,) = report.absolute_unobservable
    assert direction.kind == "internal" and not direction.about_gravity
    assert direction.joints == ["base_turn", "hinge"]
    assert direction.weights["base_turn"] == pytest.approx(-direction.weights["hinge"], abs=1e-6)
    assert direction.weights["base_turn"] ** 2 == pytest.approx(0.5, abs=1e-6)
    (message,) = report.messages()
    assert "'base_turn'" in message and "'hinge'" in message
    assert "add an IMU on 'link1'" in message


def test_report_is_deterministic_for_a_seed(human_arm: Limb) -> None:
    a = analyze_observability(human_arm, seed=5)
    b = analyze_observability(human_arm, seed=5)
    assert a == b
    assert a.messages() == b.messages()
    assert dict(a.absolute_unobservable[0].weights) == dict(b.absolute_unobservable[0].weights)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"n_samples": 0}, "n_samples must be a positive integer"),
        ({"n_samples": 2.5}, "n_samples must be a positive integer"),
        ({"tol": 0.0}, r"tol must be a number in \(0, 1\)"),
        ({"tol": 1.5}, r"tol must be a number in \(0, 1\)"),
    ],
)
def test_bad_parameters_raise(kwargs: dict, match: str) -> None:
    limb = Limb("elbow_forearm", imus={"wrist": "wrist_imu"})
    with pytest.raises(ValueError, match=match):
        analyze_observability(limb, **kwargs)


def test_states_of_the_wrong_shape_raise() -> None:
    limb = Limb("elbow_forearm", imus={"wrist": "wrist_imu"})
    with pytest.raises(
        ValueError, match=r"must have shape \(N, 2\), rates and accelerations \(N, 2\)"
    ):
        analyze_states(limb, np.zeros((3, 2)), np.zeros((3, 3)), np.zeros((3, 2)))


def test_joints_only_one_imu_sees() -> None:
    from limbtrack.observability import joints_only_seen_by

    arm = Limb("arm", imus={"upper": "upper_arm_imu", "wrist": "wrist_imu", "hand": "hand_imu"})
    assert joints_only_seen_by(arm) == {
        "upper": [],  # the shoulder also moves the wrist and hand IMUs
        "wrist": [],  # the elbow and forearm also move the hand IMU
        "hand": ["wrist_flexion", "wrist_deviation"],
    }
    single = Limb("elbow_forearm", imus={"wrist": "wrist_imu"})
    assert joints_only_seen_by(single) == {"wrist": ["elbow_flexion", "forearm_pronation"]}
