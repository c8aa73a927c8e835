"""The process model of El-Gohary & McNames, for every joint, plus slowly drifting biases.

Each tracked joint i carries angle, velocity and acceleration. Over a step of dt seconds:

    theta_i   <- theta_i + dt * dtheta_i + dt^2 / 2 * ddtheta_i
    dtheta_i  <- dtheta_i + dt * ddtheta_i
    ddtheta_i <- alpha * ddtheta_i + u_i,       u_i ~ N(0, sigma_u^2)

The paper gives alpha and sigma_u per sample. limbtrack states them for any sampling
interval, so that gaps and jitter in the time stamps use the actual dt: the joint
acceleration is a first-order Gauss-Markov process with stationary standard deviation
``accel_std`` [rad/s^2] and correlation time ``accel_time_constant`` [s], which gives

    alpha(dt)   = exp(-dt / accel_time_constant)
    sigma_u(dt) = accel_std * sqrt(1 - alpha(dt)^2)

(:meth:`ProcessModel.from_paper` converts the paper's per-sample alpha and sigma_u).
Gyroscope biases are random walks: b <- b + w, w ~ N(0, gyro_bias_walk^2 dt).

The paper puts the noise u on the acceleration alone. But the acceleration also changes
*within* the step, and that moves the angle and the velocity too; leaving it out makes the
filter overconfident about theta and dtheta whenever the sensors are precise (measured: a
UR5 chain with ten times smaller sensor noise diverged). limbtrack keeps the paper's
transition matrix and, by default, takes the noise covariance of the continuous-time
Gauss-Markov (Singer) acceleration model over the step, ``Q = 2 sigma^2 / tau *
integral_0^dt phi(s) phi(s)^T ds`` with ``phi(s) = ((s/tau - 1 + e^{-s/tau}) tau^2,
(1 - e^{-s/tau}) tau, e^{-s/tau})``; its acceleration entry equals the paper's sigma_u^2.
``ProcessModel(within_step_noise=False)`` gives the paper's diagonal Q.

The state vector is laid out in blocks: ``[theta (nv), dtheta (nv), ddtheta (nv),
gyro bias (3 per IMU, if estimated)]``; see :class:`StateLayout`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit


@dataclass(frozen=True)
class ProcessModel:
    """Tuning of the process model; every value is one standard deviation.

    Attributes:
        accel_std: stationary std of each joint's angular acceleration [rad/s^2].
        accel_time_constant: correlation time of the joint acceleration [s].
        gyro_bias_walk: random-walk density of each gyro bias axis [rad/s/sqrt(s)].
        gyro_bias_std: prior std of each gyro bias axis at the start [rad/s].
        accel_bias_walk, accel_bias_std: the same for accelerometer biases (when estimated)
            [m/s^2/sqrt(s)], [m/s^2].
        mount_std: prior std of each IMU's mounting rotation about each of its axes [rad]
            (5 deg by default: "nominally known").
        mount_offset_std: prior std of each IMU's position along each axis [m].
        mount_walk, mount_offset_walk: random-walk densities of the mounting (near constant;
            strapped sensors slip a little) [rad/sqrt(s)], [m/sqrt(s)].
        within_step_noise: Q from the continuous-time acceleration model over the step (True)
            or the paper's noise on the acceleration only (False).
    """

    accel_std: float = 15.0
    accel_time_constant: float = 0.1
    gyro_bias_walk: float = 2e-4
    gyro_bias_std: float = 0.05
    accel_bias_walk: float = 1e-3
    accel_bias_std: float = 0.2
    mount_std: float = 0.09
    mount_offset_std: float = 0.03
    mount_walk: float = 1e-5
    mount_offset_walk: float = 1e-5
    within_step_noise: bool = True

    def __post_init__(self) -> None:
        for name in (
            "accel_std",
            "accel_time_constant",
            "gyro_bias_walk",
            "gyro_bias_std",
            "accel_bias_walk",
            "accel_bias_std",
            "mount_std",
            "mount_offset_std",
            "mount_walk",
            "mount_offset_walk",
        ):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"ProcessModel.{name} must be a positive number, got {value!r}")

    @classmethod
    def from_paper(
        cls, alpha: float, u_std: float, rate_hz: float, **kwargs: float | bool
    ) -> ProcessModel:
        """The model for the paper's per-sample alpha (0 < alpha < 1) and sigma_u [rad/s^2]."""
        if not 0 < alpha < 1:
            raise ValueError(f"alpha must be in (0, 1), got {alpha}")
        if not (u_std > 0 and rate_hz > 0):
            raise ValueError(f"u_std and rate_hz must be positive, got {u_std}, {rate_hz}")
        tau = -1.0 / (rate_hz * math.log(alpha))
        std = u_std / math.sqrt(1 - alpha**2)
        return cls(accel_std=std, accel_time_constant=tau, **kwargs)  # type: ignore[arg-type]

    def alpha(self, dt: float) -> float:
        """The paper's alpha for a step of dt seconds."""
        return math.exp(-dt / self.accel_time_constant)

    def u_std(self, dt: float) -> float:
        """The paper's sigma_u [rad/s^2] for a step of dt seconds."""
        return self.accel_std * math.sqrt(-math.expm1(-2.0 * dt / self.accel_time_constant))


