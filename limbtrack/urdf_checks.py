"""Every defect of a URDF named, before Pinocchio sees it.

Pinocchio's URDF parser (urdfdom) answers most defects with one line that names nothing
("The XML stream does not contain a valid URDF model", after printing its own error on
stderr), builds some broken models without a word (a link held by two joints, an axis of
zero length), and on some inputs does not return at all. :func:`check_urdf` reads the XML
itself and raises :class:`~limbtrack.errors.URDFDefect` naming the joint or link and what
would be valid:

* the document: one ``<robot>`` element;
* names: every link and joint named, no two links and no two joints with one name;
* the tree: every joint's parent and child a link of the file, no joint from a link to
  itself, no link held by two joints, exactly one root (a link no joint holds), no loop;
* joint types: ``revolute``, ``continuous``, ``prismatic``, ``fixed``, ``floating``,
  ``planar``, and limbtrack's ``ball`` (``spherical``);
* numbers: axes of three finite numbers, not all zero; origins (of joints, inertials,
  visuals, collisions) of three finite numbers each; limits finite, lower <= upper, present
  on revolute and prismatic joints; masses finite and not negative, inertias finite.

URDF: https://wiki.ros.org/urdf/XML (joint, link).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET

from limbtrack.errors import URDFDefect, URDFError, _listing

#: Joint types of the URDF format, and limbtrack's ball joint.
JOINT_TYPES = (
    "revolute",
    "continuous",
    "prismatic",
    "fixed",
    "floating",
    "planar",
    "ball",
    "spherical",
)
#: Joint types whose ``<axis>`` is used.
_AXIS_TYPES = ("revolute", "continuous", "prismatic", "planar")
#: Joint types that need ``<limit lower upper effort velocity>``.
_LIMITED_TYPES = ("revolute", "prismatic")


def _numbers(text: str | None) -> list[float] | None:
    """The numbers of a space-separated attribute, None if one is not a number."""
    try:
        return [float(v) for v in (text or "").split()]
    except ValueError:
        return None


def _vector(text: str | None, where: str, what: str, source: str) -> list[float]:
    values = _numbers(text)
    if values is None or len(values) != 3:
        raise URDFDefect(source, where, f'{what}="{text}" must be 3 numbers')
    if not all(math.isfinite(v) for v in values):
        raise URDFDefect(source, where, f'{what}="{text}" must be 3 finite numbers')
    return values


def _check_origins(element: ET.Element, where: str, source: str) -> None:
    for origin in element.iter("origin"):
        for attribute in ("xyz", "rpy"):
            if origin.get(attribute) is not None:
                _vector(origin.get(attribute), where, f"origin {attribute}", source)


def _new_name(element: ET.Element, names: list[str], source: str) -> str:
    """The element's name, appended to ``names``; a missing or repeated one is a defect."""
    kind = element.tag
    name = (element.get("name") or "").strip()
    if not name:
        raise URDFDefect(source, f"a <{kind}>", "has no name")
    if name in names:
        raise URDFDefect(
            source, f"{kind} {name!r}", f"is defined twice: give each {kind} its own name"
        )
    names.append(name)
    return name


def _check_links(robot: ET.Element, source: str) -> list[str]:
    names: list[str] = []
    for link in robot.findall("link"):
        name = _new_name(link, names, source)
        where = f"link {name!r}"
        _check_origins(link, where, source)
        for inertial in link.findall("inertial"):
            mass = inertial.find("mass")
            if mass is not None:
                value = _numbers(mass.get("value"))
                if value is None or len(value) != 1 or not math.isfinite(value[0]) or value[0] < 0:
                    raise URDFDefect(
                        source,
                        where,
                        f'mass value="{mass.get("value")}" must be a number >= 0 [kg]',
                    )
            inertia = inertial.find("inertia")
            if inertia is not None:
                for key in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz"):
                    value = _numbers(inertia.get(key, "0"))
                    if value is None or len(value) != 1 or not math.isfinite(value[0]):
                        raise URDFDefect(
                            source,
                            where,
                            f'inertia {key}="{inertia.get(key)}" must be a finite number [kg m^2]',
                        )
    if not names:
        raise URDFDefect(source, "the robot", "has no <link>")
    return names


