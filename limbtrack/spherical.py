"""Three intersecting hinges are one rotation: a shoulder or hip triple estimated on SO(3).

Human models write a shoulder or a hip as three revolute joints whose axes meet in one
point (the ISB sequences, example-robot-data's human, the shipped ``arm`` and ``leg``).
Kinematically that is a ball joint; the three angles are a coordinate chart of its rotation,
singular where two axes line up (gimbal lock). A process model of "smooth angles" in that
chart is a statement about the chart, not about the limb: near gimbal lock it calls the
physical motion improbable, and since a turn of the whole limb about gravity changes no
reading, the filter then learns the heading from the chart alone (measured: a shoulder
moving smoothly in SO(3) with its abduction at 50-78 deg, tracked in the three angles,
heading 2-4 deg off at a std of 0.5 deg, 6-34 % of the errors within 2 std). So the
estimator tracks such a triple as the rotation it is (:meth:`SphericalGroup`), with the
body rate and acceleration of the segment as its rates, and reports the three angles the
URDF names, decomposed from the rotation, with their covariance mapped from the rotation's.

A triple is one rotation when (:func:`find_groups`): the three are 1-DoF revolute joints in
series, the second and third placed with no translation, nothing else hangs on the two
links between them (no joint, no IMU), and the axes, written in the first joint's frame,
make a Davenport sequence: ``b1 . b2 = 0`` and ``b2 . b3 = 0`` (then every rotation has
angles, as for every Cardan or Euler sequence). With ``R = Rot(b1, t1) Rot(b2, t2) Rot(b3,
t3)`` the rotation of the ball joint placed where the first hinge is (:meth:`rotation`):

* the angles (Shuster & Markley, "Generalization of Euler angles", 2003): with ``b1 = cos l
  b3 + sin l (b2 x b3)``, ``b1^T R b3 = cos(t2 - l)`` gives t2 (two branches), then t1 turns
  ``Rot(b2, t2) b3`` into ``R b3`` about b1 and t3 turns b2 into
  ``Rot(b2, -t2) Rot(b1, -t1) R b2`` about b3 (:func:`decompose`);
* the error: a turn e in the first joint's frame (the filter's error, ``exp(e) R``) is
  ``e = M dt`` with ``M = [b1, Rot(b1, t1) b2, Rot(b1, t1) Rot(b2, t2) b3]``
  (:func:`jacobian`), so the angles' covariance is ``M^-1 P M^-T``; at gimbal lock M is
  singular and the two aligned angles' std grows without bound, as it must (only their sum
  or difference is defined there);
* the rates: ``M dt/dt = R w`` with w the body rate, and ``M d2t/dt2 = R dw/dt - (dM/dt)
  dt/dt``.

The URDF's limits of the three angles are not enforced on the rotation (they bound a chart,
and a truth beyond them then gave confident errors). They choose between the two sets of
angles every rotation has (``(t1 + pi, 2 l - t2, t3 + pi)`` is the same rotation): the set
within them, and where both are or neither, the one nearest the previous row's.
"""

from __future__ import annotations

import math
import os
from collections.abc import Collection, Sequence
from dataclasses import dataclass

import numpy as np
from numba import njit

from limbtrack.kinematics import _axis_rotation

#: Largest |b . b'| of two axes taken as perpendicular, and largest translation [m] of a
#: placement taken as none.
PERPENDICULAR = 1e-9
NO_TRANSLATION = 1e-12


