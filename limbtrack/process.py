"""The process model of El-Gohary & McNames, for every joint, plus slowly drifting biases.

Each tracked joint carries its configuration q, velocity v and acceleration a, the last two
in the tangent space (one coordinate for a 1-DoF joint, three for a ball joint or a moving
root, see :mod:`limbtrack.manifold`). Over a step of dt seconds, per tangent coordinate:

    q <- q (+) (dt v + dt^2 / 2 a)          (theta + dt dtheta + dt^2/2 ddtheta for a hinge)
    v <- v + dt a
    a <- alpha a + u,       u ~ N(0, sigma_u^2)

A floating root also carries its linear acceleration (classical, in its own axes [m/s^2]),
a Gauss-Markov process of its own (``base_accel_std``, ``base_accel_time_constant``); its
position and linear velocity are not states (no IMU reading depends on them).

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

The covariance of a rotation's tangent error is carried along the step by the Jacobians of
the retraction (``q exp(d) exp(D + dD) = q exp(D) exp(R(D)^T d + J_r(D) dD)``, D the step):
the process model's F is the paper's for 1-DoF joints and its exact linearisation on SO(3).
The state is laid out in blocks, see :class:`StateLayout`.
"""

from __future__ import annotations

import math
from collections import namedtuple
from dataclasses import dataclass

import numpy as np
from numba import njit

from limbtrack.manifold import (
    PRISMATIC,
    REVOLUTE,
    retract,
    right_jacobian,
    rotvec_to_matrix,
)


@dataclass(frozen=True)
class ProcessModel:
    """Tuning of the process model; every value is one standard deviation.

    Attributes:
        accel_std: stationary std of each joint's angular acceleration [rad/s^2].
        accel_time_constant: correlation time of the joint acceleration [s].
        gyro_bias_walk: random-walk density of each gyro bias axis [rad/s/sqrt(s)]
            (2e-5: 0.07 deg/s per sqrt(hour), a MEMS gyro's in-run drift after warm-up;
            10 times more let the bias soak up accelerometer model error in motion, and a
            heading no reading fixes, which integrates it, drifted 2.3 deg in 47 s on the
            real UR5 of OpenAXES, against 0.9 deg now).
        gyro_bias_std: prior std of each gyro bias axis at the start [rad/s].
        accel_bias_walk, accel_bias_std: the same for accelerometer biases (when estimated)
            [m/s^2/sqrt(s)], [m/s^2].
        mount_std: prior std of each IMU's mounting rotation about each of its axes [rad]
            (5 deg by default: "nominally known").
        mount_offset_std: prior std of each IMU's position along each axis [m].
        mount_walk, mount_offset_walk: random-walk densities of the mounting (near constant;
            strapped sensors slip a little) [rad/sqrt(s)], [m/sqrt(s)].
        base_accel_std, base_accel_time_constant: stationary std [m/s^2] and correlation
            time [s] of a floating root's linear acceleration, changing within a tenth of
            a second. 1 m/s^2: every m/s^2 allowed here is one the accelerometer's tilt
            can hide in, and a root's tilt then rests on the gyros alone (real BROAD IMU,
            a rigid body turned by hand: tilt RMSE 3.8 deg with 3 m/s^2, 2.2 with 1; the
            RING chain's hinges and the simulated trunk at 3 m/s^2 track as well).
        within_step_noise: Q from the continuous-time acceleration model over the step (True)
            or the paper's noise on the acceleration only (False).
    """

    accel_std: float = 15.0
    accel_time_constant: float = 0.1
    gyro_bias_walk: float = 2e-5
    gyro_bias_std: float = 0.05
    accel_bias_walk: float = 1e-3
    accel_bias_std: float = 0.2
    mount_std: float = 0.09
    mount_offset_std: float = 0.03
    mount_walk: float = 1e-5
    mount_offset_walk: float = 1e-5
    base_accel_std: float = 1.0
    base_accel_time_constant: float = 0.1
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
            "base_accel_std",
            "base_accel_time_constant",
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


#: Block names of the state after the joints, in state order. The blocks that enter the
#: readings nonlinearly come first (the mounting); the biases, which add to the readings,
#: come last, so that the sigma points along them need no kinematics (see
#: :mod:`limbtrack.ukf`).
BLOCKS = ("base_accel", "mount_rotation", "mount_offset", "gyro_bias", "accel_bias")

#: Sizes and offsets for compiled code: nq, nv, n (tangent size), nx (mean size),
#: off (= nq - nv: mean index = tangent index + off after the configuration), n_imu,
#: n_nl (tangent coordinates that enter the readings nonlinearly), m (measurement size),
#: and the tangent start of each of BLOCKS (-1: absent).
Layout = namedtuple("Layout", "nq nv n nx off n_imu n_nl m base mrot moff gbias abias")


