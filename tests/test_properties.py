"""Property tests (hypothesis) for rotations, frame conversions and the observation model."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from hypothesis import given, settings
from hypothesis import strategies as st

from limbtrack.kinematics import CompiledModel
from limbtrack.limb import ImuSite, Limb
from limbtrack.manifold import quat_log_between, quat_times_exp, right_jacobian, rotvec_to_matrix
from limbtrack.measurement import MeasurementModel

finite = st.floats(min_value=-3.0, max_value=3.0, allow_nan=False)
vec3 = st.tuples(finite, finite, finite)

ELBOW = Limb("elbow_forearm", imus={"wrist": "wrist_imu"})
ARM = Limb("arm", imus={"upper": "upper_arm_imu", "wrist": "wrist_imu", "hand": "hand_imu"})


@settings(deadline=None)  # the first example compiles (numba): no deadline
@given(vec3)
def test_rotation_vector_matches_pinocchio_exp3(v):
    R = np.empty((3, 3))
    rotvec_to_matrix(np.array(v), 0, R)
    assert np.allclose(R, pin.exp3(np.array(v)), atol=1e-12)
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-12)


unit4 = st.lists(finite, min_size=4, max_size=4).filter(lambda q: np.linalg.norm(q) > 0.1)


@settings(deadline=None)  # the first example compiles (numba): no deadline
@given(unit4, vec3)
def test_quaternion_retraction_round_trips_and_matches_exp3(q, d):
    """q * exp(d) then log(q^-1 q') gives d back (|d| < pi); its matrix is R(q) exp3(d)."""
    q = np.array(q) / np.linalg.norm(q)
    d = np.array(d)
    if np.linalg.norm(d) >= np.pi - 1e-3:
        d = d * (np.pi - 0.1) / np.linalg.norm(d)
    out = np.empty(4)
    quat_times_exp(q, 0, d, 0, out, 0)
    R_q = pin.Quaternion(q).toRotationMatrix()
    assert np.allclose(pin.Quaternion(out).toRotationMatrix(), R_q @ pin.exp3(d), atol=1e-12)
    back = np.empty(3)
    quat_log_between(q, 0, out, 0, back, 0)
    assert np.allclose(back, d, atol=1e-9)


@settings(deadline=None)  # the first example compiles (numba): no deadline
@given(vec3, vec3)
def test_right_jacobian_matches_pinocchio(v, d):
    """exp(v + eps d) = exp(v) exp(eps J_r(v) d): J_r is Pinocchio's Jexp3."""
    J = np.empty((3, 3))
    right_jacobian(np.array(v), J)
    assert np.allclose(J, pin.Jexp3(np.array(v)), atol=1e-10)


@settings(max_examples=50, deadline=None)
@given(st.lists(finite, min_size=21, max_size=21))
def test_compiled_model_equals_pinocchio_on_a_7_joint_arm(values):
    x = np.array(values).reshape(3, 7)
    assert np.allclose(CompiledModel(ARM)(*x), MeasurementModel(ARM)(*x), atol=1e-10)


@settings(max_examples=50, deadline=None)
@given(st.tuples(finite, finite))
def test_at_rest_the_accelerometer_reads_gravity_magnitude_and_gyro_zero(theta):
    z = MeasurementModel(ELBOW)(np.array(theta), np.zeros(2), np.zeros(2))
    assert np.allclose(z[:3], 0.0)
    assert np.isclose(np.linalg.norm(z[3:]), 9.81, atol=1e-12)


@settings(max_examples=50, deadline=None)
@given(vec3, vec3)
def test_imu_site_parse_round_trip(xyz, rpy):
    text = "forearm@" + ",".join(repr(v) for v in (*xyz, *rpy))
    site = ImuSite.parse(text)
    assert site == ImuSite("forearm", xyz, rpy)
    T = site.T_parent_imu
    assert np.allclose(pin.rpy.rpyToMatrix(*rpy), T.rotation)


@settings(max_examples=30, deadline=None)
@given(st.tuples(finite, finite), st.floats(min_value=-3.0, max_value=3.0))
def test_rotating_the_world_about_gravity_changes_no_reading(theta, yaw):
    """Readings depend on the world only through gravity: turn both about gravity, same readings."""
    urdf = ELBOW.urdf_path.read_text()
    turned = urdf.replace(
        '<origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>',
        f'<origin xyz="0 0 0" rpy="1.5707963267948966 0 {yaw!r}"/>',
    )
    assert turned != urdf
    other = Limb(turned, imus={"wrist": "wrist_imu"})
    state = (np.array(theta), np.array([0.7, -1.1]), np.array([2.0, 3.0]))
    assert np.allclose(MeasurementModel(ELBOW)(*state), MeasurementModel(other)(*state), atol=1e-10)