@dataclass(frozen=True)
class SphericalGroup:
    """Three revolute joints whose axes meet: one rotation in the estimator.

    Attributes:
        name: the rotation's name in the estimator's model: the three joints' common prefix
            (``shoulder`` of ``shoulder_flexion``, ``shoulder_abduction``,
            ``shoulder_rotation``), or ``"a+b+c"`` when there is none or it is taken.
        names: the URDF joints, in chain order.
        axes: b1, b2, b3 as rows, unit vectors in the first joint's frame, shape (3, 3).
        C: the fixed rotation from the ball joint's frame to the third joint's child frame
            (the placements of the second and third joints), shape (3, 3).
        lower, upper: the URDF limits of the three angles [rad] (infinite where none).
    """

    name: str
    names: tuple[str, str, str]
    axes: np.ndarray
    C: np.ndarray
    lower: np.ndarray
    upper: np.ndarray

    @property
    def middle(self) -> np.ndarray:
        """Middle of each angle's range ([rad]; 0 where a limit is missing)."""
        mid = 0.5 * (self.lower + self.upper)
        return np.where(np.isfinite(mid), mid, 0.0)

    def rotation(self, angles: Sequence[float]) -> np.ndarray:
        """``R = Rot(b1, t1) Rot(b2, t2) Rot(b3, t3)`` (3, 3) of three angles [rad]."""
        R = np.empty((3, 3))
        _rotation(self.axes, np.asarray(angles, dtype=float), R)
        return R

    def angles(self, R: np.ndarray, near: Sequence[float] | None = None) -> np.ndarray:
        """The three angles [rad] of the rotation R (3, 3), the branch nearest ``near``
        (default: within the limits, nearest their middle)."""
        out = np.empty((1, 3))
        start = self.middle if near is None else np.asarray(near, dtype=float)
        decompose(self.axes, np.asarray(R, float)[None], start, self.lower, self.upper, out)
        return out[0]

    def jacobian(self, angles: Sequence[float]) -> np.ndarray:
        """M (3, 3): a change of the angles dt [rad] turns the rotation by ``e = M dt`` in
        the first joint's frame (``R(t + dt) = exp(e) R(t)``)."""
        M = np.empty((3, 3))
        jacobian(self.axes, np.asarray(angles, dtype=float), M)
        return M


def group_name(names: Sequence[str], taken: Collection[str]) -> str:
    """The name of a triple's rotation (see :attr:`SphericalGroup.name`)."""
    prefix = os.path.commonprefix(list(names)).rstrip("_-. ")
    return prefix if prefix and prefix not in taken else "+".join(names)


def find_groups(model, joint_kinds: Sequence[str], imu_joints: Sequence[int]) -> list[tuple]:
    """The spherical triples of a Pinocchio model (see the module docstring).

    Args:
        model: the reduced Pinocchio model (tracked joints only).
        joint_kinds: limbtrack's kind of every joint 1..njoints-1.
        imu_joints: the joint each IMU frame hangs on.

    Returns:
        Per triple (first joint index j, axes (3, 3), C (3, 3)); joints j, j+1, j+2.
    """
    import pinocchio as pin

    children: dict[int, list[int]] = {}
    for j in range(1, model.njoints):
        children.setdefault(model.parents[j], []).append(j)
    out: list[tuple] = []
    j = 1
    while j + 2 < model.njoints:
        triple = (j, j + 1, j + 2)
        kinds_ok = all(joint_kinds[i - 1] in ("revolute", "continuous") for i in triple)
        chained = model.parents[j + 1] == j and model.parents[j + 2] == j + 1
        alone = children.get(j) == [j + 1] and children.get(j + 1) == [j + 2]
        bare = j not in imu_joints and j + 1 not in imu_joints
        placed = all(
            np.abs(model.jointPlacements[i].translation).max() <= NO_TRANSLATION
            for i in (j + 1, j + 2)
        )
        if not (kinds_ok and chained and alone and bare and placed):
            j += 1
            continue
        axes = []
        for i in triple:
            data = model.createData()
            v = np.zeros(model.nv)
            v[model.joints[i].idx_v] = 1.0
            q0 = pin.neutral(model)
            pin.forwardKinematics(model, data, q0, v)
            motion = data.v[i] - data.liMi[i].actInv(data.v[model.parents[i]])
            axes.append(np.asarray(motion.angular, dtype=float))
        C2 = model.jointPlacements[j + 1].rotation
        C3 = model.jointPlacements[j + 2].rotation
        b = np.array([axes[0], C2 @ axes[1], C2 @ C3 @ axes[2]])
        b /= np.linalg.norm(b, axis=1, keepdims=True)
        davenport = abs(b[0] @ b[1]) <= PERPENDICULAR and abs(b[1] @ b[2]) <= PERPENDICULAR
        if not davenport:
            j += 1
            continue
        out.append((j, b, C2 @ C3))
        j += 3
    return out


