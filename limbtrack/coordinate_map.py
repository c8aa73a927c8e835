"""Motion columns onto another model's coordinates: names, signs and zero offsets.

limbtrack's motion (``.mot``) has one column per joint named as in the URDF (``J`` [deg]
or [m]; ``J_rx, J_ry, J_rz`` [deg] for a rotation). A standard OpenSim model names its
coordinates otherwise and may count them from another zero or turn them the other way. A
coordinate map is a CSV with a header and one row per column to map::

    joint,coordinate,scale,offset
    elbow_flexion,elbow_flex_r,1,0
    forearm_pronation,pro_sup_r,1,90

``joint`` is a column of limbtrack's motion, ``coordinate`` the model's coordinate, and the
value written is ``scale * value + offset``, with ``offset`` in the motion's unit of that
column (degrees for angles, metres for translations, as ``inDegrees=yes`` says). The
``_std`` companion takes ``|scale| * std``. Lines starting with ``#`` are comments.

Columns the map does not name are written as they are. A row naming a joint the URDF has
but the motion does not (a joint locked with ``--joints``) is skipped; a row naming no joint
of the URDF is refused, and so are a coordinate named twice and a scale that is zero or not
finite.

Shipped maps (:data:`limbtrack.catalog.SHIPPED_MAPS`, by name or path wherever a map is
taken): ``arm_rajagopal2016`` and ``leg_rajagopal2016``, the shipped ``arm`` and ``leg``
onto the right side of Rajagopal et al. (2016), each sign and offset explained in its file.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from limbtrack.catalog import find_coordinate_map
from limbtrack.errors import LimbtrackError

HEADER = ("joint", "coordinate", "scale", "offset")


class CoordinateMapError(LimbtrackError):
    """A coordinate map that cannot be read or does not fit the motion."""


@dataclass(frozen=True)
class CoordinateMap:
    """Motion column -> (model coordinate, scale, offset [deg or m]).

    Attributes:
        entries: (column, coordinate, scale, offset) per mapped column, in file order.
        source: where the map came from, for messages.
    """

    entries: tuple[tuple[str, str, float, float], ...]
    source: str = "<memory>"

    def __post_init__(self) -> None:
        columns = [e[0] for e in self.entries]
        targets = [e[1] for e in self.entries]
        for name in set(columns):
            if columns.count(name) > 1:
                raise CoordinateMapError(f"{self.source}: joint {name!r} is mapped twice")
        for name in set(targets):
            if targets.count(name) > 1:
                raise CoordinateMapError(f"{self.source}: coordinate {name!r} is the target twice")
        for column, coordinate, scale, offset in self.entries:
            if not (math.isfinite(scale) and scale != 0 and math.isfinite(offset)):
                raise CoordinateMapError(
                    f"{self.source}: {column} -> {coordinate}: scale must be a non-zero number "
                    f"and offset a number, got scale {scale:g}, offset {offset:g}"
                )

    @classmethod
    def read(cls, name_or_path: str | Path) -> CoordinateMap:
        """A map from a CSV file or a shipped map's name (see the module docstring).

        Raises:
            CoordinateMapError: the file is missing, malformed, or breaks a rule above.
        """
        path = find_coordinate_map(name_or_path)
        try:
            text = path.read_text(encoding="utf-8-sig")
        except (OSError, UnicodeDecodeError) as e:
            raise CoordinateMapError(f"cannot read coordinate map {path}: {e}") from None
        lines = [
            line for line in text.splitlines() if line.strip() and not line.lstrip().startswith("#")
        ]
        rows = list(csv.reader(lines))
        if not rows or tuple(c.strip() for c in rows[0]) != HEADER:
            raise CoordinateMapError(
                f"{path}: the first line must be the header {','.join(HEADER)}"
            )
        entries = []
        for number, row in enumerate(rows[1:], start=2):
            cells = [c.strip() for c in row]
            if len(cells) != 4 or not cells[0] or not cells[1]:
                raise CoordinateMapError(
                    f"{path}: row {number} must be joint,coordinate,scale,offset; got {row}"
                )
            try:
                scale, offset = float(cells[2]), float(cells[3])
            except ValueError:
                raise CoordinateMapError(
                    f"{path}: row {number}: scale and offset must be numbers, got "
                    f"{cells[2]!r} and {cells[3]!r}"
                ) from None
            entries.append((cells[0], cells[1], scale, offset))
        return cls(tuple(entries), str(path))

    def check(self, columns: Sequence[str], urdf_joints: Sequence[str]) -> None:
        """Raise unless every row names a motion column or a joint of the URDF.

        Args:
            columns: the motion's columns (without ``time``).
            urdf_joints: every movable joint of the URDF (a locked joint's row is skipped).
        """
        known = set(columns) | {j + s for j in urdf_joints for s in ("", "_rx", "_ry", "_rz")}
        unknown = [e[0] for e in self.entries if e[0] not in known]
        if unknown:
            raise CoordinateMapError(
                f"{self.source} maps {', '.join(unknown)}, which the limb has not; motion "
                f"columns: {', '.join(columns)}"
            )
        renamed = {e[1] for e in self.entries if e[0] in columns}
        clash = [c for c in columns if c in renamed and c not in {e[0] for e in self.entries}]
        if clash:
            raise CoordinateMapError(
                f"{self.source}: coordinate {clash[0]!r} would be written twice (a motion "
                "column of that name is not mapped)"
            )

    def names(self, columns: Sequence[str]) -> list[str]:
        """The mapped column names, in the motion's order."""
        rename = {e[0]: e[1] for e in self.entries}
        return [rename.get(c, c) for c in columns]

    def apply(self, columns: Sequence[str], values: np.ndarray, std: bool = False) -> np.ndarray:
        """Values (N, len(columns)) in the motion's units, mapped: ``scale * v + offset``
        (or ``|scale| * v`` for a 1-sigma, ``std=True``)."""
        out = np.array(values, dtype=float, copy=True)
        by_column = {e[0]: e for e in self.entries}
        for k, column in enumerate(columns):
            if column in by_column:
                _, _, scale, offset = by_column[column]
                out[:, k] = abs(scale) * out[:, k] if std else scale * out[:, k] + offset
        return out
