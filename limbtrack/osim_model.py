"""An OpenSim model (``.osim``) of a limb, on which limbtrack's motions and orientations fit.

:func:`osim_model` writes the limb's URDF as an OpenSim 4 model, in plain XML (writing it
needs nothing beyond limbtrack; the tests read it back with the ``opensim`` package):

* **ground** is the URDF's root frame, the frame limbtrack's world is; ``gravity`` is the
  limb's (:attr:`~limbtrack.limb.Limb.gravity_world`). With a moving root added by
  ``base`` (``--base floating`` or ``ball``), the root link is a body on that root joint,
  named ``root_joint`` as in Pinocchio and in the estimates.
* **bodies**: one per URDF link but the root, with the URDF's mass, centre of mass and
  inertia (about the centre of mass, in the link's axes); where the URDF has none,
  :data:`PLACEHOLDER_MASS` and :data:`PLACEHOLDER_INERTIA` (OpenSim cannot build a chain
  that ends in a massless body; kinematics do not use them).
* **joints**, one per URDF joint, named as in the URDF, between the bodies of its parent
  and child links:

  ===========================  ===============  ===========================================
  URDF / limbtrack joint        OpenSim joint    coordinates (the ``.mot``'s columns)
  ===========================  ===============  ===========================================
  revolute, continuous          PinJoint         ``J`` [rad], the URDF's limits
  prismatic                     SliderJoint      ``J`` [m], the URDF's limits
  ball (spherical)              BallJoint        ``J_rx, J_ry, J_rz``: R = Rx Ry Rz
  floating (a moving root)      FreeJoint        ``J_rx, J_ry, J_rz``, ``J_tx, J_ty, J_tz``
  fixed                         WeldJoint        none
  ===========================  ===============  ===========================================

  A PinJoint turns about the z axis of its frames and a SliderJoint slides along x: both
  frames are the URDF joint's frame turned so that that axis is the URDF's ``axis``, so
  that R_parent_child(q) is the URDF's exactly. Joints limbtrack does not track (not in
  ``joints``) are locked at the limb's reference pose. A root's translation is not
  estimated: ``J_tx, J_ty, J_tz`` stay at 0.
* **IMU frames**: one ``PhysicalOffsetFrame`` per IMU on the body of its segment, named
  as the OpenSense orientation table's column (``<segment>_imu``,
  :func:`limbtrack.opensim.orientation_columns`), at the IMU's site, with the segment's
  axes: the orientation table holds each segment's orientation, so that with the motion
  set on the model every IMU frame is where the table says. (OpenSense finds frames by
  name: a URDF link that is an IMU's own frame and bears the column's name, as the
  shipped models' ``thigh_imu`` does, is left out, the IMU frame standing for it; any
  other link with that name is refused.)
* **default pose**: the first row of a motion when one is given (so that OpenSense's IMU
  placer, which takes the model's default pose as the pose of the table's first row,
  places the frames where they are), else the reference pose.

Coordinates are not clamped (``clamped`` false): the range is the URDF's, the values are
what the estimates say.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from limbtrack import writer
from limbtrack.errors import LimbtrackError, RecordingError, UnsupportedJoint
from limbtrack.limb import _prepare
from limbtrack.opensim import (
    EULER_SUFFIXES,
    QUAT_SUFFIXES,
    EstimateColumns,
    euler_xyz,
    orientation_columns,
    read_estimates,
    segment_frames,
)

if TYPE_CHECKING:
    from limbtrack.limb import Limb

#: OpenSim document version written (OpenSim 4.0 and later read it).
DOCUMENT_VERSION = "40000"
#: Translations of a FreeJoint, after its rotations.
TRANSLATION_SUFFIXES = ("_tx", "_ty", "_tz")
#: Range of a rotation without limits [rad] (not clamped: only the GUI's sliders use it).
FREE_ANGLE = 2 * math.pi
#: Range of a translation without limits [m].
FREE_LENGTH = 10.0
#: Mass [kg] and principal moments [kg m^2] of a body whose URDF link has no inertial (the
#: shipped models are kinematics only): Simbody cannot build a chain that ends in a massless
#: body. Small enough to be seen as a placeholder; kinematics (IMU placer, IMU inverse
#: kinematics) do not use them.
PLACEHOLDER_MASS = 1e-3
PLACEHOLDER_INERTIA = 1e-6


def _vec(values: np.ndarray | tuple | list) -> str:
    return " ".join(f"{float(v):.17g}" for v in values)


def _floats(text: str | None, count: int = 3, default: float = 0.0) -> np.ndarray:
    if not text:
        return np.full(count, default)
    return np.array([float(v) for v in text.split()])


def _origin(element: ET.Element | None) -> pin.SE3:
    """The placement of a URDF ``<origin xyz rpy>`` (identity where absent)."""
    origin = element.find("origin") if element is not None else None
    if origin is None:
        return pin.SE3.Identity()
    xyz = _floats(origin.get("xyz"))
    rpy = _floats(origin.get("rpy"))
    return pin.SE3(pin.rpy.rpyToMatrix(*rpy), xyz)


def _turn_to(axis: np.ndarray, along: np.ndarray) -> np.ndarray:
    """A rotation R with R @ along = axis (unit vectors); the smallest such turn."""
    axis = axis / np.linalg.norm(axis)
    c = float(np.dot(along, axis))
    if c > 1.0 - 1e-12:
        return np.eye(3)
    if c < -1.0 + 1e-12:  # half a turn about any axis normal to ``along``
        helper = np.array([1.0, 0.0, 0.0]) if abs(along[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        normal = np.cross(along, helper)
        return pin.exp3(np.pi * normal / np.linalg.norm(normal))
    w = np.cross(along, axis)
    return pin.exp3(w / np.linalg.norm(w) * math.acos(c))


def _xyz_euler(R: np.ndarray) -> np.ndarray:
    """OpenSim's frame ``orientation``: body-fixed X-Y-Z angles [rad], R = Rx Ry Rz."""
    return euler_xyz(np.roll(np.asarray(pin.Quaternion(R).coeffs(), dtype=float), 1))[0]