# ---------------------------------------------------------------------- compiled parts
@njit(cache=True)
def _rotation(b, t, R):  # pragma: no cover - compiled
    """R = Rot(b1, t1) Rot(b2, t2) Rot(b3, t3)."""
    A = np.empty((3, 3))
    B = np.empty((3, 3))
    _axis_rotation(b, 0, math.cos(t[0]), math.sin(t[0]), R)
    for k in range(1, 3):
        _axis_rotation(b, k, math.cos(t[k]), math.sin(t[k]), A)
        for r in range(3):
            for c in range(3):
                B[r, c] = R[r, 0] * A[0, c] + R[r, 1] * A[1, c] + R[r, 2] * A[2, c]
        R[:, :] = B


@njit(cache=True)
def jacobian(b, t, M):  # pragma: no cover - compiled
    """M (3, 3), columns b1, Rot(b1, t1) b2, Rot(b1, t1) Rot(b2, t2) b3."""
    R1 = np.empty((3, 3))
    R2 = np.empty((3, 3))
    _axis_rotation(b, 0, math.cos(t[0]), math.sin(t[0]), R1)
    _axis_rotation(b, 1, math.cos(t[1]), math.sin(t[1]), R2)
    for r in range(3):
        M[r, 0] = b[0, r]
        M[r, 1] = R1[r, 0] * b[1, 0] + R1[r, 1] * b[1, 1] + R1[r, 2] * b[1, 2]
    u = np.empty(3)
    for r in range(3):
        u[r] = R2[r, 0] * b[2, 0] + R2[r, 1] * b[2, 1] + R2[r, 2] * b[2, 2]
    for r in range(3):
        M[r, 2] = R1[r, 0] * u[0] + R1[r, 1] * u[1] + R1[r, 2] * u[2]


@njit(cache=True, inline="always")
def _wrap_near(angle, target):  # pragma: no cover - compiled
    """The angle a whole number of turns from ``angle`` nearest ``target``."""
    return target + (angle - target + math.pi) % (2.0 * math.pi) - math.pi


@njit(cache=True)
def _branch(b, R, t2, t1_hint, out):  # pragma: no cover - compiled
    """t1 and t3 of R given t2 (t1 = t1_hint where b1 and Rot(b2, t2) b3 line up)."""
    A = np.empty((3, 3))
    _axis_rotation(b, 1, math.cos(t2), math.sin(t2), A)
    u = np.empty(3)
    w = np.empty(3)
    for r in range(3):
        u[r] = A[r, 0] * b[2, 0] + A[r, 1] * b[2, 1] + A[r, 2] * b[2, 2]
        w[r] = R[r, 0] * b[2, 0] + R[r, 1] * b[2, 1] + R[r, 2] * b[2, 2]
    bu = b[0, 0] * u[0] + b[0, 1] * u[1] + b[0, 2] * u[2]
    bw = b[0, 0] * w[0] + b[0, 1] * w[1] + b[0, 2] * w[2]
    for r in range(3):
        u[r] -= bu * b[0, r]
        w[r] -= bw * b[0, r]
    nu = math.sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2])
    nw = math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    if nu < 1e-9 or nw < 1e-9:
        t1 = t1_hint  # gimbal lock: only t1 + t3 (or t1 - t3) is defined
    else:
        cx = u[1] * w[2] - u[2] * w[1]
        cy = u[2] * w[0] - u[0] * w[2]
        cz = u[0] * w[1] - u[1] * w[0]
        t1 = math.atan2(
            b[0, 0] * cx + b[0, 1] * cy + b[0, 2] * cz, u[0] * w[0] + u[1] * w[1] + u[2] * w[2]
        )
    # M3 = Rot(b2, -t2) Rot(b1, -t1) R; t3 turns b2 into M3 b2 about b3
    B1 = np.empty((3, 3))
    _axis_rotation(b, 0, math.cos(-t1), math.sin(-t1), B1)
    _axis_rotation(b, 1, math.cos(-t2), math.sin(-t2), A)
    e = np.empty(3)
    f = np.empty(3)
    for r in range(3):
        e[r] = R[r, 0] * b[1, 0] + R[r, 1] * b[1, 1] + R[r, 2] * b[1, 2]
    for r in range(3):
        f[r] = B1[r, 0] * e[0] + B1[r, 1] * e[1] + B1[r, 2] * e[2]
    for r in range(3):
        e[r] = A[r, 0] * f[0] + A[r, 1] * f[1] + A[r, 2] * f[2]
    cx = b[1, 1] * e[2] - b[1, 2] * e[1]
    cy = b[1, 2] * e[0] - b[1, 0] * e[2]
    cz = b[1, 0] * e[1] - b[1, 1] * e[0]
    t3 = math.atan2(
        b[2, 0] * cx + b[2, 1] * cy + b[2, 2] * cz,
        b[1, 0] * e[0] + b[1, 1] * e[1] + b[1, 2] * e[2],
    )
    out[0] = t1
    out[1] = t2
    out[2] = t3


