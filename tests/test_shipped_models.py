"""The shipped arm and leg URDFs, and scaling them to a subject.

Each documented property of urdf/arm.urdf and urdf/leg.urdf is checked against Pinocchio:
joint names, order and limits, IMU frames, Winter's segment lengths (H = 1.75 m), the sign
conventions of every joint, and the accelerometer at rest. Then limbtrack.scaling: height
scaling multiplies every position by the ratio, measured segment lengths are met exactly,
and each bad input raises an error naming the valid choices.
"""

from __future__ import annotations

import io
import math

import numpy as np
import pinocchio as pin
import pytest
import yourdfpy

from limbtrack.catalog import find_urdf
from limbtrack.errors import LimbtrackError, URDFError
from limbtrack.limb import Limb
from limbtrack.measurement import MeasurementModel
from limbtrack.scaling import ScalingError, SegmentNotFound, scale_urdf, segment_lengths

H = 1.75  # [m] the height the shipped models are built for
G = 9.81  # [m/s^2]

# Documented joints in chain order, limits in degrees.
JOINTS = {
    "arm": {
        "shoulder_flexion": (-60, 180),
        "shoulder_abduction": (-30, 180),
        "shoulder_rotation": (-90, 70),
        "elbow_flexion": (0, 145),
        "forearm_pronation": (-85, 85),
        "wrist_flexion": (-70, 80),
        "wrist_deviation": (-20, 30),
    },
    "leg": {
        "hip_flexion": (-30, 120),
        "hip_adduction": (-45, 30),
        "hip_rotation": (-45, 45),
        "knee_flexion": (0, 135),
        "ankle_dorsiflexion": (-50, 20),
        "ankle_inversion": (-15, 35),
    },
}

# IMU frame -> the sensor axis that points up at the zero pose (index into x, y, z).
IMUS = {
    "arm": {"upper_arm_imu": 0, "wrist_imu": 0, "hand_imu": 0},
    "leg": {"thigh_imu": 0, "shank_imu": 0, "foot_imu": 2},
}


def full_model(urdf: str) -> tuple[pin.Model, pin.Data]:
    if "<robot" in urdf:
        model = pin.buildModelFromXML(urdf)
    else:
        model = pin.buildModelFromUrdf(str(find_urdf(urdf)))
    return model, model.createData()


def positions(urdf: str, q: dict[str, float] | None = None) -> dict[str, np.ndarray]:
    """Frame name -> origin in the root frame [m] at joint angles q (default zero)."""
    model, data = full_model(urdf)
    config = pin.neutral(model)
    for name, value in (q or {}).items():
        config[model.joints[model.getJointId(name)].idx_q] = value
    pin.framesForwardKinematics(model, data, config)
    return {f.name: data.oMf[i].translation.copy() for i, f in enumerate(model.frames)}


def rotations(urdf: str, q: dict[str, float]) -> dict[str, np.ndarray]:
    model, data = full_model(urdf)
    config = pin.neutral(model)
    for name, value in q.items():
        config[model.joints[model.getJointId(name)].idx_q] = value
    pin.framesForwardKinematics(model, data, config)
    return {f.name: data.oMf[i].rotation.copy() for i, f in enumerate(model.frames)}


def random_q(urdf: str, rng: np.random.Generator) -> dict[str, float]:
    return {j: float(rng.uniform(*np.radians(lim))) for j, lim in JOINTS[urdf].items()}


def distance(p: dict[str, np.ndarray], a: str, b: str) -> float:
    return float(np.linalg.norm(p[a] - p[b]))


# ------------------------------------------------------------------ loading, joints, IMUs
@pytest.mark.parametrize("name", ["arm", "leg"])
def test_loads_through_limb_with_documented_joints_and_limits(name: str) -> None:
    limb = Limb(name, imus={frame: frame for frame in IMUS[name]})
    assert limb.robot_name == name
    assert limb.joint_names == list(JOINTS[name])
    lower, upper = np.radians(np.array(list(JOINTS[name].values()), dtype=float)).T
    np.testing.assert_allclose(limb.lower, lower, atol=1e-4)  # limits written to 4 decimals
    np.testing.assert_allclose(limb.upper, upper, atol=1e-4)
    assert {j.kind for j in limb.joints} == {"revolute"}


