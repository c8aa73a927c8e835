"""How well can any estimator track the joints? The posterior Cramér–Rao bound.

For the tracker's own state (:class:`~limbtrack.process.StateLayout`: per joint its
configuration's tangent dq, rate and acceleration — one coordinate for a 1-DoF joint, three
for a ball joint or a moving root — a floating root's linear acceleration, then a gyro bias
per IMU axis), process model (:mod:`limbtrack.process`) and sensor noise, the posterior
Cramér–Rao bound of Tichavský, Muravchik & Nehorai ("Posterior Cramér-Rao bounds for
discrete-time nonlinear filtering", IEEE TSP 46(5), 1998) bounds the mean square error of
every estimator, the UKF included. Their recursion is
``J_{k+1} = D22 - D21 (J_k + D11)^{-1} D12``; with the process ``x' = f(x) + w,
w ~ N(0, Q)`` linearised at the true state, ``F_k = df/dx``, it reduces to

    J_{k+1} = (Q + F_k J_k^{-1} F_k^T)^{-1} + Jbar_{k+1},
    Jbar_k  = E[H_k^T R^{-1} H_k],    H_k = d h / d x at the true state x_k,

with h the generated observation model (:class:`~limbtrack.measurement.MeasurementModel`
plus the gyro biases) and E over motions (Monte-Carlo: the mean over simulated trajectories
of the same motion statistics, or one given trajectory).

**Rotations.** Everything lives in the tangent, as the filter's covariance does (q (+) d =
``Limb.retract``: ``exp(d) q`` for a ball joint or a moving root, the rotation vector in
the parent's axes). H is Pinocchio's analytic derivative in its own tangent, turned into
the limb's (:func:`imu_jacobians`; a free-flyer's translation, on which no reading depends,
is dropped and its linear acceleration is the root's). F is the estimator core's own
:func:`~limbtrack.process.transition` at the true state — for a 1-DoF joint the paper's
constant F, for a rotation ``F_qq = I``, ``F_qv = R' J_r(D) dt`` with D the step — then
carried from the tangent at the predicted mean to the tangent at the true next state
(:func:`motion_transitions`). The per-joint output of a rotation is per tangent coordinate
(``J_x, J_y, J_z``, ``Limb.tangent_names``), and for a ball or floating root also its heading
about gravity and its tilt (:attr:`Bound.heading_variance`): no reading and no step of
the model tell the heading, so its bound keeps the start-up prior and grows with the
integrated gyro noise.

**Which form.** limbtrack propagates the covariance-form bound ``P_k = J_k^{-1}``, with
the information of a sample written ``Jbar_k = L_k^T L_k`` (L_k = R^{-1/2} H_k, the
whitened Jacobian):

    P- = F P F^T + Q,    S = I + L P- L^T,    P = P- - P- L^T S^{-1} L P-,

the Riccati recursion of a Kalman filter, equal to ``(P-^{-1} + Jbar)^{-1}``. It never
inverts P- or Jbar, and both may be singular or nearly so: Jbar is singular along every
direction the sensors cannot see (a joint no IMU moves, a heading about gravity, the gyro
bias about the vertical), P- nearly so along well-known ones (a known start). S is
symmetric with eigenvalues >= 1, so the update is well conditioned whatever Jbar is, and
the bound along an unobservable direction keeps the growth Q gives it, which is what it
must show. (The information form needs ``J_k^{-1}`` of a singular J; a tiny prior to
make it invertible would hide the growth.)

**A smoother's bound.** The tracker's smoother sees the whole recording, the samples
after each time as well as before. Its bound is the inverse of the whole motion's
information (block tridiagonal: the prior, every step's ``F`` and ``Q``, every sample's
``Jbar``), block by block, which the Rauch-Tung-Striebel pass back over the same ``P``
gives without forming it (``smoothed=True``; :func:`_smoothed`). It is never above the
filter's bound and equals it at the last sample.

**Several motions.** Tichavský's expectation averages the information over motions. Where
the unobservable direction depends on the pose (the heading of a hip or shoulder triple),
that average fills in every pose's null space with the others' information and claims an
accuracy no filter reaches; :func:`joint_angle_bound` therefore averages the bounds of the
motions by default (``average="bound"``; ``"information"`` gives the textbook form).

**Unknown heading.** The joint-space process model is not invariant to turning the whole
chain about gravity, which changes no reading; where that heading depends on the pose (a
shoulder or hip triple) the recursion alone would credit the process prior with heading
information. Without a known start, :func:`heading_variance` keeps the heading offset at
its start-up prior instead (see there).

**What it bounds.** The mean square error of any estimator when the motion follows the
tracker's process model (tested: motions drawn from it, RMSE >= bound within Monte-Carlo
error, also on the moving-base arm's joints). Smooth human-like motion is gentler than the
model's random acceleration, and the tracker then does a little better than its model and
the bound predict (measured, ``benchmarks/bench_bound.py``: RMSE/bound 0.83-1.04 per joint
on the elbow, human arm and leg; see the README for the UR5 and the moving-base arm); as a
prediction of the tracker's accuracy it is within 20 % for the joints. A moving trunk's
tilt is the exception: its true acceleration in the simulations is a few smooth sinusoids
that average out, far gentler than the model's Gauss-Markov process, and the tracker's
tilt error is a quarter of the bound.

Units: angles [rad] inside, ``_deg`` at the edges; shapes in each docstring.
"""

from __future__ import annotations

from collections.abc import Collection, Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from limbtrack.errors import JointNotFound, LimbtrackError
from limbtrack.limb import Limb
from limbtrack.manifold import REVOLUTE
from limbtrack.measurement import SensorNoise
from limbtrack.process import (
    ProcessModel,
    StateLayout,
    process_params,
    transition,
)
from limbtrack.simulate import Trajectory

__all__ = [
    "Bound",
    "covariance_bound",
    "assemble_factors",
    "joint_angle_bound",
    "measurement_jacobian",
    "motion_transitions",
    "whitened_jacobians",
    "start_covariance",
]


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def state_layout(limb: Limb, n_imu: int, gyro_bias: bool) -> StateLayout:
    """The bound's state for a limb and n_imu IMUs: the tracker's
    :class:`~limbtrack.process.StateLayout` without the optional sensor blocks
    (``[dq, v, a (nv each), a floating root's linear velocity and acceleration (3 each,
    root's axes), gyro biases]``)."""
    return StateLayout(limb.nv, n_imu, gyro_bias, nq=limb.nq, base_accel=limb.floating)