@njit(cache=True)
def decompose(b, Rs, start, lower, upper, out):  # pragma: no cover - compiled
    """The angles (N, 3) [rad] of the rotations Rs (N, 3, 3), row by row: of the two
    branches (the same rotation), the one with fewer angles outside [lower, upper] (a turn
    apart counting as the same angle), then the one nearest the previous row (the first
    row: ``start``), each angle wrapped to the turn nearest the previous row's."""
    # b1 = cos(l) b3 + sin(l) (b2 x b3)
    c23 = np.empty(3)
    c23[0] = b[1, 1] * b[2, 2] - b[1, 2] * b[2, 1]
    c23[1] = b[1, 2] * b[2, 0] - b[1, 0] * b[2, 2]
    c23[2] = b[1, 0] * b[2, 1] - b[1, 1] * b[2, 0]
    lam = math.atan2(
        b[0, 0] * c23[0] + b[0, 1] * c23[1] + b[0, 2] * c23[2],
        b[0, 0] * b[2, 0] + b[0, 1] * b[2, 1] + b[0, 2] * b[2, 2],
    )
    prev = start.copy()
    cand = np.empty((2, 3))
    for k in range(Rs.shape[0]):
        R = Rs[k]
        s = 0.0
        for r in range(3):
            s += b[0, r] * (R[r, 0] * b[2, 0] + R[r, 1] * b[2, 1] + R[r, 2] * b[2, 2])
        s = min(1.0, max(-1.0, s))
        a = math.acos(s)
        _branch(b, R, lam + a, prev[0], cand[0])
        _branch(b, R, lam - a, prev[0], cand[1])
        best, best_score = 0, 1e300
        for i in range(2):
            outside = 0
            dist = 0.0
            for c in range(3):
                cand[i, c] = _wrap_near(cand[i, c], prev[c])
                if upper[c] - lower[c] < 2.0 * math.pi:
                    mid = 0.5 * (lower[c] + upper[c])
                    a = _wrap_near(cand[i, c], mid)
                    if a < lower[c] or a > upper[c]:
                        outside += 1
                dist += (cand[i, c] - prev[c]) ** 2
            score = dist + 1e6 * outside
            if score < best_score:
                best, best_score = i, score
        for c in range(3):
            out[k, c] = cand[best, c]
            prev[c] = cand[best, c]


