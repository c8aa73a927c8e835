"""The observation model, compiled: what every IMU reads, for any chain of any joint kinds.

The chain is extracted from the limb's Pinocchio model once (:class:`ChainTable`: per joint
its kind, parent, fixed placement ``T_parent_joint`` and axis; per IMU its parent joint and
``T_joint_imu``), then the readings of a state are computed by the forward Newton-Euler
recursion of Pinocchio's ``forwardKinematics`` in local frames (Craig, ch. 6). For joint j
with parent p, relative rotation ``R = R_parent_joint R_j(q_j)`` and origin ``t`` in the
parent frame::

    a_o      = a_p + domega_p x t + omega_p x (omega_p x t)       (classical, parent axes)
               [+ 2 omega_p x u dq + u ddq for a prismatic joint along u]
    omega_j  = R^T omega_p + w_rel
    domega_j = R^T domega_p + dw_rel + (R^T omega_p) x w_rel
    a_j      = R^T a_o        [+ the root's own linear acceleration for a floating root]

with ``w_rel = axis dq`` for a revolute joint and the tangent velocity itself for a ball
joint or a moving root's orientation. At the IMU::

    omega_imu = R_joint_imu^T omega_j                                           [rad/s]
    f_imu     = R_joint_imu^T (a_j + domega_j x t + omega_j x (omega_j x t))
                - R_world_imu^T g                                                [m/s^2]

The stacked measurement is ``[gyr_x, gyr_y, gyr_z, acc_x, acc_y, acc_z]`` per IMU. It is
generated from the URDF, nothing is limb-specific, and the test suite holds it equal to
Pinocchio's ``getFrameVelocity`` / ``getFrameClassicalAcceleration`` for every joint kind.
"""

from __future__ import annotations

from collections import namedtuple
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin
from numba import njit

from limbtrack.manifold import FLOATING, PRISMATIC, REVOLUTE, quat_to_matrix

if TYPE_CHECKING:
    from limbtrack.limb import Limb

#: The chain as arrays, for compiled code. Index 0 of the per-joint arrays is the world.
#: kind, iq, iv (nj+1,); parent (nj+1,); R_parent_joint (nj+1, 3, 3); t_parent_joint,
#: axis (nj+1, 3); imu_joint (n_imu,); R_joint_imu (n_imu, 3, 3); t_joint_imu (n_imu, 3);
#: gravity (3,) [m/s^2] in the world frame.
ChainTable = namedtuple(
    "ChainTable",
    "kind iq iv parent R_parent_joint t_parent_joint axis imu_joint R_joint_imu t_joint_imu "
    "gravity",
)

#: Scratch arrays of the kinematics (no allocation per call): per joint Rw (nj+1, 3, 3)
#: world rotations, Rrel relative rotations, t (nj+1, 3) origins in the parent, u prismatic
#: axes in the parent; w, dw, acc (nj+1, 3) rates and accelerations; m33 (2, 3, 3), m3 (4, 3).
Scratch = namedtuple("Scratch", "Rw Rrel t u w dw acc m33 m3")


def chain_table(limb: Limb) -> ChainTable:
    """The :class:`ChainTable` of a limb (axes found from Pinocchio's motion subspaces)."""
    model = limb.model
    nj = model.njoints - 1
    R_pj = np.zeros((nj + 1, 3, 3))
    R_pj[0] = np.eye(3)
    t_pj = np.zeros((nj + 1, 3))
    axis = np.zeros((nj + 1, 3))
    data = model.createData()
    q0 = pin.neutral(model)
    for j in range(1, nj + 1):
        M = model.jointPlacements[j]
        R_pj[j] = M.rotation
        t_pj[j] = M.translation
        code = limb.kind_codes[j]
        if code in (REVOLUTE, PRISMATIC):
            jm = model.joints[j]
            v = np.zeros(model.nv)
            v[jm.idx_v] = 1.0
            pin.forwardKinematics(model, data, q0, v)
            motion = data.v[j] - data.liMi[j].actInv(data.v[model.parents[j]])
            axis[j] = motion.angular if code == REVOLUTE else motion.linear
    return ChainTable(
        kind=limb.kind_codes.copy(),
        iq=limb.iq.copy(),
        iv=limb.iv.copy(),
        parent=np.array(list(model.parents), dtype=np.int64),
        R_parent_joint=R_pj,
        t_parent_joint=t_pj,
        axis=axis,
        imu_joint=np.array([imu.parent_joint for imu in limb.imus], dtype=np.int64),
        R_joint_imu=np.array([imu.T_joint_imu.rotation for imu in limb.imus]).reshape(-1, 3, 3),
        t_joint_imu=np.array([imu.T_joint_imu.translation for imu in limb.imus]).reshape(-1, 3),
        gravity=np.asarray(limb.gravity_world, dtype=float).copy(),
    )


