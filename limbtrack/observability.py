"""What the IMUs on a limb can and cannot tell: observability of the joint angles.

A gyroscope and an accelerometer on a fixed-base chain read, in the IMU's own axes, the
angular velocity ``omega_imu`` and the specific force ``R_world_imu^T (a_world - g_world)``.
Two kinds of motion change none of these readings, so no filter can recover them:

* a rotation of the whole chain about the gravity vector (its *heading*): gravity and the
  chain's own motion look the same from every IMU afterwards. When the first tracked
  joint(s) can turn everything about the vertical, the absolute value of that angle (or
  that combination of angles) is not observable; the gyroscopes still see its rate, so the
  estimate keeps its initial error and drifts;
* a joint that moves no IMU (distal to all of them, or on another branch): its angle,
  velocity and acceleration enter no reading at all.

A third, chain-specific case is more joints than the IMUs can constrain: a combination of
angles that changes no reading at every pose. Losing rank at isolated poses (gimbal lock, a
hinge axis that happens to be vertical) is normal and is not reported.

The test is local and numerical, at sampled states ``x = (theta, dtheta, ddtheta)``, with
``h(x)`` the stacked readings (the compiled :class:`~limbtrack.kinematics.CompiledModel`) and
``H_s = dh/dtheta`` at state ``s``:

* unseen joints: their angle, velocity and acceleration columns of ``dh/dx`` vanish;
* heading: the joint-rate field ``d(theta)`` that turns every IMU rigidly about one fixed
  vertical line (least squares on the world-aligned IMU frame Jacobians) exists at every
  state, and h does not change along its lift to the state,
  ``delta x = (d, Dd[dtheta], Dd[ddtheta] + D2d[dtheta, dtheta])``: the rotated trajectory
  gives the same readings. When the first joint's axis is vertical, d is that joint and
  constant; for a 3-DoF shoulder with a horizontal first axis it is a mix of the three
  shoulder angles that changes with the pose (and ``H_s`` alone, with the velocities held,
  would miss it);
* fixed combinations: the null space of the stacked ``[H_1; H_2; ...]`` (SVD, relative
  tolerance), the heading taken out;
* pose-dependent rank loss: a null space of ``H_s`` beyond the fixed one that every sampled
  state has.

Example:
    >>> from limbtrack.limb import Limb
    >>> analyze_observability(Limb("elbow_forearm", imus={"wrist": "wrist_imu"})).ok
    True
"""

from __future__ import annotations

import math
import types
from collections.abc import Mapping
from dataclasses import dataclass, field, replace

import numpy as np
import pinocchio as pin

from limbtrack.kinematics import CompiledModel
from limbtrack.limb import Limb

#: A joint is "involved" in a direction when its weight (unit-norm direction) exceeds this.
INVOLVED_WEIGHT = 0.1
#: Std of the sampled joint velocities [rad/s] and accelerations [rad/s^2].
SAMPLE_VELOCITY_STD = 1.0
SAMPLE_ACCELERATION_STD = 2.0

_KINDS = ("heading", "internal", "other", "lever_arm")
#: Relative cut-off of the pseudo-inverses of IMU frame Jacobians.
_RCOND = 1e-10


