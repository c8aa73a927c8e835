"""The fast engine: the same unscented Kalman filter, compiled with numba.

The reference engine (filterpy's UKF calling Pinocchio once per sigma point) spends its time
in Python overhead, not arithmetic. This module extracts the chain from the Pinocchio model
once — per joint its parent, fixed placement ``T_parent_joint`` and axis; per IMU its parent
joint and ``T_joint_imu`` — and runs the whole filter loop over a chunk of samples in
compiled code:

* kinematics: the forward Newton-Euler recursion of Pinocchio's ``forwardKinematics`` for
  revolute joints, in local frames (Craig, ch. 6)::

      R = R_parent_joint Rot(axis, theta),  t = t_parent_joint
      omega_j  = R^T omega_p + axis dtheta
      domega_j = R^T domega_p + axis ddtheta + (R^T omega_p) x axis dtheta
      a_j      = R^T (a_p + domega_p x t + omega_p x (omega_p x t))

  then at the IMU ``omega_imu = R_j_imu^T omega_j`` and
  ``f_imu = R_j_imu^T (a_j + domega_j x t + omega_j x (omega_j x t)) - R_world_imu^T g``.
  It is generic (nothing limb-specific) and the test suite holds it equal to Pinocchio.
* the filter: exact linear prediction (the process model is linear, so the unscented
  prediction of the reference equals ``F P F^T + Q``), Van der Merwe sigma points from the
  upper Cholesky factor exactly as filterpy draws them, the unscented update, NIS gating,
  symmetrisation and joint-limit clamping in the same order as the reference.

Chains with prismatic joints use the reference engine.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin
from numba import njit

from limbtrack.process import joint_noise

if TYPE_CHECKING:
    from limbtrack.limb import Limb
    from limbtrack.tracker import Tracker

# Flag bits, as limbtrack.tracker.Flag; return codes, as limbtrack.tracker.DONE etc.
_MISSING, _PREDICT_ONLY, _OUTLIER, _AT_LIMIT, _REST = 1, 2, 4, 32, 64
_DONE, _RESTART, _FAILED = 0, 1, 2
# Per-channel NIS above this counts as this much in the running mean (one outlier moves it little).
_NIS_CAP = 1000.0
#: Largest factor the adaptive noise may put on R (a std 100 times the nominal).
_SCALE_MAX = 1e4
#: Damping of the least-squares heading direction: near a gimbal lock the joint combination
#: that turns the chain about "up" needs unbounded rates; damping keeps it bounded.
HEADING_DAMPING = 0.05
#: A heading direction exists at a pose when J d reproduces "up" for every IMU to this
#: (relative to the norm of the stacked "up" vectors).
HEADING_RESIDUAL = 0.05
#: Near a gimbal lock the heading direction needs joint rates beyond this per unit heading
#: rate; the lock is then skipped (moving along it would turn the singular combination).
HEADING_MAX_RATE = 1.5


class Chain:
    """Arrays describing a revolute chain and its IMUs, extracted from a Limb's model.

    Attributes:
        parent: parent joint of joint j (0 = base), shape (nj+1,); index 0 is the base.
        R_parent_joint, t_parent_joint: fixed placement of each joint, (nj+1, 3, 3), (nj+1, 3).
        axis: unit rotation axis in the joint frame, (nj+1, 3).
        imu_joint: parent joint of each IMU, (n_imu,).
        R_joint_imu, t_joint_imu: placement of each IMU in its joint's frame.
        gravity: gravity in the world frame [m/s^2], (3,).
    """

    def __init__(self, limb: Limb) -> None:
        model = limb.model
        nj = model.njoints - 1
        self.parent = np.array(list(model.parents), dtype=np.int64)
        self.R_parent_joint = np.zeros((nj + 1, 3, 3))
        self.t_parent_joint = np.zeros((nj + 1, 3))
        self.axis = np.zeros((nj + 1, 3))
        data = model.createData()
        q0 = pin.neutral(model)
        for j in range(1, nj + 1):
            jm = model.joints[j]
            M = model.jointPlacements[j]
            self.R_parent_joint[j] = M.rotation
            self.t_parent_joint[j] = M.translation
            v = np.zeros(model.nv)
            v[jm.idx_v] = 1.0
            pin.forwardKinematics(model, data, q0, v)
            motion = data.v[j] - data.liMi[j].actInv(data.v[model.parents[j]])
            if (
                np.linalg.norm(motion.linear) > 1e-12
                or abs(np.linalg.norm(motion.angular) - 1) > 1e-9
            ):
                raise NotImplementedError(f"joint {model.names[j]} is not revolute")
            self.axis[j] = motion.angular
        self.imu_joint = np.array([imu.parent_joint for imu in limb.imus], dtype=np.int64)
        self.R_joint_imu = np.array([imu.T_joint_imu.rotation for imu in limb.imus])
        self.t_joint_imu = np.array([imu.T_joint_imu.translation for imu in limb.imus])
        self.gravity = np.asarray(limb.gravity_world, dtype=float).copy()
        #: support[k, j]: joint j moves IMU k (j is the IMU's joint or one of its ancestors).
        self.support = np.zeros((len(limb.imus), nj + 1), dtype=np.bool_)
        for k, j in enumerate(self.imu_joint):
            while j > 0:
                self.support[k, j] = True
                j = self.parent[j]
        self.up = -self.gravity / np.linalg.norm(self.gravity)


@njit(cache=True, fastmath=False)
def _cross(a, b, out):  # pragma: no cover - compiled
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]


@njit(cache=True, inline="always")
def _joint_rotation(Rpj, axis, Rw, j, p, c, s, Rot, Rrel):  # pragma: no cover - compiled
    """Rrel = R_parent_joint Rot(axis_j, theta_j) and Rw[j] = Rw[p] Rrel (Rodrigues)."""
    kx, ky, kz = axis[j, 0], axis[j, 1], axis[j, 2]
    v = 1.0 - c
    Rot[0, 0] = c + kx * kx * v
    Rot[0, 1] = kx * ky * v - kz * s
    Rot[0, 2] = kx * kz * v + ky * s
    Rot[1, 0] = ky * kx * v + kz * s
    Rot[1, 1] = c + ky * ky * v
    Rot[1, 2] = ky * kz * v - kx * s
    Rot[2, 0] = kz * kx * v - ky * s
    Rot[2, 1] = kz * ky * v + kx * s
    Rot[2, 2] = c + kz * kz * v
    for a in range(3):
        for b in range(3):
            Rrel[a, b] = (
                Rpj[j, a, 0] * Rot[0, b] + Rpj[j, a, 1] * Rot[1, b] + Rpj[j, a, 2] * Rot[2, b]
            )
    for a in range(3):
        for b in range(3):
            Rw[j, a, b] = (
                Rw[p, a, 0] * Rrel[0, b] + Rw[p, a, 1] * Rrel[1, b] + Rw[p, a, 2] * Rrel[2, b]
            )


@njit(cache=True)
def _readings(
    theta,
    dtheta,
    ddtheta,
    parent,
    Rpj,
    tpj,
    axis,
    imu_joint,
    Rji,
    tji,
    g,
    Rw,
    w,
    dw,
    acc,
    out,
    scr33,
    scr3,
):  # pragma: no cover - compiled
    """IMU readings [gyro, specific force] per IMU into out (6 n_imu,).

    Scratch (no allocation per call, it is called once per sigma point): Rw (nj+1, 3, 3),
    w, dw, acc (nj+1, 3), scr33 (2, 3, 3), scr3 (3, 3).
    """
    nj = parent.shape[0] - 1
    Rw[0, :, :] = 0.0
    for i in range(3):
        Rw[0, i, i] = 1.0
        w[0, i] = 0.0
        dw[0, i] = 0.0
        acc[0, i] = 0.0
    Rrel = scr33[0]
    Rot = scr33[1]
    tmp = scr3[0]
    tmp2 = scr3[1]
    u = scr3[2]
    for j in range(1, nj + 1):
        p = parent[j]
        th = theta[j - 1]
        c = math.cos(th)
        s = math.sin(th)
        _joint_rotation(Rpj, axis, Rw, j, p, c, s, Rot, Rrel)
        t = tpj[j]
        # a_p + domega_p x t + omega_p x (omega_p x t), in the parent frame
        _cross(dw[p], t, tmp)
        _cross(w[p], t, u)
        _cross(w[p], u, tmp2)
        for a in range(3):
            tmp[a] += acc[p, a] + tmp2[a]
        dq = dtheta[j - 1]
        ddq = ddtheta[j - 1]
        for b in range(3):
            w_rot = Rrel[0, b] * w[p, 0] + Rrel[1, b] * w[p, 1] + Rrel[2, b] * w[p, 2]
            u[b] = w_rot
            acc[j, b] = Rrel[0, b] * tmp[0] + Rrel[1, b] * tmp[1] + Rrel[2, b] * tmp[2]
            dw[j, b] = Rrel[0, b] * dw[p, 0] + Rrel[1, b] * dw[p, 1] + Rrel[2, b] * dw[p, 2]
        _cross(u, axis[j], tmp2)
        for b in range(3):
            w[j, b] = u[b] + axis[j, b] * dq
            dw[j, b] += axis[j, b] * ddq + tmp2[b] * dq
    for k in range(imu_joint.shape[0]):
        j = imu_joint[k]
        t = tji[k]
        _cross(dw[j], t, tmp)
        _cross(w[j], t, u)
        _cross(w[j], u, tmp2)
        for a in range(3):
            tmp[a] += acc[j, a] + tmp2[a]
        for b in range(3):
            gw = 0.0
            wb = 0.0
            ab = 0.0
            for a in range(3):
                R_w_imu_ab = (
                    Rw[j, a, 0] * Rji[k, 0, b]
                    + Rw[j, a, 1] * Rji[k, 1, b]
                    + Rw[j, a, 2] * Rji[k, 2, b]
                )
                gw += R_w_imu_ab * g[a]
                wb += Rji[k, a, b] * w[j, a]
                ab += Rji[k, a, b] * tmp[a]
            out[6 * k + b] = wb
            out[6 * k + 3 + b] = ab - gw


@njit(cache=True)
def _rotvec_to_matrix(v, R):  # pragma: no cover - compiled
    """Exp of a rotation vector v [rad] (Rodrigues) into R (3, 3)."""
    angle = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    if angle < 1e-12:
        a_ = 1.0
        b_ = 0.5
    else:
        a_ = math.sin(angle) / angle
        b_ = (1.0 - math.cos(angle)) / (angle * angle)
    kx, ky, kz = v[0], v[1], v[2]
    R[0, 0] = 1.0 - b_ * (ky * ky + kz * kz)
    R[0, 1] = -a_ * kz + b_ * kx * ky
    R[0, 2] = a_ * ky + b_ * kx * kz
    R[1, 0] = a_ * kz + b_ * kx * ky
    R[1, 1] = 1.0 - b_ * (kx * kx + kz * kz)
    R[1, 2] = -a_ * kx + b_ * ky * kz
    R[2, 0] = -a_ * ky + b_ * kx * kz
    R[2, 1] = a_ * kx + b_ * ky * kz
    R[2, 2] = 1.0 - b_ * (kx * kx + ky * ky)


@njit(cache=True)
def _cholesky_lower(A, L):  # pragma: no cover - compiled
    """L L^T = A for symmetric A; returns False if A is not positive definite."""
    n = A.shape[0]
    for i in range(n):
        for j in range(i + 1):
            s = A[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            if i == j:
                if not s > 0.0:
                    return False
                L[i, i] = math.sqrt(s)
            else:
                L[i, j] = s / L[j, j]
        for j in range(i + 1, n):
            L[i, j] = 0.0
    return True


@njit(cache=True, inline="always")
def _cho_solve(L, b, out, n):  # pragma: no cover - compiled
    """out[:n] = (L L^T)^-1 b[:n] by forward and back substitution (out may not alias b)."""
    for a in range(n):
        acc = b[a]
        for c in range(a):
            acc -= L[a, c] * out[c]
        out[a] = acc / L[a, a]
    for a in range(n - 1, -1, -1):
        acc = out[a]
        for c in range(a + 1, n):
            acc -= L[c, a] * out[c]
        out[a] = acc / L[a, a]


@njit(cache=True)
def _orientations(theta, parent, Rpj, axis, Rw):  # pragma: no cover - compiled
    """R_world_joint of every joint into Rw (nj+1, 3, 3)."""
    nj = parent.shape[0] - 1
    Rw[0, :, :] = 0.0
    for i in range(3):
        Rw[0, i, i] = 1.0
    Rot = np.empty((3, 3))
    Rrel = np.empty((3, 3))
    for j in range(1, nj + 1):
        p = parent[j]
        c = math.cos(theta[j - 1])
        s = math.sin(theta[j - 1])
        _joint_rotation(Rpj, axis, Rw, j, p, c, s, Rot, Rrel)


@njit(cache=True)
def _imu_rotation(Rw, j, Rji_k, out):  # pragma: no cover - compiled
    for a in range(3):
        for b in range(3):
            out[a, b] = (
                Rw[j, a, 0] * Rji_k[0, b] + Rw[j, a, 1] * Rji_k[1, b] + Rw[j, a, 2] * Rji_k[2, b]
            )


@njit(cache=True)
def _heading_change(
    theta_prior, theta_post, dvel, half_dt, parent, Rpj, axis, imu_joint, Rji, support, up, Rw, d
):  # pragma: no cover - compiled
    """Heading change [rad] about ``up`` that an update gave the first IMU beyond what its
    correction of the joint rates explains, and into d the joint direction turning every IMU
    at unit rate about up (at the posterior).

    The rate correction dvel [rad/s] of an update changes the heading legitimately by
    ``dt/2 * up . (J_0 dvel)`` (the rate error grew over the step); the rest is the leak of
    the accelerometer correction into the heading. Returns NaN where no joint direction
    turns the chain rigidly about up at this pose.
    """
    nv = theta_prior.shape[0]
    n_imu = imu_joint.shape[0]
    R0 = np.empty((3, 3))
    R1 = np.empty((3, 3))
    _orientations(theta_prior, parent, Rpj, axis, Rw)
    _imu_rotation(Rw, imu_joint[0], Rji[0], R0)
    _orientations(theta_post, parent, Rpj, axis, Rw)
    _imu_rotation(Rw, imu_joint[0], Rji[0], R1)
    # dR = R1 R0^T (world frame), its rotation vector, projected on up
    dR = np.empty((3, 3))
    for a in range(3):
        for b in range(3):
            dR[a, b] = R1[a, 0] * R0[b, 0] + R1[a, 1] * R0[b, 1] + R1[a, 2] * R0[b, 2]
    wx = 0.5 * (dR[2, 1] - dR[1, 2])
    wy = 0.5 * (dR[0, 2] - dR[2, 0])
    wz = 0.5 * (dR[1, 0] - dR[0, 1])
    cos_a = min(1.0, max(-1.0, 0.5 * (dR[0, 0] + dR[1, 1] + dR[2, 2] - 1.0)))
    angle = math.acos(cos_a)
    scale = 1.0 if angle < 1e-8 else angle / math.sin(angle)
    dpsi = scale * (wx * up[0] + wy * up[1] + wz * up[2])
    # J d = [up; up; ...] in least squares, J the world angular Jacobian of every IMU
    m = 3 * n_imu
    J = np.zeros((m, nv))
    for k in range(n_imu):
        for j in range(1, nv + 1):
            if support[k, j]:
                for a in range(3):
                    J[3 * k + a, j - 1] = (
                        Rw[j, a, 0] * axis[j, 0]
                        + Rw[j, a, 1] * axis[j, 1]
                        + Rw[j, a, 2] * axis[j, 2]
                    )
    A = np.empty((nv, nv))
    rhs = np.empty(nv)
    for r in range(nv):
        acc = 0.0
        for k in range(n_imu):
            for a in range(3):
                acc += J[3 * k + a, r] * up[a]
        rhs[r] = acc
        for c in range(nv):
            acc = 0.0
            for i in range(m):
                acc += J[i, r] * J[i, c]
            A[r, c] = acc + (HEADING_DAMPING**2 if r == c else 0.0)
    L = np.empty((nv, nv))
    if not _cholesky_lower(A, L):
        return math.nan
    _cho_solve(L, rhs, d, nv)
    res = 0.0
    for k in range(n_imu):
        for a in range(3):
            acc = -up[a]
            for j in range(nv):
                acc += J[3 * k + a, j] * d[j]
            res += acc * acc
    if math.sqrt(res) > HEADING_RESIDUAL * math.sqrt(n_imu):
        return math.nan
    for j in range(nv):
        if abs(d[j]) > HEADING_MAX_RATE:
            return math.nan
    legit = 0.0
    for a in range(3):
        for j in range(nv):
            legit += up[a] * J[a, j] * dvel[j]
    return dpsi - half_dt * legit


def heading_change(
    chain: Chain, theta_prior: np.ndarray, theta_post: np.ndarray
) -> tuple[float, np.ndarray]:
    """Python entry to :func:`_heading_change` (for tests): (delta psi [rad], direction d)."""
    d = np.zeros(len(theta_prior))
    dpsi = _heading_change(
        np.ascontiguousarray(theta_prior, float),
        np.ascontiguousarray(theta_post, float),
        np.zeros(len(theta_prior)),
        0.0,
        chain.parent,
        chain.R_parent_joint,
        chain.axis,
        chain.imu_joint,
        chain.R_joint_imu,
        chain.support,
        chain.up,
        np.empty((chain.parent.shape[0], 3, 3)),
        d,
    )
    return float(dpsi), d


@njit(cache=True)
def _run(
    x,
    P,
    monitor,
    have_prev,
    t_prev,
    time,
    Z,
    rest,
    start,
    first_flags,
    r_diag,
    nv,
    n_imu,
    blocks,
    walk_var,
    zupt_var,
    accel_std,
    tau,
    within_step,
    limits_on,
    lower,
    upper,
    gate_table,
    alpha_s,
    beta_s,
    kappa_s,
    max_gap,
    restart_rejects,
    divergence_nis,
    cooldown,
    adapt_time,
    robust_c,
    heading_lock,
    support,
    up,
    parent,
    Rpj,
    tpj,
    axis,
    imu_joint,
    Rji,
    tji,
    g,
    out_x,
    out_var,
    out_flags,
    out_nis,
    record,
    out_P,
    out_xp,
    out_Pp,
):  # pragma: no cover - compiled
    """Filter samples start.. of a chunk; x, P and monitor are updated in place.

    ``blocks`` holds the first state index of the gyro bias, accelerometer bias, mounting
    rotation and mounting offset blocks (3 per IMU each; -1 when not estimated);
    ``walk_var`` the random-walk variance rate [unit^2/s] of every state past the joints.
    ``rest`` marks samples at rest (zero-velocity update with variances ``zupt_var``).
    With ``record``, the predicted mean and covariance and the posterior covariance of
    every sample go to out_xp, out_Pp and out_P (for the smoother).

    Returns (code, k): (DONE, len) when finished, (RESTART, k) when the filter must be
    restarted before sample k (long gap, rejected run, divergence), (FAILED, k) when the
    covariance lost positive definiteness at sample k.
    """
    n = x.shape[0]
    m = Z.shape[1]
    nj = parent.shape[0]
    Rw = np.empty((nj, 3, 3))
    scr33 = np.empty((2, 3, 3))
    scr3 = np.empty((3, 3))
    w = np.empty((nj, 3))
    dw = np.empty((nj, 3))
    acc = np.empty((nj, 3))
    lam = alpha_s * alpha_s * (n + kappa_s) - n
    n_sig = 2 * n + 1
    wm0 = lam / (n + lam)
    wc0 = wm0 + 1.0 - alpha_s * alpha_s + beta_s
    wi = 0.5 / (n + lam)
    sig = np.empty((n_sig, n))
    Xd = np.empty((n_sig, n))
    hs = np.empty((n_sig, m))
    zfull = np.empty(m)
    L = np.empty((n, n))
    A = np.empty((n, n))
    FP = np.empty((n, n))
    th = np.empty(nv)
    zp = np.empty(m)
    S = np.empty((m, m))
    Ls = np.empty((m, m))
    Pxz = np.empty((n, m))
    K = np.empty((n, m))
    y = np.empty(m)
    sol = np.empty(m)
    idx = np.empty(m, dtype=np.int64)
    th_prior = np.empty(nv)
    th_post = np.empty(nv)
    d_head = np.empty(nv)
    K_dot_y = np.empty(2 * nv)
    Qj = np.empty((3, 3))
    gb, ab, mr, mp = blocks[0], blocks[1], blocks[2], blocks[3]
    Rji_s = Rji.copy()
    tji_s = tji.copy()
    dR = np.empty((3, 3))
    for k in range(start, time.shape[0]):
        flags = first_flags if k == start else 0
        # ---------------------------------------------------------------- predict
        dt = 0.0
        if have_prev:
            dt = time[k] - t_prev
            if dt > max_gap:
                return _RESTART, k
            monitor[2] += dt
            al = math.exp(-dt / tau)
            joint_noise(dt, accel_std, tau, within_step, Qj)
            # x <- F x
            for i in range(nv):
                x[i] += dt * x[nv + i] + 0.5 * dt * dt * x[2 * nv + i]
                x[nv + i] += dt * x[2 * nv + i]
                x[2 * nv + i] *= al
            # FP = F P  (row operations), then P = FP F^T (column operations)
            for r in range(n):
                for c in range(n):
                    FP[r, c] = P[r, c]
            for i in range(nv):
                for c in range(n):
                    FP[i, c] = P[i, c] + dt * P[nv + i, c] + 0.5 * dt * dt * P[2 * nv + i, c]
                    FP[nv + i, c] = P[nv + i, c] + dt * P[2 * nv + i, c]
                    FP[2 * nv + i, c] = al * P[2 * nv + i, c]
            for r in range(n):
                for c in range(n):
                    P[r, c] = FP[r, c]
            for i in range(nv):
                for r in range(n):
                    P[r, i] = FP[r, i] + dt * FP[r, nv + i] + 0.5 * dt * dt * FP[r, 2 * nv + i]
                    P[r, nv + i] = FP[r, nv + i] + dt * FP[r, 2 * nv + i]
                    P[r, 2 * nv + i] = al * FP[r, 2 * nv + i]
            for i in range(nv):
                for a in range(3):
                    for b in range(3):
                        P[a * nv + i, b * nv + i] += Qj[a, b]
            for i in range(3 * nv, n):
                P[i, i] += walk_var[i] * dt
        have_prev = True
        if record:
            for r in range(n):
                out_xp[k, r] = x[r]
                for c in range(n):
                    out_Pp[k, r, c] = P[r, c]
        t_prev = time[k]
        # ---------------------------------------------------------------- update
        mv = 0
        for i in range(m):
            if math.isfinite(Z[k, i]):
                idx[mv] = i
                mv += 1
        if mv < m:
            flags |= _MISSING
        nis = math.nan
        if mv > 0:
            for r in range(n):
                for c in range(n):
                    A[r, c] = (n + lam) * P[r, c]
            if not _cholesky_lower(A, L):
                return _FAILED, k
            for i in range(n):
                sig[0, i] = x[i]
            for col in range(n):
                for i in range(n):
                    sig[1 + col, i] = x[i] + L[i, col]
                    sig[1 + n + col, i] = x[i] - L[i, col]
            for s_ in range(n_sig):
                for i in range(nv):
                    v = sig[s_, i]
                    if limits_on:
                        if v < lower[i]:
                            v = lower[i]
                        elif v > upper[i]:
                            v = upper[i]
                    th[i] = v
                if mr >= 0 or mp >= 0:
                    for kk in range(n_imu):
                        if mr >= 0:
                            _rotvec_to_matrix(sig[s_, mr + 3 * kk : mr + 3 * kk + 3], dR)
                            for a in range(3):
                                for b in range(3):
                                    Rji_s[kk, a, b] = (
                                        Rji[kk, a, 0] * dR[0, b]
                                        + Rji[kk, a, 1] * dR[1, b]
                                        + Rji[kk, a, 2] * dR[2, b]
                                    )
                        if mp >= 0:
                            for a in range(3):
                                tji_s[kk, a] = tji[kk, a] + sig[s_, mp + 3 * kk + a]
                _readings(
                    th,
                    sig[s_, nv : 2 * nv],
                    sig[s_, 2 * nv : 3 * nv],
                    parent,
                    Rpj,
                    tpj,
                    axis,
                    imu_joint,
                    Rji_s,
                    tji_s,
                    g,
                    Rw,
                    w,
                    dw,
                    acc,
                    zfull,
                    scr33,
                    scr3,
                )
                for kk in range(n_imu):
                    for a in range(3):
                        if gb >= 0:
                            zfull[6 * kk + a] += sig[s_, gb + 3 * kk + a]
                        if ab >= 0:
                            zfull[6 * kk + 3 + a] += sig[s_, ab + 3 * kk + a]
                for i in range(mv):
                    hs[s_, i] = zfull[idx[i]]
            for i in range(mv):
                acc_ = wm0 * hs[0, i]
                for s_ in range(1, n_sig):
                    acc_ += wi * hs[s_, i]
                zp[i] = acc_
            # S = sum_s wc_s dh_s dh_s^T and Pxz = sum_s wc_s dx_s dh_s^T, as BLAS products
            Hd = np.empty((n_sig, mv))
            HdW = np.empty((n_sig, mv))
            for s_ in range(n_sig):
                wc = wc0 if s_ == 0 else wi
                for a in range(mv):
                    da = hs[s_, a] - zp[a]
                    Hd[s_, a] = da
                    HdW[s_, a] = wc * da
                for r in range(n):
                    Xd[s_, r] = sig[s_, r] - x[r]
            S_mv = np.dot(HdW.T, Hd)
            Pxz_mv = np.dot(Xd.T, HdW)
            for a in range(mv):
                for b in range(mv):
                    S[a, b] = S_mv[a, b]
                for r in range(n):
                    Pxz[r, a] = Pxz_mv[r, a]
            lam_g, lam_a = monitor[4], monitor[5]  # the R scales of this update
            for a in range(mv):
                S[a, a] += r_diag[idx[a]] * (lam_g if idx[a] % 6 < 3 else lam_a)
                y[a] = Z[k, idx[a]] - zp[a]
            Ssub = S[:mv, :mv]
            Lsub = Ls[:mv, :mv]
            if not _cholesky_lower(Ssub, Lsub):
                return _FAILED, k
            _cho_solve(Lsub, y, sol, mv)  # sol = S^-1 y
            nis = 0.0
            for a in range(mv):
                nis += y[a] * sol[a]
            w_ema = min(1.0, dt / 1.0) if dt > 0.0 else 0.01
            monitor[1] += w_ema * (min(nis / mv, _NIS_CAP) - monitor[1])
            if adapt_time > 0.0:
                # covariance matching: scale R per sensor type until its innovations fit
                e_g = 0.0
                e_a = 0.0
                n_g = 0
                for a in range(mv):
                    e = y[a] * y[a] / S[a, a]
                    if idx[a] % 6 < 3:
                        e_g += e
                        n_g += 1
                    else:
                        e_a += e
                w_l = min(1.0, dt / adapt_time) if dt > 0.0 else 0.005
                if n_g > 0:
                    monitor[4] = min(
                        _SCALE_MAX,
                        max(1.0, monitor[4] * (1.0 + w_l * (min(e_g / n_g, 10.0) - 1.0))),
                    )
                if mv > n_g:
                    monitor[5] = min(
                        _SCALE_MAX,
                        max(1.0, monitor[5] * (1.0 + w_l * (min(e_a / (mv - n_g), 10.0) - 1.0))),
                    )
            if nis > gate_table[mv] * max(1.0, monitor[1]):
                flags |= _OUTLIER | _PREDICT_ONLY
                monitor[0] += 1.0
            else:
                monitor[0] = 0.0
                if robust_c > 0.0:
                    # Huber: a channel whose normalised innovation exceeds c counts with its
                    # noise variance scaled by |nu| / c (an impact on one IMU, not the sample)
                    changed = False
                    for a in range(mv):
                        nu = abs(y[a]) / math.sqrt(S[a, a])
                        if nu > robust_c:
                            r_a = r_diag[idx[a]] * (lam_g if idx[a] % 6 < 3 else lam_a)
                            S[a, a] += r_a * (nu / robust_c - 1.0)
                            changed = True
                    if changed and not _cholesky_lower(Ssub, Lsub):
                        return _FAILED, k
                # K = Pxz S^-1: solve S K^T = Pxz^T row by row of K
                for r in range(n):
                    _cho_solve(Lsub, Pxz[r], K[r], mv)
                for r in range(n):
                    s = 0.0
                    for a in range(mv):
                        s += K[r, a] * y[a]
                    x[r] += s
                    if r < 2 * nv:
                        K_dot_y[r] = s
                # P -= K S K^T = K Pxz^T
                Kmv = np.ascontiguousarray(K[:, :mv])
                KP = np.dot(Kmv, Pxz_mv.T)
                for r in range(n):
                    for c in range(n):
                        P[r, c] -= KP[r, c]
                if heading_lock:
                    # Readings do not depend on the heading: undo what the update moved it.
                    for i in range(nv):
                        th_post[i] = x[i]
                        th_prior[i] = x[i] - K_dot_y[i]
                    dpsi = _heading_change(
                        th_prior,
                        th_post,
                        K_dot_y[nv:],
                        0.5 * dt,
                        parent,
                        Rpj,
                        axis,
                        imu_joint,
                        Rji,
                        support,
                        up,
                        Rw,
                        d_head,
                    )
                    if math.isfinite(dpsi):
                        for i in range(nv):
                            x[i] -= dpsi * d_head[i]
        else:
            flags |= _PREDICT_ONLY
        if rest[k]:
            # zero-velocity update: dtheta = 0 and ddtheta = 0, one scalar at a time (exact)
            flags |= _REST
            for i in range(nv, 3 * nv):
                rv = zupt_var[0] if i < 2 * nv else zupt_var[1]
                sv = P[i, i] + rv
                xi = x[i]
                for r in range(n):
                    Pxz[r, 0] = P[r, i] / sv
                for r in range(n):
                    x[r] -= Pxz[r, 0] * xi
                for r in range(n):
                    for c in range(n):
                        FP[r, c] = Pxz[r, 0] * P[i, c]
                for r in range(n):
                    for c in range(n):
                        P[r, c] -= FP[r, c]
        for r in range(n):
            for c in range(r + 1, n):
                v = 0.5 * (P[r, c] + P[c, r])
                P[r, c] = v
                P[c, r] = v
        if limits_on:
            for i in range(nv):
                if x[i] < lower[i]:
                    x[i] = lower[i]
                    flags |= _AT_LIMIT
                elif x[i] > upper[i]:
                    x[i] = upper[i]
                    flags |= _AT_LIMIT
        for i in range(n):
            out_x[k, i] = x[i]
            out_var[k, i] = P[i, i]
        if record:
            for r in range(n):
                for c in range(n):
                    out_P[k, r, c] = P[r, c]
        out_flags[k] = flags
        out_nis[k] = nis
        if monitor[0] >= restart_rejects or (monitor[1] > divergence_nis and monitor[2] > cooldown):
            return _RESTART, k + 1
    return _DONE, time.shape[0]


def readings(
    chain: Chain, theta: np.ndarray, dtheta: np.ndarray, ddtheta: np.ndarray
) -> np.ndarray:
    """The compiled observation model at one state (for tests): shape (6 n_imu,)."""
    nj = chain.parent.shape[0]
    out = np.empty(6 * chain.imu_joint.shape[0])
    _readings(
        np.ascontiguousarray(theta, float),
        np.ascontiguousarray(dtheta, float),
        np.ascontiguousarray(ddtheta, float),
        chain.parent,
        chain.R_parent_joint,
        chain.t_parent_joint,
        chain.axis,
        chain.imu_joint,
        chain.R_joint_imu,
        chain.t_joint_imu,
        chain.gravity,
        np.empty((nj, 3, 3)),
        np.empty((nj, 3)),
        np.empty((nj, 3)),
        np.empty((nj, 3)),
        out,
        np.empty((2, 3, 3)),
        np.empty((3, 3)),
    )
    return out


class FastEngine:
    """Runs :func:`_run` for a :class:`~limbtrack.tracker.Tracker` (revolute chains)."""

    def __init__(self, tracker: Tracker) -> None:
        self._t = tracker
        self.chain = Chain(tracker.limb)
        m = tracker.h.size
        self._gates = np.array([tracker.gate_threshold(d) if d else np.inf for d in range(m + 1)])

    def run(self, x, P, monitor, t_prev, time, Z, out, start, first_flags, rest):
        """Same contract as the reference engine's ``run``."""
        t = self._t
        s = t.settings
        c = self.chain
        record = "P" in out
        dummy3 = np.empty((1, 1, 1))
        code, k = _run(
            x,
            P,
            monitor,
            t_prev is not None,
            0.0 if t_prev is None else float(t_prev),
            time,
            Z,
            rest,
            start,
            first_flags,
            t.r_diag,
            t.layout.nv,
            len(t.limb.imus),
            t.layout.block_starts(),
            t.walk_var,
            t.zupt_var,
            s.process.accel_std,
            s.process.accel_time_constant,
            s.process.within_step_noise,
            s.joint_limits,
            t._lower,
            t._upper,
            self._gates,
            s.sigma_alpha,
            s.sigma_beta,
            s.sigma_kappa,
            s.max_gap,
            s.restart_after_rejects,
            t.divergence_nis,
            s.restart_cooldown,
            s.noise_adapt_time if s.adaptive_noise else 0.0,
            s.robust_threshold if s.robust_threshold is not None else 0.0,
            t.heading_lock,
            c.support,
            c.up,
            c.parent,
            c.R_parent_joint,
            c.t_parent_joint,
            c.axis,
            c.imu_joint,
            c.R_joint_imu,
            c.t_joint_imu,
            c.gravity,
            out["x"],
            out["var"],
            out["flags"],
            out["nis"],
            record,
            out["P"] if record else dummy3,
            out["xp"] if record else np.empty((1, 1)),
            out["Pp"] if record else dummy3,
        )
        return int(code), int(k)


