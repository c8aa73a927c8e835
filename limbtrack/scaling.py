"""Scale a URDF to a subject: by body height, by measured segment lengths, or both.

The shipped human models (``arm``, ``leg``) use Winter's segment lengths for a 1.75 m
subject. A real subject differs, and the accelerometer model depends on the lever arms: an
IMU at ``r`` from a joint reads ``omega x (omega x r) + alpha x r`` on top of gravity. This
module rewrites the URDF text so that the lever arms fit the subject; the result is plain
URDF XML that :class:`~limbtrack.limb.Limb` accepts directly::

    limb = Limb(scale_urdf("arm", height=1.62), imus={"wrist": "wrist_imu"})
    limb = Limb(scale_urdf("arm", segments={"forearm": 0.27}), imus={"wrist": "wrist_imu"})

What a segment's length is. In a URDF a link's child joints (movable, or fixed joints
carrying IMU and landmark frames) sit at their ``<origin>`` in the link's frame, whose
origin is the link's proximal joint. The *length* of a link is the distance from that
origin to its farthest child-joint origin, ``max_j |xyz_j|``: for the shipped arm,
``upper_arm`` = shoulder centre -> elbow axis, ``forearm`` = elbow -> wrist, ``hand`` =
wrist -> fingertip. :func:`segment_lengths` lists them. Links whose children all sit at
their origin (the virtual links between intersecting joint axes) have no length and are
not scalable.

What is scaled. Only positions: joint ``<origin xyz>`` (movable and fixed joints alike, so
IMU sites and landmarks move with their segment) and ``<inertial><origin xyz>`` (centres of
mass). Orientations (``rpy``), joint axes and limits, masses, inertia tensors and
visual/collision geometry are copied unchanged, so meshes keep their size: the result is
meant for kinematics. Comments are kept and one is added that records the scaling.
"""

from __future__ import annotations

import math
import numbers
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from pathlib import Path

from limbtrack.catalog import find_urdf
from limbtrack.errors import LimbtrackError, URDFError
from limbtrack.urdf_checks import check_urdf

#: Height [m] of the subject the shipped models (arm, leg, elbow_forearm) are built for.
REFERENCE_HEIGHT = 1.75

#: Plausible body heights [m]; outside, the value is most likely in the wrong unit.
HEIGHT_RANGE = (0.5, 2.6)

#: Allowed ratio measured / model length of a segment; outside, most likely a unit mistake.
SEGMENT_RATIO_RANGE = (0.25, 4.0)


class ScalingError(LimbtrackError):
    """A height or segment length :func:`scale_urdf` cannot use."""


class SegmentNotFound(ScalingError):
    """A segment to scale is not a link of the URDF, or a link without a length."""

    def __init__(self, name: str, available: Sequence[str], reason: str | None = None) -> None:
        self.name = name
        self.available = sorted(available)
        what = reason or f"no link {name!r} in the URDF"
        super().__init__(
            f"{what}; segments with a length to scale: {', '.join(self.available) or '(none)'}"
        )


# ---------------------------------------------------------------------------- reading
def _read_urdf_text(urdf: str | Path) -> str:
    """The XML text of a URDF given as XML text, a file path or a model name."""
    if isinstance(urdf, str) and "<robot" in urdf:
        return urdf
    path = find_urdf(urdf)
    try:
        return path.read_text()
    except OSError as e:
        raise URDFError(f"cannot read URDF {path}: {e}") from e


def _parse(urdf: str | Path) -> tuple[list[str], ET.Element]:
    """The comments before the ``<robot>`` element, and that element (comments kept)."""
    text = _read_urdf_text(urdf)
    parser = ET.XMLParser(target=ET.TreeBuilder(insert_comments=True))
    try:
        root = ET.fromstring(text, parser=parser)
    except ET.ParseError as e:
        raise URDFError(f"the URDF is not well-formed XML: {e}") from e
    if root.tag != "robot":
        raise URDFError(f"the URDF's root element is <{root.tag}>, expected <robot>")
    source = "the URDF text" if isinstance(urdf, str) and "<robot" in urdf else str(urdf)
    check_urdf(text, source)  # a defect named before the tree is walked
    # ElementTree keeps only comments inside the root; the header comment comes before it.
    prolog: list[str] = []
    pull: ET.XMLPullParser = ET.XMLPullParser(events=("start", "comment"))
    pull.feed(text)
    for event, element in pull.read_events():  # type: ignore[misc]
        if event == "start":
            break
        prolog.append(getattr(element, "text", None) or "")
    return prolog, root


def _xyz(origin: ET.Element | None) -> tuple[float, float, float]:
    if origin is None:
        return (0.0, 0.0, 0.0)
    text = origin.get("xyz", "0 0 0")
    try:
        values = tuple(float(v) for v in text.split())
    except ValueError:
        values = ()
    if len(values) != 3:
        raise URDFError(f"origin xyz={text!r} is not three numbers")
    return (values[0], values[1], values[2])


def _set_xyz(origin: ET.Element, xyz: Sequence[float]) -> None:
    # repr is the shortest text that reads back as the same float: scaling is exact.
    origin.set("xyz", " ".join(repr(float(v)) for v in xyz))


def _lengths(root: ET.Element) -> dict[str, float]:
    """Link name -> length [m] (0 for links without child joints away from their origin)."""
    lengths = {link.get("name", ""): 0.0 for link in root.findall("link")}
    for joint in root.findall("joint"):
        parent = joint.find("parent")
        if parent is None:
            continue
        name = parent.get("link", "")
        norm = math.sqrt(sum(v * v for v in _xyz(joint.find("origin"))))
        lengths[name] = max(lengths.get(name, 0.0), norm)
    return lengths


