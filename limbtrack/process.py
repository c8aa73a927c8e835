"""The process model of El-Gohary & McNames, for every joint, plus slowly drifting biases.

Each tracked joint carries its configuration q, velocity v and acceleration a, the last two
in the tangent space (one coordinate for a 1-DoF joint, three for a ball joint or a moving
root, see :mod:`limbtrack.manifold`). Over a step of dt seconds, per tangent coordinate:

    q <- q (+) (dt v + dt^2 / 2 a)          (theta + dt dtheta + dt^2/2 ddtheta for a hinge)
    v <- v + dt a
    a <- alpha a + u,       u ~ N(0, sigma_u^2)

A floating root also carries its linear velocity v_w [m/s] and classical linear
acceleration a_w [m/s^2], which move in the world (gravity) frame, per axis as the
stationary process

    dv_w/dt = a_w,    da_w/dt = -a_w / tau_a - v_w / (tau_a tau_v) + w,
    w white, intensity 2 sigma_a^2 / tau_a,

(:func:`base_transition`): the acceleration changes within ``tau_a`` and tends to the value
``-v_w / tau_v`` that brings the velocity back to zero within ``tau_v``. Its stationary stds
are ``sigma_a`` and ``sigma_v = sigma_a sqrt(tau_a tau_v)``, and because the velocity stays
bounded the acceleration has no power at zero frequency: brief accelerations of many m/s^2
are plausible, an acceleration sustained for seconds is not, and a tilt error, which shows
as a constant world-frame acceleration, cannot hide in it for long. The state holds both in
the root's own axes, ``v = R_world_root^T v_w``, ``a = R_world_root^T a_w`` (the
accelerometers see a as it is), carried over a step by ``y <- exp(D)^T y`` with D the
root's turn (``R_world_root <- R_world_root exp(D)``). Held in world axes instead, the
root's heading about gravity, which no reading tells, would be coupled to the horizontal
direction of a_w, and the linearised filter and bound would learn it from nothing (the
bound's heading variance fell from its prior 1 rad^2 to 0.01 in 10 s of the simulated
moving trunk). The position is not a state (no IMU reading depends on it), and the velocity
is seen through the acceleration alone.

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

The covariance of a rotation's error, in the parent's axes (``q = exp(d) q_hat``, see
:mod:`limbtrack.manifold`), is carried along the step by ``exp(d) q exp(D + dD) = exp(d +
R' J_r(D) dD) q'`` to first order, with D the step of the body rate, ``q' = q exp(D)`` and R'
its rotation matrix: ``F_dd = I``, ``F_dv = R' J_r(D) dt``, ``F_da = R' J_r(D) dt^2 / 2``. The
process model's F is the paper's for 1-DoF joints and its exact linearisation on SO(3); a
turn of the whole limb about gravity (``d`` along "up" at the root) is carried unchanged.
The state is laid out in blocks, see :class:`StateLayout`.
"""

from __future__ import annotations

import math
from collections import namedtuple
from dataclasses import dataclass

import numpy as np
from numba import njit

from limbtrack.manifold import (
    FLOATING,
    PRISMATIC,
    REVOLUTE,
    integrate,
    quat_to_matrix,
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
        base_accel_std, base_accel_time_constant: stationary std sigma_a [m/s^2] and time
            constant tau_a [s] of a floating root's linear acceleration in the world (see
            the module docstring).
        base_velocity_time_constant: tau_v [s]: the acceleration tends to ``-v / tau_v``;
            the velocity's stationary std is ``sigma_a sqrt(tau_a tau_v)``
            (:attr:`base_velocity_std`).
            The defaults, 5 m/s^2, 0.3 s and 0.05 s (velocity std 0.61 m/s; a resonance
            at 1.3 Hz, damping ratio 0.2), are the spectrum of fast hand motion: BROAD
            trial 21 (a rigid body moved by hand, optical truth), whose world-frame
            acceleration has a std of 5.4 m/s^2 (peaks of 34) and its power at 1-2 Hz,
            and whose velocity has a std of 0.5-0.7 m/s (a log-spectrum fit gave 4.8
            m/s^2, 0.35 s, 0.04 s). Tilt RMSE after 5 s on BROAD trials 01 (slow) / 21
            (fast): 0.63 / 1.88 deg, against 2.18 / 5.47 with the earlier body-axes
            Gauss-Markov acceleration (1 m/s^2, 0.1 s) and VQF 6D's 0.5 / 1.4. Tighter
            priors fit BROAD better still (1 m/s^2, 0.1 s, 0.05 s, velocity std 0.07 m/s:
            0.42 / 1.41) but claim less motion than the fast trial has, and mistake the
            simulated trunk's slow sway for tilt (1.0 deg against 0.5); looser ones (velocity
            std 1 m/s and more) lose what the model is for (1.18 / 2.88 at 3 m/s^2, 0.1 s,
            1 s). The RING chain's hinges barely move with these values (within 4 %).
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
    base_accel_std: float = 5.0
    base_accel_time_constant: float = 0.3
    base_velocity_time_constant: float = 0.05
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
            "base_velocity_time_constant",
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

    @property
    def base_velocity_std(self) -> float:
        """Stationary std of a floating root's world-frame velocity [m/s]:
        ``sigma_a sqrt(tau_a tau_v)``."""
        return self.base_accel_std * math.sqrt(
            self.base_accel_time_constant * self.base_velocity_time_constant
        )

    def alpha(self, dt: float) -> float:
        """The paper's alpha for a step of dt seconds."""
        return math.exp(-dt / self.accel_time_constant)

    def u_std(self, dt: float) -> float:
        """The paper's sigma_u [rad/s^2] for a step of dt seconds."""
        return self.accel_std * math.sqrt(-math.expm1(-2.0 * dt / self.accel_time_constant))