def _sub(parent: ET.Element, tag: str, text: str | None = None, **attrib: str) -> ET.Element:
    element = ET.SubElement(parent, tag, attrib)
    if text is not None:
        element.text = text
    return element


def _offset_frame(parent: ET.Element, name: str, socket: str, T: pin.SE3) -> ET.Element:
    frame = _sub(parent, "PhysicalOffsetFrame", name=name)
    _sub(frame, "socket_parent", socket)
    _sub(frame, "translation", _vec(T.translation))
    _sub(frame, "orientation", _vec(_xyz_euler(T.rotation)))
    return frame


def _coordinate(
    parent: ET.Element,
    name: str,
    value: float,
    lower: float,
    upper: float,
    locked: bool,
) -> None:
    c = _sub(parent, "Coordinate", name=name)
    _sub(c, "default_value", f"{value:.17g}")
    _sub(c, "default_speed_value", "0")
    _sub(c, "range", f"{lower:.17g} {upper:.17g}")
    _sub(c, "clamped", "false")
    _sub(c, "locked", "true" if locked else "false")


def _body(bodies: ET.Element, link: ET.Element) -> ET.Element:
    """A Body with the URDF link's inertia (about its centre of mass, in the link's axes)."""
    body = _sub(bodies, "Body", name=link.get("name", ""))
    inertial = link.find("inertial")
    mass, com, inertia = 0.0, np.zeros(3), np.zeros((3, 3))
    if inertial is not None:
        T = _origin(inertial)
        mass_el, tensor = inertial.find("mass"), inertial.find("inertia")
        mass = float(mass_el.get("value", "0")) if mass_el is not None else 0.0
        com = T.translation
        if tensor is not None:
            get = {k: float(tensor.get(k, "0")) for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
            local = np.array(
                [
                    [get["ixx"], get["ixy"], get["ixz"]],
                    [get["ixy"], get["iyy"], get["iyz"]],
                    [get["ixz"], get["iyz"], get["izz"]],
                ]
            )
            inertia = T.rotation @ local @ T.rotation.T
    if inertial is None:  # Simbody refuses massless bodies at the end of a chain
        mass, inertia = PLACEHOLDER_MASS, np.eye(3) * PLACEHOLDER_INERTIA
    _sub(body, "mass", f"{mass:.17g}")
    _sub(body, "mass_center", _vec(com))
    six = [inertia[0, 0], inertia[1, 1], inertia[2, 2], inertia[0, 1], inertia[0, 2], inertia[1, 2]]
    _sub(body, "inertia", _vec(six))
    return body


class _Pose:
    """Default coordinate values [rad or m] and which coordinates are locked."""

    def __init__(self, limb: Limb, values: Mapping[str, float] | None) -> None:
        self.limb = limb
        self.tracked = set(limb.joint_names)
        self.values = dict(values or {})

    def scalar(self, joint: str) -> tuple[float, bool]:
        if joint in self.tracked:
            return float(self.values.get(joint, self.limb.reference_pose.get(joint, 0.0))), False
        return float(self.limb.reference_pose.get(joint, 0.0)), True

    def rotation(self, joint: str) -> tuple[np.ndarray, bool]:
        angles = [self.values.get(joint + s, 0.0) for s in EULER_SUFFIXES]
        return np.array(angles, dtype=float), joint not in self.tracked


def first_pose(limb: Limb, motion: str | Path) -> dict[str, float]:
    """The first row of a motion as the model's coordinate values [rad, m], by coordinate.

    Args:
        limb: the limb (its joints' kinds say which columns are angles).
        motion: an estimates CSV (its quaternions become X-Y-Z Euler angles) or a ``.mot``
            / ``.sto`` motion limbtrack wrote (degrees, or radians if ``inDegrees=no``).

    Raises:
        RecordingError: the file lacks a tracked joint's column (naming them) or cannot be
            read.
    """
    path = Path(motion)
    if path.suffix.lower() in (".mot", ".sto"):
        names, row, degrees = _first_motion_row(path)
        values = dict(zip(names, row))
        out: dict[str, float] = {}
        missing = []
        for joint in limb.joints:
            columns = [joint.name]
            if joint.is_rotation:
                columns = [joint.name + s for s in EULER_SUFFIXES]
            for column in columns:
                if column not in values:
                    missing.append(column)
                    continue
                in_degrees = degrees and joint.kind != "prismatic"
                out[column] = math.radians(values[column]) if in_degrees else values[column]
        if missing:
            raise RecordingError(
                f"{path} has no column(s) {', '.join(missing)} for the limb's joints; columns: "
                f"{', '.join(names) or '(none)'}"
            )
        return out
    estimates, table = read_estimates(path)
    index = {c: i for i, c in enumerate(estimates.header)}
    _require_joints(limb, estimates, path)
    out = {}
    for joint in limb.joints:
        if joint.is_rotation:
            quat_wxyz = table[0, [index[joint.name + s] for s in QUAT_SUFFIXES]]
            for s, angle in zip(EULER_SUFFIXES, euler_xyz(quat_wxyz)[0]):
                out[joint.name + s] = float(angle)
        else:
            out[joint.name] = float(table[0, index[joint.name]])
    return out


def _require_joints(limb: Limb, columns: EstimateColumns, path: Path) -> None:
    missing = [
        j.name
        for j in limb.joints
        if (j.name not in columns.quaternion if j.is_rotation else j.name not in columns.scalar)
    ]
    if missing:
        raise RecordingError(
            f"{path} has no estimates of joint(s) {', '.join(missing)}; joints in the file: "
            f"{', '.join(columns.joints) or '(none)'}"
        )


def _first_motion_row(path: Path) -> tuple[list[str], list[float], bool]:
    """Column names (without ``time``), the first row and whether it is in degrees."""
    degrees = True
    try:
        with open(path, encoding="utf-8") as f:
            for line in f:
                text = line.strip()
                if text.lower().startswith("indegrees="):
                    degrees = text.split("=", 1)[1].strip().lower() == "yes"
                if text.lower() == "endheader":
                    break
            else:
                raise RecordingError(f"{path} is not an OpenSim motion: no 'endheader' line")
            header = f.readline().split()
            first = f.readline().split()
    except OSError as e:
        raise RecordingError(f"cannot read motion {path}: {e.strerror or e}") from None
    if not header or header[0] != "time" or len(first) != len(header):
        raise RecordingError(f"{path}: expected a 'time' column and a first row of numbers")
    try:
        row = [float(v) for v in first[1:]]
    except ValueError:
        raise RecordingError(f"{path}: the first row is not all numbers") from None
    return header[1:], row, degrees


def osim_model(limb: Limb, pose: Mapping[str, float] | None = None) -> str:
    """The limb as an OpenSim model, XML text (see the module docstring).

    Args:
        limb: the limb (URDF, tracked joints, reference pose, root, gravity, IMUs).
        pose: default coordinate values by coordinate name [rad, m] (:func:`first_pose`);
            tracked coordinates not given take the reference pose.

    Raises:
        UnsupportedJoint: a URDF joint OpenSim's joint types here cannot stand for (planar).
    """
    robot_xml, balls, add_root = _prepare(limb.urdf_text, limb.base, limb.robot_name)
    robot = ET.fromstring(robot_xml)
    links = {link.get("name", ""): link for link in robot.findall("link")}
    joints = robot.findall("joint")
    held = {j.find("child").get("link") for j in joints}  # type: ignore[union-attr]
    root = next(name for name in links if name not in held)
    values = _Pose(limb, pose)

    document = ET.Element("OpenSimDocument", Version=DOCUMENT_VERSION)
    model = _sub(document, "Model", name=limb.robot_name)
    _sub(model, "credits", "written by limbtrack from the URDF " + str(limb.urdf_path or "text"))
    _sub(model, "publications", "")
    _sub(model, "length_units", "meters")
    _sub(model, "force_units", "N")
    _sub(model, "gravity", _vec(limb.gravity_world))
    ground = _sub(model, "Ground", name="ground")
    bodies = _sub(_sub(model, "BodySet", name="bodyset"), "objects")
    joint_set = _sub(_sub(model, "JointSet", name="jointset"), "objects")

    def socket(link: str) -> str:
        return "/ground" if (link == root and not add_root) else f"/bodyset/{link}"

    if add_root:  # a moving root limbtrack adds: Pinocchio's "root_joint"
        _body(bodies, links[root])
        kind = "floating" if add_root == "floating" else "ball"
        _joint(joint_set, "root_joint", kind, "/ground", socket(root), pin.SE3.Identity(),
               np.array([0.0, 0.0, 1.0]), None, values)  # fmt: skip
    names = orientation_columns(limb)
    parents = {j.find("parent").get("link") for j in joints}  # type: ignore[union-attr]
    left_out = set()
    for joint in joints:
        child = joint.find("child").get("link", "")  # type: ignore[union-attr]
        if child not in names:
            continue
        if (
            joint.get("type") == "fixed"
            and child not in parents
            and links[child].find("inertial") is None
        ):
            left_out.add(child)  # the IMU's own link: the IMU frame stands for it
        else:
            raise LimbtrackError(
                f"URDF link {child!r} has the name of an IMU frame of the OpenSim model "
                f"(the orientation table's column {child!r}); rename the link"
            )
    for joint in _tree_order(joints, root):
        name = joint.get("name", "")
        kind = joint.get("type", "fixed")
        if joint.find("child").get("link") in left_out:  # type: ignore[union-attr]
            continue
        if kind == "floating":
            kind = "ball" if name in balls else "floating"
        parent = joint.find("parent").get("link", "")  # type: ignore[union-attr]
        child = joint.find("child").get("link", "")  # type: ignore[union-attr]
        _body(bodies, links[child])
        axis_el = joint.find("axis")
        axis = _floats(axis_el.get("xyz") if axis_el is not None else None, default=0.0)
        if axis_el is None or not np.any(axis):
            axis = np.array([1.0, 0.0, 0.0])
        _joint(joint_set, name, kind, socket(parent), socket(child), _origin(joint), axis,
               joint.find("limit"), values)  # fmt: skip

    for (segment, fid), imu, frame_name in zip(segment_frames(limb), limb.imus, names):
        frames = limb.model.frames
        T_segment_imu = frames[fid].placement.inverse() * frames[imu.frame_id].placement
        if frames[fid].parentJoint != frames[imu.frame_id].parentJoint:
            raise LimbtrackError(f"IMU {imu.name!r} is not fixed to segment {segment!r}")
        site = pin.SE3(np.eye(3), T_segment_imu.translation)  # the segment's axes
        if segment == root and not add_root:
            components = ground.find("components")
            if components is None:
                components = _sub(ground, "components")
        else:
            body = next(b for b in bodies if b.get("name") == segment)
            components = body.find("components")
            if components is None:
                components = _sub(body, "components")
        _offset_frame(components, frame_name, "..", site)
    ET.indent(document, space="\t")
    return '<?xml version="1.0" encoding="UTF-8" ?>\n' + ET.tostring(document, encoding="unicode")


def _tree_order(joints: list[ET.Element], root: str) -> list[ET.Element]:
    """The joints from the root outward (each after the joint holding its parent link)."""
    by_parent: dict[str, list[ET.Element]] = {}
    for joint in joints:
        by_parent.setdefault(joint.find("parent").get("link", ""), []).append(joint)  # type: ignore[union-attr]
    out: list[ET.Element] = []
    frontier = [root]
    while frontier:
        link = frontier.pop(0)
        for joint in by_parent.get(link, []):
            out.append(joint)
            frontier.append(joint.find("child").get("link", ""))  # type: ignore[union-attr]
    return out


def _limits(limit: ET.Element | None, free: float) -> tuple[float, float]:
    if limit is None or limit.get("lower") is None or limit.get("upper") is None:
        return -free, free
    lower, upper = float(limit.get("lower", "0")), float(limit.get("upper", "0"))
    return (lower, upper) if lower < upper else (-free, free)


def _joint(
    joint_set: ET.Element,
    name: str,
    kind: str,
    parent: str,
    child: str,
    T_parent_joint: pin.SE3,
    axis: np.ndarray,
    limit: ET.Element | None,
    pose: _Pose,
) -> None:
    """One OpenSim joint for a URDF joint (the module docstring's table)."""
    tag = {
        "revolute": "PinJoint",
        "continuous": "PinJoint",
        "prismatic": "SliderJoint",
        "ball": "BallJoint",
        "floating": "FreeJoint",
        "fixed": "WeldJoint",
    }.get(kind)
    if tag is None:
        why = "OpenSim models are written for revolute, continuous, prismatic, ball, floating "
        raise UnsupportedJoint(name, kind, why + "and fixed joints")
    element = _sub(joint_set, tag, name=name)
    _sub(element, "socket_parent_frame", f"{name}_parent")
    _sub(element, "socket_child_frame", f"{name}_child")
    coordinates = _sub(element, "coordinates")
    turn = np.eye(3)
    if tag == "PinJoint":  # turns about z
        turn = _turn_to(axis, np.array([0.0, 0.0, 1.0]))
        lower, upper = _limits(limit if kind == "revolute" else None, FREE_ANGLE)
        value, locked = pose.scalar(name)
        _coordinate(coordinates, name, value, lower, upper, locked)
    elif tag == "SliderJoint":  # slides along x
        turn = _turn_to(axis, np.array([1.0, 0.0, 0.0]))
        lower, upper = _limits(limit, FREE_LENGTH)
        value, locked = pose.scalar(name)
        _coordinate(coordinates, name, value, lower, upper, locked)
    elif tag in ("BallJoint", "FreeJoint"):
        angles, locked = pose.rotation(name)
        for s, value in zip(EULER_SUFFIXES, angles):
            _coordinate(coordinates, name + s, float(value), -FREE_ANGLE, FREE_ANGLE, locked)
        if tag == "FreeJoint":
            for s in TRANSLATION_SUFFIXES:
                _coordinate(coordinates, name + s, 0.0, -FREE_LENGTH, FREE_LENGTH, locked)
    frames = _sub(element, "frames")
    R = pin.SE3(turn, np.zeros(3))
    _offset_frame(frames, f"{name}_parent", parent, T_parent_joint * R)
    _offset_frame(frames, f"{name}_child", child, R)


def write_osim(
    path: str | Path,
    limb: Limb,
    motion: str | Path | None = None,
    inputs: tuple = (),
) -> Path:
    """Write :func:`osim_model` of ``limb`` to ``path`` (atomically), its default pose the
    first row of ``motion`` if given (:func:`first_pose`).

    Raises:
        OutputError: ``path`` is not a regular file or a new name, or is an input (the URDF,
            the motion; by identity).
        RecordingError: ``motion`` lacks a tracked joint.
    """
    pose = first_pose(limb, motion) if motion is not None else None
    reads: list = [(motion, "motion")] if motion is not None else []
    if limb.urdf_path is not None:
        reads.append((limb.urdf_path, "URDF"))
    return writer.write_text(path, osim_model(limb, pose), [*reads, *inputs], what="model")