class CompiledModel:
    """The observation model of :class:`~limbtrack.measurement.MeasurementModel` through the
    compiled kernel: same call signature, about ten times cheaper per call from Python.

    Used by the fast engine's start-up fit, which evaluates the model thousands of times.
    """

    def __init__(self, limb: Limb, chain: Chain | None = None) -> None:
        self.limb = limb
        self.chain = chain or Chain(limb)
        nj = self.chain.parent.shape[0]
        self._scratch = (
            np.empty((nj, 3, 3)),
            np.empty((nj, 3)),
            np.empty((nj, 3)),
            np.empty((nj, 3)),
        )
        self._scr33 = np.empty((2, 3, 3))
        self._scr3 = np.empty((3, 3))

    @property
    def size(self) -> int:
        return 6 * len(self.limb.imus)

    def __call__(self, theta: np.ndarray, dtheta: np.ndarray, ddtheta: np.ndarray) -> np.ndarray:
        c = self.chain
        out = np.empty(self.size)
        _readings(
            np.ascontiguousarray(theta, float),
            np.ascontiguousarray(dtheta, float),
            np.ascontiguousarray(ddtheta, float),
            c.parent,
            c.R_parent_joint,
            c.t_parent_joint,
            c.axis,
            c.imu_joint,
            c.R_joint_imu,
            c.t_joint_imu,
            c.gravity,
            *self._scratch,
            out,
            self._scr33,
            self._scr3,
        )
        return out