@pytest.mark.parametrize("name", ["arm", "leg"])
def test_imu_frames_are_bodies_and_yourdfpy_loads_the_model(name: str) -> None:
    model, _ = full_model(name)
    for frame in IMUS[name]:
        assert model.existFrame(frame), frame
        assert model.frames[model.getFrameId(frame)].type == pin.FrameType.BODY
    robot = yourdfpy.URDF.load(str(find_urdf(name)), load_meshes=False)
    assert robot.actuated_joint_names == list(JOINTS[name])
    assert set(IMUS[name]) <= set(robot.link_map)


def test_wrist_joints_are_optional() -> None:
    limb = Limb("arm", imus={"upper_arm": "upper_arm_imu", "wrist": "wrist_imu"})
    assert limb.joint_names == list(JOINTS["arm"])[:5]


# ------------------------------------------------------------------ anthropometry
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_arm_segment_lengths_are_winters(seed: int) -> None:
    """Winter (2009): upper arm 0.186 H, forearm 0.146 H, hand 0.108 H, in any pose."""
    q = {} if seed == 0 else random_q("arm", np.random.default_rng(seed))
    p = positions("arm", q)
    assert distance(p, "shoulder_rotation", "elbow_flexion") == pytest.approx(0.186 * H, abs=1e-12)
    assert distance(p, "elbow_flexion", "wrist_flexion") == pytest.approx(0.146 * H, abs=1e-12)
    assert distance(p, "wrist_flexion", "fingertip") == pytest.approx(0.108 * H, abs=1e-12)
    # the three shoulder axes intersect at the root's origin
    for joint in ("shoulder_flexion", "shoulder_abduction", "shoulder_rotation"):
        np.testing.assert_allclose(p[joint], 0.0, atol=1e-15)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_leg_segment_lengths_are_winters(seed: int) -> None:
    """Winter (2009): thigh 0.245 H, shank 0.246 H, foot height 0.039 H, length 0.152 H."""
    q = {} if seed == 0 else random_q("leg", np.random.default_rng(seed))
    p = positions("leg", q)
    assert distance(p, "hip_rotation", "knee_flexion") == pytest.approx(0.245 * H, abs=1e-12)
    assert distance(p, "knee_flexion", "ankle_dorsiflexion") == pytest.approx(0.246 * H, abs=1e-12)
    assert distance(p, "heel", "toe") == pytest.approx(0.152 * H, abs=1e-12)
    if seed == 0:  # standing: the sole is horizontal, 0.039 H below the ankle
        for point in ("heel", "toe"):
            height = p["ankle_dorsiflexion"][2] - p[point][2]
            assert height == pytest.approx(0.039 * H, abs=1e-12)


def test_imus_sit_where_documented() -> None:
    """Mid-segment lateral upper arm and thigh, distal dorsal forearm, anterior tibia."""
    arm, leg = positions("arm"), positions("leg")
    l_upper, l_thigh = 0.186 * H, 0.245 * H
    np.testing.assert_allclose(arm["upper_arm_imu"], [0, -0.045, -l_upper / 2], atol=1e-12)
    np.testing.assert_allclose(leg["thigh_imu"][2], -l_thigh / 2, atol=1e-4)
    assert leg["thigh_imu"][1] < -0.05  # lateral of a right thigh: -y
    assert leg["shank_imu"][0] > 0.02  # anterior
    wrist_from_elbow = arm["elbow_flexion"][2] - arm["wrist_imu"][2]
    assert 0.85 * 0.146 * H < wrist_from_elbow < 0.146 * H  # distal forearm
    assert arm["wrist_imu"][1] < -0.02 and arm["hand_imu"][1] < -0.01  # dorsal = lateral


# ------------------------------------------------------------------ sign conventions
L_UA, L_FA, L_HAND = 0.186 * H, 0.146 * H, 0.108 * H
L_TH, L_SH = 0.245 * H, 0.246 * H
QUARTER = math.pi / 2