#: Block names of the state after the joints, in state order: a floating root's
#: velocity and acceleration, then the sensors'. The blocks that enter the
#: readings nonlinearly come first (the mounting); the biases, which add to the readings,
#: come last, so that the sigma points along them need no kinematics (see
#: :mod:`limbtrack.ukf`).
BLOCKS = (
    "base_velocity",
    "base_accel",
    "mount_rotation",
    "mount_offset",
    "gyro_bias",
    "accel_bias",
)

#: Sizes and offsets for compiled code: nq, nv, n (tangent size), nx (mean size),
#: off (= nq - nv: mean index = tangent index + off after the configuration), n_imu,
#: n_nl (tangent coordinates that enter the readings nonlinearly), m (measurement size),
#: and the tangent start of each of BLOCKS (-1: absent).
Layout = namedtuple("Layout", "nq nv n nx off n_imu n_nl m bvel base mrot moff gbias abias")


@dataclass(frozen=True)
class StateLayout:
    """Where each quantity sits in the filter's state.

    The mean is ``[q (nq), v (nv), a (nv), blocks...]``, the covariance is over the
    tangent ``[dq (nv), v (nv), a (nv), blocks...]`` (size :attr:`size`). The blocks, each
    only when present: a floating root's linear velocity (3) [m/s] and classical
    acceleration (3) [m/s^2] in its own axes, then per IMU (3
    each) the mounting rotation (rotation vector of the IMU's true axes in its nominal
    axes, [rad]), the mounting offset (true minus nominal position, parent joint frame,
    [m]), the gyro bias [rad/s] and the accelerometer bias [m/s^2].

    Attributes:
        nv: tangent size of the joints; nq: their configuration size (default nv).
        n_imu: number of IMUs.
        gyro_bias, accel_bias, mounting: which sensor blocks are estimated.
        base_accel: a floating root's linear velocity and acceleration are states.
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
            "base_velocity": self.base_accel,
            "base_accel": self.base_accel,
            "mount_rotation": self.mounting,
            "mount_offset": self.mounting,
            "gyro_bias": self.gyro_bias,
            "accel_bias": self.accel_bias,
        }
        return [
            (name, 3 if name in ("base_velocity", "base_accel") else 3 * self.n_imu)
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
#: acceleration std [m/s^2], its time constant and its velocity's [s], random-walk
#: variance rate of every tangent coordinate [unit^2/s].
ProcessParams = namedtuple(
    "ProcessParams", "accel_std tau within_step base_std base_tau base_vtau walk_var"
)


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
        float(process.base_velocity_time_constant),
        random_walk_variances(layout, process),
    )


@njit(cache=True, inline="always")
def _floating_root(kind, iv):  # pragma: no cover - compiled
    """Tangent start of the floating root's rotation, -1 if there is none."""
    for jj in range(1, kind.shape[0]):
        if kind[jj] == FLOATING:
            return iv[jj]
    return -1


@njit(cache=True, inline="always")
def _cross_entry(y, a, b):  # pragma: no cover - compiled
    """Entry (a, b) of the cross-product matrix [y]_x."""
    if a == b:
        return 0.0
    if a == 0:
        return -y[2] if b == 1 else y[1]
    if a == 1:
        return y[2] if b == 0 else -y[0]
    return -y[1] if b == 0 else y[0]