@dataclass(frozen=True)
class UnobservableDirection:
    """A combination of joint angles whose absolute value no reading constrains.

    Attributes:
        weights: joint name -> weight, unit Euclidean norm, over every tracked joint that
            some IMU sees (unseen joints are reported apart). For a heading, positive weights
            turn the chain counter-clockwise about the upward vertical. For a pose-dependent
            direction (``pose_dependent``),
            the weights are root-mean-square values over the sampled states (signed by their
            mean for a heading, non-negative otherwise).
        kind: ``"heading"`` (a rotation of the chain about gravity), ``"internal"`` (moves no
            IMU at all, e.g. two coincident hinge axes turning against each other),
            ``"other"`` (moves the IMUs without changing any reading) or ``"lever_arm"``
            (turns no IMU, only moves them: seen through their linear accelerations alone,
            see :attr:`ObservabilityReport.lever_arm_only`).
        pose_dependent: True when the combination changes with the pose (the angles
            involved are fixed, their mix is not), as for a 3-DoF shoulder's heading.
        dimension: number of independent unobservable combinations this entry stands for
            (1 except for pose-dependent ``"other"`` deficiencies).
    """

    weights: Mapping[str, float] = field(hash=False)
    kind: str = "other"
    pose_dependent: bool = False
    dimension: int = 1
    joint_of: Mapping[str, str] | None = field(default=None, hash=False, repr=False)

    def __post_init__(self) -> None:
        if self.kind not in _KINDS:
            raise ValueError(f"kind must be one of {', '.join(_KINDS)}, got {self.kind!r}")
        if self.dimension < 1:
            raise ValueError(f"dimension must be at least 1, got {self.dimension}")
        object.__setattr__(
            self, "weights", types.MappingProxyType({k: float(v) for k, v in self.weights.items()})
        )

    @property
    def coordinates(self) -> list[str]:
        """Tangent coordinates whose weight exceeds :data:`INVOLVED_WEIGHT` in magnitude."""
        return [name for name, w in self.weights.items() if abs(w) > INVOLVED_WEIGHT]

    @property
    def joints(self) -> list[str]:
        """Joints of the involved coordinates (:attr:`coordinates`), in chain order."""
        out: list[str] = []
        for name in self.coordinates:
            joint = (self.joint_of or {}).get(name, name)
            if joint not in out:
                out.append(joint)
        return out

    @property
    def about_gravity(self) -> bool:
        """True when the direction turns the whole chain about the gravity vector."""
        return self.kind == "heading"