@pytest.mark.parametrize(
    ("q", "frame", "expected"),
    [
        ({"shoulder_flexion": QUARTER}, "elbow_flexion", [L_UA, 0, 0]),  # arm forward
        ({"shoulder_abduction": QUARTER}, "elbow_flexion", [0, -L_UA, 0]),  # sideways (right)
        ({"elbow_flexion": QUARTER}, "wrist_flexion", [L_FA, 0, -L_UA]),  # hand forward
        # internal rotation with the elbow at 90 deg: hand toward the belly (+y)
        (
            {"elbow_flexion": QUARTER, "shoulder_rotation": QUARTER},
            "wrist_flexion",
            [0, L_FA, -L_UA],
        ),
        # palmar flexion: fingers toward the palm, which faces the thigh (+y)
        ({"wrist_flexion": QUARTER}, "fingertip", [0, L_HAND, -L_UA - L_FA]),
        # ulnar deviation: fingers toward the little finger, posterior (-x)
        ({"wrist_deviation": QUARTER}, "fingertip", [-L_HAND, 0, -L_UA - L_FA]),
    ],
)
def test_arm_sign_conventions(q: dict[str, float], frame: str, expected: list[float]) -> None:
    np.testing.assert_allclose(positions("arm", q)[frame], expected, atol=1e-12)


def test_forearm_pronation_turns_the_palm_backward() -> None:
    R = rotations("arm", {"forearm_pronation": QUARTER})["wrist_imu"]
    # the sensor's z is the dorsal normal: lateral (-y) in neutral, forward once pronated
    np.testing.assert_allclose(R[:, 2], [1, 0, 0], atol=1e-12)


@pytest.mark.parametrize(
    ("q", "frame", "expected"),
    [
        ({"hip_flexion": QUARTER}, "knee_flexion", [L_TH, 0, 0]),  # thigh forward
        ({"hip_adduction": QUARTER}, "knee_flexion", [0, L_TH, 0]),  # toward the midline
        ({"knee_flexion": QUARTER}, "ankle_dorsiflexion", [-L_SH, 0, -L_TH]),  # foot back
        # internal rotation, knee extended: the toes turn inward (+y)
        ({"hip_rotation": QUARTER}, "toe", [0, 0.1995, -L_TH - L_SH - 0.039 * H]),
    ],
)
def test_leg_sign_conventions(q: dict[str, float], frame: str, expected: list[float]) -> None:
    np.testing.assert_allclose(positions("leg", q)[frame], expected, atol=1e-12)


def test_ankle_sign_conventions() -> None:
    up = positions("leg", {"ankle_dorsiflexion": 0.3})
    assert up["toe"][2] > up["heel"][2] + 0.05  # dorsiflexion lifts the toes
    R = rotations("leg", {"ankle_inversion": 0.3})["foot"]
    sole_normal = -R[:, 2]
    assert sole_normal[1] == pytest.approx(math.sin(0.3), abs=1e-12)  # faces medially (+y)


# ------------------------------------------------------------------ accelerometer at rest
@pytest.mark.parametrize("name", ["arm", "leg"])
def test_accelerometers_read_gravity_on_the_up_axis_at_rest(name: str) -> None:
    limb = Limb(name, imus={frame: frame for frame in IMUS[name]})
    z = MeasurementModel(limb)(np.zeros(limb.nv), np.zeros(limb.nv), np.zeros(limb.nv))
    for k, (frame, up_axis) in enumerate(IMUS[name].items()):
        gyro, accel = z[6 * k : 6 * k + 3], z[6 * k + 3 : 6 * k + 6]
        np.testing.assert_allclose(gyro, 0.0, atol=1e-15)
        expected = np.zeros(3)
        expected[up_axis] = G
        np.testing.assert_allclose(accel, expected, atol=1e-12, err_msg=frame)