@dataclass(frozen=True)
class StateLayout:
    """Where each quantity sits in the filter's state vector.

    Blocks, in order: theta, dtheta, ddtheta (nv each); then, 3 per IMU each and only when
    estimated, the gyro bias [rad/s], the accelerometer bias [m/s^2], the mounting rotation
    (rotation vector of the IMU's true axes in its nominal axes, [rad]) and the mounting
    offset (the IMU's true position minus its nominal one, in the parent joint frame, [m]).
    """

    nv: int
    n_imu: int
    gyro_bias: bool
    accel_bias: bool = False
    mounting: bool = False

    def _blocks(self) -> list[tuple[str, int]]:
        names = []
        if self.gyro_bias:
            names.append("gyro_bias")
        if self.accel_bias:
            names.append("accel_bias")
        if self.mounting:
            names += ["mount_rotation", "mount_offset"]
        start, out = 3 * self.nv, []
        for name in names:
            out.append((name, start))
            start += 3 * self.n_imu
        return out

    @property
    def size(self) -> int:
        return 3 * self.nv + 3 * self.n_imu * len(self._blocks())

    @property
    def theta(self) -> slice:
        return slice(0, self.nv)

    @property
    def dtheta(self) -> slice:
        return slice(self.nv, 2 * self.nv)

    @property
    def ddtheta(self) -> slice:
        return slice(2 * self.nv, 3 * self.nv)

    def block(self, name: str) -> slice:
        """Slice of an optional block (``gyro_bias``, ``accel_bias``, ``mount_rotation``,
        ``mount_offset``); an empty slice when it is not estimated."""
        for block, start in self._blocks():
            if block == name:
                return slice(start, start + 3 * self.n_imu)
        return slice(0, 0)

    @property
    def bias(self) -> slice:
        """The gyro-bias block."""
        return self.block("gyro_bias")

    def block_starts(self) -> np.ndarray:
        """First index of gyro bias, accel bias, mounting rotation, mounting offset (-1: absent)."""
        starts = dict(self._blocks())
        return np.array(
            [
                starts.get(n, -1)
                for n in ("gyro_bias", "accel_bias", "mount_rotation", "mount_offset")
            ],
            dtype=np.int64,
        )


_GL_NODES, _GL_WEIGHTS = np.polynomial.legendre.leggauss(8)


@njit(cache=True)
def joint_noise(
    dt: float, accel_std: float, tau: float, within_step: bool, out: np.ndarray
) -> None:  # pragma: no cover - compiled
    """Process noise of one joint's (theta, dtheta, ddtheta) over dt [s] into out (3, 3).

    ``Q = 2 sigma^2 / tau * integral_0^dt phi(s) phi(s)^T ds`` (8-point Gauss-Legendre,
    exact to rounding for these smooth integrands), or the paper's ``diag(0, 0, sigma_u^2)``.
    """
    for a in range(3):
        for b in range(3):
            out[a, b] = 0.0
    q33 = accel_std * accel_std * (-math.expm1(-2.0 * dt / tau))
    if not within_step:
        out[2, 2] = q33
        return
    scale = 2.0 * accel_std * accel_std / tau * 0.5 * dt
    phi = np.empty(3)
    for k in range(_GL_NODES.shape[0]):
        s = 0.5 * dt * (_GL_NODES[k] + 1.0)
        e = math.exp(-s / tau)
        phi[0] = (s / tau - 1.0 + e) * tau * tau
        phi[1] = -math.expm1(-s / tau) * tau
        phi[2] = e
        for a in range(3):
            for b in range(3):
                out[a, b] += scale * _GL_WEIGHTS[k] * phi[a] * phi[b]
    out[2, 2] = q33  # the closed form of the same integral, to rounding


def transition(
    layout: StateLayout, process: ProcessModel, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """State transition matrix F and process noise covariance Q for a step of dt [s].

    Returns:
        (F, Q), each of shape (n, n) with n = layout.size.
    """
    n, nv = layout.size, layout.nv
    F = np.eye(n)
    Q = np.zeros((n, n))
    alpha = process.alpha(dt)
    idx = np.arange(nv)
    F[idx, nv + idx] = dt
    F[idx, 2 * nv + idx] = 0.5 * dt * dt
    F[nv + idx, 2 * nv + idx] = dt
    F[2 * nv + idx, 2 * nv + idx] = alpha
    block = np.empty((3, 3))
    joint_noise(
        dt, process.accel_std, process.accel_time_constant, process.within_step_noise, block
    )
    for a in range(3):
        for b in range(3):
            Q[a * nv + idx, b * nv + idx] = block[a, b]
    walk = random_walk_variances(layout, process)
    Q[np.arange(n), np.arange(n)] += walk * dt
    return F, Q


def random_walk_variances(layout: StateLayout, process: ProcessModel) -> np.ndarray:
    """Random-walk variance rate of every state [unit^2/s] (zero for the joint states)."""
    walk = np.zeros(layout.size)
    walk[layout.block("gyro_bias")] = process.gyro_bias_walk**2
    walk[layout.block("accel_bias")] = process.accel_bias_walk**2
    walk[layout.block("mount_rotation")] = process.mount_walk**2
    walk[layout.block("mount_offset")] = process.mount_offset_walk**2
    return walk
