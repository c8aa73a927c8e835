"""A limb: a URDF kinematic chain, the joints to track, and the IMUs on it.

The URDF is read by Pinocchio (kinematics only: meshes are never loaded). Joints not
tracked are locked at a reference pose (zero unless given) with
``pinocchio.buildReducedModel``, so the filter only carries the joints the user names. IMUs
are frames of the URDF (a link, or the child of a fixed joint) whose axes are the sensor
axes, or sites attached in code to a parent frame with a placement (:class:`ImuSite`).

Joint kinds (:data:`KINDS`): ``revolute``, ``continuous`` and ``prismatic`` (one coordinate
[rad] or [m]); ``ball`` (a spherical joint: a shoulder or a hip as one joint, no gimbal
lock); and a moving root, ``ball`` (orientation only) or ``floating`` (orientation and the
root's linear acceleration). URDF has no ball joint: write ``type="ball"`` (or
``"spherical"``, as Drake and SDFormat do) and limbtrack builds Pinocchio's spherical joint
there; ``type="floating"`` on the joint from a root link is a free-flyer. ``base=`` (``--base``
on the command line) overrides the root: ``fixed``, ``ball`` or ``floating``.

A floating root's position is not observable from IMUs and is not estimated; its linear
acceleration is (it enters every accelerometer, like gravity), with the linear velocity that
keeps it bounded (:mod:`limbtrack.process`).

Frames: "world" is the URDF's root frame. Gravity is a vector in that frame, (0, 0, -9.81)
m/s^2 by default; many human models are y-up and want (0, -9.81, 0).
"""

from __future__ import annotations

import copy
import math
import re
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pinocchio as pin

from limbtrack import manifold
from limbtrack.catalog import find_urdf
from limbtrack.errors import (
    FrameNotFound,
    JointNotFound,
    LimbtrackError,
    UnsupportedJoint,
    URDFError,
)
from limbtrack.spherical import SphericalGroup, find_groups, group_name
from limbtrack.urdf_checks import check_urdf

STANDARD_GRAVITY = 9.81  # [m/s^2]


@dataclass(frozen=True)
class ImuSite:
    """An IMU attached in code to a frame of the URDF.

    Attributes:
        parent: name of the frame (link or joint) the IMU is rigidly attached to.
        xyz: position of the IMU origin in the parent frame [m].
        rpy: orientation of the IMU axes in the parent frame, URDF roll-pitch-yaw [rad]
            (R_parent_imu = Rz(yaw) Ry(pitch) Rx(roll)).
    """

    parent: str
    xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        xyz = tuple(float(v) for v in self.xyz)
        rpy = tuple(float(v) for v in self.rpy)
        if len(xyz) != 3 or len(rpy) != 3 or not all(map(math.isfinite, xyz + rpy)):
            raise LimbtrackError(
                f"IMU site on {self.parent!r} needs finite xyz [m] and rpy [rad], "
                f"3 numbers each; got xyz={self.xyz}, rpy={self.rpy}"
            )
        object.__setattr__(self, "xyz", xyz)
        object.__setattr__(self, "rpy", rpy)

    @property
    def T_parent_imu(self) -> pin.SE3:
        """Placement of the IMU frame in its parent frame."""
        return pin.SE3(pin.rpy.rpyToMatrix(*self.rpy), np.array(self.xyz))

    @classmethod
    def parse(cls, text: str) -> ImuSite | str:
        """Parse ``FRAME`` or ``PARENT@x,y,z[,roll,pitch,yaw]`` (metres, radians).

        Returns the frame name for the first form, an :class:`ImuSite` for the second.
        """
        if "@" not in text:
            return text.strip()
        parent, _, numbers = text.partition("@")
        try:
            values = [float(v) for v in re.split(r"[,\s]+", numbers.strip()) if v]
        except ValueError:
            values = []
        if len(values) not in (3, 6):
            raise LimbtrackError(
                f"IMU placement {text!r} is not PARENT@x,y,z or PARENT@x,y,z,roll,pitch,yaw "
                "(metres and radians)"
            )
        xyz, rpy = values[:3], (values[3:] or [0.0, 0.0, 0.0])
        return cls(parent.strip(), tuple(xyz), tuple(rpy))  # type: ignore[arg-type]


