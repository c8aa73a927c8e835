"""The generated observation model against the paper's closed form and basic physics."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from limbtrack.analytic import FOREARM_LENGTH, elbow_forearm_imu
from limbtrack.measurement import MeasurementModel


def test_pinocchio_model_equals_paper_closed_form(elbow):
    h = MeasurementModel(elbow)
    rng = np.random.default_rng(0)
    worst = 0.0
    for _ in range(2000):
        theta = rng.uniform(-np.pi, np.pi, 2)
        dtheta = rng.uniform(-6, 6, 2)
        ddtheta = rng.uniform(-40, 40, 2)
        worst = max(
            worst,
            np.abs(h(theta, dtheta, ddtheta) - elbow_forearm_imu(theta, dtheta, ddtheta)).max(),
        )
    assert worst < 1e-9


def test_closed_form_has_centripetal_not_squared_acceleration(elbow):
    """The abstract's -l_f*ddtheta_1^2 would differ; the physics says -l_f*dtheta_1^2."""
    h = MeasurementModel(elbow)
    theta, dtheta, ddtheta = np.array([0.3, 0.2]), np.array([2.0, 0.0]), np.array([5.0, 0.0])
    f_z = h(theta, dtheta, ddtheta)[5]
    g = 9.81
    assert np.isclose(f_z, -FOREARM_LENGTH * 2.0**2 + g * np.sin(0.3), atol=1e-12)
    assert not np.isclose(f_z, -FOREARM_LENGTH * 5.0**2 + g * np.sin(0.3), atol=1e-3)


def test_accelerometer_reads_plus_g_along_up_at_rest(elbow):
    h = MeasurementModel(elbow)
    zero = np.zeros(2)
    for theta in ([0.0, 0.0], [-np.pi / 2, 0.3], [0.7, -1.0]):
        theta = np.array(theta)
        z = h(theta, zero, zero)
        assert np.allclose(z[:3], 0.0)
        R_world_imu = elbow.T_world_imu(theta)[0].rotation
        up_in_imu = R_world_imu.T @ np.array([0.0, 0.0, 1.0])
        assert np.allclose(z[3:], 9.81 * up_in_imu, atol=1e-12)
    # Forearm pointing straight up (theta_1 = 90 deg): the sensor's z axis is up.
    z = h(np.array([np.pi / 2, 0.0]), zero, zero)
    assert np.allclose(z[3:], [0.0, 0.0, 9.81], atol=1e-12)


def test_rotation_about_one_joint_shows_on_gyro_along_its_axis(elbow):
    h = MeasurementModel(elbow)
    model, data = elbow.model, elbow.data
    rng = np.random.default_rng(1)
    for _ in range(20):
        theta = rng.uniform(-1, 1, 2)
        pin.framesForwardKinematics(model, data, elbow.configuration(theta))
        R_world_imu = data.oMf[elbow.imus[0].frame_id].rotation
        for j in range(2):
            rate = np.zeros(2)
            rate[j] = 1.5
            omega = h(theta, rate, np.zeros(2))[:3]
            joint_id = j + 1
            axis_world = data.oMi[joint_id].rotation @ np.array(
                [0.0, 0.0, 1.0]
            )  # both joints turn about local z
            assert np.allclose(omega, 1.5 * R_world_imu.T @ axis_world, atol=1e-12)
    # The pronation axis is the sensor's z axis.
    assert np.allclose(h(np.zeros(2), np.array([0.0, 2.0]), np.zeros(2))[:3], [0, 0, 2.0])