@njit(cache=True)
def _inverse3(M, out):  # pragma: no cover - compiled
    """out = M^-1 (3, 3) by the adjugate; all entries inf where M is singular."""
    det = (
        M[0, 0] * (M[1, 1] * M[2, 2] - M[1, 2] * M[2, 1])
        - M[0, 1] * (M[1, 0] * M[2, 2] - M[1, 2] * M[2, 0])
        + M[0, 2] * (M[1, 0] * M[2, 1] - M[1, 1] * M[2, 0])
    )
    if abs(det) < 1e-12:
        out[:, :] = np.inf
        return
    for r in range(3):
        for c in range(3):
            r1, r2 = (c + 1) % 3, (c + 2) % 3
            c1, c2 = (r + 1) % 3, (r + 2) % 3
            out[r, c] = (M[r1, c1] * M[r2, c2] - M[r1, c2] * M[r2, c1]) / det


@njit(cache=True)
def to_angles(  # pragma: no cover - compiled
    b, Rs, w, dw, cov_e, cov_w, start, lower, upper, angles, rates, accels, var, var_rate
):
    """Per row of a ball joint's rotation Rs (N, 3, 3), body rate w and acceleration dw
    (N, 3), error covariance cov_e and rate covariance cov_w (N, 3, 3): the three angles
    (:func:`decompose`), their rates and accelerations and the variances of the angles and
    rates, ``diag(M^-1 C M^-T)`` (inf at gimbal lock), into the (N, 3) outputs."""
    decompose(b, Rs, start, lower, upper, angles)
    M = np.empty((3, 3))
    Mi = np.empty((3, 3))
    u = np.empty(3)
    for k in range(Rs.shape[0]):
        jacobian(b, angles[k], M)
        _inverse3(M, Mi)
        R = Rs[k]
        for r in range(3):  # the rate in the first joint's frame
            u[r] = R[r, 0] * w[k, 0] + R[r, 1] * w[k, 1] + R[r, 2] * w[k, 2]
        for r in range(3):
            rates[k, r] = Mi[r, 0] * u[0] + Mi[r, 1] * u[1] + Mi[r, 2] * u[2]
        # dM/dt dt/dt = t2' (t1' m1 x m2) + t3' ((t1' m1 + t2' m2) x m3)
        t1, t2, t3 = rates[k, 0], rates[k, 1], rates[k, 2]
        ax, ay, az = M[0, 0] * t1, M[1, 0] * t1, M[2, 0] * t1
        bx, by, bz = ax + M[0, 1] * t2, ay + M[1, 1] * t2, az + M[2, 1] * t2
        e0 = t2 * (ay * M[2, 1] - az * M[1, 1]) + t3 * (by * M[2, 2] - bz * M[1, 2])
        e1 = t2 * (az * M[0, 1] - ax * M[2, 1]) + t3 * (bz * M[0, 2] - bx * M[2, 2])
        e2 = t2 * (ax * M[1, 1] - ay * M[0, 1]) + t3 * (bx * M[1, 2] - by * M[0, 2])
        for r in range(3):
            u[r] = R[r, 0] * dw[k, 0] + R[r, 1] * dw[k, 1] + R[r, 2] * dw[k, 2]
        u[0] -= e0
        u[1] -= e1
        u[2] -= e2
        for r in range(3):
            accels[k, r] = Mi[r, 0] * u[0] + Mi[r, 1] * u[1] + Mi[r, 2] * u[2]
        for r in range(3):
            s_e = 0.0
            s_w = 0.0
            for a in range(3):
                # rows of M^-1 R for the rate covariance (in the body's axes)
                ga = Mi[r, 0] * R[0, a] + Mi[r, 1] * R[1, a] + Mi[r, 2] * R[2, a]
                for c in range(3):
                    gc = Mi[r, 0] * R[0, c] + Mi[r, 1] * R[1, c] + Mi[r, 2] * R[2, c]
                    s_e += Mi[r, a] * cov_e[k, a, c] * Mi[r, c]
                    s_w += ga * cov_w[k, a, c] * gc
            var[k, r] = s_e
            var_rate[k, r] = s_w


