"""Closed-form reference models: the paper's elbow/forearm observation model.

El-Gohary & McNames, "Human joint angles tracking with inertial sensors": elbow flexion
theta_1 about Z1, forearm pronation theta_2 about Z2, one IMU at the wrist at distance l_f
from the elbow on the pronation axis, gravity g along -Y0. In the IMU's axes:

    omega_x = sin(theta_2) * dtheta_1
    omega_y = cos(theta_2) * dtheta_1
    omega_z = dtheta_2
    f_x =  cos(theta_2) * (l_f * ddtheta_1 + g * cos(theta_1))
    f_y = -sin(theta_2) * (l_f * ddtheta_1 + g * cos(theta_1))
    f_z = -l_f * dtheta_1**2 + g * sin(theta_1)

The abstract prints the last term as ``-l_f * ddtheta_1**2``; that is a typo. The sensor
moves on a circle of radius l_f about Z1, so its acceleration along the forearm (toward the
elbow) is the centripetal term ``-l_f * dtheta_1**2`` (derive: p = l_f (cos t1, sin t1, 0),
p'' = l_f ddtheta_1 (-sin, cos, 0) - l_f dtheta_1^2 (cos, sin, 0); project on X1). The test
suite checks this form against Pinocchio on ``urdf/elbow_forearm.urdf`` to 1e-9.
"""

from __future__ import annotations

import numpy as np

#: Forearm length of the shipped ``elbow_forearm.urdf`` [m].
FOREARM_LENGTH = 0.2555


def elbow_forearm_imu(
    theta: np.ndarray,
    dtheta: np.ndarray,
    ddtheta: np.ndarray,
    forearm_length: float = FOREARM_LENGTH,
    g: float = 9.81,
) -> np.ndarray:
    """The paper's closed-form wrist IMU readings.

    Args:
        theta: (theta_1 elbow, theta_2 forearm) [rad], shape (2,) or (N, 2).
        dtheta: angular velocities [rad/s], same shape.
        ddtheta: angular accelerations [rad/s^2], same shape.
        forearm_length: l_f, elbow to sensor [m].
        g: gravity magnitude [m/s^2].

    Returns:
        ``[omega_x, omega_y, omega_z, f_x, f_y, f_z]`` in the IMU frame, [rad/s] and
        [m/s^2], shape (6,) or (N, 6).
    """
    theta, dtheta, ddtheta = (np.asarray(a, dtype=float) for a in (theta, dtheta, ddtheta))
    t1, t2 = theta[..., 0], theta[..., 1]
    d1, d2 = dtheta[..., 0], dtheta[..., 1]
    a1 = ddtheta[..., 0]
    tangential = forearm_length * a1 + g * np.cos(t1)
    return np.stack(
        [
            np.sin(t2) * d1,
            np.cos(t2) * d1,
            d2,
            np.cos(t2) * tangential,
            -np.sin(t2) * tangential,
            -forearm_length * d1**2 + g * np.sin(t1),
        ],
        axis=-1,
    )