@dataclass(frozen=True)
class StateLayout:
    """Where each quantity sits in the filter's state.

    The mean is ``[q (nq), v (nv), a (nv), blocks...]``, the covariance is over the
    tangent ``[dq (nv), v (nv), a (nv), blocks...]`` (size :attr:`size`). The blocks, each
    only when present: a floating root's linear acceleration (3) [m/s^2], then per IMU (3
    each) the mounting rotation (rotation vector of the IMU's true axes in its nominal
    axes, [rad]), the mounting offset (true minus nominal position, parent joint frame,
    [m]), the gyro bias [rad/s] and the accelerometer bias [m/s^2].

    Attributes:
        nv: tangent size of the joints; nq: their configuration size (default nv).
        n_imu: number of IMUs.
        gyro_bias, accel_bias, mounting: which sensor blocks are estimated.
        base_accel: a floating root's linear acceleration is a state.
    """

    nv: int
    n_imu: int
    gyro_bias: bool
    accel_bias: bool = False
    mounting: bool = False
    nq: int = -1
    base_accel: bool = False

    def __post_init__(self) -> None:
        if self.nq < 0:
            object.__setattr__(self, "nq", self.nv)

    def _sizes(self) -> list[tuple[str, int]]:
        present = {
            "base_accel": self.base_accel,
            "mount_rotation": self.mounting,
            "mount_offset": self.mounting,
            "gyro_bias": self.gyro_bias,
            "accel_bias": self.accel_bias,
        }
        return [
            (name, 3 if name == "base_accel" else 3 * self.n_imu)
            for name in BLOCKS
            if present[name]
        ]

    def _starts(self) -> dict[str, int]:
        start, out = 3 * self.nv, {}
        for name, size in self._sizes():
            out[name] = start
            start += size
        return out

    @property
    def size(self) -> int:
        """Tangent size: the covariance is size x size."""
        return 3 * self.nv + sum(size for _, size in self._sizes())

    @property
    def mean_size(self) -> int:
        """Size of the mean (configurations as quaternions)."""
        return self.size + self.nq - self.nv

    @property
    def offset(self) -> int:
        """Mean index minus tangent index, for everything after the configuration."""
        return self.nq - self.nv

    @property
    def q(self) -> slice:
        """The configuration in the mean."""
        return slice(0, self.nq)

    @property
    def dq(self) -> slice:
        """The configuration's tangent in the covariance."""
        return slice(0, self.nv)

    @property
    def v(self) -> slice:
        """The velocities in the tangent (add :attr:`offset` for the mean)."""
        return slice(self.nv, 2 * self.nv)

    @property
    def a(self) -> slice:
        """The accelerations in the tangent (add :attr:`offset` for the mean)."""
        return slice(2 * self.nv, 3 * self.nv)

    def block(self, name: str) -> slice:
        """Tangent slice of a block of :data:`BLOCKS` (empty when not estimated)."""
        if name not in BLOCKS:
            raise ValueError(f"no state block {name!r}; blocks: {', '.join(BLOCKS)}")
        starts = dict(self._sizes())
        if name not in starts:
            return slice(0, 0)
        start = self._starts()[name]
        return slice(start, start + starts[name])

    def mean(self, tangent: slice) -> slice:
        """The mean slice of a tangent slice after the configuration."""
        if tangent.stop <= tangent.start:
            return tangent
        return slice(tangent.start + self.offset, tangent.stop + self.offset)

    @property
    def bias(self) -> slice:
        """The gyro-bias block (tangent)."""
        return self.block("gyro_bias")

    @property
    def n_nonlinear(self) -> int:
        """Leading tangent coordinates that enter the readings nonlinearly: the
        configuration and the rates (and, when estimated, everything up to the mounting);
        the readings are linear in the accelerations, the root's acceleration and the
        biases that follow."""
        if self.mounting:
            return self.block("mount_offset").stop
        return 2 * self.nv

    def compiled(self) -> Layout:
        """The :data:`Layout` tuple for compiled code."""
        starts = self._starts()
        return Layout(
            self.nq,
            self.nv,
            self.size,
            self.mean_size,
            self.offset,
            self.n_imu,
            self.n_nonlinear,
            6 * self.n_imu,
            *(starts.get(name, -1) for name in BLOCKS),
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


#: Process parameters for compiled code: per-coordinate Gauss-Markov acceleration std
#: [rad/s^2] and time constant [s], within-step noise, the floating root's linear
#: acceleration std [m/s^2] and time constant [s], random-walk variance rate of every
#: tangent coordinate [unit^2/s].
ProcessParams = namedtuple("ProcessParams", "accel_std tau within_step base_std base_tau walk_var")


def random_walk_variances(layout: StateLayout, process: ProcessModel) -> np.ndarray:
    """Random-walk variance rate of every state [unit^2/s] (zero for the joint states)."""
    walk = np.zeros(layout.size)
    walk[layout.block("gyro_bias")] = process.gyro_bias_walk**2
    walk[layout.block("accel_bias")] = process.accel_bias_walk**2
    walk[layout.block("mount_rotation")] = process.mount_walk**2
    walk[layout.block("mount_offset")] = process.mount_offset_walk**2
    return walk


def process_params(layout: StateLayout, process: ProcessModel) -> ProcessParams:
    """The :data:`ProcessParams` of a process model for a state layout."""
    return ProcessParams(
        float(process.accel_std),
        float(process.accel_time_constant),
        bool(process.within_step_noise),
        float(process.base_accel_std),
        float(process.base_accel_time_constant),
        random_walk_variances(layout, process),
    )


@njit(cache=True)
def predict_mean(kind, iq, iv, lay, pp, x, dt, out):  # pragma: no cover - compiled
    """out = the mean x (nx,) carried over dt [s] (out may be x)."""
    nv, off = lay.nv, lay.off
    alpha = math.exp(-dt / pp.tau)
    step = np.empty(nv)
    for i in range(nv):
        step[i] = dt * x[nv + off + i] + 0.5 * dt * dt * x[2 * nv + off + i]
    retract(kind, iq, iv, x, step, out)
    for i in range(nv):
        out[nv + off + i] = x[nv + off + i] + dt * x[2 * nv + off + i]
        out[2 * nv + off + i] = alpha * x[2 * nv + off + i]
    for i in range(3 * nv + off, lay.nx):
        out[i] = x[i]
    if lay.base >= 0:
        alpha_b = math.exp(-dt / pp.base_tau)
        for i in range(3):
            out[lay.base + off + i] = alpha_b * x[lay.base + off + i]


@njit(cache=True)
def transition(kind, iq, iv, lay, pp, x, dt, F, Q):  # pragma: no cover - compiled
    """Tangent transition F (n, n) and process noise Q (n, n) of a step dt [s] from mean x.

    1-DoF joints: the paper's F. Rotations: ``F_qq = R(D)^T``, ``F_qv = J_r(D) dt``,
    ``F_qa = J_r(D) dt^2 / 2`` with D the step's rotation vector. Q per tangent coordinate
    from :func:`joint_noise`; the floating root's acceleration ``base_std^2 (1 - alpha^2)``;
    random walks ``walk_var dt``.
    """
    n, nv, off = lay.n, lay.nv, lay.off
    alpha = math.exp(-dt / pp.tau)
    for r in range(n):
        for c in range(n):
            F[r, c] = 0.0
            Q[r, c] = 0.0
        F[r, r] = 1.0
    step = np.empty(3)
    R = np.empty((3, 3))
    J = np.empty((3, 3))
    for jj in range(1, kind.shape[0]):
        b = iv[jj]
        if kind[jj] == REVOLUTE or kind[jj] == PRISMATIC:
            F[b, nv + b] = dt
            F[b, 2 * nv + b] = 0.5 * dt * dt
        else:
            for i in range(3):
                step[i] = dt * x[nv + off + b + i] + 0.5 * dt * dt * x[2 * nv + off + b + i]
            rotvec_to_matrix(step, 0, R)
            right_jacobian(step, J)
            for r in range(3):
                for c in range(3):
                    F[b + r, b + c] = R[c, r]
                    F[b + r, nv + b + c] = J[r, c] * dt
                    F[b + r, 2 * nv + b + c] = J[r, c] * 0.5 * dt * dt
    for i in range(nv):
        F[nv + i, 2 * nv + i] = dt
        F[2 * nv + i, 2 * nv + i] = alpha
    block = np.empty((3, 3))
    joint_noise(dt, pp.accel_std, pp.tau, pp.within_step, block)
    for i in range(nv):
        for r in range(3):
            for c in range(3):
                Q[r * nv + i, c * nv + i] = block[r, c]
    if lay.base >= 0:
        alpha_b = math.exp(-dt / pp.base_tau)
        q_b = pp.base_std * pp.base_std * (-math.expm1(-2.0 * dt / pp.base_tau))
        for i in range(3):
            F[lay.base + i, lay.base + i] = alpha_b
            Q[lay.base + i, lay.base + i] = q_b
    for i in range(n):
        Q[i, i] += pp.walk_var[i] * dt