# ------------------------------------------------------------------ scaling
@pytest.mark.parametrize("name", ["arm", "leg", "elbow_forearm"])
@pytest.mark.parametrize("height", [1.52, 1.62, 1.93])
def test_height_scales_every_position_by_the_ratio(name: str, height: float) -> None:
    k = height / H
    rng = np.random.default_rng(int(height * 100))
    q = random_q(name, rng) if name in JOINTS else {"elbow_flexion": 0.4, "forearm_pronation": -1}
    p, p_scaled = positions(name, q), positions(scale_urdf(name, height=height), q)
    assert p.keys() == p_scaled.keys()
    for frame in p:
        np.testing.assert_allclose(p_scaled[frame], k * p[frame], rtol=0, atol=1e-14, err_msg=frame)
    assert any(np.linalg.norm(v) > 0.1 for v in p.values())  # not a trivial comparison


def test_height_scaling_scales_the_lever_arm_part_of_the_accelerometer() -> None:
    """Rotations are unchanged: same gyro, and f - f_gravity scales by height / 1.75."""
    imus = {frame: frame for frame in IMUS["arm"]}
    h = MeasurementModel(Limb("arm", imus=imus))
    h_small = MeasurementModel(Limb(scale_urdf("arm", height=1.40), imus=imus))
    rng = np.random.default_rng(11)
    theta = rng.uniform(h.limb.lower, h.limb.upper)
    dtheta, ddtheta = rng.normal(0, 2, h.limb.nv), rng.normal(0, 10, h.limb.nv)
    z, z_small = h(theta, dtheta, ddtheta), h_small(theta, dtheta, ddtheta)
    # the gravity part is the reading at the same pose at rest
    zero = np.zeros(h.limb.nv)
    f_grav = h(theta, zero, zero)
    for k in range(len(imus)):
        gyro, acc = slice(6 * k, 6 * k + 3), slice(6 * k + 3, 6 * k + 6)
        np.testing.assert_allclose(z_small[gyro], z[gyro], atol=1e-12)
        np.testing.assert_allclose(
            z_small[acc] - f_grav[acc], (1.40 / H) * (z[acc] - f_grav[acc]), atol=1e-11
        )
        assert np.linalg.norm(z[acc] - f_grav[acc]) > 0.5  # the lever arms matter here


def test_measured_segment_length_is_met_exactly() -> None:
    text = scale_urdf("arm", segments={"forearm": 0.27})
    q = random_q("arm", np.random.default_rng(3))
    p, p0 = positions(text, q), positions("arm", q)
    assert distance(p, "elbow_flexion", "wrist_flexion") == pytest.approx(0.27, abs=1e-12)
    assert distance(p, "shoulder_rotation", "elbow_flexion") == pytest.approx(L_UA, abs=1e-12)
    assert distance(p, "wrist_flexion", "fingertip") == pytest.approx(L_HAND, abs=1e-12)
    # the wrist IMU stays at the same fraction of the forearm
    ratio = distance(p, "elbow_flexion", "wrist_imu") / distance(p0, "elbow_flexion", "wrist_imu")
    assert ratio == pytest.approx(0.27 / L_FA, rel=1e-12)
    # the thorax's length is the trunk IMU's offset from the shoulder centre
    assert segment_lengths(text) == pytest.approx(
        {
            "thorax": float(np.linalg.norm([0.10, 0.12, 0.10])),
            "upper_arm": L_UA,
            "forearm": 0.27,
            "hand": L_HAND,
        },
        abs=1e-15,
    )


def test_segments_override_height() -> None:
    text = scale_urdf("leg", height=1.60, segments={"thigh": 0.45, "shank": 0.41})
    p = positions(text, random_q("leg", np.random.default_rng(5)))
    assert distance(p, "hip_rotation", "knee_flexion") == pytest.approx(0.45, abs=1e-12)
    assert distance(p, "knee_flexion", "ankle_dorsiflexion") == pytest.approx(0.41, abs=1e-12)
    assert distance(p, "heel", "toe") == pytest.approx(0.152 * 1.60, abs=1e-12)