#: Joint kinds limbtrack tracks, as :attr:`JointInfo.kind`.
KINDS = ("revolute", "continuous", "prismatic", "ball", "floating")
#: Root choices of ``Limb(base=...)``: as the URDF says, or overridden.
BASES = ("urdf", "fixed", "ball", "floating")
#: URDF joint types read as a ball (spherical) joint.
BALL_TYPES = ("ball", "spherical")

_KIND_CODE = {
    "revolute": manifold.REVOLUTE,
    "continuous": manifold.REVOLUTE,
    "prismatic": manifold.PRISMATIC,
    "ball": manifold.SPHERICAL,
    "floating": manifold.FLOATING,
}


def _is_xml(text: str) -> bool:
    return "<robot" in text


def _urdf_text(urdf: str | Path) -> tuple[str, Path | None]:
    if isinstance(urdf, str) and _is_xml(urdf):
        return urdf, None
    path = find_urdf(urdf)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise URDFError(f"cannot read URDF {path}: {e}") from e
    if not _is_xml(text):
        raise URDFError(f"{path} is not a URDF: no <robot> element")
    return text, path


def _prepare(text: str, base: str, source: str) -> tuple[str, set[str], str | None]:
    """URDF text Pinocchio can parse, the ball joints to rebuild, and a root joint to add.

    Ball joints become ``floating`` for the parser and are rebuilt as spherical joints; the
    root joint (the one joint leaving a root link that has no geometry of its own, or none)
    takes the kind ``base`` asks for.
    """
    try:
        robot = ET.fromstring(text.encode("utf-8"))
    except ET.ParseError as e:
        raise URDFError(f"{source} could not be parsed as XML: {e}") from e
    balls: set[str] = set()
    joints = robot.findall("joint")
    for joint in joints:
        if joint.get("type") in BALL_TYPES:
            balls.add(joint.get("name", ""))
            joint.set("type", "floating")
    children = {j.find("child").get("link") for j in joints if j.find("child") is not None}
    roots = [link.get("name") for link in robot.findall("link") if link.get("name") not in children]
    root_joint: ET.Element | None = None
    if len(roots) == 1:
        leaving = [
            j for j in joints if (p := j.find("parent")) is not None and p.get("link") == roots[0]
        ]
        link = next(lk for lk in robot.findall("link") if lk.get("name") == roots[0])
        empty = not list(link)
        if len(leaving) == 1 and (empty or leaving[0].get("type") == "floating"):
            root_joint = leaving[0]
    add_root: str | None = None
    if base != "urdf":
        if root_joint is not None and root_joint.get("type") in ("floating", "fixed"):
            name = root_joint.get("name", "")
            balls.discard(name)
            root_joint.set("type", "fixed" if base == "fixed" else "floating")
            if base == "ball":
                balls.add(name)
        elif base != "fixed":
            add_root = base
    return ET.tostring(robot, encoding="unicode"), balls, add_root


def _rebuild(model: pin.Model, balls: set[str]) -> pin.Model:
    """The same model with the free-flyers named in ``balls`` made spherical joints."""
    if not balls:
        return model
    new = pin.Model()
    new.name = model.name
    new.gravity = model.gravity
    for j in range(1, model.njoints):
        jm = model.joints[j]
        if model.names[j] in balls:
            jm = pin.JointModelSpherical()
        jid = new.addJoint(
            model.parents[j],
            jm,
            model.jointPlacements[j],
            model.names[j],
        )
        new.appendBodyToJoint(jid, model.inertias[j], pin.SE3.Identity())
    for j in range(1, model.njoints):  # 1-DoF limits (the ball joints have none)
        old, jm = model.joints[j], new.joints[j]
        if jm.nq == old.nq == 1:
            new.lowerPositionLimit[jm.idx_q] = model.lowerPositionLimit[old.idx_q]
            new.upperPositionLimit[jm.idx_q] = model.upperPositionLimit[old.idx_q]
    for frame in list(model.frames)[1:]:
        new.addFrame(
            pin.Frame(
                frame.name,
                frame.parentJoint,
                frame.parentFrame,
                frame.placement,
                frame.type,
                frame.inertia,
            ),
            False,
        )
    return new


