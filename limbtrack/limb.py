"""A limb: a URDF kinematic chain, the joints to track, and the IMUs on it.

The URDF is read by Pinocchio (kinematics only: meshes are never loaded). Joints not
tracked are locked at a reference pose (zero unless given) with
``pinocchio.buildReducedModel``, so the filter only carries the joints the user names. IMUs
are frames of the URDF (a link, or the child of a fixed joint) whose axes are the sensor
axes, or sites attached in code to a parent frame with a placement (:class:`ImuSite`).

Frames: "world" is the URDF's root frame (the base is fixed). Gravity is a vector in that
frame, (0, 0, -9.81) m/s^2 by default; many human models are y-up and want (0, -9.81, 0).
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

from limbtrack.catalog import find_urdf
from limbtrack.errors import (
    FrameNotFound,
    JointNotFound,
    LimbtrackError,
    UnsupportedJoint,
    URDFError,
)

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


def _is_xml(text: str) -> bool:
    return "<robot" in text


def _load_full_model(urdf: str | Path) -> tuple[pin.Model, Path | None]:
    """Build the Pinocchio model (fixed base) from a file path, a model name or XML text."""
    if isinstance(urdf, str) and _is_xml(urdf):
        try:
            return pin.buildModelFromXML(urdf), None
        except (RuntimeError, ValueError) as e:
            raise URDFError(f"the URDF text could not be parsed: {e}") from e
    path = find_urdf(urdf)
    try:
        text = path.read_text()
    except OSError as e:
        raise URDFError(f"cannot read URDF {path}: {e}") from e
    if not _is_xml(text):
        raise URDFError(f"{path} is not a URDF: no <robot> element")
    try:
        return pin.buildModelFromXML(text), path
    except (RuntimeError, ValueError) as e:
        raise URDFError(f"{path} could not be parsed as URDF: {e}") from e


@dataclass(frozen=True)
class JointInfo:
    """A tracked joint: its name, type and position limits [rad] (or [m] if prismatic)."""

    name: str
    kind: str
    lower: float
    upper: float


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

    Args:
        urdf: a URDF file path, a model name (see :func:`limbtrack.catalog.find_urdf`), or
            the URDF's XML text.
        imus: IMU name -> a frame of the URDF (its axes are the sensor axes), or an
            :class:`ImuSite`. At least one IMU.
        joints: names of the joints to track (1-DoF: revolute, continuous, prismatic).
            Default: every movable joint between the root and an IMU. The state and all
            outputs follow the model's tree order (:attr:`joint_names`), not this list's.
        reference_pose: joint name -> position [rad]. Joints that are not tracked are
            locked there (default zero); for tracked joints it is the pose start-up pulls
            toward where the sensors cannot tell (e.g. heading about gravity).
        gravity: gravity in the URDF root frame [m/s^2], default (0, 0, -9.81).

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
    ) -> None:
        full, self.urdf_path = _load_full_model(urdf)
        self.robot_name: str = full.name
        if not imus:
            raise LimbtrackError("a limb needs at least one IMU (name -> frame)")
        gravity_world = np.asarray(gravity, dtype=float).reshape(-1)
        if gravity_world.shape != (3,) or not np.all(np.isfinite(gravity_world)):
            raise LimbtrackError(f"gravity must be 3 finite numbers [m/s^2], got {gravity}")
        if not 1.0 < np.linalg.norm(gravity_world) < 100.0:
            raise LimbtrackError(
                f"gravity {tuple(gravity_world)} has magnitude {np.linalg.norm(gravity_world):.3g}"
                " m/s^2; expected about 9.81 (units are m/s^2)"
            )
        self.gravity_world: np.ndarray = gravity_world

        movable = [full.names[j] for j in range(1, full.njoints)]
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
        for name in joints:
            jm = full.joints[full.getJointId(name)]
            if jm.nv != 1:
                raise UnsupportedJoint(name, jm.shortname())

        q_ref = pin.neutral(full)
        for name, value in (reference_pose or {}).items():
            if name not in movable:
                raise JointNotFound(name, movable)
            jm = full.joints[full.getJointId(name)]
            if jm.nv != 1:
                raise UnsupportedJoint(name, jm.shortname())
            q_ref[jm.idx_q : jm.idx_q + jm.nq] = pin.integrate(
                _single_joint_model(jm), _single_neutral(jm), np.array([float(value)])
            )
        self.reference_pose: dict[str, float] = dict(reference_pose or {})
        locked = [full.getJointId(n) for n in movable if n not in joints]
        model = pin.buildReducedModel(full, locked, q_ref) if locked else full
        self.model: pin.Model = model
        self.data: pin.Data = model.createData()
        # Reduced-model order (tree order) is the state order.
        self.joint_names: list[str] = [model.names[j] for j in range(1, model.njoints)]
        self.joints: list[JointInfo] = []
        for j in range(1, model.njoints):
            jm = model.joints[j]
            kind = jm.shortname()
            if jm.nq == 1:
                lower = float(model.lowerPositionLimit[jm.idx_q])
                upper = float(model.upperPositionLimit[jm.idx_q])
                if not (np.isfinite(lower) and np.isfinite(upper)) or lower >= upper:
                    lower, upper = -math.inf, math.inf
                # Pinocchio fills missing limits with huge values: treat those as none.
                if abs(lower) > 1e10 or abs(upper) > 1e10:
                    lower, upper = -math.inf, math.inf
            else:
                lower, upper = -math.inf, math.inf
            self.joints.append(JointInfo(model.names[j], kind, lower, upper))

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
        self._q_neutral = pin.neutral(model)

    # ------------------------------------------------------------------ properties
    @property
    def nv(self) -> int:
        """Number of tracked joints (degrees of freedom)."""
        return int(self.model.nv)

    @property
    def imu_names(self) -> list[str]:
        return [imu.name for imu in self.imus]

    @property
    def lower(self) -> np.ndarray:
        """Lower position limit per tracked joint [rad] (-inf where none)."""
        return np.array([j.lower for j in self.joints])

    @property
    def upper(self) -> np.ndarray:
        """Upper position limit per tracked joint [rad] (+inf where none)."""
        return np.array([j.upper for j in self.joints])

    def configuration(self, theta: np.ndarray) -> np.ndarray:
        """Pinocchio configuration q for joint coordinates theta [rad], shape (nv,).

        q = integrate(neutral, theta): the identity for revolute and prismatic joints,
        (cos, sin) for continuous ones. Joints whose configuration is not a plain angle
        (spherical, free-flyer) would enter here through the same two functions.
        """
        return pin.integrate(self.model, self._q_neutral, np.asarray(theta, dtype=float))

    def coordinates(self, q: np.ndarray) -> np.ndarray:
        """Joint coordinates theta [rad] of a configuration q: difference(neutral, q)."""
        return pin.difference(self.model, self._q_neutral, np.asarray(q, dtype=float))

    def T_world_imu(self, theta: np.ndarray) -> list[pin.SE3]:
        """Placement of every IMU frame in the world (URDF root) frame at joint angles theta."""
        pin.framesForwardKinematics(self.model, self.data, self.configuration(theta))
        return [self.data.oMf[imu.frame_id].copy() for imu in self.imus]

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