@njit(cache=True)
def base_transition(dt, std, tau_a, tau_v, F, Q):  # pragma: no cover - compiled
    """A floating root's (v_w, a_w) over dt [s], per world axis: F (2, 2) and Q (2, 2).

    The continuous model ``d/dt (v, a) = A (v, a) + (0, w)``, ``A = [[0, 1], [-1 / (tau_a
    tau_v), -1 / tau_a]]``, w of intensity ``2 std^2 / tau_a``, is stationary with covariance
    ``P = diag(std^2 tau_a tau_v, std^2)``; so ``F = exp(A dt)`` (closed form: A's eigenvalues
    ``m +- d``, ``m = -1 / (2 tau_a)``, ``d^2 = m^2 - 1 / (tau_a tau_v)``, real or complex)
    and ``Q = P - F P F^T``, exact for any dt.
    """
    m = -0.5 / tau_a
    d2 = m * m - 1.0 / (tau_a * tau_v)
    if d2 > 0.0:
        d = math.sqrt(d2)
        c = math.cosh(d * dt)
        s = math.sinh(d * dt) / d if d * dt > 1e-6 else dt * (1.0 + d2 * dt * dt / 6.0)
    else:
        d = math.sqrt(-d2)
        c = math.cos(d * dt)
        s = math.sin(d * dt) / d if d * dt > 1e-6 else dt * (1.0 + d2 * dt * dt / 6.0)
    e = math.exp(m * dt)
    # exp(A dt) = e^{m dt} (c I + s (A - m I))
    F[0, 0] = e * (c - s * m)
    F[0, 1] = e * s
    F[1, 0] = -e * s / (tau_a * tau_v)
    F[1, 1] = e * (c + s * (-1.0 / tau_a - m))
    pv = std * std * tau_a * tau_v
    pa = std * std
    Q[0, 0] = pv - (F[0, 0] * F[0, 0] * pv + F[0, 1] * F[0, 1] * pa)
    Q[0, 1] = -(F[0, 0] * F[1, 0] * pv + F[0, 1] * F[1, 1] * pa)
    Q[1, 0] = Q[0, 1]
    Q[1, 1] = pa - (F[1, 0] * F[1, 0] * pv + F[1, 1] * F[1, 1] * pa)


@njit(cache=True)
def predict_mean(kind, iq, iv, lay, pp, x, dt, out):  # pragma: no cover - compiled
    """out = the mean x (nx,) carried over dt [s] (out may be x)."""
    nv, off = lay.nv, lay.off
    alpha = math.exp(-dt / pp.tau)
    step = np.empty(nv)
    for i in range(nv):
        step[i] = dt * x[nv + off + i] + 0.5 * dt * dt * x[2 * nv + off + i]
    integrate(kind, iq, iv, x, step, out)
    for i in range(nv):
        out[nv + off + i] = x[nv + off + i] + dt * x[2 * nv + off + i]
        out[2 * nv + off + i] = alpha * x[2 * nv + off + i]
    for i in range(3 * nv + off, lay.nx):
        out[i] = x[i]
    if lay.base >= 0:
        # world-frame (v, a) carried by base_transition, then into the turned root's axes:
        # y' = exp(D)^T (F2 y), D the root's step
        Fb = np.empty((2, 2))
        Qb = np.empty((2, 2))
        base_transition(dt, pp.base_std, pp.base_tau, pp.base_vtau, Fb, Qb)
        R = np.eye(3)
        r0 = _floating_root(kind, iv)
        if r0 >= 0:
            rotvec_to_matrix(step, r0, R)
        yv = np.empty(3)
        ya = np.empty(3)
        for i in range(3):
            vi = x[lay.bvel + off + i]
            ai = x[lay.base + off + i]
            yv[i] = Fb[0, 0] * vi + Fb[0, 1] * ai
            ya[i] = Fb[1, 0] * vi + Fb[1, 1] * ai
        for i in range(3):
            out[lay.bvel + off + i] = R[0, i] * yv[0] + R[1, i] * yv[1] + R[2, i] * yv[2]
            out[lay.base + off + i] = R[0, i] * ya[0] + R[1, i] * ya[1] + R[2, i] * ya[2]


