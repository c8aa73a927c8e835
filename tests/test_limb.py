"""Building limbs from URDFs: joint selection, IMU sites, gravity, and every error path."""

from __future__ import annotations

import numpy as np
import pytest

from limbtrack.catalog import find_urdf
from limbtrack.errors import FrameNotFound, JointNotFound, LimbtrackError, URDFError
from limbtrack.limb import ImuSite, Limb
from limbtrack.measurement import MeasurementModel

ELBOW_XML = find_urdf("elbow_forearm").read_text()


def test_limb_from_path_name_and_xml_text_agree():
    a = Limb(find_urdf("elbow_forearm"), imus={"w": "wrist_imu"})
    b = Limb("elbow_forearm", imus={"w": "wrist_imu"})
    c = Limb(ELBOW_XML, imus={"w": "wrist_imu"})
    state = (np.array([0.3, -0.4]), np.array([1.0, 2.0]), np.array([3.0, -1.0]))
    za, zb, zc = (MeasurementModel(limb)(*state) for limb in (a, b, c))
    assert np.array_equal(za, zb) and np.array_equal(za, zc)
    assert a.joint_names == ["elbow_flexion", "forearm_pronation"]
    assert np.allclose(a.lower, [-1.5708, -1.4835]) and np.allclose(a.upper, [0.9599, 1.4835])


def test_imu_site_in_code_equals_urdf_frame():
    in_urdf = Limb("elbow_forearm", imus={"w": "wrist_imu"})
    in_code = Limb("elbow_forearm", imus={"w": ImuSite("forearm", (0, 0, 0.2555))})
    state = (np.array([0.3, -0.4]), np.array([1.0, 2.0]), np.array([3.0, -1.0]))
    assert np.allclose(
        MeasurementModel(in_urdf)(*state), MeasurementModel(in_code)(*state), atol=1e-12
    )


def test_locked_joint_is_held_at_reference_pose():
    tracked = Limb(
        "elbow_forearm",
        imus={"w": "wrist_imu"},
        joints=["elbow_flexion"],
        reference_pose={"forearm_pronation": 0.5},
    )
    full = Limb("elbow_forearm", imus={"w": "wrist_imu"})
    assert tracked.joint_names == ["elbow_flexion"]
    z_locked = MeasurementModel(tracked)(np.array([0.2]), np.array([1.0]), np.array([0.5]))
    z_full = MeasurementModel(full)(
        np.array([0.2, 0.5]), np.array([1.0, 0.0]), np.array([0.5, 0.0])
    )
    assert np.allclose(z_locked, z_full, atol=1e-12)


def test_default_joints_are_those_between_root_and_imus():
    limb = Limb(
        "human", imus={"fa": ImuSite("left_lowerarm", (0, -0.1, 0.03))}, gravity=(0, -9.81, 0)
    )
    assert "left_elbow_Y" in limb.joint_names and "left_shoulder_Z" in limb.joint_names
    assert not any(n.startswith("right_") or "hip" in n for n in limb.joint_names)


def test_imu_site_parse():
    assert ImuSite.parse("wrist_imu") == "wrist_imu"
    site = ImuSite.parse("forearm@0,0.01,0.2,0,0,1.5")
    assert site == ImuSite("forearm", (0.0, 0.01, 0.2), (0.0, 0.0, 1.5))
    assert ImuSite.parse("forearm@0,0,0.2") == ImuSite("forearm", (0.0, 0.0, 0.2))
    with pytest.raises(LimbtrackError, match=r"not PARENT@x,y,z or PARENT@x,y,z,roll,pitch,yaw"):
        ImuSite.parse("forearm@0,0")


def test_unknown_frame_lists_frames():
    with pytest.raises(FrameNotFound, match=r"no frame 'wrist' in the URDF; frames: .*wrist_imu"):
        Limb("elbow_forearm", imus={"w": "wrist"})
    with pytest.raises(FrameNotFound, match=r"no frame 'hand'.*forearm"):
        Limb("elbow_forearm", imus={"w": ImuSite("hand", (0, 0, 0.1))})


def test_unknown_joint_lists_movable_joints():
    with pytest.raises(
        JointNotFound, match=r"no movable joint 'elbow'.*elbow_flexion, forearm_pronation"
    ):
        Limb("elbow_forearm", imus={"w": "wrist_imu"}, joints=["elbow"])
    with pytest.raises(JointNotFound, match=r"no movable joint 'wrist_imu_fixed'"):
        Limb("elbow_forearm", imus={"w": "wrist_imu"}, joints=["wrist_imu_fixed"])


def test_imu_that_no_tracked_joint_moves_is_refused():
    with pytest.raises(
        LimbtrackError, match=r"IMU 'w' is on frame 'upper_arm', which no tracked joint moves"
    ):
        Limb("elbow_forearm", imus={"w": "upper_arm"}, joints=["elbow_flexion"])
    with pytest.raises(
        LimbtrackError,
        match=r"no movable joint between the URDF root and the IMU frames \(upper_arm\)",
    ):
        Limb("elbow_forearm", imus={"w": "upper_arm"})


def test_malformed_and_missing_urdf():
    with pytest.raises(URDFError, match=r"the URDF text: joint 'j' has no <child link"):
        broken = "<robot name='x'><link name='a'/><joint name='j' type='revolute'>"
        Limb(broken + "<parent link='a'/></joint></robot>", imus={"w": "a"})
    with pytest.raises(
        URDFError,
        match=r"no URDF file 'nope.urdf'; give an existing .urdf path or a model name: "
        r".*elbow_forearm",
    ):
        Limb("nope.urdf", imus={"w": "wrist_imu"})


def test_not_a_urdf_file(tmp_path):
    bad = tmp_path / "limb.urdf"
    bad.write_text("this is not xml")
    with pytest.raises(URDFError, match="is not a URDF: no <robot> element"):
        Limb(bad, imus={"w": "x"})


def test_gravity_is_validated():
    with pytest.raises(LimbtrackError, match="gravity must be 3 finite numbers"):
        Limb("elbow_forearm", imus={"w": "wrist_imu"}, gravity=(0, 9.81))
    with pytest.raises(LimbtrackError, match=r"expected about 9.81 \(units are m/s\^2\)"):
        Limb("elbow_forearm", imus={"w": "wrist_imu"}, gravity=(0, 0, -1000.0))


def test_gravity_direction_is_configurable():
    """A y-up world: rotating the whole URDF's gravity changes what the IMU reads."""
    z_up = Limb("elbow_forearm", imus={"w": "wrist_imu"})
    y_up = Limb("elbow_forearm", imus={"w": "wrist_imu"}, gravity=(0, -9.81, 0))
    zero = np.zeros(2)
    assert not np.allclose(
        MeasurementModel(z_up)(zero, zero, zero), MeasurementModel(y_up)(zero, zero, zero)
    )
    assert np.isclose(np.linalg.norm(MeasurementModel(y_up)(zero, zero, zero)[3:]), 9.81)