def body_motion(
    group: SphericalGroup, angles: np.ndarray, rates: np.ndarray, accels: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The ball joint's rotations (N, 3, 3), body rates and accelerations (N, 3) of the
    three angles' motion (N, 3 each): ``w = R^T M dt/dt``, ``dw = R^T (M d2t/dt2 + (dM/dt)
    dt/dt)``."""
    n = len(angles)
    Rs = np.empty((n, 3, 3))
    w = np.empty((n, 3))
    dw = np.empty((n, 3))
    for k in range(n):
        R = group.rotation(angles[k])
        M = group.jacobian(angles[k])
        t1, t2, t3 = rates[k]
        m1, m2, m3 = M[:, 0], M[:, 1], M[:, 2]
        dM = t2 * np.cross(t1 * m1, m2) + t3 * np.cross(t1 * m1 + t2 * m2, m3)
        Rs[k] = R
        w[k] = R.T @ (M @ rates[k])
        dw[k] = R.T @ (M @ accels[k] + dM)
    return Rs, w, dw


class Charts:
    """Between a limb's URDF joints and the estimator's model of it (:meth:`Limb.estimation`).

    Configurations, rates and variances of the estimator's state become the URDF joints'
    (:meth:`to_user`), and the URDF joints' become the estimator's (:meth:`to_estimator`).
    The spherical triples' angles continue the branch of the last row converted
    (:attr:`last_angles`), so that a recording converted chunk by chunk is continuous.

    Args:
        user: the limb as the user gave it.
    """

    def __init__(self, user) -> None:  # user: Limb (import cycle)
        self.user = user
        self.est = user.estimation()
        est_index = {j.name: j for j in self.est.joints}
        user_index = {j.name: j for j in user.joints}
        #: per group: (group, the estimator's ball joint, the URDF joints)
        self.groups = [
            (g, est_index[g.name], [user_index[n] for n in g.names]) for g in user.spherical
        ]
        grouped = {n for g in user.spherical for n in g.names}
        #: (user joint, estimator joint) of every joint tracked as it is
        self.same = [(j, est_index[j.name]) for j in user.joints if j.name not in grouped]
        #: the angles of each group at the last row converted, or None before any
        self.last_angles: list[np.ndarray | None] = [None] * len(self.groups)

    @property
    def identity(self) -> bool:
        """True when the estimator tracks the URDF's joints as they are."""
        return not self.groups

    def reset(self) -> None:
        """Forget the last angles: the next conversion starts a recording."""
        self.last_angles = [None] * len(self.groups)

    def to_estimator(
        self, q: np.ndarray, v: np.ndarray | None = None, a: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The estimator's configurations (N, nq_e), body rates and accelerations (N, nv_e)
        of the URDF joints' (N, nq), (N, nv) (v, a default zero)."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        n = len(q)
        v = np.zeros((n, self.user.nv)) if v is None else np.atleast_2d(np.asarray(v, float))
        a = np.zeros((n, self.user.nv)) if a is None else np.atleast_2d(np.asarray(a, float))
        qe = np.tile(self.est.neutral(), (n, 1))
        ve, ae = np.zeros((n, self.est.nv)), np.zeros((n, self.est.nv))
        for ju, je in self.same:
            qe[:, je.idx_q : je.idx_q + je.nq] = q[:, ju.idx_q : ju.idx_q + ju.nq]
            ve[:, je.idx_v : je.idx_v + je.nv] = v[:, ju.idx_v : ju.idx_v + ju.nv]
            ae[:, je.idx_v : je.idx_v + je.nv] = a[:, ju.idx_v : ju.idx_v + ju.nv]
        import pinocchio as pin

        for g, je, trio in self.groups:
            iq = [j.idx_q for j in trio]
            iv = [j.idx_v for j in trio]
            Rs, w, dw = body_motion(g, q[:, iq], v[:, iv], a[:, iv])
            for k in range(n):
                qe[k, je.idx_q : je.idx_q + 4] = pin.Quaternion(Rs[k]).coeffs()
            ve[:, je.idx_v : je.idx_v + 3] = w
            ae[:, je.idx_v : je.idx_v + 3] = dw
        return qe, ve, ae

    def angle_covariance(
        self, group: int, angles: Sequence[float], angle_cov: np.ndarray
    ) -> np.ndarray:
        """The estimator's error covariance (3, 3) [rad^2] of group ``group`` at its three
        angles [rad] for a covariance of the angles (3, 3): ``M C M^T``."""
        M = self.groups[group][0].jacobian(angles)
        return M @ np.asarray(angle_cov, dtype=float) @ M.T

    def to_user(
        self,
        q: np.ndarray,
        v: np.ndarray,
        a: np.ndarray,
        var_q: np.ndarray,
        var_v: np.ndarray,
        cov_q: np.ndarray | None = None,
        cov_v: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The URDF joints' configurations, rates, accelerations and variances of the
        estimator's.

        Args:
            q: (N, nq_e); v, a: (N, nv_e) body rates and accelerations.
            var_q, var_v: the tangent variances (N, nv_e) of the configuration and rates.
            cov_q, cov_v: per group its error's and rate's covariance (N, n_groups, 3, 3)
                (default: diagonal, from var_q and var_v).

        Returns:
            q (N, nq), v, a, var_q, var_v (N, nv) of the URDF joints.
        """
        n = len(q)
        nq, nv = self.user.nq, self.user.nv
        qu, vu, au = np.zeros((n, nq)), np.zeros((n, nv)), np.zeros((n, nv))
        var_qu, var_vu = np.zeros((n, nv)), np.zeros((n, nv))
        for ju, je in self.same:
            qu[:, ju.idx_q : ju.idx_q + ju.nq] = q[:, je.idx_q : je.idx_q + je.nq]
            for dst, src in ((vu, v), (au, a), (var_qu, var_q), (var_vu, var_v)):
                dst[:, ju.idx_v : ju.idx_v + ju.nv] = src[:, je.idx_v : je.idx_v + je.nv]
        from limbtrack.simulate import _rotations

        for i, (g, je, trio) in enumerate(self.groups):
            b = slice(je.idx_v, je.idx_v + 3)
            Rs = _rotations(np.ascontiguousarray(q[:, je.idx_q : je.idx_q + 4]))
            ce = np.zeros((n, 3, 3)) if cov_q is None else np.ascontiguousarray(cov_q[:, i])
            cw = np.zeros((n, 3, 3)) if cov_v is None else np.ascontiguousarray(cov_v[:, i])
            if cov_q is None:
                ce[:, [0, 1, 2], [0, 1, 2]] = var_q[:, b]
            if cov_v is None:
                cw[:, [0, 1, 2], [0, 1, 2]] = var_v[:, b]
            start = self.last_angles[i]
            start = g.middle if start is None else start
            out = [np.empty((n, 3)) for _ in range(5)]
            to_angles(
                g.axes,
                Rs,
                np.ascontiguousarray(v[:, b]),
                np.ascontiguousarray(a[:, b]),
                ce,
                cw,
                np.asarray(start, dtype=float),
                np.where(np.isfinite(g.lower), g.lower, -1e300),
                np.where(np.isfinite(g.upper), g.upper, 1e300),
                *out,
            )
            angles, rates, accels, var, var_rate = out
            if n:
                self.last_angles[i] = angles[-1].copy()
            # an angle with a range is reported a whole turn from the middle of it at most
            finite = np.isfinite(g.lower) & np.isfinite(g.upper)
            mid = g.middle
            angles[:, finite] = (
                mid[finite] + (angles[:, finite] - mid[finite] + np.pi) % (2 * np.pi) - np.pi
            )
            iq = [j.idx_q for j in trio]
            iv = [j.idx_v for j in trio]
            qu[:, iq], vu[:, iv], au[:, iv] = angles, rates, accels
            var_qu[:, iv], var_vu[:, iv] = var, var_rate
        return qu, vu, au, var_qu, var_vu