@njit(cache=True)
def transition(kind, iq, iv, lay, pp, x, dt, F, Q):  # pragma: no cover - compiled
    """Tangent transition F (n, n) and process noise Q (n, n) of a step dt [s] from mean x.

    1-DoF joints: the paper's F. Rotations (error in the parent's axes): ``F_qq = I``,
    ``F_qv = R' J_r(D) dt``, ``F_qa = R' J_r(D) dt^2 / 2`` with D the step's rotation vector
    and R' the rotation after the step. Q per tangent coordinate
    from :func:`joint_noise`; the floating root's velocity and acceleration from
    :func:`base_transition`; random walks ``walk_var dt``.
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
    Rq = np.empty((3, 3))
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
            quat_to_matrix(x, iq[jj], Rq)
            for r in range(3):
                for c in range(3):
                    # R' J_r(D), R' = R(q) exp(D): the rotation after the step
                    rj = 0.0
                    for t in range(3):
                        rpt = Rq[r, 0] * R[0, t] + Rq[r, 1] * R[1, t] + Rq[r, 2] * R[2, t]
                        rj += rpt * J[t, c]
                    F[b + r, nv + b + c] = rj * dt
                    F[b + r, 2 * nv + b + c] = rj * 0.5 * dt * dt
    for i in range(nv):
        F[nv + i, 2 * nv + i] = dt
        F[2 * nv + i, 2 * nv + i] = alpha
    block = np.empty((3, 3))
    joint_noise(dt, pp.accel_std, pp.tau, pp.within_step, block)
    for i in range(nv):
        for r in range(3):
            for c in range(3):
                Q[r * nv + i, c * nv + i] = block[r, c]
    # A rotation's error is in the parent's axes, its rate and acceleration in the child's:
    # the noise the step's random acceleration puts on the error is G = R' J_r(D) times that
    # of the angle it integrates to (the same G as in F), so the error's rows and columns
    # of Q are turned by G (isotropic noise keeps its size: G G^T = I to O(dt^2)).
    G = np.empty((3, 3))
    for jj in range(1, kind.shape[0]):
        if kind[jj] == REVOLUTE or kind[jj] == PRISMATIC:
            continue
        b = iv[jj]
        for r in range(3):
            for c in range(3):
                G[r, c] = F[b + r, nv + b + c] / dt if dt > 0.0 else (1.0 if r == c else 0.0)
        for r in range(3):
            for c in range(3):
                gg = 0.0
                for t in range(3):
                    gg += G[r, t] * G[c, t]
                Q[b + r, b + c] = block[0, 0] * gg
                Q[b + r, nv + b + c] = G[r, c] * block[0, 1]
                Q[nv + b + c, b + r] = G[r, c] * block[1, 0]
                Q[b + r, 2 * nv + b + c] = G[r, c] * block[0, 2]
                Q[2 * nv + b + c, b + r] = G[r, c] * block[2, 0]
    if lay.base >= 0:
        # y' = exp(D)^T (F2 y) per block (v, a): d y' / d y = F2 R(D)^T, and the turn
        # exp(D + dD)^T y2 = y' + [y']_x J_r(D) dD with dD = dt dv + dt^2/2 da of the root.
        # Q as in the world frame (isotropic, so the same in any axes).
        Fb = np.empty((2, 2))
        Qb = np.empty((2, 2))
        base_transition(dt, pp.base_std, pp.base_tau, pp.base_vtau, Fb, Qb)
        r0 = _floating_root(kind, iv)
        for i in range(3):
            step[i] = 0.0
        if r0 >= 0:
            for i in range(3):
                step[i] = dt * x[nv + off + r0 + i] + 0.5 * dt * dt * x[2 * nv + off + r0 + i]
        rotvec_to_matrix(step, 0, R)
        right_jacobian(step, J)
        starts = (lay.bvel, lay.base)
        y = np.empty(3)
        for r in range(2):
            for i in range(3):
                acc = 0.0
                for c in range(2):
                    for k in range(3):
                        acc += R[k, i] * Fb[r, c] * x[starts[c] + off + k]
                y[i] = acc
            for c in range(2):
                for a in range(3):
                    for b in range(3):
                        F[starts[r] + a, starts[c] + b] = Fb[r, c] * R[b, a]
                        Q[starts[r] + a, starts[c] + b] = Qb[r, c] if a == b else 0.0
            if r0 >= 0:
                # [y]_x J_r
                for a in range(3):
                    for b in range(3):
                        yxj = 0.0
                        for k in range(3):
                            yxj += _cross_entry(y, a, k) * J[k, b]
                        F[starts[r] + a, nv + r0 + b] = yxj * dt
                        F[starts[r] + a, 2 * nv + r0 + b] = yxj * 0.5 * dt * dt
    for i in range(n):
        Q[i, i] += pp.walk_var[i] * dt