def _merge_spherical(model: pin.Model, groups: Mapping[int, tuple[np.ndarray, str]]) -> pin.Model:
    """The model with each spherical triple (first joint index -> (C, name): C the rotation
    from the ball's frame to the third joint's) made one spherical joint placed where the
    first is:
    the third joint's body, frames and children hang on it turned by C; the two links
    between the hinges, which carry nothing, go."""
    new = pin.Model()
    new.name = model.name
    new.gravity = model.gravity
    index = {0: 0}  # old joint -> new joint
    turn = {}  # old joint -> the placement its own frame takes in its new joint's frame
    j = 1
    while j < model.njoints:
        parent = index[model.parents[j]]
        placement = model.jointPlacements[j]
        if model.parents[j] in turn:
            placement = turn[model.parents[j]] * placement
        if j in groups:
            rotation, name = groups[j]
            jid = new.addJoint(parent, pin.JointModelSpherical(), placement, name)
            C = pin.SE3(rotation, np.zeros(3))
            new.appendBodyToJoint(jid, model.inertias[j + 2], C)
            index[j] = index[j + 1] = index[j + 2] = jid
            turn[j + 2] = C
            j += 3
            continue
        jid = new.addJoint(parent, model.joints[j], placement, model.names[j])
        new.appendBodyToJoint(jid, model.inertias[j], pin.SE3.Identity())
        jm, old = new.joints[jid], model.joints[j]
        if jm.nq == 1:
            new.lowerPositionLimit[jm.idx_q] = model.lowerPositionLimit[old.idx_q]
            new.upperPositionLimit[jm.idx_q] = model.upperPositionLimit[old.idx_q]
        index[j] = jid
        j += 1
    merged = {j + 1 for j in groups} | {j + 2 for j in groups} | set(groups)
    inner = {j for j in groups} | {j + 1 for j in groups}
    frames = {0: 0}
    for fid, frame in enumerate(model.frames):
        if fid == 0 or frame.parentJoint in inner:
            continue  # the universe; frames of the links between merged hinges
        placement = frame.placement
        if frame.parentJoint in turn:
            placement = turn[frame.parentJoint] * placement
        if frame.type == pin.FrameType.JOINT and frame.parentJoint in merged:
            continue
        new_fid = new.addFrame(
            pin.Frame(
                frame.name,
                index[frame.parentJoint],
                frames.get(frame.parentFrame, 0),
                placement,
                frame.type,
                frame.inertia,
            ),
            False,
        )
        frames[fid] = new_fid
    return new


def _load_full_model(urdf: str | Path, base: str) -> tuple[pin.Model, Path | None]:
    """The Pinocchio model (all joints, ball joints and the root as asked) of a URDF."""
    text, path = _urdf_text(urdf)
    source = str(path) if path is not None else "the URDF text"
    check_urdf(text, source)  # every defect named before Pinocchio's parser sees it
    xml, balls, add_root = _prepare(text, base, source)
    try:
        if add_root == "floating":
            model = pin.buildModelFromXML(xml, pin.JointModelFreeFlyer())
        elif add_root == "ball":
            model = pin.buildModelFromXML(xml, pin.JointModelSpherical())
        else:
            model = pin.buildModelFromXML(xml)
    except (RuntimeError, ValueError) as e:
        raise URDFError(f"{source} could not be parsed as URDF: {e}") from e
    return _rebuild(model, balls), path


def _kind(model: pin.Model, j: int) -> str:
    """limbtrack's kind of joint j of a Pinocchio model, or UnsupportedJoint."""
    jm = model.joints[j]
    short = jm.shortname()
    if short == "JointModelSpherical":
        return "ball"
    if short == "JointModelFreeFlyer":
        if model.parents[j] != 0:
            raise UnsupportedJoint(
                model.names[j], "floating", "a floating joint must be the root of the chain"
            )
        return "floating"
    if jm.nv == 1 and jm.nq == 2:
        return "continuous"
    if jm.nv == 1 and jm.nq == 1:
        return (
            "prismatic" if "Prismatic" in short or short.startswith("JointModelP") else "revolute"
        )
    raise UnsupportedJoint(model.names[j], short)