@dataclass(frozen=True)
class ObservabilityReport:
    """What the IMUs of a limb cannot see; built by :func:`analyze_observability`.

    Attributes:
        joint_names: the tracked joints, in state order.
        imu_names: the IMUs.
        child_links: joint name -> the link it moves first (to say where an IMU would help).
        distal_links: joint name -> the link of its most distal tracked descendant (an IMU
            there sees the joint and every tracked joint in between).
        unseen_joints: joints that affect no reading (their angle, velocity and acceleration
            columns of dh/dx are zero at every sampled state), in chain order.
        absolute_unobservable: combinations of the other joints' angles that change no
            reading at any sampled state.
        lever_arm_only: combinations that turn no IMU at any sampled state but move some:
            only the accelerometers' linear accelerations (centripetal, tangential: the
            lever arms) tell them apart, and at human speeds a few centimetres of error in
            an IMU's position, or soft tissue, outweigh that (two parallel hinges with the
            IMUs beyond both: the real UR5's shoulder lift and elbow came out 90-130 deg
            apart from the truth, their sum within 1.5 deg). Not counted by :attr:`ok`.
        n_samples: number of states analysed.
    """

    joint_names: tuple[str, ...]
    imu_names: tuple[str, ...]
    child_links: Mapping[str, str] = field(hash=False, repr=False)
    distal_links: Mapping[str, str] = field(hash=False, repr=False)
    unseen_joints: tuple[str, ...] = ()
    absolute_unobservable: tuple[UnobservableDirection, ...] = ()
    lever_arm_only: tuple[UnobservableDirection, ...] = ()
    n_samples: int = 0

    @property
    def ok(self) -> bool:
        """True when every joint angle is observable (:meth:`messages` is empty)."""
        return not self.unseen_joints and not self.absolute_unobservable

    @property
    def heading_joints(self) -> list[str]:
        """Joints involved in a heading (rotation about gravity) direction."""
        return [j for d in self.absolute_unobservable if d.about_gravity for j in d.joints]

    def messages(self) -> list[str]:
        """One human-readable warning per problem, naming the joints and the remedy."""
        out: list[str] = []
        imus = ", ".join(self.imu_names)
        for name in self.unseen_joints:
            link, distal = self.child_links.get(name), self.distal_links.get(name)
            if link and distal and distal != link:
                where = f"on a segment it moves ({link!r} or beyond, e.g. {distal!r})"
            elif link:
                where = f"on {link!r} or a segment beyond it"
            else:
                where = "on a segment it moves"
            out.append(
                f"joint {name!r}: no IMU sees it. It moves none of the IMUs ({imus}), so its "
                "angle, velocity and acceleration affect no reading and the filter only carries "
                f"its prior. Add an IMU {where}, or stop tracking it (leave it out of joints=; "
                "it is then locked at its reference pose)."
            )
        for d in self.absolute_unobservable:
            names = d.joints or list(d.weights)
            listed = ", ".join(repr(n) for n in names)
            # starting angles can be given for 1-DoF joints (their coordinate is the joint)
            angles = [n for n in names if n in d.weights] or names
            initial_cli = ",".join(f"{n}=RAD" for n in angles)
            initial_api = "{" + ", ".join(f"{n!r}: RAD" for n in angles) + "}"
            give_pose = (
                f"give a known starting pose (--initial {initial_cli} on the command line, "
                f"initial_pose={initial_api} in the API) or start from a static calibration "
                "pose whose angles are known"
            )
            if d.kind == "heading" and len(names) == 1 and d.coordinates != names:
                out.append(
                    f"heading not observable: the rotation of {listed} about gravity turns the "
                    "whole chain, which changes no accelerometer reading. Its heading is "
                    "reported relative to the start-up estimate and drifts with the gyros; "
                    "the angles of the joints below it are not affected. Remedy, if the "
                    "absolute heading matters: a heading reference (magnetometer or optical)."
                )
                continue
            if d.kind == "heading":
                if len(names) == 1 and not d.pose_dependent:
                    what = f"joint {listed} turns the whole chain about gravity"
                else:
                    mix = "a pose-dependent combination" if d.pose_dependent else "a combination"
                    what = f"{mix} of joints {listed} turns the whole chain about gravity"
                out.append(
                    f"heading not observable: {what}, which changes no accelerometer reading. "
                    "The gyroscopes see only its rate, so the absolute heading keeps whatever "
                    f"error it starts with and drifts. Remedy: {give_pose}. More IMUs do not "
                    "help without a heading reference (magnetometer)."
                )
            else:
                first = names[0]
                link = self.child_links.get(first)
                segment = f"on {link!r} (the segment after {first!r})" if link else "between them"
                plural = "s" if d.dimension > 1 else ""
                moves = "moves no IMU" if d.kind == "internal" else "changes no reading"
                out.append(
                    f"joints {listed}: {d.dimension} combination{plural} of their angles "
                    f"{moves} at any sampled pose, more joints than the IMUs ({imus}) can "
                    f"constrain. Remedy: add an IMU {segment}, or {give_pose}."
                )
        for d in self.lever_arm_only:
            names = d.joints or list(d.weights)
            listed = ", ".join(repr(n) for n in names)
            link = self.child_links.get(names[0])
            segment = f"on {link!r} (the segment after {names[0]!r})" if link else "between them"
            some = (
                f"a combination of their angles turns none of the IMUs ({imus}), only moves"
                if d.dimension == 1
                else f"{d.dimension} combinations of their angles turn none of the IMUs "
                f"({imus}), only move"
            )
            out.append(
                f"joints {listed}: {some} them. The gyroscopes and "
                "gravity see these angles only together; just the accelerometers' lever arms "
                "(centripetal and tangential accelerations) tell them apart, which a few "
                "centimetres of error in an IMU's position or soft tissue outweigh. Their "
                "individual angles are unreliable (the combinations that turn an IMU are "
                f"not), and their std may not show it. Remedy: add an IMU {segment}, or lock "
                "one of them (leave it out of joints=)."
            )
        return out


def joints_only_seen_by(limb: Limb) -> dict[str, list[str]]:
    """IMU name -> the tracked joints that move it and no other IMU, in chain order (what
    the limb loses when that IMU stops reading)."""
    model = limb.model
    support = {
        imu.name: [model.names[j] for j in model.supports[imu.parent_joint] if j > 0]
        for imu in limb.imus
    }
    out = {}
    for name, joints in support.items():
        others = {j for other, js in support.items() if other != name for j in js}
        out[name] = [j for j in joints if j not in others]
    return out