# ---------------------------------------------------------------------------- public
def segment_lengths(urdf: str | Path) -> dict[str, float]:
    """Length of every link that has one, as :func:`scale_urdf` measures and scales it.

    Args:
        urdf: a URDF file path, a model name (see :func:`limbtrack.catalog.find_urdf`) or
            the URDF's XML text.

    Returns:
        Link name -> distance [m] from the link's origin (its proximal joint) to its
        farthest child-joint origin, for the links where that distance is positive.

    Example:
        >>> segment_lengths("arm")["forearm"]  # elbow axis -> wrist centre, 0.146 x 1.75 m
        0.2555
    """
    _, root = _parse(urdf)
    return {name: length for name, length in _lengths(root).items() if length > 0}


def _check_height(name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ScalingError(f"{name} must be a number in metres, got {value!r}")
    value = float(value)
    lo, hi = HEIGHT_RANGE
    if not (math.isfinite(value) and lo <= value <= hi):
        raise ScalingError(
            f"{name} = {value!r} m is not a body height: expected {lo} to {hi} m "
            "(heights are in metres, e.g. 1.62)"
        )
    return value


def scale_urdf(
    urdf: str | Path,
    height: float | None = None,
    segments: Mapping[str, float] | None = None,
    reference_height: float = REFERENCE_HEIGHT,
) -> str:
    """Scale the lengths of a URDF to a subject; returns the new URDF XML text.

    Every link ``L`` gets a factor ``k_L`` that multiplies the ``xyz`` of its child joints'
    origins and of its centre of mass:

    * ``k_L = height / reference_height`` (``1`` without ``height``), then
    * ``k_L = segments[L] / length_L`` for the links in ``segments``, so that the link's
      length (see :func:`segment_lengths`) becomes the measured value exactly, whatever
      ``height`` is.

    Args:
        urdf: a URDF file path, a model name (see :func:`limbtrack.catalog.find_urdf`) or
            the URDF's XML text.
        height: the subject's body height [m]; scales every joint origin by
            ``height / reference_height``.
        segments: link name -> the subject's measured length of that segment [m], e.g.
            ``{"upper_arm": 0.31, "forearm": 0.27}``. A segment's length runs from its
            proximal joint to its farthest child frame (for the shipped models: upper_arm,
            forearm, hand (wrist -> fingertip); thigh, shank, foot (ankle centre -> toe
            tip, not heel -> toe)). The whole segment is scaled, IMU offsets included.
        reference_height: the body height [m] the input URDF is built for; 1.75 m for the
            shipped models.

    Returns:
        URDF XML text, with a comment recording the scaling. Mesh paths are copied as they
        are; relative ones no longer resolve, which does not matter to :class:`Limb`
        (it never loads meshes).

    Raises:
        URDFError: the URDF cannot be found or parsed.
        ScalingError: a height outside 0.5..2.6 m (a unit mistake), a segment length that
            is not a positive number or is more than 4 times (or less than a quarter of)
            the model's.
        SegmentNotFound: a segment that is not a link with a length; lists those that are.

    Example:
        >>> text = scale_urdf("arm", height=1.62)
        >>> round(segment_lengths(text)["forearm"], 4)  # 0.2555 * 1.62 / 1.75
        0.2365
    """
    prolog, root = _parse(urdf)
    reference_height = _check_height("reference_height", reference_height)
    if height is not None:
        height = _check_height("height", height)
    k_height = 1.0 if height is None else height / reference_height

    lengths = _lengths(root)
    scalable = [name for name, length in lengths.items() if length > 0]
    k: dict[str, float] = dict.fromkeys(lengths, k_height)
    notes = [] if height is None else [f"height {height!r} m / {reference_height!r} m"]
    if segments is not None:
        if not isinstance(segments, Mapping):
            raise ScalingError(
                "segments must map link names to measured lengths in metres, e.g. "
                f"{{'forearm': 0.27}}; got {segments!r}"
            )
        for name, measured in segments.items():
            if name not in lengths:
                raise SegmentNotFound(name, scalable)
            if lengths[name] <= 0:
                raise SegmentNotFound(
                    name,
                    scalable,
                    f"link {name!r} has no length to scale (its child joints sit at its origin)",
                )
            if isinstance(measured, bool) or not isinstance(measured, numbers.Real):
                raise ScalingError(
                    f"segments[{name!r}] must be a length in metres, got {measured!r}"
                )
            ratio = float(measured) / lengths[name]
            lo, hi = SEGMENT_RATIO_RANGE
            if not (math.isfinite(ratio) and lo <= ratio <= hi):
                raise ScalingError(
                    f"segments[{name!r}] = {float(measured)!r} m is {ratio:.3g} times the model's "
                    f"{lengths[name]:.4g} m; give the measured length in metres "
                    f"({lo:g} to {hi:g} times the model's)"
                )
            k[name] = ratio
            notes.append(f"{name} {float(measured)!r} m")

    for joint in root.findall("joint"):
        parent, origin = joint.find("parent"), joint.find("origin")
        if parent is not None and origin is not None:
            factor = k[parent.get("link", "")]
            _set_xyz(origin, [factor * v for v in _xyz(origin)])
    for link in root.findall("link"):
        origin = link.find("inertial/origin")
        if origin is not None:
            factor = k[link.get("name", "")]
            _set_xyz(origin, [factor * v for v in _xyz(origin)])

    record = "; ".join(notes) if notes else "unchanged"
    prolog.append(
        f" scaled by limbtrack.scaling.scale_urdf: {record}."
        + (" Lengths quoted above are those before scaling. " if notes else " ")
    )
    header = "".join(f"<!--{text}-->\n" for text in prolog)
    return '<?xml version="1.0"?>\n' + header + ET.tostring(root, encoding="unicode") + "\n"