@dataclass(frozen=True)
class JointInfo:
    """A tracked joint and where it sits in the filter's state.

    Attributes:
        name: the URDF joint name.
        kind: one of :data:`KINDS`.
        lower, upper: position limits [rad] (or [m] if prismatic); infinite where none
            (always for ball and floating joints).
        idx_q, nq: first index and size in the configuration (1, or 4 for a quaternion).
        idx_v, nv: first index and size in the tangent (1, or 3 for a rotation vector).
    """

    name: str
    kind: str
    lower: float
    upper: float
    idx_q: int = 0
    nq: int = 1
    idx_v: int = 0
    nv: int = 1

    @property
    def is_rotation(self) -> bool:
        """True for a ball joint or a moving root: a quaternion configuration."""
        return self.kind in ("ball", "floating")


@dataclass(frozen=True)
class ImuInfo:
    """A resolved IMU: its name, the reduced model's frame id, parent joint and placement."""

    name: str
    frame: str
    frame_id: int
    parent_joint: int
    T_joint_imu: pin.SE3 = field(repr=False)


class Limb:
    """A kinematic chain from a URDF, the joints to track and the IMUs on it.

    The filter's configuration ``q`` (size :attr:`nq`) holds one coordinate per 1-DoF joint
    and a unit quaternion ``(x, y, z, w)`` per ball joint or moving root, in tree order; its
    tangent (size :attr:`nv`) one coordinate per 1-DoF joint and a rotation vector [rad] per
    rotation: rates and accelerations in the child segment's axes, the error of an estimate
    in the parent's (see :mod:`limbtrack.manifold`).

    Args:
        urdf: a URDF file path, a model name (see :func:`limbtrack.catalog.find_urdf`), or
            the URDF's XML text.
        imus: IMU name -> a frame of the URDF (its axes are the sensor axes), or an
            :class:`ImuSite`. At least one IMU.
        joints: names of the joints to track (any of :data:`KINDS`). Default: every movable
            joint between the root and an IMU, the root included. The state and all
            outputs follow the model's tree order (:attr:`joint_names`), not this list's.
        reference_pose: joint name -> position [rad] of a 1-DoF joint. Joints that are not
            tracked are locked there (default zero; ball joints at the identity); for
            tracked joints it is the pose start-up pulls toward where the sensors cannot
            tell (e.g. heading about gravity).
        gravity: gravity in the URDF root frame [m/s^2], default (0, 0, -9.81).
        base: the root: ``"urdf"`` (as written), ``"fixed"``, ``"ball"`` or ``"floating"``.

    Raises:
        URDFError, FrameNotFound, JointNotFound, UnsupportedJoint: with the valid choices.

    Example:
        >>> limb = Limb("elbow_forearm", imus={"wrist": "wrist_imu"})
        >>> limb.joint_names
        ['elbow_flexion', 'forearm_pronation']
    """

    def __init__(
        self,
        urdf: str | Path,
        imus: Mapping[str, str | ImuSite],
        joints: Sequence[str] | None = None,
        reference_pose: Mapping[str, float] | None = None,
        gravity: Sequence[float] = (0.0, 0.0, -STANDARD_GRAVITY),
        base: str = "urdf",
    ) -> None:
        if base not in BASES:
            raise LimbtrackError(f"base must be one of {', '.join(BASES)}, got {base!r}")
        full, self.urdf_path = _load_full_model(urdf, base)
        #: the URDF's XML, as read (the OpenSim model is built from it)
        self.urdf_text: str = _urdf_text(urdf)[0]
        self.base = base
        self.robot_name: str = full.name
        if not imus:
            raise LimbtrackError("a limb needs at least one IMU (name -> frame)")
        gravity_world = np.asarray(gravity, dtype=float).reshape(-1)
        if gravity_world.shape != (3,) or not np.all(np.isfinite(gravity_world)):
            raise LimbtrackError(f"gravity must be 3 finite numbers [m/s^2], got {gravity}")
        if not 1.0 < np.linalg.norm(gravity_world) < 100.0:
            plain = ",".join(f"{v:g}" for v in gravity_world)
            raise LimbtrackError(
                f"gravity {plain} has magnitude {np.linalg.norm(gravity_world):.3g} m/s^2; "
                "expected about 9.81 (units are m/s^2)"
            )
        self.gravity_world: np.ndarray = gravity_world

        movable = [full.names[j] for j in range(1, full.njoints)]
        #: every movable joint of the URDF, tracked or locked, in tree order
        self.urdf_joint_names: list[str] = list(movable)
        frame_names = [f.name for f in full.frames if f.name != "universe"]

        # IMU frames: added to the full model before reduction so they survive it.
        imu_frames: dict[str, str] = {}
        for name, spec in imus.items():
            if isinstance(spec, ImuSite):
                if not full.existFrame(spec.parent):
                    raise FrameNotFound(spec.parent, frame_names)
                parent = full.frames[full.getFrameId(spec.parent)]
                frame_name = f"limbtrack_imu_{name}"
                full.addFrame(
                    pin.Frame(
                        frame_name,
                        parent.parentJoint,
                        full.getFrameId(spec.parent),
                        parent.placement * spec.T_parent_imu,
                        pin.FrameType.OP_FRAME,
                    )
                )
                imu_frames[name] = frame_name
            else:
                if not full.existFrame(spec):
                    raise FrameNotFound(spec, frame_names)
                imu_frames[name] = spec

        if joints is None:
            chain: set[int] = set()
            for frame_name in imu_frames.values():
                j = full.frames[full.getFrameId(frame_name)].parentJoint
                while j > 0:
                    chain.add(j)
                    j = full.parents[j]
            joints = [full.names[j] for j in sorted(chain)]
            if not joints:
                raise LimbtrackError(
                    "no movable joint between the URDF root and the IMU frames "
                    f"({', '.join(imu_frames.values())}): put an IMU on a moving segment"
                )
        joints = list(joints)
        if not joints:
            raise LimbtrackError("no joint to track: name at least one movable joint")
        for name in joints:
            if name not in movable:
                raise JointNotFound(name, movable)
        if len(set(joints)) != len(joints):
            raise LimbtrackError(f"joints listed twice in {joints}")
        for j in range(1, full.njoints):
            if full.names[j] in joints:
                _kind(full, j)  # raises for a kind limbtrack cannot track

        q_ref = pin.neutral(full)
        for name, value in (reference_pose or {}).items():
            if name not in movable:
                raise JointNotFound(name, movable)
            jm = full.joints[full.getJointId(name)]
            if jm.nv != 1:
                raise LimbtrackError(
                    f"reference_pose gives {name!r} one angle, but it is a "
                    f"{_kind(full, full.getJointId(name))} joint: reference poses are for "
                    "1-DoF joints (ball joints are locked at the identity)"
                )
            q_ref[jm.idx_q : jm.idx_q + jm.nq] = pin.integrate(
                _single_joint_model(jm), _single_neutral(jm), np.array([float(value)])
            )
        self.reference_pose: dict[str, float] = dict(reference_pose or {})
        locked = [full.getJointId(n) for n in movable if n not in joints]
        model = pin.buildReducedModel(full, locked, q_ref) if locked else full
        self._index(model, imu_frames)
        #: Three intersecting hinges the estimator tracks as one rotation
        #: (:mod:`limbtrack.spherical`); empty for the estimator's own model.
        self.spherical: list[SphericalGroup] = []
        self._reference_q: np.ndarray | None = None
        self._estimation: Limb | None = None
        imu_joints = [imu.parent_joint for imu in self.imus]
        taken = {f.name for f in model.frames} | set(self.joint_names)
        for j, axes, C in find_groups(model, [jt.kind for jt in self.joints], imu_joints):
            trio = self.joints[j - 1 : j + 2]
            names = tuple(jt.name for jt in trio)
            self.spherical.append(
                SphericalGroup(
                    group_name(names, taken),
                    names,  # type: ignore[arg-type]
                    axes,
                    C,
                    np.array([jt.lower for jt in trio]),
                    np.array([jt.upper for jt in trio]),
                )
            )

    def _index(self, model: pin.Model, imu_frames: Mapping[str, str]) -> None:
        """Set the model and everything indexed by it: joints, IMUs, kind codes."""
        self.model: pin.Model = model
        self.data: pin.Data = model.createData()
        # Reduced-model order (tree order) is the state order.
        self.joint_names: list[str] = [model.names[j] for j in range(1, model.njoints)]
        self.joints: list[JointInfo] = []
        iq = iv = 0
        for j in range(1, model.njoints):
            jm = model.joints[j]
            kind = _kind(model, j)
            lower, upper = -math.inf, math.inf
            if jm.nq == 1:
                lower = float(model.lowerPositionLimit[jm.idx_q])
                upper = float(model.upperPositionLimit[jm.idx_q])
                # Pinocchio fills missing limits with huge values: treat those as none.
                if not (np.isfinite(lower) and np.isfinite(upper)) or lower >= upper:
                    lower, upper = -math.inf, math.inf
                if abs(lower) > 1e10 or abs(upper) > 1e10:
                    lower, upper = -math.inf, math.inf
            nq, nv = manifold.NQ[_KIND_CODE[kind]], manifold.NV[_KIND_CODE[kind]]
            self.joints.append(JointInfo(model.names[j], kind, lower, upper, iq, nq, iv, nv))
            iq, iv = iq + nq, iv + nv

        self.imus: list[ImuInfo] = []
        for name, frame_name in imu_frames.items():
            fid = model.getFrameId(frame_name)
            frame = model.frames[fid]
            self.imus.append(ImuInfo(name, frame_name, fid, frame.parentJoint, frame.placement))
        for imu in self.imus:
            if imu.parent_joint == 0:
                raise LimbtrackError(
                    f"IMU {imu.name!r} is on frame {imu.frame!r}, which no tracked joint moves;"
                    f" tracked joints: {', '.join(self.joint_names)}"
                )
        self.kind_codes = np.array([-1] + [_KIND_CODE[j.kind] for j in self.joints], dtype=np.int64)
        self.iq = np.array([0] + [j.idx_q for j in self.joints], dtype=np.int64)
        self.iv = np.array([0] + [j.idx_v for j in self.joints], dtype=np.int64)
        self._all_scalar = not any(j.is_rotation for j in self.joints)

    def estimation(self) -> Limb:
        """The limb as the estimator tracks it: every spherical triple
        (:attr:`spherical`) one ball joint, named ``"a+b+c"`` after its three joints and
        placed where the first is (the same limb when there is none). Its configuration
        holds that joint's rotation ``Rot(b1, t1) Rot(b2, t2) Rot(b3, t3)`` as a
        quaternion; :class:`~limbtrack.spherical.Charts` converts between the two."""
        if not self.spherical:
            return self
        if self._estimation is None:
            firsts = {self.joint_names.index(g.names[0]) + 1: g for g in self.spherical}
            model = _merge_spherical(self.model, {j: (g.C, g.name) for j, g in firsts.items()})
            est = copy.copy(self)
            est._index(model, {imu.name: imu.frame for imu in self.imus})
            est.spherical, est._estimation = [], None
            q_ref = est.neutral()
            for j in est.joints:
                group = next((g for g in self.spherical if g.name == j.name), None)
                if group is not None:
                    angles = [float(self.reference_pose.get(n, 0.0)) for n in group.names]
                    quat = pin.Quaternion(group.rotation(angles)).coeffs()
                    q_ref[j.idx_q : j.idx_q + 4] = quat
                elif not j.is_rotation:
                    q_ref[j.idx_q] = float(self.reference_pose.get(j.name, 0.0))
            est._reference_q = q_ref
            self._estimation = est
        return self._estimation

    # ------------------------------------------------------------------ properties
    @property
    def nq(self) -> int:
        """Size of the filter's configuration (1 per 1-DoF joint, 4 per rotation)."""
        return sum(j.nq for j in self.joints)

    @property
    def nv(self) -> int:
        """Size of the tangent: degrees of freedom (1 per 1-DoF joint, 3 per rotation)."""
        return sum(j.nv for j in self.joints)

    @property
    def floating(self) -> bool:
        """True when the root is floating: its linear acceleration is a state too."""
        return bool(self.joints) and self.joints[0].kind == "floating"

    @property
    def imu_names(self) -> list[str]:
        return [imu.name for imu in self.imus]

    @property
    def tangent_names(self) -> list[str]:
        """Name of every tangent coordinate: ``J`` for 1-DoF, ``J_x, J_y, J_z`` otherwise."""
        out: list[str] = []
        for j in self.joints:
            out += [f"{j.name}_{a}" for a in "xyz"] if j.is_rotation else [j.name]
        return out

    @property
    def tangent_joint(self) -> list[str]:
        """The joint of every tangent coordinate."""
        return [j.name for j in self.joints for _ in range(j.nv)]

    @property
    def lower(self) -> np.ndarray:
        """Lower position limit per tangent coordinate [rad] (-inf where none)."""
        return np.array([j.lower for j in self.joints for _ in range(j.nv)])

    @property
    def upper(self) -> np.ndarray:
        """Upper position limit per tangent coordinate [rad] (+inf where none)."""
        return np.array([j.upper for j in self.joints for _ in range(j.nv)])

    @property
    def scalar_mask(self) -> np.ndarray:
        """True for tangent coordinates of 1-DoF joints (their q entry is the coordinate)."""
        return np.array([not j.is_rotation for j in self.joints for _ in range(j.nv)])

    # ------------------------------------------------------------------ configurations
    def neutral(self) -> np.ndarray:
        """The zero configuration (angles 0, identity rotations), shape (nq,)."""
        return manifold.neutral(self.kind_codes, self.iq, self.nq)

    def reference(self) -> np.ndarray:
        """The reference configuration: ``reference_pose`` angles, identity rotations
        (a spherical triple's rotation of its reference angles, in the estimator's model)."""
        if self._reference_q is not None:
            return self._reference_q.copy()
        q = self.neutral()
        for j in self.joints:
            if not j.is_rotation:
                q[j.idx_q] = float(self.reference_pose.get(j.name, 0.0))
        return q

    def integrate(self, q: np.ndarray, step: np.ndarray) -> np.ndarray:
        """The configuration q (nq,) moved by a step of the motion (nv,): angles added,
        rotations ``q exp(D)`` with D in the child's axes (``pin.integrate``)."""
        if self._all_scalar:  # 1-DoF joints only: the sum
            return np.asarray(q, dtype=float) + np.asarray(step, dtype=float)
        out = np.asarray(q, dtype=float).copy()
        manifold.integrate(self.kind_codes, self.iq, self.iv, out, np.asarray(step, float), out)
        return out

    def displacement(self, q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
        """The step of the motion (nv,) from q0 to q1: ``q1 = integrate(q0, step)``
        (rotations in the child's axes)."""
        if self._all_scalar:
            return np.asarray(q1, dtype=float) - np.asarray(q0, dtype=float)
        out = np.empty(self.nv)
        manifold.displacement(
            self.kind_codes, self.iq, self.iv, np.asarray(q0, float), np.asarray(q1, float), out
        )
        return out

    def retract(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """q (+) dq, the error chart: angles added, rotations ``exp(d) q`` with d in the
        parent's axes (the world's for a root; see :mod:`limbtrack.manifold`)."""
        if self._all_scalar:
            return np.asarray(q, dtype=float) + np.asarray(dq, dtype=float)
        out = np.asarray(q, dtype=float).copy()
        manifold.retract(self.kind_codes, self.iq, self.iv, out, np.asarray(dq, float), out)
        return out

    def difference(self, q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
        """q1 (-) q0: the error dq (nv,) with q1 = q0 (+) dq (:meth:`retract`)."""
        if self._all_scalar:
            return np.asarray(q1, dtype=float) - np.asarray(q0, dtype=float)
        out = np.empty(self.nv)
        manifold.difference(
            self.kind_codes, self.iq, self.iv, np.asarray(q0, float), np.asarray(q1, float), out
        )
        return out

    def random_configuration(self, rng: np.random.Generator) -> np.ndarray:
        """A configuration drawn uniformly within the limits ([-pi, pi] where none) and
        uniform rotations."""
        q = self.neutral()
        for j in self.joints:
            if j.is_rotation:
                u = rng.normal(size=4)
                q[j.idx_q : j.idx_q + 4] = u / np.linalg.norm(u)
            else:
                lo = j.lower if math.isfinite(j.lower) else -math.pi
                hi = j.upper if math.isfinite(j.upper) else math.pi
                q[j.idx_q] = rng.uniform(lo, hi)
        return q

    def configuration(self, q: np.ndarray) -> np.ndarray:
        """Pinocchio configuration (model.nq) of a filter configuration q (nq,).

        1-DoF angles as they are ((cos, sin) for continuous joints), quaternions as they
        are, a floating root at the origin (its position is not estimated).
        """
        q = np.asarray(q, dtype=float)
        out = pin.neutral(self.model)
        for j, info in zip(self.model.joints[1:], self.joints):
            a = info.idx_q
            if info.kind == "continuous":
                out[j.idx_q : j.idx_q + 2] = (math.cos(q[a]), math.sin(q[a]))
            elif info.kind == "floating":
                out[j.idx_q + 3 : j.idx_q + 7] = q[a : a + 4]
            else:
                out[j.idx_q : j.idx_q + info.nq] = q[a : a + info.nq]
        return out

    def pinocchio_state(
        self,
        q: np.ndarray,
        v: np.ndarray,
        a: np.ndarray,
        base_accel: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pinocchio's (q, v, a) for the filter's q (nq,), v and a (nv,) and, for a floating
        root, its classical linear acceleration [m/s^2] in the root segment's axes.

        A floating root has linear velocity 0 in Pinocchio (so its spatial acceleration
        equals the classical one); no reading depends on that velocity.
        """
        v_pin = np.zeros(self.model.nv)
        a_pin = np.zeros(self.model.nv)
        for j, info in zip(self.model.joints[1:], self.joints):
            src = slice(info.idx_v, info.idx_v + info.nv)
            if info.kind == "floating":
                v_pin[j.idx_v + 3 : j.idx_v + 6] = v[src]
                a_pin[j.idx_v + 3 : j.idx_v + 6] = a[src]
                if base_accel is not None:
                    a_pin[j.idx_v : j.idx_v + 3] = base_accel
            else:
                v_pin[j.idx_v : j.idx_v + info.nv] = v[src]
                a_pin[j.idx_v : j.idx_v + info.nv] = a[src]
        return self.configuration(q), v_pin, a_pin

    def coordinates(self, q_pin: np.ndarray) -> np.ndarray:
        """The filter configuration (nq,) of a Pinocchio configuration (model.nq,)."""
        q_pin = np.asarray(q_pin, dtype=float)
        out = self.neutral()
        for j, info in zip(self.model.joints[1:], self.joints):
            a = info.idx_q
            if info.kind == "continuous":
                out[a] = math.atan2(q_pin[j.idx_q + 1], q_pin[j.idx_q])
            elif info.kind == "floating":
                out[a : a + 4] = q_pin[j.idx_q + 3 : j.idx_q + 7]
            else:
                out[a : a + info.nq] = q_pin[j.idx_q : j.idx_q + info.nq]
        return out

    def T_world_imu(self, q: np.ndarray) -> list[pin.SE3]:
        """Placement of every IMU frame in the world (URDF root) frame at configuration q
        (a floating root at the origin)."""
        pin.framesForwardKinematics(self.model, self.data, self.configuration(q))
        return [self.data.oMf[imu.frame_id].copy() for imu in self.imus]

    def remounted(self, placements: Mapping[str, pin.SE3]) -> Limb:
        """The same limb with some IMUs placed anew on their segments.

        Args:
            placements: IMU name -> its placement in its parent joint's frame
                (``T_joint_imu``, as :attr:`ImuInfo.T_joint_imu`); IMUs not named keep theirs.

        Returns:
            A copy sharing nothing mutable with this limb (model, data, IMU list).
        """
        unknown = set(placements) - set(self.imu_names)
        if unknown:
            raise LimbtrackError(
                f"no IMU named {', '.join(sorted(unknown))}; IMUs: {', '.join(self.imu_names)}"
            )
        new = copy.copy(self)
        new.model = self.model.copy()
        new.imus = []
        for imu in self.imus:
            T = placements.get(imu.name, imu.T_joint_imu).copy()
            new.model.frames[imu.frame_id].placement = T
            new.imus.append(replace(imu, T_joint_imu=T))
        new.data = new.model.createData()
        return new

    def __repr__(self) -> str:
        return (
            f"Limb({self.robot_name!r}, joints={self.joint_names}, "
            f"imus={[(i.name, i.frame) for i in self.imus]})"
        )


def _single_joint_model(jm: pin.JointModel) -> pin.Model:
    model = pin.Model()
    model.addJoint(0, jm, pin.SE3.Identity(), "j")
    return model


def _single_neutral(jm: pin.JointModel) -> np.ndarray:
    return pin.neutral(_single_joint_model(jm))
