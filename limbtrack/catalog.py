"""Where URDFs come from: the models shipped with limbtrack and those of example-robot-data.

``find_urdf("elbow_forearm")`` returns the path of a shipped model; ``find_urdf("human")``
the human of example-robot-data (``human_description/robots/human.urdf``: y-up, 36
revolute joints); ``find_urdf("ur5")`` and ``find_urdf("panda")`` its robot arms, useful as
validation rigs. An existing file path is returned unchanged, so every command that takes a
URDF takes either a path or one of these names.
"""

from __future__ import annotations

import importlib.metadata
import importlib.resources
from pathlib import Path

from limbtrack.errors import LimbtrackError, URDFError

#: Models that ship inside limbtrack (``urdf/`` in the source tree).
SHIPPED: dict[str, str] = {
    "elbow_forearm": "elbow_forearm.urdf",
    "arm": "arm.urdf",
    "leg": "leg.urdf",
    "ring_chain": "ring_chain.urdf",
}

#: Coordinate maps that ship inside limbtrack, beside the URDFs (see
#: :mod:`limbtrack.coordinate_map`): the shipped arm and leg onto Rajagopal et al. (2016).
SHIPPED_MAPS: dict[str, str] = {
    "arm_rajagopal2016": "arm_rajagopal2016.csv",
    "leg_rajagopal2016": "leg_rajagopal2016.csv",
}

#: Models of the example-robot-data package, relative to its ``robots/`` folder.
PACKAGED: dict[str, str] = {
    "human": "human_description/robots/human.urdf",
    "ur5": "ur_description/urdf/ur5_robot.urdf",
    "ur5_limited": "ur_description/urdf/ur5_joint_limited_robot.urdf",
    "panda": "panda_description/urdf/panda.urdf",
}


def shipped_dir() -> Path:
    """The folder of the URDFs shipped with limbtrack.

    Installed, they are the subpackage ``limbtrack.urdf`` (mapped from ``urdf/`` at build
    time); run from a source checkout, they are ``urdf/`` beside the package.
    """
    source = Path(__file__).resolve().parent.parent / "urdf"
    try:
        installed = Path(str(importlib.resources.files("limbtrack.urdf")))
    except ModuleNotFoundError:
        return source
    return installed if (installed / SHIPPED["elbow_forearm"]).is_file() else source


def example_robot_data_dir() -> Path:
    """The ``robots/`` folder of the installed example-robot-data package.

    Raises:
        URDFError: if example-robot-data is not installed.
    """
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError as e:
        raise URDFError(
            "example-robot-data is not installed: pip install example-robot-data"
        ) from e
    for rel in ("cmeel.prefix/share/example-robot-data/robots", "share/example-robot-data/robots"):
        path = Path(str(dist.locate_file(rel)))
        if path.is_dir():
            return path
    raise URDFError("example-robot-data is installed but its robots/ folder was not found")


def available_models() -> list[str]:
    """Names :func:`find_urdf` accepts besides file paths."""
    return sorted([*SHIPPED, *PACKAGED])


def find_urdf(name_or_path: str | Path) -> Path:
    """The URDF file for a model name or a path.

    Args:
        name_or_path: an existing file, or one of :func:`available_models`.

    Returns:
        The path of the URDF file.

    Raises:
        URDFError: if it is neither an existing file nor a known model name.
    """
    path = Path(name_or_path)
    if path.is_file():
        return path
    name = str(name_or_path)
    if name in SHIPPED:
        return shipped_dir() / SHIPPED[name]
    if name in PACKAGED:
        found = example_robot_data_dir() / PACKAGED[name]
        if not found.is_file():
            raise URDFError(f"example-robot-data has no {PACKAGED[name]} in this version")
        return found
    raise URDFError(
        f"no URDF file {name!r}; give an existing .urdf path or a model name: "
        f"{', '.join(available_models())}"
    )


def find_coordinate_map(name_or_path: str | Path) -> Path:
    """The CSV file of a coordinate map: an existing file, or one of :data:`SHIPPED_MAPS`.

    Raises:
        LimbtrackError: if it is neither.
    """
    path = Path(name_or_path)
    if path.is_file():
        return path
    if str(name_or_path) in SHIPPED_MAPS:
        return shipped_dir() / SHIPPED_MAPS[str(name_or_path)]
    raise LimbtrackError(
        f"no coordinate map {str(name_or_path)!r}: give a CSV file "
        f"(joint,coordinate,scale,offset) or a shipped map: {', '.join(SHIPPED_MAPS)}"
    )