def scratch(chain: ChainTable) -> Scratch:
    n = chain.parent.shape[0]
    return Scratch(
        np.empty((n, 3, 3)),
        np.empty((n, 3, 3)),
        np.empty((n, 3)),
        np.empty((n, 3)),
        np.empty((n, 3)),
        np.empty((n, 3)),
        np.empty((n, 3)),
        np.empty((2, 3, 3)),
        np.empty((4, 3)),
    )


@njit(cache=True, inline="always")
def _cross(a, b, out):  # pragma: no cover - compiled
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]


@njit(cache=True, inline="always")
def _axis_rotation(axis, j, c, s, Rot):  # pragma: no cover - compiled
    """Rot = rotation by angle (cos c, sin s) about unit axis[j] (Rodrigues)."""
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


@njit(cache=True)
def orientations(chain, q, scr):  # pragma: no cover - compiled
    """Per joint at configuration q: the relative rotation ``Rrel = R_parent_joint R_j(q_j)``,
    the world rotation ``Rw``, the origin ``t`` in the parent frame and a prismatic joint's
    axis ``u`` in the parent frame, into the scratch."""
    nj = chain.parent.shape[0] - 1
    Rw, Rrel_all, t_all, u_all = scr.Rw, scr.Rrel, scr.t, scr.u
    Rot = scr.m33[1]
    Rpj = chain.R_parent_joint
    axis = chain.axis
    for i in range(3):
        for k in range(3):
            Rw[0, i, k] = 1.0 if i == k else 0.0
    for j in range(1, nj + 1):
        p = chain.parent[j]
        kind = chain.kind[j]
        Rrel = Rrel_all[j]
        for i in range(3):
            t_all[j, i] = chain.t_parent_joint[j, i]
        if kind == PRISMATIC:
            for a in range(3):
                for b in range(3):
                    Rrel[a, b] = Rpj[j, a, b]
            d = q[chain.iq[j]]
            for i in range(3):
                u_all[j, i] = (
                    Rpj[j, i, 0] * axis[j, 0]
                    + Rpj[j, i, 1] * axis[j, 1]
                    + Rpj[j, i, 2] * axis[j, 2]
                )
                t_all[j, i] += u_all[j, i] * d
        else:
            if kind == REVOLUTE:
                th = q[chain.iq[j]]
                _axis_rotation(axis, j, np.cos(th), np.sin(th), Rot)
            else:
                quat_to_matrix(q, chain.iq[j], Rot)
            for a in range(3):
                for b in range(3):
                    Rrel[a, b] = (
                        Rpj[j, a, 0] * Rot[0, b]
                        + Rpj[j, a, 1] * Rot[1, b]
                        + Rpj[j, a, 2] * Rot[2, b]
                    )
        for i in range(3):
            for k in range(3):
                Rw[j, i, k] = (
                    Rw[p, i, 0] * Rrel[0, k] + Rw[p, i, 1] * Rrel[1, k] + Rw[p, i, 2] * Rrel[2, k]
                )