def _sample_states(
    limb: Limb, n_samples: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    theta = np.stack([limb.random_configuration(rng) for _ in range(n_samples)])
    dtheta = rng.normal(0.0, SAMPLE_VELOCITY_STD, size=(n_samples, limb.nv))
    ddtheta = rng.normal(0.0, SAMPLE_ACCELERATION_STD, size=(n_samples, limb.nv))
    return theta, dtheta, ddtheta


def _null_space(matrix: np.ndarray, tol: float) -> np.ndarray:
    """Orthonormal basis of the null space (singular values <= tol * largest), shape (n, k)."""
    n = matrix.shape[1]
    _, s, vt = np.linalg.svd(matrix, full_matrices=True)
    s_full = np.zeros(n)
    s_full[: len(s)] = s
    scale = s_full[0] if s_full[0] > 0 else 1.0
    return vt[s_full <= tol * scale].T


def _orth(matrix: np.ndarray, tol: float) -> np.ndarray:
    """Orthonormal basis of the column space (singular values > tol, of unit-norm columns)."""
    if matrix.shape[1] == 0:
        return matrix
    u, s, _ = np.linalg.svd(matrix, full_matrices=False)
    return u[:, s > tol]


def _remove(basis: np.ndarray, span: np.ndarray) -> np.ndarray:
    """Orthonormal basis of span(basis) with span(span) projected out (both orthonormal)."""
    if span.shape[1]:
        basis = basis - span @ (span.T @ basis)
    return _orth(basis, tol=1e-3)


def _links(limb: Limb) -> tuple[dict[str, str], dict[str, str]]:
    """Joint name -> its child link, and -> the child link of its most distal tracked
    descendant (joint ids are in tree order, so descendants come after their ancestors)."""
    model = limb.model
    body: dict[int, str] = {}
    for frame in model.frames:
        if frame.type == pin.FrameType.BODY and frame.parentJoint > 0:
            body.setdefault(frame.parentJoint, frame.name)
    child: dict[str, str] = {}
    distal: dict[str, str] = {}
    for j in range(1, model.njoints):
        deepest = j
        for k in range(j + 1, model.njoints):
            a = k
            while a > j:
                a = model.parents[a]
            if a == j:
                deepest = k
        if j in body:
            child[model.names[j]] = body[j]
        if deepest in body:
            distal[model.names[j]] = body[deepest]
    return child, distal


class _ImuKinematics:
    """World-aligned IMU frame Jacobians of a limb, on a private Pinocchio data."""

    def __init__(self, limb: Limb, seen: np.ndarray) -> None:
        self.limb = limb
        self.seen = seen
        # Pinocchio's velocity index of every tangent coordinate (a floating root: its
        # angular part; no reading depends on its translation)
        cols: list[int] = []
        for jm, info in zip(limb.model.joints[1:], limb.joints):
            first = jm.idx_v + (3 if info.kind == "floating" else 0)
            cols += list(range(first, first + info.nv))
        self.columns = np.array(cols, dtype=int)
        self.data = limb.model.createData()
        self.up = -limb.gravity_world / np.linalg.norm(limb.gravity_world)

    def twists(self, theta: np.ndarray, chart: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Per IMU, d[v; omega]/dtheta (world axes, seen joints) and the origin [m]; a
        rotation's columns in Pinocchio's tangent (the child's axes), or with ``chart`` in
        the filter's (the parent's: ``J R^T``).

        Returns:
            Jacobians, shape (n_imu, 6, n_seen); positions, shape (n_imu, 3).
        """
        model, data = self.limb.model, self.data
        pin.computeJointJacobians(model, data, self.limb.configuration(theta))
        pin.updateFramePlacements(model, data)
        jac = np.stack(
            [
                # (Pinocchio returns a flat (6,) array for a one-column Jacobian)
                np.reshape(
                    pin.getFrameJacobian(model, data, imu.frame_id, pin.LOCAL_WORLD_ALIGNED),
                    (6, model.nv),
                )
                for imu in self.limb.imus
            ]
        )
        pos = np.stack([data.oMf[imu.frame_id].translation for imu in self.limb.imus])
        jac = jac[:, :, self.columns]
        if chart:
            from limbtrack.bound import chart_rotations

            for b, R in chart_rotations(self.limb, theta):
                jac[:, :, b : b + 3] = jac[:, :, b : b + 3] @ R.T
        return jac[:, :, self.seen], pos

    def _heading_system(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The heading equations at theta, ``jac d + E v0 = rhs`` with E = [-I; 0] per IMU.

        rhs stacks every IMU's twist [v; omega] (world axes) for a turn at 1 rad/s about the
        upward vertical through the world origin; v0 moves the pivot. Returns (jac, rhs).
        """
        jac, pos = self.twists(theta)
        rhs = np.concatenate([np.cross(self.up, pos), np.tile(self.up, (len(pos), 1))], axis=1)
        return jac.reshape(-1, jac.shape[2]), rhs.reshape(-1)

    def _offset_map(self) -> np.ndarray:
        return np.tile(np.vstack([-np.eye(3), np.zeros((3, 3))]), (len(self.limb.imus), 1))

    def heading_offset(self, theta: np.ndarray) -> np.ndarray:
        """The pivot term v0 [m/s per rad/s] shared by every state, shape (3,).

        A turn about a vertical line through c moves a point p at ``up x p + v0`` with
        ``v0 = -up x c`` (plus any vertical screw velocity, which no reading sees either).
        The line must be the same at every state, so v0 is fitted to all of them at once:
        per state the joint rates absorb what they can (``d = jac^+ (rhs - E v0)``), v0 the
        rest, in least squares.
        """
        offset = self._offset_map()
        rows, rhs = [], []
        for t in np.atleast_2d(theta):
            jac, b = self._heading_system(t)
            residual_map = np.eye(len(b)) - jac @ np.linalg.pinv(jac, rcond=_RCOND)
            rows.append(residual_map @ offset)
            rhs.append(residual_map @ b)
        v0, *_ = np.linalg.lstsq(np.vstack(rows), np.concatenate(rhs), rcond=None)
        return v0

    def heading_field(self, theta: np.ndarray, v0: np.ndarray) -> tuple[np.ndarray, float]:
        """Joint rates that turn every IMU rigidly about the upward vertical at 1 rad/s.

        The minimum-norm d over the seen joints with ``J_v,k d - v0 = up x p_k`` and
        ``J_omega,k d = up`` for every IMU k (p_k its origin, v0 the pivot term of
        :meth:`heading_offset`).

        Returns:
            (d, relative residual): d has shape (n_seen,); a residual near 0 means the
            chain can turn about gravity at this pose.
        """
        jac, b = self._heading_system(theta)
        target = b - self._offset_map() @ v0
        d = np.linalg.pinv(jac, rcond=_RCOND) @ target
        return d, float(np.linalg.norm(jac @ d - target) / np.linalg.norm(b))


def _heading_directions(
    kin: _ImuKinematics,
    jac_h: np.ndarray,
    theta: np.ndarray,
    dtheta: np.ndarray,
    ddtheta: np.ndarray,
    tol: float,
    eps: float = 1e-4,
) -> np.ndarray | None:
    """Unit heading directions in angle space per state, shape (N, n_seen), or None.

    A rotation of the chain about gravity is the flow of the joint-rate field d(theta) of
    :meth:`_ImuKinematics.heading_field`. It maps a trajectory theta(t) onto one with the same
    readings, so the state moves along the field prolonged to velocities and accelerations::

        delta theta   = d
        delta dtheta  = Dd[dtheta]
        delta ddtheta = Dd[ddtheta] + D2d[dtheta, dtheta]

    The heading is unobservable when h does not change along that direction at every state:
    ``|dh/dx delta x| <= tol |dh/dx| |delta x|``. Derivatives of d by central differences.
    """
    nv = dtheta.shape[1]
    seen = kin.seen
    v0 = kin.heading_offset(theta)
    out = []
    for s in range(theta.shape[0]):
        d0, r0 = kin.heading_field(theta[s], v0)
        if r0 > tol or not np.linalg.norm(d0) > 0:
            return None
        fields = [
            kin.heading_field(kin.limb.integrate(theta[s], sign * eps * v), v0)
            for v in (dtheta[s], ddtheta[s])
            for sign in (1, -1)
        ]
        (dv_p, _), (dv_m, _), (da_p, _), (da_m, _) = fields
        delta = np.zeros(3 * nv)
        delta[:nv][seen] = d0
        delta[nv : 2 * nv][seen] = (dv_p - dv_m) / (2 * eps)
        delta[2 * nv :][seen] = (da_p - da_m) / (2 * eps) + (dv_p - 2 * d0 + dv_m) / eps**2
        # A rotation's rates are in its own axes: q exp(e d) has body rate v + e (d' + v x d)
        # (and, differentiated once more, acceleration a + e (d'' + a x d + v x d')); the
        # same turn is exp(e R d) q in the filter's chart (the parent's axes).
        for joint in kin.limb.joints:
            if joint.is_rotation:
                r = slice(joint.idx_v, joint.idx_v + 3)
                d_r, dv_r = delta[:nv][r].copy(), delta[nv : 2 * nv][r].copy()
                vel, acc = dtheta[s][r], ddtheta[s][r]
                delta[nv : 2 * nv][r] += np.cross(vel, d_r)
                delta[2 * nv :][r] += np.cross(acc, d_r) + np.cross(vel, dv_r)
                quat = theta[s][joint.idx_q : joint.idx_q + 4]
                delta[:nv][r] = pin.Quaternion(quat).normalized().toRotationMatrix() @ d_r
        change = np.linalg.norm(jac_h[s] @ delta)
        if change > tol * np.linalg.norm(jac_h[s], 2) * np.linalg.norm(delta):
            return None
        d_chart = delta[:nv][seen]  # the angles' part, in the filter's chart
        out.append(d_chart / np.linalg.norm(d_chart))
    return np.array(out)


def analyze_states(
    limb: Limb,
    theta: np.ndarray,
    dtheta: np.ndarray,
    ddtheta: np.ndarray,
    tol: float = 1e-6,
) -> ObservabilityReport:
    """Observability of the joint angles at given states (see :func:`analyze_observability`).

    Args:
        limb: the limb and its IMUs.
        theta: joint angles [rad], shape (N, nv).
        dtheta: joint velocities [rad/s], shape (N, nv).
        ddtheta: joint accelerations [rad/s^2], shape (N, nv).
        tol: relative tolerance on singular values (of the largest) below which a direction
            counts as unseen; the heading test uses sqrt(tol).

    Returns:
        The report: what holds at *every* given state.
    """
    theta, dtheta, ddtheta = (
        np.atleast_2d(np.asarray(a, dtype=float)) for a in (theta, dtheta, ddtheta)
    )
    nv, nq = limb.nv, limb.nq
    if not (
        dtheta.shape == ddtheta.shape
        and theta.shape[0] == dtheta.shape[0]
        and theta.shape[1] == nq
        and dtheta.shape[1] == nv
    ):
        raise ValueError(
            f"configurations must have shape (N, {nq}), rates and accelerations (N, {nv}); "
            f"got {theta.shape}, {dtheta.shape}, {ddtheta.shape}"
        )
    if theta.shape[0] < 1 or not all(np.all(np.isfinite(x)) for x in (theta, dtheta, ddtheta)):
        raise ValueError("need at least one state, all values finite")
    if isinstance(tol, bool) or not isinstance(tol, (int, float)) or not 0 < tol < 1:
        raise ValueError(f"tol must be a number in (0, 1), got {tol!r}")
    n = theta.shape[0]
    h = CompiledModel(limb)  # the filter's own model; Pinocchio's to rounding
    loose = math.sqrt(tol)

    jac_h = np.stack([h.jacobian(theta[s], dtheta[s], ddtheta[s]) for s in range(n)])

    # (b) joints that affect no reading: angle, velocity and acceleration columns all zero.
    magnitude = np.abs(jac_h).reshape(n, h.size, 3, nv).max(axis=(0, 1, 2))
    seen = magnitude > tol * max(float(magnitude.max()), 1e-300)
    owner = limb.tangent_joint
    unseen = tuple(j.name for j in limb.joints if not seen[j.idx_v : j.idx_v + j.nv].any())
    names = [name for name, ok in zip(limb.tangent_names, seen) if ok]
    joint_of = {t: owner[i] for i, t in enumerate(limb.tangent_names)}
    directions: list[UnobservableDirection] = []
    lever: list[UnobservableDirection] = []
    if names:
        kin = _ImuKinematics(limb, seen)
        # per state, every IMU's twist [v; omega] per seen joint: (N, 6 n_imu, n_seen), the
        # columns of a rotation's error in the filter's chart (the parent's axes)
        imu_twists = np.stack([kin.twists(t, chart=True)[0].reshape(-1, len(names)) for t in theta])
        directions = _directions(
            limb, kin, imu_twists, jac_h, theta, dtheta, ddtheta, seen, names, tol, loose
        )
        lever = _lever_arm_only(limb, imu_twists, names, directions, tol)
        directions = [replace(d, joint_of=joint_of) for d in directions]
        lever = [replace(d, joint_of=joint_of) for d in lever]
    child, distal = _links(limb)
    return ObservabilityReport(
        joint_names=tuple(limb.joint_names),
        imu_names=tuple(limb.imu_names),
        child_links=types.MappingProxyType(child),
        distal_links=types.MappingProxyType(distal),
        unseen_joints=unseen,
        absolute_unobservable=tuple(directions),
        lever_arm_only=tuple(lever),
        n_samples=n,
    )


def _omega_rows(n_imu: int) -> np.ndarray:
    """Rows of the angular rates in a stack of IMU twists [v; omega] per IMU."""
    return (np.arange(n_imu)[:, None] * 6 + np.arange(3, 6)).reshape(-1)


def _lever_arm_only(
    limb: Limb,
    imu_twists: np.ndarray,
    names: list[str],
    reported: list[UnobservableDirection],
    tol: float,
) -> list[UnobservableDirection]:
    """Fixed combinations of the seen joints' angles that turn no IMU at any state (the
    null space of the stacked IMU angular Jacobians), less those already reported."""
    omega = imu_twists[:, _omega_rows(len(limb.imus)), :].reshape(-1, len(names))
    blind = _null_space(omega, tol)
    known = [np.array([d.weights[n] for n in names]) for d in reported if not d.pose_dependent]
    if known:
        blind = _remove(blind, _orth(np.column_stack(known), tol=1e-3))
    if blind.shape[1] == 0:
        return []
    if blind.shape[1] == 1:
        v = blind[:, 0] * np.sign(blind[np.argmax(np.abs(blind[:, 0])), 0])
        return [UnobservableDirection(dict(zip(names, v)), "lever_arm")]
    involvement = np.sqrt(np.sum(blind**2, axis=1))  # several: one entry, who takes part
    weights = dict(zip(names, involvement / np.linalg.norm(involvement)))
    return [UnobservableDirection(weights, "lever_arm", dimension=blind.shape[1])]


def _directions(
    limb: Limb,
    kin: _ImuKinematics,
    imu_twists: np.ndarray,
    jac_h: np.ndarray,
    theta: np.ndarray,
    dtheta: np.ndarray,
    ddtheta: np.ndarray,
    seen: np.ndarray,
    names: list[str],
    tol: float,
    loose: float,
) -> list[UnobservableDirection]:
    """The unobservable angle combinations of the seen joints (see analyze_observability)."""
    nv = limb.nv
    h_theta = jac_h[:, :, :nv][:, :, seen]  # (N, rows, n_seen)
    twist_scale = max(float(np.abs(imu_twists).max()), 1e-300)
    out: list[UnobservableDirection] = []

    # Fixed combinations: the null space of the stacked angle Jacobians [H_1; ...; H_N].
    common = _null_space(h_theta.reshape(-1, len(names)), tol)

    # (a) heading: a rotation of the whole chain about gravity that no reading sees. A fixed
    # combination whose IMU rotations are all the same turn about the vertical is preferred
    # (for a redundant chain the pose-dependent field below would also exist).
    constant_heading = np.zeros((len(names), 0))
    if common.shape[1]:
        n_imu = len(limb.imus)
        a = imu_twists[:, _omega_rows(n_imu), :].reshape(-1, len(names)) @ common
        target = np.tile(kin.up, n_imu * len(theta))
        c, *_ = np.linalg.lstsq(a, target, rcond=None)
        if np.linalg.norm(a @ c - target) <= loose * np.linalg.norm(target):
            constant_heading = (common @ c / np.linalg.norm(common @ c))[:, None]
    heading = None
    if constant_heading.shape[1]:
        out.append(UnobservableDirection(dict(zip(names, constant_heading[:, 0])), "heading"))
    else:
        heading = _heading_directions(kin, jac_h, theta, dtheta, ddtheta, loose)
        if heading is not None:
            # A constant field would have lain in the fixed null space: this one turns.
            mean = heading.mean(axis=0)
            rms = np.sqrt(np.mean(heading**2, axis=0))
            signed = np.where(mean < 0, -rms, rms)
            out.append(
                UnobservableDirection(dict(zip(names, signed)), "heading", pose_dependent=True)
            )

    for v in _remove(common, constant_heading).T:
        v = v * np.sign(v[np.argmax(np.abs(v))])
        moves = np.abs(imu_twists @ v).max() > loose * twist_scale
        out.append(UnobservableDirection(dict(zip(names, v)), "other" if moves else "internal"))

    # (c) a null space every H_s has beyond the fixed one, turning with the pose. Rank lost
    # at some states only (gimbal lock, an axis that happens to be vertical) is not reported.
    def known(s: int) -> np.ndarray:
        """What is already reported at state s: the fixed null space and the heading."""
        if heading is None:
            return common
        return _orth(np.column_stack([common, heading[s]]), tol=1e-3)

    extra = [_remove(_null_space(h_theta[s], tol), known(s)) for s in range(len(theta))]
    persistent = min(basis.shape[1] for basis in extra)
    if persistent > 0:
        involvement = np.sqrt(np.mean([np.sum(b**2, axis=1) for b in extra], axis=0))
        moves = any(
            np.abs(imu_twists[s] @ b).max() > loose * twist_scale for s, b in enumerate(extra)
        )
        out.append(
            UnobservableDirection(
                dict(zip(names, involvement / np.linalg.norm(involvement))),
                "other" if moves else "internal",
                pose_dependent=True,
                dimension=persistent,
            )
        )
    return out


def analyze_observability(
    limb: Limb, n_samples: int = 20, seed: int = 0, tol: float = 1e-6
) -> ObservabilityReport:
    """Which joint angles the limb's IMUs cannot determine, at random states.

    Samples ``n_samples`` states: angles uniform within the joint limits (``[-pi, pi]`` for
    unlimited joints), velocities ~ N(0, 1 rad/s), accelerations ~ N(0, 2 rad/s^2). At
    each, ``dh/d[theta, dtheta, ddtheta]`` is taken by central differences
    (:meth:`CompiledModel.jacobian`) and the IMU frame Jacobians from Pinocchio. Then:

    * joints whose three columns are zero at every state are *unseen*;
    * a *heading* is reported when the chain can turn every IMU about one vertical line at
      every state and the lifted direction (see the module docstring) changes no reading
      there (relative tolerance ``sqrt(tol)``); pose-dependent when the mix of angles
      changes from state to state;
    * the null space of the stacked angle Jacobians ``[H_1; ...; H_N]`` (SVD, singular
      values below ``tol`` times the largest), heading removed, gives the other fixed
      unobservable combinations, labelled ``"internal"`` when they move no IMU;
    * a null-space dimension that every single ``H_s`` has beyond that gives pose-dependent
      ones (rank lost at isolated poses only is ignored).

    Cost: about ``N (6 nv + 5)`` evaluations of h and the frame Jacobians, about 0.1 s for
    a 6-joint chain with 2 IMUs and N = 20.

    Args:
        limb: the limb and its IMUs.
        n_samples: number of random states (at least 1; more make "at every state" surer).
        seed: seed of the state draw (the report is deterministic).
        tol: relative singular-value tolerance.

    Returns:
        An :class:`ObservabilityReport`; ``report.messages()`` lists the warnings.

    Example:
        >>> from limbtrack.limb import Limb, ImuSite
        >>> from limbtrack.catalog import find_urdf
        >>> limb = Limb(find_urdf("ur5"), imus={"fa": ImuSite("forearm_link"),
        ...                                      "tool": ImuSite("wrist_3_link")})
        >>> analyze_observability(limb).heading_joints
        ['shoulder_pan_joint']
    """
    if isinstance(n_samples, bool) or not isinstance(n_samples, int) or n_samples < 1:
        raise ValueError(f"n_samples must be a positive integer, got {n_samples!r}")
    rng = np.random.default_rng(seed)
    theta, dtheta, ddtheta = _sample_states(limb, n_samples, rng)
    return analyze_states(limb, theta, dtheta, ddtheta, tol=tol)