def test_scaled_text_loads_everywhere_and_keeps_the_documentation() -> None:
    text = scale_urdf("arm", height=1.62)
    limb = Limb(text, imus={"wrist": "wrist_imu"})
    assert limb.joint_names == list(JOINTS["arm"])[:5]
    robot = yourdfpy.URDF.load(io.StringIO(text), load_meshes=False)
    assert robot.actuated_joint_names == list(JOINTS["arm"])
    assert "Winter" in text and "scaled by limbtrack.scaling.scale_urdf: height 1.62 m" in text
    assert "<!-- x up, y posterior" in text  # comments inside <robot> are kept too


def test_scale_accepts_a_path_and_xml_text() -> None:
    path = find_urdf("leg")
    by_name = scale_urdf("leg", height=1.8)
    assert scale_urdf(path, height=1.8) == by_name
    assert scale_urdf(str(path), height=1.8) == by_name
    # XML text in, XML text out; scaling twice multiplies the factors
    twice = scale_urdf(scale_urdf(path.read_text(), height=1.4), height=1.6, reference_height=1.4)
    p, p_ref = positions(twice), positions(scale_urdf("leg", height=1.6))
    for frame in p:
        np.testing.assert_allclose(p[frame], p_ref[frame], rtol=0, atol=1e-15)


def test_no_scaling_leaves_the_model_unchanged() -> None:
    p, p0 = positions(scale_urdf("arm")), positions("arm")
    for frame in p0:
        np.testing.assert_array_equal(p[frame], p0[frame])


# ------------------------------------------------------------------ scaling errors
ARM_SEGMENTS = r"segments with a length to scale: forearm, hand, thorax, upper_arm"


@pytest.mark.parametrize(
    ("kwargs", "error", "message"),
    [
        ({"segments": {"forarm": 0.27}}, SegmentNotFound, r"no link 'forarm'.*" + ARM_SEGMENTS),
        (
            {"segments": {"humerus_flexion": 0.3}},
            SegmentNotFound,
            r"'humerus_flexion' has no length.*" + ARM_SEGMENTS,
        ),
        (
            {"segments": {"forearm": 27}},
            ScalingError,
            r"= 27.0 m is 106 times the model's 0.2555 m.*metres",
        ),
        ({"segments": {"forearm": 0.0}}, ScalingError, r"0 times the model's.*metres"),
        ({"segments": {"forearm": -0.27}}, ScalingError, r"metres"),
        ({"segments": {"forearm": float("nan")}}, ScalingError, r"metres"),
        ({"segments": {"forearm": "0.27"}}, ScalingError, r"must be a length in metres"),
        ({"segments": [("forearm", 0.27)]}, ScalingError, r"must map link names.*'forearm': 0.27"),
        ({"height": 175}, ScalingError, r"height = 175.0 m is not a body height.*metres"),
        ({"height": 0.0}, ScalingError, r"not a body height: expected 0.5 to 2.6 m"),
        ({"height": float("inf")}, ScalingError, r"not a body height"),
        ({"height": "1.75"}, ScalingError, r"height must be a number in metres"),
        ({"height": 1.6, "reference_height": 175}, ScalingError, r"reference_height = 175"),
    ],
)
def test_bad_scaling_inputs_raise_with_the_valid_choices(
    kwargs: dict, error: type[Exception], message: str
) -> None:
    with pytest.raises(error, match=message) as info:
        scale_urdf("arm", **kwargs)
    assert isinstance(info.value, LimbtrackError)


def test_segment_not_found_carries_the_choices() -> None:
    with pytest.raises(SegmentNotFound) as info:
        scale_urdf("leg", segments={"knee": 0.4})
    assert info.value.name == "knee"
    assert info.value.available == ["foot", "pelvis", "shank", "thigh"]


@pytest.mark.parametrize(
    ("urdf", "message"),
    [
        ("armm", r"no URDF file 'armm'.*arm, elbow_forearm, human, leg"),
        ("<robot name='x'><link name='a'></robot>", r"not well-formed XML"),
        ("<?xml version='1.0'?><robots><robot/></robots>", r"root element is <robots>"),
    ],
)
def test_bad_urdf_raises(urdf: str, message: str) -> None:
    with pytest.raises(URDFError, match=message):
        scale_urdf(urdf, height=1.6)