def _check_joint(joint: ET.Element, name: str, links: set[str], source: str) -> tuple[str, str]:
    where = f"joint {name!r}"
    kind = joint.get("type")
    if kind not in JOINT_TYPES:
        raise URDFDefect(
            source, where, f"has type {kind!r}; URDF joint types: {', '.join(JOINT_TYPES)}"
        )
    ends = []
    for end in ("parent", "child"):
        element = joint.find(end)
        link = (element.get("link") or "").strip() if element is not None else ""
        if not link:
            raise URDFDefect(source, where, f'has no <{end} link="..."/>')
        if link not in links:
            raise URDFDefect(
                source, where, f"has {end} link {link!r}, which is not a link of the URDF"
            )
        ends.append(link)
    if ends[0] == ends[1]:
        raise URDFDefect(source, where, f"joins link {ends[0]!r} to itself (a loop)")
    _check_origins(joint, where, source)
    axis = joint.find("axis")
    if kind in _AXIS_TYPES and axis is not None:
        xyz = _vector(axis.get("xyz", "1 0 0"), where, "axis xyz", source)
        if math.sqrt(sum(v * v for v in xyz)) < 1e-9:
            raise URDFDefect(
                source,
                where,
                f'axis xyz="{axis.get("xyz")}" has no direction: give 3 numbers, not all 0',
            )
    limit = joint.find("limit")
    if kind in _LIMITED_TYPES and limit is None:
        raise URDFDefect(
            source,
            where,
            f'is {kind} but has no <limit lower=".." upper=".." effort=".." velocity=".."/>'
            + ("; a hinge without limits is type continuous" if kind == "revolute" else ""),
        )
    if limit is not None:
        values = {}
        for key in ("lower", "upper", "effort", "velocity"):
            text = limit.get(key)
            if text is None:
                if kind in _LIMITED_TYPES and key in ("effort", "velocity"):
                    raise URDFDefect(source, where, f"<limit> has no {key} (URDF requires it)")
                continue
            value = _numbers(text)
            if value is None or len(value) != 1 or not math.isfinite(value[0]):
                raise URDFDefect(source, where, f'limit {key}="{text}" must be a finite number')
            values[key] = value[0]
        if "lower" in values and "upper" in values and values["lower"] > values["upper"]:
            raise URDFDefect(
                source,
                where,
                f"limit lower {values['lower']:g} is above upper {values['upper']:g}",
            )
    return ends[0], ends[1]


def _loop(parent_of: dict[str, tuple[str, str]], start: str) -> list[str]:
    """The joints of the loop above link ``start`` (each link's holding joint, upward)."""
    seen: list[str] = []
    link = start
    while link not in seen:
        seen.append(link)
        link = parent_of[link][1]
    cycle = seen[seen.index(link) :]
    return [parent_of[lk][0] for lk in cycle]


def check_urdf(text: str, source: str = "the URDF") -> None:
    """Raise :class:`~limbtrack.errors.URDFDefect` for the first defect of a URDF, naming
    its joint or link (the list in the module docstring).

    Args:
        text: the URDF's XML.
        source: the file (or "the URDF text") for messages.

    Raises:
        URDFError: the text is not XML or has no ``<robot>`` element.
        URDFDefect: a defect, naming the element.
    """
    try:
        robot = ET.fromstring(text.encode("utf-8"))
    except ET.ParseError as e:
        raise URDFError(f"{source} could not be parsed as XML: {e}") from None
    if robot.tag != "robot":
        raise URDFError(f"{source} is not a URDF: its root element is <{robot.tag}>, not <robot>")
    links = _check_links(robot, source)
    link_set = set(links)
    joint_names: list[str] = []
    parent_of: dict[str, tuple[str, str]] = {}  # child link -> (joint, parent link)
    for joint in robot.findall("joint"):
        name = _new_name(joint, joint_names, source)
        parent, child = _check_joint(joint, name, link_set, source)
        if child in parent_of:
            raise URDFDefect(
                source,
                f"link {child!r}",
                f"is the child of two joints, {parent_of[child][0]!r} and {name!r}: "
                "a URDF is a tree, each link held by one joint",
            )
        parent_of[child] = (name, parent)
    roots = [link for link in links if link not in parent_of]
    if len(roots) > 1:
        raise URDFDefect(
            source,
            "the tree",
            f"has {len(roots)} root links ({_listing(roots, 6)}), links no joint holds: a URDF "
            "is one tree; join them with a joint",
        )
    reached = set(roots)
    frontier = list(roots)
    children: dict[str, list[str]] = {}
    for child, (_, parent) in parent_of.items():
        children.setdefault(parent, []).append(child)
    while frontier:
        link = frontier.pop()
        for child in children.get(link, []):
            if child not in reached:
                reached.add(child)
                frontier.append(child)
    unreached = [link for link in links if link not in reached]
    if unreached:
        loop = _loop(parent_of, unreached[0])
        raise URDFDefect(
            source,
            "the tree",
            f"has a loop through joints {', '.join(repr(j) for j in loop)}: a URDF is a tree "
            "(a closed chain cannot be written in URDF)",
        )