def _process_matrices(
    nv: int, n_imu: int, process: ProcessModel, dt: float, gyro_bias: bool
) -> tuple[np.ndarray, np.ndarray]:
    """F and Q over dt [s] of a chain of nv 1-DoF joints, state
    ``[theta, dtheta, ddtheta (nv each), gyro bias (3 n_imu, if estimated)]`` (they do not
    depend on the state)."""
    layout = StateLayout(nv, n_imu, gyro_bias)
    kind = np.array([-1] + [REVOLUTE] * nv, dtype=np.int64)
    index = np.array([0, *range(nv)], dtype=np.int64)
    return _transition(layout, (kind, index, index), process, np.zeros(layout.mean_size), dt)


def _transition(
    layout: StateLayout,
    chain: tuple[np.ndarray, np.ndarray, np.ndarray],
    process: ProcessModel,
    x: np.ndarray,
    dt: float,
    pp: object | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """F and Q of the step dt [s] from the mean x: the estimator core's
    :func:`~limbtrack.process.transition`, the one place the bound meets the process model.

    Args:
        chain: the kind codes, configuration and tangent indices (``Limb.kind_codes``,
            ``iq``, ``iv``).
        x: the mean before the step, shape (layout.mean_size,).
        pp: :func:`~limbtrack.process.process_params` of (layout, process), if at hand.
    """
    n = layout.size
    F, Q = np.empty((n, n)), np.empty((n, n))
    kind, iq, iv = chain
    transition(
        kind,
        iq,
        iv,
        layout.compiled(),
        process_params(layout, process) if pp is None else pp,
        np.ascontiguousarray(x, dtype=float),
        float(dt),
        F,
        Q,
    )
    return F, Q


def true_mean(limb: Limb, layout: StateLayout, motion: Trajectory, k: int) -> np.ndarray:
    """The filter's mean (layout.mean_size,) at the true state of sample k of a motion:
    ``[q, v, a, base_velocity, base_accel, zero biases]``."""
    x = np.zeros(layout.mean_size)
    nq, nv = limb.nq, limb.nv
    x[:nq] = motion.q[k]
    x[nq : nq + nv] = motion.v[k]
    x[nq + nv : nq + 2 * nv] = motion.a[k]
    if layout.base_accel and motion.base_accel is not None:
        x[layout.mean(layout.block("base_accel"))] = motion.base_accel[k]
    if layout.base_accel and motion.base_velocity is not None:
        x[layout.mean(layout.block("base_velocity"))] = motion.base_velocity[k]
    return x


# ---------------------------------------------------------------------- Jacobians
def tangent_columns(limb: Limb) -> tuple[np.ndarray, np.ndarray]:
    """Where the limb's tangent sits in Pinocchio's velocity vector (model.nv,).

    Returns:
        (columns, base): for every tangent coordinate (nv,) its index in Pinocchio's v
        (1-DoF joints and ball joints as they are, a floating root's orientation as the
        angular part of the free-flyer), and the free-flyer's linear part (3,) (the root's
        linear acceleration, empty without a floating root).
    """
    cols: list[int] = []
    base: list[int] = []
    for jm, info in zip(limb.model.joints[1:], limb.joints):
        if info.kind == "floating":
            base += range(jm.idx_v, jm.idx_v + 3)
            cols += range(jm.idx_v + 3, jm.idx_v + 6)
        else:
            cols += range(jm.idx_v, jm.idx_v + info.nv)
    return np.array(cols, dtype=int), np.array(base, dtype=int)


def imu_jacobians(
    limb: Limb,
    q: np.ndarray,
    v: np.ndarray,
    a: np.ndarray,
    data: pin.Data | None = None,
    base_accel: np.ndarray | None = None,
) -> np.ndarray:
    """d h / d [dq, v, a (, base_velocity, base_accel)] of every IMU in the limb's tangent,
    from Pinocchio's analytic derivatives.

    Per IMU (LOCAL frame; omega, v: the frame's angular and linear velocity; a: its spatial
    linear acceleration; R = R_world_imu; J_w: angular rows of the frame Jacobian):

        gyro  = omega                         d = d omega
        f_imu = a + omega x v - R^T g         d = da + omega x dv - v x d omega
                                                  - [R^T g]_x J_w dq

    (the last term: dR = R [J_w dq]_x, so d(R^T g) = [R^T g]_x J_w dq). Pinocchio's
    derivatives are in its own tangent (``pin.integrate``: ``q exp(d)`` for a ball joint, d
    in the child's axes); the columns of a rotation's error are then turned into the
    filter's chart (``exp(e) q``, e in the parent's axes: d = R^T e,
    :func:`chart_rotations`). For a floating root Pinocchio adds the translation, on which
    no reading depends; the root's linear velocity is 0 in Pinocchio
    and its spatial linear acceleration is the state's classical one (see
    :meth:`~limbtrack.limb.Limb.pinocchio_state`), so the columns of the free-flyer's linear
    acceleration are d h / d base_accel. No reading depends on the root's linear velocity
    (zero columns).

    Args:
        limb: the limb and its IMUs.
        q: configuration (nq,) (joint angles [rad] for a chain of 1-DoF joints).
        v, a: tangent rates [rad/s] and accelerations [rad/s^2], shape (nv,) each.
        data: Pinocchio data to reuse (default: a new one).
        base_accel: a floating root's linear acceleration in its own axes [m/s^2] (3,)
            (default 0; ignored without a floating root).

    Returns:
        Shape (n_imu, 6, 3 nv (+ 6 for a floating root)): rows gyr_x..z [rad/s],
        acc_x..z [m/s^2] per IMU; columns dq, v, a (nv each), then base_velocity and
        base_accel.
    """
    model, nv = limb.model, limb.nv
    data = model.createData() if data is None else data
    q_pin, v_pin, a_pin = limb.pinocchio_state(
        np.asarray(q, float), np.asarray(v, float), np.asarray(a, float), base_accel
    )
    cols, base = tangent_columns(limb)
    pin.computeForwardKinematicsDerivatives(model, data, q_pin, v_pin, a_pin)
    out = np.zeros((len(limb.imus), 6, 3 * nv + 2 * len(base)))
    for k, imu in enumerate(limb.imus):
        fid = imu.frame_id
        # Pinocchio hands a one-column matrix back as a flat (6,) array: keep them (6, nv)
        dv_dq, da_dq, da_dv, da_da = (
            np.asarray(m).reshape(6, model.nv)
            for m in pin.getFrameAccelerationDerivatives(model, data, fid, pin.LOCAL)
        )
        J = da_da  # d a / d ddq is the frame Jacobian (LOCAL)
        vel = pin.getFrameVelocity(model, data, fid, pin.LOCAL)
        w_x, v_x = _skew(vel.angular), _skew(vel.linear)
        R_world_imu = data.oMi[imu.parent_joint].rotation @ imu.T_joint_imu.rotation
        g_x = _skew(R_world_imu.T @ limb.gravity_world)
        d_acc_dq = da_dq[:3] + w_x @ dv_dq[:3] - v_x @ dv_dq[3:] - g_x @ J[3:]
        d_acc_dv = da_dv[:3] + w_x @ J[:3] - v_x @ J[3:]
        out[k, :3, :nv] = dv_dq[3:, cols]
        out[k, :3, nv : 2 * nv] = J[3:, cols]
        out[k, 3:, :nv] = d_acc_dq[:, cols]
        out[k, 3:, nv : 2 * nv] = d_acc_dv[:, cols]
        out[k, 3:, 2 * nv : 3 * nv] = J[:3, cols]
        # the gyro sees neither the root's velocity nor its acceleration, the
        # accelerometer its acceleration only
        out[k, 3:, 3 * nv + len(base) :] = J[:3, base]
    for b, R in chart_rotations(limb, q):
        out[:, :, b : b + 3] = out[:, :, b : b + 3] @ R.T
    return out


def chart_rotations(limb: Limb, q: np.ndarray) -> list[tuple[int, np.ndarray]]:
    """Per rotation (a ball joint, a moving root): its first tangent index and the rotation
    R (3, 3) of its configuration in q (nq,), which turns an error in its child's axes
    (Pinocchio's tangent) into the filter's, in the parent's axes: ``e = R d``."""
    out = []
    for joint in limb.joints:
        if joint.is_rotation:
            quat = np.asarray(q[joint.idx_q : joint.idx_q + 4], dtype=float)
            out.append((joint.idx_v, pin.Quaternion(quat).normalized().toRotationMatrix()))
    return out


def measurement_jacobian(
    limb: Limb,
    q: np.ndarray,
    v: np.ndarray,
    a: np.ndarray,
    base_accel: np.ndarray | None = None,
) -> np.ndarray:
    """d h / d [dq, v, a (, base_velocity, base_accel)] of
    :class:`~limbtrack.measurement.MeasurementModel`, analytic (see :func:`imu_jacobians`);
    shape (6 n_imu, 3 nv (+ 6)), rows in h's order."""
    jac = imu_jacobians(limb, q, v, a, base_accel=base_accel)
    return jac.reshape(6 * len(limb.imus), -1)


def whitened_jacobians(
    limb: Limb, motion: Trajectory, noise: SensorNoise, gyro_bias: bool = True
) -> np.ndarray:
    """``R^{-1/2} H`` of every IMU at every sample of a motion (its true state).

    Columns: ``[dq, v, a (nv each), a floating root's linear velocity and acceleration (3
    each, if floating), the IMU's own gyro bias (3, if estimated)]``; rows: the IMU's six
    readings divided by their noise std (R = diag(gyro^2 x3, accel^2 x3)).

    Returns:
        Shape (N, n_imu, 6, m), m = 3 nv (+ 6 floating) (+ 3 gyro bias); dimensionless
        per unit of the state.
    """
    n, nv, n_imu = len(motion.time), limb.nv, len(limb.imus)
    shared = 3 * nv + (6 if limb.floating else 0)
    m = shared + (3 if gyro_bias else 0)
    scale = 1.0 / np.sqrt(noise.for_limb(limb).variances(1))[:, None]  # (6, 1)
    data = limb.model.createData()
    base = motion.base_accel if limb.floating else None
    out = np.zeros((n, n_imu, 6, m))
    for k in range(n):
        out[k, :, :, :shared] = imu_jacobians(
            limb, motion.q[k], motion.v[k], motion.a[k], data, None if base is None else base[k]
        )
    if gyro_bias:
        out[:, :, :3, shared:] = np.eye(3)
    return out * scale


def assemble_factors(
    whitened: np.ndarray, imus: Sequence[int], nv: int, base_accel: bool = False
) -> np.ndarray:
    """The whitened Jacobian of a set of IMUs in the state
    ``[joints (3 nv), a floating root's velocity and acceleration (6), their biases]``.

    Args:
        whitened: from :func:`whitened_jacobians`, shape (..., N, n_imu, 6, m).
        imus: indices of the IMUs in the set; their gyro biases follow in this order.
        nv: tangent size of the joints.
        base_accel: the state has a floating root's linear velocity and acceleration
            (``Limb.floating``).

    Returns:
        Shape (..., N, 6 len(imus), n), n = 3 nv (+ 6) + 3 len(imus) (without the biases
        3 nv (+ 6)); the information of sample k is ``L_k^T L_k``.
    """
    imus = list(imus)
    *lead, _, _, m = whitened.shape
    nj = 3 * nv + (6 if base_accel else 0)
    bias = m > nj
    n = nj + (3 * len(imus) if bias else 0)
    out = np.zeros((*lead, 6 * len(imus), n))
    for slot, i in enumerate(imus):
        rows = slice(6 * slot, 6 * slot + 6)
        out[..., rows, :nj] = whitened[..., i, :, :nj]
        if bias:
            out[..., rows, nj + 3 * slot : nj + 3 * slot + 3] = whitened[..., i, :, nj:]
    return out


def information_factors(information: np.ndarray) -> np.ndarray:
    """A factor L with ``L^T L = information`` per sample (symmetric eigen-decomposition,
    negative rounding clipped), shape (..., n, n) -> (..., n, n)."""
    lam, V = np.linalg.eigh(0.5 * (information + np.swapaxes(information, -1, -2)))
    return np.swapaxes(V * np.sqrt(np.clip(lam, 0.0, None))[..., None, :], -1, -2)


# ---------------------------------------------------------------------- heading
#: Relative residual below which the chain can turn rigidly about gravity at a pose.
HEADING_RESIDUAL = 1e-6


def heading_directions(limb: Limb, theta: np.ndarray, n_fit: int = 24) -> np.ndarray | None:
    """Joint-angle change per radian of heading (the whole chain turned about gravity).

    The joint rates d that turn every IMU rigidly about one vertical line at 1 rad/s:
    ``J_w,k d = up`` and ``J_v,k d = up x p_k + v0`` for every IMU k (world-aligned frame
    Jacobians, p_k the IMU origin, v0 = -up x c for a line through c, fitted once to
    ``n_fit`` poses of the motion), minimum norm. No reading changes along d.

    Args:
        limb: the limb and its IMUs.
        theta: joint angles [rad], shape (N, nv).

    Returns:
        d [rad per rad], shape (N, nv), or None when the chain has no heading (some pose
        cannot turn about gravity, e.g. a horizontal first axis).
    """
    model, data = limb.model, limb.model.createData()
    up = -limb.gravity_world / np.linalg.norm(limb.gravity_world)
    n_imu = len(limb.imus)
    offset = np.tile(np.vstack([np.eye(3), np.zeros((3, 3))]), (n_imu, 1))  # v0 enters v

    def system(th: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        pin.computeJointJacobians(model, data, limb.configuration(th))
        pin.updateFramePlacements(model, data)
        J = np.vstack(
            [
                np.asarray(
                    pin.getFrameJacobian(model, data, i.frame_id, pin.LOCAL_WORLD_ALIGNED)
                ).reshape(6, model.nv)
                for i in limb.imus
            ]
        )
        b = np.concatenate(
            [
                np.concatenate([np.cross(up, data.oMf[i.frame_id].translation), up])
                for i in limb.imus
            ]
        )
        return J, b

    theta = np.atleast_2d(theta)
    rows, rhs = [], []
    for th in theta[np.linspace(0, len(theta) - 1, min(n_fit, len(theta))).astype(int)]:
        J, b = system(th)
        residual_map = np.eye(len(b)) - J @ np.linalg.pinv(J, rcond=1e-10)
        rows.append(residual_map @ offset)
        rhs.append(residual_map @ b)
    v0, *_ = np.linalg.lstsq(np.vstack(rows), -np.concatenate(rhs), rcond=None)
    out = np.empty(theta.shape)
    for k, th in enumerate(theta):
        J, b = system(th)
        target = b + offset @ v0
        d = np.linalg.pinv(J, rcond=1e-10) @ target
        if np.linalg.norm(J @ d - target) > HEADING_RESIDUAL * np.linalg.norm(b):
            return None
        for i, R in chart_rotations(limb, th):  # ball joints: into the filter's chart
            d[i : i + 3] = R @ d[i : i + 3]
        out[k] = d
    return out


def heading_variance(
    limb: Limb, motion: Trajectory, known: np.ndarray, prior_std: float | None = None
) -> np.ndarray | None:
    """What an unknown heading adds to the angle variances along a motion [rad^2], (N, nv).

    The joint-space process model is not invariant to turning the chain about gravity, so
    the recursion alone credits the prior with heading information that no reading gives
    (measured: shipped arm, three IMUs, unknown start: shoulder bound 0.8 deg, the tracker's
    RMSE 30 deg). The heading offset psi is therefore kept apart: theta = theta~ + d psi with
    psi at its start-up prior for ever (no reading and no dynamics involve it), which adds
    ``prior_std^2 d d^T`` to the bound (conservative: theta~ keeps the prior too). None when
    the chain has no heading or every joint it involves starts known.

    None too when the root is a rotation (a ball or floating root): the heading is then
    the root's turn about gravity, one fixed direction of its error (``M^T up``, the error
    being in the parent's axes), and the process model is invariant to it: the recursion
    itself keeps the start's prior along it (see :func:`root_heading`).
    """
    from limbtrack import startup

    if limb.joints[0].is_rotation:
        return None
    d = heading_directions(limb, motion.theta)
    if d is None:
        return None
    involved = np.abs(d).max(axis=0) > 1e-6 * np.abs(d).max()
    if np.all(known[involved]):
        return None
    std = startup.UNKNOWN_ANGLE_STD if prior_std is None else prior_std
    return std**2 * d**2


def root_heading(limb: Limb, motion: Trajectory) -> np.ndarray | None:
    """The heading direction of a rotation root in its tangent: ``u = M^T up`` (M the
    root's placement in the world), the unit rotation vector that turns the whole limb
    about gravity; the same at every sample of the motion (the error is in the parent's
    axes), shape (N, 3); None when the root is not a ball or floating joint.

    No reading changes along u (gravity is along it), so the bound along u only keeps what
    the start knew and loses what the gyros' noise integrates: ``u^T P u`` grows.
    """
    root = limb.joints[0]
    if not root.is_rotation:
        return None
    M = limb.model.jointPlacements[1].rotation  # the root's placement in the world
    up = -limb.gravity_world / np.linalg.norm(limb.gravity_world)
    return np.tile(M.T @ up, (len(motion.time), 1))


# ---------------------------------------------------------------------- recursion
def covariance_bound(
    P0: np.ndarray,
    factors: np.ndarray,
    F: np.ndarray,
    Q: np.ndarray,
    smoothed: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """The bound recursion in covariance form, for one motion or a batch of them.

    With the information of sample k written ``Jbar_k = L_k^T L_k`` (L_k: the whitened
    measurement Jacobian, r rows), ``P_0`` is P0 updated with sample 0; for k >= 1

        P- = F P F^T + Q,   S = I_r + L_k P- L_k^T,   P_k = P- - P- L_k^T S^{-1} L_k P-,

    which equals ``(P-^{-1} + Jbar_k)^{-1}`` without inverting P- or Jbar_k: S >= I is
    symmetric positive definite however singular Jbar_k is, so the update is well
    conditioned, and directions Jbar never sees keep the growth Q gives them.

    Args:
        P0: prior covariance before the first sample (the tracker's start), shape (n, n).
        factors: L_k, shape (B, N, r, n) or (N, r, n) (one motion).
        F, Q: transition and process noise, shape (n, n) for every step, or one per step,
            (N - 1, n, n): the step from sample k - 1 to k.
        smoothed: the smoother's bound, from the Rauch-Tung-Striebel pass over the P_k.

    Returns:
        (variances, P_last): the diagonal of P_k (smoothed: of the smoother's), shape
        (B, N, n) (or (N, n)), and P at the last sample, shape (B, n, n) (or (n, n)).
    """
    variances, P, _ = _recursion(P0, factors, F, Q, smoothed=smoothed)
    return variances, P


def _recursion(
    P0: np.ndarray,
    factors: np.ndarray,
    F: np.ndarray,
    Q: np.ndarray,
    block: slice | None = None,
    smoothed: bool = False,
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """:func:`covariance_bound`, and the covariance of one block of the state at every
    sample, shape (B, N, s, s) (or (N, s, s)), when ``block`` is given; ``smoothed``: the
    bound of a fixed-interval smoother instead (:func:`_smoothed`)."""
    single = factors.ndim == 3
    L_all = factors[None] if single else factors
    B, N, r, n = L_all.shape
    if P0.shape != (n, n):
        raise ValueError(f"P0 has shape {P0.shape}, expected ({n}, {n})")
    if smoothed:  # the pass keeps every P: motions in batches of at most SMOOTH_BATCH_BYTES
        per = max(1, int(SMOOTH_BATCH_BYTES // (N * n * n * 8)))
        out = [_smoothed(P0, L_all[i : i + per], F, Q, block) for i in range(0, B, per)]
        variances = np.concatenate([o[0] for o in out])
        P_last = np.concatenate([o[1] for o in out])
        kept = None if block is None else np.concatenate([o[2] for o in out])
    else:
        variances, P_last, kept, _ = _forward(P0, L_all, F, Q, block)
    if single:
        return variances[0], P_last[0], None if kept is None else kept[0]
    return variances, P_last, kept


def _step(F: np.ndarray, Q: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """F and Q from sample k to k + 1 (one pair for every step, or one per step)."""
    return (F, Q) if F.ndim == 2 else (F[k], Q[k])


def _forward(
    P0: np.ndarray,
    L_all: np.ndarray,
    F: np.ndarray,
    Q: np.ndarray,
    block: slice | None,
    keep_all: bool = False,
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray | None]:
    """The covariance-form recursion along a batch of motions (L_all: (B, N, r, n)):
    (variances (B, N, n), P at the last sample (B, n, n), the block's covariances
    (B, N, s, s) or None, every P (B, N, n, n) when ``keep_all``, else None)."""
    B, N, r, n = L_all.shape
    P = np.broadcast_to(np.asarray(P0, float), (B, n, n)).copy()
    eye = np.eye(r)
    variances = np.empty((B, N, n))
    every = np.empty((B, N, n, n)) if keep_all else None
    kept = None
    if block is not None:
        block = np.arange(n)[block]  # a slice or indices
        kept = np.empty((B, N, len(block), len(block)))
    for k in range(N):
        if k:
            Fk, Qk = _step(F, Q, k - 1)
            P = Fk @ P @ Fk.T + Qk
        L = L_all[:, k]
        LP = L @ P  # (B, r, n)
        S = eye + LP @ np.swapaxes(L, 1, 2)
        P = P - np.swapaxes(LP, 1, 2) @ np.linalg.solve(S, LP)
        P = 0.5 * (P + np.swapaxes(P, 1, 2))
        variances[:, k] = np.diagonal(P, axis1=1, axis2=2)
        if kept is not None:
            kept[:, k] = P[:, block[:, None], block[None, :]]
        if every is not None:
            every[:, k] = P
    return variances, P, kept, every


#: Memory the smoother's bound may keep for a batch of motions (every filtered P) [bytes].
SMOOTH_BATCH_BYTES = 256e6


def _smoothed(
    P0: np.ndarray, L_all: np.ndarray, F: np.ndarray, Q: np.ndarray, block: slice | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """The bound of a fixed-interval smoother along a batch of motions (L_all: (B, N, r, n)):
    the forward recursion (:func:`_forward`) keeping every P_k, then the
    Rauch-Tung-Striebel pass back

        P-_{k+1} = F_k P_k F_k^T + Q_k,   C_k = P_k F_k^T (P-_{k+1})^-1,
        Ps_k = P_k + C_k (Ps_{k+1} - P-_{k+1}) C_k^T,

    which is the inverse of the whole motion's information (block tridiagonal: the process
    model's steps and every sample's ``L^T L``) block by block: what no estimator that sees
    the whole recording, before and after each sample, can beat. Returns (variances
    (B, N, n), P at the last sample (B, n, n), the block's covariances (B, N, s, s) or
    None)."""
    variances, P_last, kept, P_f = _forward(P0, L_all, F, Q, block, keep_all=True)
    assert P_f is not None
    Ps = P_last
    for k in range(P_f.shape[1] - 2, -1, -1):
        Fk, Qk = _step(F, Q, k)
        Pp = Fk @ P_f[:, k] @ Fk.T + Qk
        Pp = 0.5 * (Pp + np.swapaxes(Pp, 1, 2))
        C = np.swapaxes(np.linalg.solve(Pp, Fk @ P_f[:, k]), 1, 2)  # P- is symmetric
        Ps = P_f[:, k] + C @ (Ps - Pp) @ np.swapaxes(C, 1, 2)
        Ps = 0.5 * (Ps + np.swapaxes(Ps, 1, 2))
        variances[:, k] = np.diagonal(Ps, axis1=1, axis2=2)
        if kept is not None:
            idx = np.arange(Ps.shape[-1])[block]
            kept[:, k] = Ps[:, idx[:, None], idx[None, :]]
    return variances, P_last, kept


def start_covariance(
    nv: int,
    n_imu: int,
    process: ProcessModel,
    gyro_bias: bool = True,
    known: np.ndarray | None = None,
    base_accel: bool = False,
) -> np.ndarray:
    """The tracker's prior at the first sample (its start-up), shape (n, n).

    Angles the user gives (``initial_pose``): the start-up's ``KNOWN_ANGLE_STD``; the others
    (and every rotation's tangent) its prior ``UNKNOWN_ANGLE_STD`` toward the reference pose
    (the start-up then fits them to the first readings, which the bound counts as
    measurements). Rates: ``UNKNOWN_RATE_STD``; accelerations: ``process.accel_std``; a
    floating root's linear velocity and acceleration: ``process.base_velocity_std`` and
    ``process.base_accel_std``; gyro biases:
    ``process.gyro_bias_std``.

    Args:
        nv: tangent size of the joints.
        known: boolean per tangent coordinate, shape (nv,): is its starting value given
            (default: none).
        base_accel: the state has a floating root's linear velocity and acceleration
            (``Limb.floating``).
    """
    from limbtrack import startup

    known = np.zeros(nv, bool) if known is None else np.asarray(known, bool)
    var = np.concatenate(
        [
            np.where(known, startup.KNOWN_ANGLE_STD, startup.UNKNOWN_ANGLE_STD) ** 2,
            np.full(nv, startup.UNKNOWN_RATE_STD**2),
            np.full(nv, process.accel_std**2),
            np.full(3 if base_accel else 0, process.base_velocity_std**2),
            np.full(3 if base_accel else 0, process.base_accel_std**2),
            np.full(3 * n_imu if gyro_bias else 0, process.gyro_bias_std**2),
        ]
    )
    return np.diag(var)


def _steps(time: np.ndarray) -> np.ndarray:
    dt = np.diff(np.asarray(time, dtype=float))
    if len(dt) and not np.all(dt > 0):
        raise LimbtrackError("the motion's time stamps must be strictly increasing")
    return dt


def transitions(
    time: np.ndarray, nv: int, n_imu: int, process: ProcessModel, gyro_bias: bool
) -> tuple[np.ndarray, np.ndarray]:
    """F and Q of a chain of nv 1-DoF joints for every step of ``time`` [s]: shapes
    (N - 1, n, n); a constant step gives (n, n) each (F and Q do not depend on the state;
    for rotations see :func:`motion_transitions`)."""
    dt = _steps(time)
    if len(dt) == 0 or np.ptp(dt) <= 1e-9 * dt.mean():
        return _process_matrices(
            nv, n_imu, process, float(dt.mean() if len(dt) else 0.01), gyro_bias
        )
    cache: dict[float, tuple[np.ndarray, np.ndarray]] = {}
    Fs, Qs = [], []
    for step in dt:
        key = round(float(step), 9)
        if key not in cache:
            cache[key] = _process_matrices(nv, n_imu, process, key, gyro_bias)
        Fs.append(cache[key][0])
        Qs.append(cache[key][1])
    return np.stack(Fs), np.stack(Qs)


def motion_transitions(
    limb: Limb, motion: Trajectory, n_imu: int, process: ProcessModel, gyro_bias: bool
) -> tuple[np.ndarray, np.ndarray]:
    """F and Q of the tracker's process model along a motion, F at the true state.

    For a chain of 1-DoF joints F does not depend on the state (:func:`transitions`). A
    rotation's F does: ``F_qq = I``, ``F_qv = R' J_r(D) dt``, ``F_qa = R' J_r(D) dt^2 / 2``
    with D the step's rotation vector from the rate and acceleration and R' the rotation
    after it (the error in the parent's axes, :mod:`limbtrack.process`). The step from
    sample k - 1 to k takes that F at the true state x of sample k - 1 (:func:`true_mean`),
    as the filter takes it at its mean (:func:`~limbtrack.process.transition`, the same
    function). The model's one-step error (about 1e-5 rad at 100 Hz on smooth motion) is
    the process noise's: the next P is taken as the true next state's. (Written at the
    predicted configuration instead, the turn between the two would rotate a root's
    heading, which no reading tells, into its tilt step by step, and its bound would shrink.)

    Args:
        limb: the limb; n_imu: IMUs whose gyro biases the state carries.
        motion: the true motion.

    Returns:
        F, Q: shape (n, n) each for 1-DoF chains on a constant step, else (N - 1, n, n).
    """
    if not any(j.is_rotation for j in limb.joints):
        return transitions(motion.time, limb.nv, n_imu, process, gyro_bias)
    dt = _steps(motion.time)
    layout = state_layout(limb, n_imu, gyro_bias)
    chain = (limb.kind_codes, limb.iq, limb.iv)
    pp = process_params(layout, process)
    n = layout.size
    Fs, Qs = np.empty((len(dt), n, n)), np.empty((len(dt), n, n))
    for k, step in enumerate(dt):
        Fs[k], Qs[k] = _transition(
            layout, chain, process, true_mean(limb, layout, motion, k), step, pp
        )
    return Fs, Qs


@dataclass(frozen=True)
class Bound:
    """The posterior Cramér–Rao bound along a motion.

    Attributes:
        time: sample times [s], shape (N,).
        joint_names: the tracked tangent coordinates, state order (``Limb.tangent_names``:
            the joint names of a 1-DoF chain; ``J_x, J_y, J_z`` for a rotation, its
            error's rotation vector in the parent's axes).
        imu_names: the IMUs whose readings count.
        variances: bound on the variance of every state per sample, shape (N, n): the
            configuration's tangent [rad^2], rates, accelerations, then a floating root's
            linear acceleration [m^2/s^4] and the gyro biases [rad^2/s^2].
        heading_variance: for a ball or floating root, the bound along its heading about
            gravity ``u^T P u`` (see :func:`root_heading`) [rad^2], shape (N,); else None.
        tilt_variance: the rest of the root's orientation, ``trace(P_root) - u^T P u``: the
            mean square of its tilt angle [rad^2], shape (N,); else None.
        smoothed: the bound of a smoother (the whole recording seen), else a filter's.
    """

    time: np.ndarray
    joint_names: list[str]
    imu_names: list[str]
    variances: np.ndarray
    heading_variance: np.ndarray | None = None
    tilt_variance: np.ndarray | None = None
    smoothed: bool = False

    @property
    def angle_std(self) -> np.ndarray:
        """Lower bound on each coordinate's RMS error per sample [rad], shape (N, nv)."""
        return np.sqrt(self.variances[:, : len(self.joint_names)])

    @property
    def angle_std_deg(self) -> np.ndarray:
        """:attr:`angle_std` in degrees, shape (N, nv)."""
        return np.degrees(self.angle_std)

    def _keep(self, skip_s: float) -> np.ndarray:
        keep = self.time >= self.time[0] + skip_s
        if not keep.any():
            keep[:] = True
        return keep

    def rms_deg(self, skip_s: float = 1.0) -> np.ndarray:
        """Steady-state bound per coordinate: RMS over the samples after ``skip_s`` [deg],
        (nv,).

        Comparable with a filter's RMSE over the same samples (sqrt of the mean variance).
        """
        keep = self._keep(skip_s)
        return np.degrees(np.sqrt(self.variances[keep, : len(self.joint_names)].mean(axis=0)))

    def root_rms_deg(self, skip_s: float = 1.0) -> tuple[float, float] | None:
        """(heading, tilt) of a rotation root, RMS after ``skip_s`` [deg], or None."""
        if self.heading_variance is None or self.tilt_variance is None:
            return None
        keep = self._keep(skip_s)
        return (
            float(np.degrees(np.sqrt(self.heading_variance[keep].mean()))),
            float(np.degrees(np.sqrt(self.tilt_variance[keep].mean()))),
        )


def known_mask(limb: Limb, known_start: bool | Collection[str] | None) -> np.ndarray:
    """Per tangent coordinate (nv,): does its starting value reach the tracker
    (``initial_pose``: 1-DoF joints only; rotations always start from the readings)."""
    scalar = limb.scalar_mask
    if known_start is None or known_start is False:
        return np.zeros(limb.nv, bool)
    if known_start is True:
        return scalar.copy()
    for name in known_start:
        if name not in limb.joint_names:
            raise JointNotFound(name, limb.joint_names)
        joint = limb.joints[limb.joint_names.index(name)]
        if joint.is_rotation:
            raise LimbtrackError(
                f"known start given for {name!r}, a {joint.kind} joint: the tracker takes "
                "starting angles of 1-DoF joints only (a rotation starts from the readings)"
            )
    return np.array([n in known_start for n in limb.tangent_joint]) & scalar


AVERAGES = ("bound", "information")


def joint_angle_bound(
    limb: Limb,
    motions: Trajectory | Sequence[Trajectory],
    noise: SensorNoise | None = None,
    process: ProcessModel | None = None,
    gyro_bias: bool = True,
    known_start: bool | Collection[str] | None = None,
    average: str = "bound",
    initial_covariance: np.ndarray | None = None,
    smoothed: bool = False,
) -> Bound:
    """The posterior Cramér–Rao bound of the tracker's state along a motion.

    Args:
        limb: the limb and its IMUs (any joint kinds, a ball or floating root included).
        motions: one trajectory (the bound along it) or several with the same time stamps
            (Monte-Carlo over motions of the same statistics).
        noise: sensor noise (default: :class:`SensorNoise` defaults, as the tracker's).
        process: the process model (default: :class:`ProcessModel` defaults, as the tracker's).
        gyro_bias: the state includes a gyro bias per IMU axis (the tracker's default).
        known_start: which starting angles are given to the tracker: None or False (the
            tracker's default, start-up from the readings), True (all 1-DoF joints) or
            joint names (1-DoF joints; a rotation always starts from the readings).
        average: how several motions are combined.
            ``"bound"`` (default): the recursion along each motion, then the mean of the
            variances, ``E[P_k]``. ``"information"``: Tichavský's recursion with the
            averaged information ``E[H^T R^-1 H]``. The second is the textbook Bayesian
            bound, but where the unobservable direction depends on the pose (the heading
            of a hip or shoulder triple) the average over poses fills in each pose's null
            space, and the bound claims what no filter can do (measured, leg with three
            IMUs, known start: hip adduction 0.02 deg averaged information, 0.44 deg the
            per-motion bound, 0.40 deg the UKF's RMSE). ``E[P_k] >= (E[J_k])^{-1}``
            (Jensen), so the default is never the lower of the two. With one motion both
            are the same. Only for 1-DoF chains: a rotation's F depends on the motion, so
            the motions share no transition to run the averaged information through.
        initial_covariance: the prior before the first sample, shape (n, n), instead of
            the tracker's start (:func:`start_covariance`); ``known_start`` then only
            decides whether the heading keeps its start-up prior.
        smoothed: the bound of an estimator that sees the whole recording, as the
            tracker's smoother does (``Tracker.track(..., smooth=True)``, the CLI's
            default), instead of the filter's, which sees only the samples up to each
            time: the Rauch-Tung-Striebel pass over the same recursion. Never above the
            filter's bound; equal to it at the last sample.

    Returns:
        A :class:`Bound`, of the estimator's model of the limb: a spherical triple of hinges
        is one rotation there (:mod:`limbtrack.spherical`), bounded as a ball joint, its
        coordinates named after it (``shoulder_x``, ...).

    Example:
        >>> limb = Limb("elbow_forearm", imus={"wrist": "wrist_imu"})
        >>> from limbtrack.simulate import random_trajectory
        >>> b = joint_angle_bound(limb, random_trajectory(limb, 5.0, seed=0))
        >>> b.rms_deg().shape
        (2,)
    """
    if average not in AVERAGES:
        raise LimbtrackError(f"average must be one of {', '.join(AVERAGES)}; got {average!r}")
    if limb.spherical:
        return _spherical_bound(
            limb, motions, noise, process, gyro_bias, known_start, average, smoothed
        )
    variances, blocks, root, _ = _bound(
        limb, motions, noise, process, gyro_bias, known_start, average, initial_covariance,
        smoothed, (),
    )  # fmt: skip
    return Bound(
        _check_motions(motions, limb)[0].time.copy(),
        list(limb.tangent_names),
        list(limb.imu_names),
        variances.mean(axis=0),
        *root,
        smoothed,
    )


def _bound(
    limb: Limb,
    motions: Trajectory | Sequence[Trajectory],
    noise: SensorNoise | None,
    process: ProcessModel | None,
    gyro_bias: bool,
    known_start: bool | Collection[str] | None,
    average: str,
    initial_covariance: np.ndarray | None,
    smoothed: bool,
    keep: Sequence[int],
) -> tuple[np.ndarray, np.ndarray | None, tuple, np.ndarray | None]:
    """:func:`joint_angle_bound`'s recursion: the variances per motion (M, N, n), the
    covariance of the tangent indices ``keep`` per motion (M, N, s, s) or None, the root's
    (heading, tilt) variances, and the start covariance."""
    rotations = [j.name for j in limb.joints if j.is_rotation]
    noise = (noise or SensorNoise()).for_limb(limb)
    process = process or ProcessModel()
    motions = _check_motions(motions, limb)
    if average == "information" and rotations and len(motions) > 1:
        raise LimbtrackError(
            f"average='information' needs one transition for every motion, but the F of "
            f"{', '.join(rotations)} (a ball joint or moving root) depends on the motion's "
            "rates; use average='bound'"
        )
    n_imu = len(limb.imus)
    known = known_mask(limb, known_start)
    white = np.stack([whitened_jacobians(limb, m, noise, gyro_bias) for m in motions])
    factors = assemble_factors(white, range(n_imu), limb.nv, limb.floating)  # (M, N, r, n)
    if average == "information":
        info = np.einsum("mkri,mkrj->kij", factors, factors) / len(motions)
        factors = information_factors(info)[None]
    P0 = start_covariance(limb.nv, n_imu, process, gyro_bias, known, limb.floating)
    if initial_covariance is not None:
        if np.shape(initial_covariance) != P0.shape:
            raise LimbtrackError(
                f"initial_covariance has shape {np.shape(initial_covariance)}, expected {P0.shape}"
            )
        P0 = np.array(initial_covariance, dtype=float)
    root = [0, 1, 2] if limb.joints[0].is_rotation else []
    block = np.array(root + list(keep), dtype=int)
    variances, blocks = _bound_per_motion(
        limb, motions, factors, P0, process, gyro_bias, n_imu, block if len(block) else None,
        smoothed,
    )  # fmt: skip
    if average == "information":
        variances = np.broadcast_to(variances, (len(motions), *variances.shape[1:])).copy()
    for i, motion in enumerate(motions):
        extra = heading_variance(limb, motion, known)
        if extra is not None:
            variances[i, :, : limb.nv] += extra
    heading = tilt = None
    if root and blocks is not None:
        heading, tilt = _heading_and_tilt(limb, motions, blocks[..., :3, :3])
    kept = None if blocks is None or not len(keep) else blocks[..., len(root) :, len(root) :]
    return variances, kept, (heading, tilt), P0


def estimator_motions(limb: Limb, motions: Sequence[Trajectory]) -> list[Trajectory]:
    """Motions of the URDF's joints as motions of the estimator's model of the limb
    (:meth:`Limb.estimation`: a spherical triple's three angles as its rotation, their rates
    as its body rate and acceleration; the same motions when it has none)."""
    if not limb.spherical:
        return list(motions)
    from limbtrack.spherical import Charts

    charts = Charts(limb)
    out = []
    for m in motions:
        q, v, a = charts.to_estimator(m.q, m.v, m.a)
        out.append(
            Trajectory(m.time, list(charts.est.joint_names), q, v, a, m.base_accel, m.base_velocity)
        )
    return out


def _spherical_bound(
    limb: Limb,
    motions: Trajectory | Sequence[Trajectory],
    noise: SensorNoise | None,
    process: ProcessModel | None,
    gyro_bias: bool,
    known_start: bool | Collection[str] | None,
    average: str,
    smoothed: bool,
) -> Bound:
    """The bound of a limb with spherical triples, on the model the tracker estimates: each
    triple one rotation (:mod:`limbtrack.spherical`), bounded as a ball joint is (its error's
    rotation vector in the parent's axes, ``J_x, J_y, J_z``; no gimbal lock), the motions
    turned into it (:func:`estimator_motions`). A triple whose three starting angles are
    known starts within their std, turned (``M C M^T``)."""
    from limbtrack.spherical import Charts
    from limbtrack.startup import KNOWN_ANGLE_STD

    motions = _check_motions(motions, limb)
    charts = Charts(limb)
    est = charts.est
    if known_start is None or known_start is False:
        known_user: set[str] = set()
    elif known_start is True:
        known_user = {j.name for j in limb.joints if not j.is_rotation}
    else:
        known_user = set(known_start)
    grouped = {n for g in limb.spherical for n in g.names}
    known_est = [n for n in known_user if n not in grouped]
    n_imu = len(est.imus)
    P0 = start_covariance(
        est.nv, n_imu, process or ProcessModel(), gyro_bias, known_mask(est, known_est),
        est.floating,
    )  # fmt: skip
    for i, (g, joint, trio) in enumerate(charts.groups):
        if set(g.names) <= known_user:
            angles = [motions[0].q[0, j.idx_q] for j in trio]
            b = slice(joint.idx_v, joint.idx_v + 3)
            P0[b, b] = charts.angle_covariance(i, angles, np.eye(3) * KNOWN_ANGLE_STD**2)
    est_motions = estimator_motions(limb, motions)
    variances, _, root, _ = _bound(
        est, est_motions, noise, process, gyro_bias, known_est, average, P0, smoothed, ()
    )
    return Bound(
        motions[0].time.copy(),
        list(est.tangent_names),
        list(est.imu_names),
        variances.mean(axis=0),
        *root,
        smoothed,
    )


def _bound_per_motion(
    limb: Limb,
    motions: Sequence[Trajectory],
    factors: np.ndarray,
    P0: np.ndarray,
    process: ProcessModel,
    gyro_bias: bool,
    n_imu: int,
    block: slice | None,
    smoothed: bool = False,
) -> tuple[np.ndarray, np.ndarray | None]:
    """The recursion along each motion (factors (M, N, r, n), or (1, N, r, n) averaged) for
    a state with the gyro biases of n_imu IMUs: variances (M or 1, N, n) and the
    covariance of ``block``, (M or 1, N, s, s); a smoother's bound when ``smoothed``."""
    if not any(j.is_rotation for j in limb.joints):  # one F for every motion: batched
        F, Q = transitions(motions[0].time, limb.nv, n_imu, process, gyro_bias)
        variances, _, blocks = _recursion(P0, factors, F, Q, block, smoothed)
        return variances, blocks
    out_var, out_blocks = [], []
    for motion, L in zip(motions, factors):
        F, Q = motion_transitions(limb, motion, n_imu, process, gyro_bias)
        variances, _, blocks = _recursion(P0, L, F, Q, block, smoothed)
        out_var.append(variances)
        out_blocks.append(blocks)
    return np.stack(out_var), None if block is None else np.stack(out_blocks)


def _heading_and_tilt(
    limb: Limb, motions: Sequence[Trajectory], blocks: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Mean over motions of the root's heading and tilt variances [rad^2], (N,) each, from
    its covariance per motion (M, N, 3, 3) (one averaged: (1, N, 3, 3))."""
    heading = []
    for i, motion in enumerate(motions):
        u = root_heading(limb, motion)
        P = blocks[min(i, len(blocks) - 1)]
        heading.append(np.einsum("ni,nij,nj->n", u, P, u))
    trace = np.trace(blocks, axis1=-2, axis2=-1)
    h = np.mean(heading, axis=0)
    return h, np.clip(trace.mean(axis=0) - h, 0.0, None)


def _check_motions(
    motions: Trajectory | Sequence[Trajectory] | None, limb: Limb | None = None
) -> list[Trajectory]:
    out = [motions] if isinstance(motions, Trajectory) else list(motions or [])
    if not out:
        raise LimbtrackError("no motion to evaluate the bound on")
    if limb is not None:
        for m in out:
            if m.q.shape[1:] != (limb.nq,) or m.v.shape[1:] != (limb.nv,):
                raise LimbtrackError(
                    f"the motion has configurations of size {m.q.shape[1:]} and rates of "
                    f"size {m.v.shape[1:]}; the limb needs nq={limb.nq}, nv={limb.nv}"
                )
            if limb.floating and m.base_accel is None:
                raise LimbtrackError(
                    "the limb's root is floating but the motion has no base_accel (the "
                    "root's linear acceleration, which every accelerometer reads)"
                )
    for m in out[1:]:
        if m.time.shape != out[0].time.shape or not np.allclose(m.time, out[0].time):
            raise LimbtrackError("Monte-Carlo motions must share their time stamps")
    return out