@njit(cache=True)
def rates(chain, v, a, base_accel, R_ji, t_ji, scr, gravity, out):  # pragma: no cover
    """Readings (6 n_imu,) into out, for the orientations already in the scratch.

    Linear in (a, base_accel) for fixed q and v = 0; with ``gravity`` False the gravity term
    is left out (used for the Jacobian of the readings in the accelerations).
    """
    nj = chain.parent.shape[0] - 1
    Rw, Rrel_all, t_all, u_all, w, dw, acc = scr.Rw, scr.Rrel, scr.t, scr.u, scr.w, scr.dw, scr.acc
    tmp = scr.m3[0]
    tmp2 = scr.m3[1]
    u = scr.m3[2]
    for i in range(3):
        w[0, i] = 0.0
        dw[0, i] = 0.0
        acc[0, i] = 0.0
    axis = chain.axis
    for j in range(1, nj + 1):
        p = chain.parent[j]
        kind = chain.kind[j]
        Rrel = Rrel_all[j]
        t = t_all[j]
        iv = chain.iv[j]
        if kind == PRISMATIC:
            _cross(w[p], u_all[j], tmp2)
            for i in range(3):
                tmp2[i] = 2.0 * v[iv] * tmp2[i] + a[iv] * u_all[j, i]
        else:
            for i in range(3):
                tmp2[i] = 0.0
        # classical acceleration of the joint origin, parent axes
        _cross(dw[p], t, tmp)
        for i in range(3):
            tmp[i] += acc[p, i] + tmp2[i]
        _cross(w[p], t, u)
        _cross(w[p], u, tmp2)
        for i in range(3):
            tmp[i] += tmp2[i]
        for k in range(3):
            u[k] = Rrel[0, k] * w[p, 0] + Rrel[1, k] * w[p, 1] + Rrel[2, k] * w[p, 2]
            acc[j, k] = Rrel[0, k] * tmp[0] + Rrel[1, k] * tmp[1] + Rrel[2, k] * tmp[2]
            dw[j, k] = Rrel[0, k] * dw[p, 0] + Rrel[1, k] * dw[p, 1] + Rrel[2, k] * dw[p, 2]
        # u = R^T omega_p; the relative rate and acceleration in the child frame: tmp, tmp2
        if kind == REVOLUTE:
            for k in range(3):
                tmp[k] = axis[j, k] * v[iv]
                tmp2[k] = axis[j, k] * a[iv]
        elif kind == PRISMATIC:
            for k in range(3):
                tmp[k] = 0.0
                tmp2[k] = 0.0
        else:
            for k in range(3):
                tmp[k] = v[iv + k]
                tmp2[k] = a[iv + k]
            if kind == FLOATING:
                for k in range(3):
                    acc[j, k] += base_accel[k]
        for k in range(3):
            w[j, k] = u[k] + tmp[k]
            dw[j, k] += tmp2[k]
        _cross(u, tmp, tmp2)
        for k in range(3):
            dw[j, k] += tmp2[k]
    g = chain.gravity
    for m in range(chain.imu_joint.shape[0]):
        j = chain.imu_joint[m]
        _cross(dw[j], t_ji[m], tmp)
        _cross(w[j], t_ji[m], u)
        _cross(w[j], u, tmp2)
        for i in range(3):
            tmp[i] += acc[j, i] + tmp2[i]
        for k in range(3):
            gw = 0.0
            wk = 0.0
            ak = 0.0
            for i in range(3):
                wk += R_ji[m, i, k] * w[j, i]
                ak += R_ji[m, i, k] * tmp[i]
            if gravity:
                for i in range(3):
                    R_w_imu = (
                        Rw[j, i, 0] * R_ji[m, 0, k]
                        + Rw[j, i, 1] * R_ji[m, 1, k]
                        + Rw[j, i, 2] * R_ji[m, 2, k]
                    )
                    gw += R_w_imu * g[i]
            out[6 * m + k] = wk
            out[6 * m + 3 + k] = ak - gw


@njit(cache=True)
def readings(chain, q, v, a, base_accel, R_ji, t_ji, scr, out):  # pragma: no cover - compiled
    """IMU readings ``[omega_imu, f_imu]`` per IMU into out (6 n_imu,).

    Args:
        chain: the :class:`ChainTable`.
        q: configuration (nq,); v, a: tangent velocity [rad/s] and acceleration [rad/s^2]
            (nv,).
        base_accel: a floating root's classical linear acceleration in its own axes
            [m/s^2] (3,), ignored otherwise.
        R_ji, t_ji: the IMUs' placements in their joints (n_imu, 3, 3), (n_imu, 3)
            (``chain.R_joint_imu`` / ``t_joint_imu``, or a mounting being estimated).
        scr: :class:`Scratch`.
    """
    orientations(chain, q, scr)
    rates(chain, v, a, base_accel, R_ji, t_ji, scr, True, out)


class CompiledModel:
    """The compiled observation model, callable from Python: ``h(q, v, a, base_accel)``.

    Same readings as :class:`limbtrack.measurement.MeasurementModel` (Pinocchio) to
    rounding, about ten times cheaper per call; used where the model is evaluated many
    times from Python (start-up, observability).
    """

    def __init__(self, limb: Limb) -> None:
        self.limb = limb
        self.chain = chain_table(limb)
        self._scratch = scratch(self.chain)
        self._zero3 = np.zeros(3)

    @property
    def size(self) -> int:
        """Length of the measurement vector: 6 per IMU."""
        return 6 * len(self.limb.imus)

    def __call__(
        self,
        q: np.ndarray,
        v: np.ndarray,
        a: np.ndarray,
        base_accel: np.ndarray | None = None,
    ) -> np.ndarray:
        """Readings (6 n_imu,) at configuration q (nq,), rates v and accelerations a (nv,)."""
        c = self.chain
        out = np.empty(self.size)
        readings(
            c,
            np.ascontiguousarray(q, dtype=float),
            np.ascontiguousarray(v, dtype=float),
            np.ascontiguousarray(a, dtype=float),
            self._zero3 if base_accel is None else np.ascontiguousarray(base_accel, float),
            c.R_joint_imu,
            c.t_joint_imu,
            self._scratch,
            out,
        )
        return out
