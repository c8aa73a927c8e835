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

import math
from collections import namedtuple
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin
from numba import njit

from limbtrack.manifold import FLOATING, PRISMATIC, REVOLUTE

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
    axis ``u`` in the parent frame, into the scratch.

    (Written with scalars and whole-array indices: views of the scratch inside this loop
    cost more than the arithmetic.)"""
    nj = chain.parent.shape[0] - 1
    Rw, Rr, t_all, u_all = scr.Rw, scr.Rrel, scr.t, scr.u
    Rot = scr.m33
    Rpj = chain.R_parent_joint
    tpj = chain.t_parent_joint
    axis = chain.axis
    parent, kinds, iq = chain.parent, chain.kind, chain.iq
    for i in range(3):
        for k in range(3):
            Rw[0, i, k] = 1.0 if i == k else 0.0
    for j in range(1, nj + 1):
        p = parent[j]
        kind = kinds[j]
        for i in range(3):
            t_all[j, i] = tpj[j, i]
        if kind == PRISMATIC:
            for a in range(3):
                for b in range(3):
                    Rr[j, a, b] = Rpj[j, a, b]
            d = q[iq[j]]
            for i in range(3):
                u_all[j, i] = (
                    Rpj[j, i, 0] * axis[j, 0]
                    + Rpj[j, i, 1] * axis[j, 1]
                    + Rpj[j, i, 2] * axis[j, 2]
                )
                t_all[j, i] += u_all[j, i] * d
        else:
            if kind == REVOLUTE:
                th = q[iq[j]]
                c = math.cos(th)
                s_ = math.sin(th)
                kx, ky, kz = axis[j, 0], axis[j, 1], axis[j, 2]
                v = 1.0 - c
                Rot[0, 0, 0] = c + kx * kx * v
                Rot[0, 0, 1] = kx * ky * v - kz * s_
                Rot[0, 0, 2] = kx * kz * v + ky * s_
                Rot[0, 1, 0] = ky * kx * v + kz * s_
                Rot[0, 1, 1] = c + ky * ky * v
                Rot[0, 1, 2] = ky * kz * v - kx * s_
                Rot[0, 2, 0] = kz * kx * v - ky * s_
                Rot[0, 2, 1] = kz * ky * v + kx * s_
                Rot[0, 2, 2] = c + kz * kz * v
            else:
                i0 = iq[j]
                x, y, z, w = q[i0], q[i0 + 1], q[i0 + 2], q[i0 + 3]
                Rot[0, 0, 0] = 1.0 - 2.0 * (y * y + z * z)
                Rot[0, 0, 1] = 2.0 * (x * y - z * w)
                Rot[0, 0, 2] = 2.0 * (x * z + y * w)
                Rot[0, 1, 0] = 2.0 * (x * y + z * w)
                Rot[0, 1, 1] = 1.0 - 2.0 * (x * x + z * z)
                Rot[0, 1, 2] = 2.0 * (y * z - x * w)
                Rot[0, 2, 0] = 2.0 * (x * z - y * w)
                Rot[0, 2, 1] = 2.0 * (y * z + x * w)
                Rot[0, 2, 2] = 1.0 - 2.0 * (x * x + y * y)
            for a in range(3):
                for b in range(3):
                    Rr[j, a, b] = (
                        Rpj[j, a, 0] * Rot[0, 0, b]
                        + Rpj[j, a, 1] * Rot[0, 1, b]
                        + Rpj[j, a, 2] * Rot[0, 2, b]
                    )
        for i in range(3):
            for k in range(3):
                Rw[j, i, k] = (
                    Rw[p, i, 0] * Rr[j, 0, k]
                    + Rw[p, i, 1] * Rr[j, 1, k]
                    + Rw[p, i, 2] * Rr[j, 2, k]
                )


@njit(cache=True, inline="always")
def _point_acceleration(acc, w, dw, j, tx, ty, tz):  # pragma: no cover - compiled
    """Classical acceleration of the point t of body j, in j's axes:
    ``a_j + domega_j x t + omega_j x (omega_j x t)``."""
    wx, wy, wz = w[j, 0], w[j, 1], w[j, 2]
    ax_, ay_, az_ = dw[j, 0], dw[j, 1], dw[j, 2]
    cx = wy * tz - wz * ty
    cy = wz * tx - wx * tz
    cz = wx * ty - wy * tx
    return (
        acc[j, 0] + (ay_ * tz - az_ * ty) + (wy * cz - wz * cy),
        acc[j, 1] + (az_ * tx - ax_ * tz) + (wz * cx - wx * cz),
        acc[j, 2] + (ax_ * ty - ay_ * tx) + (wx * cy - wy * cx),
    )


@njit(cache=True)
def rates(
    chain, v, vo, a, ao, base_accel, bo, R_ji, t_ji, scr, gravity, out
):  # pragma: no cover - compiled
    """Readings (6 n_imu,) into out, for the orientations already in the scratch.

    The rates are ``v[vo:vo + nv]``, the accelerations ``a[ao:ao + nv]`` and a floating
    root's acceleration ``base_accel[bo:bo + 3]`` (offsets into whole vectors rather than
    slices, and scalars rather than views: views cost compiled code more than the
    arithmetic). Linear in (a, base_accel) for fixed q and v = 0; with ``gravity`` False
    the gravity term is left out (used for the Jacobian of the readings in the
    accelerations).
    """
    nj = chain.parent.shape[0] - 1
    Rw, Rr, t_all, u_all, w, dw, acc = scr.Rw, scr.Rrel, scr.t, scr.u, scr.w, scr.dw, scr.acc
    axis = chain.axis
    parent, kinds, ivs, imu_joint, g = (
        chain.parent,
        chain.kind,
        chain.iv,
        chain.imu_joint,
        chain.gravity,
    )
    for i in range(3):
        w[0, i] = 0.0
        dw[0, i] = 0.0
        acc[0, i] = 0.0
    for j in range(1, nj + 1):
        p = parent[j]
        kind = kinds[j]
        iv = ivs[j]
        wx, wy, wz = w[p, 0], w[p, 1], w[p, 2]
        ax_, ay_, az_ = dw[p, 0], dw[p, 1], dw[p, 2]
        # classical acceleration of the joint origin, parent axes
        # [+ 2 omega_p x u dq + u ddq for a prismatic joint]
        ox, oy, oz = _point_acceleration(acc, w, dw, p, t_all[j, 0], t_all[j, 1], t_all[j, 2])
        if kind == PRISMATIC:
            ux, uy, uz = u_all[j, 0], u_all[j, 1], u_all[j, 2]
            dd = v[vo + iv]
            ddd = a[ao + iv]
            ox += 2.0 * dd * (wy * uz - wz * uy) + ddd * ux
            oy += 2.0 * dd * (wz * ux - wx * uz) + ddd * uy
            oz += 2.0 * dd * (wx * uy - wy * ux) + ddd * uz
        # into the child frame: R^T
        px = Rr[j, 0, 0] * wx + Rr[j, 1, 0] * wy + Rr[j, 2, 0] * wz
        py = Rr[j, 0, 1] * wx + Rr[j, 1, 1] * wy + Rr[j, 2, 1] * wz
        pz = Rr[j, 0, 2] * wx + Rr[j, 1, 2] * wy + Rr[j, 2, 2] * wz
        acc[j, 0] = Rr[j, 0, 0] * ox + Rr[j, 1, 0] * oy + Rr[j, 2, 0] * oz
        acc[j, 1] = Rr[j, 0, 1] * ox + Rr[j, 1, 1] * oy + Rr[j, 2, 1] * oz
        acc[j, 2] = Rr[j, 0, 2] * ox + Rr[j, 1, 2] * oy + Rr[j, 2, 2] * oz
        ex = Rr[j, 0, 0] * ax_ + Rr[j, 1, 0] * ay_ + Rr[j, 2, 0] * az_
        ey = Rr[j, 0, 1] * ax_ + Rr[j, 1, 1] * ay_ + Rr[j, 2, 1] * az_
        ez = Rr[j, 0, 2] * ax_ + Rr[j, 1, 2] * ay_ + Rr[j, 2, 2] * az_
        # relative rate r and acceleration s in the child frame
        if kind == REVOLUTE:
            qd = v[vo + iv]
            qdd = a[ao + iv]
            rx, ry, rz = axis[j, 0] * qd, axis[j, 1] * qd, axis[j, 2] * qd
            sx, sy, sz = axis[j, 0] * qdd, axis[j, 1] * qdd, axis[j, 2] * qdd
        elif kind == PRISMATIC:
            rx = ry = rz = 0.0
            sx = sy = sz = 0.0
        else:
            rx, ry, rz = v[vo + iv], v[vo + iv + 1], v[vo + iv + 2]
            sx, sy, sz = a[ao + iv], a[ao + iv + 1], a[ao + iv + 2]
            if kind == FLOATING:
                acc[j, 0] += base_accel[bo]
                acc[j, 1] += base_accel[bo + 1]
                acc[j, 2] += base_accel[bo + 2]
        w[j, 0] = px + rx
        w[j, 1] = py + ry
        w[j, 2] = pz + rz
        dw[j, 0] = ex + sx + (py * rz - pz * ry)
        dw[j, 1] = ey + sy + (pz * rx - px * rz)
        dw[j, 2] = ez + sz + (px * ry - py * rx)
    for m in range(imu_joint.shape[0]):
        j = imu_joint[m]
        wx, wy, wz = w[j, 0], w[j, 1], w[j, 2]
        ox, oy, oz = _point_acceleration(acc, w, dw, j, t_ji[m, 0], t_ji[m, 1], t_ji[m, 2])
        if gravity:
            # gravity in the joint frame: Rw^T g
            gx = Rw[j, 0, 0] * g[0] + Rw[j, 1, 0] * g[1] + Rw[j, 2, 0] * g[2]
            gy = Rw[j, 0, 1] * g[0] + Rw[j, 1, 1] * g[1] + Rw[j, 2, 1] * g[2]
            gz = Rw[j, 0, 2] * g[0] + Rw[j, 1, 2] * g[1] + Rw[j, 2, 2] * g[2]
            ox -= gx
            oy -= gy
            oz -= gz
        for k in range(3):
            out[6 * m + k] = R_ji[m, 0, k] * wx + R_ji[m, 1, k] * wy + R_ji[m, 2, k] * wz
            out[6 * m + 3 + k] = R_ji[m, 0, k] * ox + R_ji[m, 1, k] * oy + R_ji[m, 2, k] * oz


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
    rates(chain, v, 0, a, 0, base_accel, 0, R_ji, t_ji, scr, True, out)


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

    def jacobian(
        self, q: np.ndarray, v: np.ndarray, a: np.ndarray, eps: float = 1e-6
    ) -> np.ndarray:
        """d h / d [dq, v, a] by central differences in the tangent, shape (6 n_imu, 3 nv)."""
        from limbtrack.measurement import tangent_jacobian

        return tangent_jacobian(self, q, v, a, eps)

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
