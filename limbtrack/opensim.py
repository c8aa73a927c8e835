"""Estimates as OpenSim files: a motion of coordinates and an OpenSense orientation table.

Two files, both plain text that OpenSim reads without limbtrack (``opensim`` is needed only
by the tests that read them back):

**Motion** (``.mot`` or ``.sto``, OpenSim's Storage format, version 1)::

    angles                  <- the file's name (its stem)
    version=1
    nRows=N
    nColumns=1+M            <- time plus M coordinates
    inDegrees=yes
    endheader
    time<TAB>J1<TAB>J2 ...

``time`` [s]; one column per coordinate: a revolute or continuous joint ``J`` in [deg], a
prismatic joint in [m]. Its 1-sigma companion (``angles_std.mot``, :func:`std_motion_path`)
has the same header and columns, each coordinate's 1-sigma in the same units
(:func:`euler_xyz_std` for a rotation's angles); a
:class:`~limbtrack.coordinate_map.CoordinateMap` renames and rescales both for another
model. OpenSim coordinates are scalars, so a ball joint or a moving root
``J`` (estimated as a unit quaternion ``J_qw, J_qx, J_qy, J_qz``) becomes three columns
``J_rx, J_ry, J_rz`` [deg]: the body-fixed X-Y-Z Euler angles of OpenSim's ``BallJoint``
and ``FreeJoint``, R_parent_child = Rx(rx) Ry(ry) Rz(rz), unwrapped over time so that a
motion through +-180 deg stays continuous. (A root's translation is not estimated.)

**Orientations** (``.sto``, OpenSense's ``DataType=Quaternion`` table, version 3): one
column per IMU-carrying segment named ``<segment>_imu`` (the name OpenSense's IMU placer
looks for on the model), each cell ``w,x,y,z``: the rotation R_world_segment of the link
the IMU is fixed to, from forward kinematics of the estimated configuration, with w >= 0.
"world" is the URDF's root frame, which is the ground of the model
:mod:`limbtrack.osim_model` writes (give OpenSense ``sensor_to_opensim_rotations = (0, 0,
0)`` with it); with a y-up OpenSim model of your own and a z-up limbtrack world (the
shipped models), ``(-pi/2, 0, 0)``.

Every file is written through :mod:`limbtrack.writer`, to a temporary file in the
destination folder moved into place with :func:`os.replace` when complete: a run that
fails leaves the previous file (or no file), never half of one. ``nRows`` must be known
before the first row, so the estimates are read twice: once to count rows, once to convert
them, in chunks (bounded memory).
"""

from __future__ import annotations

import contextlib
import io as _io
import math
import re
import warnings
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, TextIO

import numpy as np
import pinocchio as pin

from limbtrack import writer
from limbtrack.errors import LimbtrackError, RecordingError
from limbtrack.writer import atomic_text

if TYPE_CHECKING:
    from limbtrack.coordinate_map import CoordinateMap
    from limbtrack.limb import Limb
    from limbtrack.pipeline import TrackReport
    from limbtrack.tracker import Tracker

QUAT_SUFFIXES = ("_qw", "_qx", "_qy", "_qz")  # scalar first, as in the estimates CSV
EULER_SUFFIXES = ("_rx", "_ry", "_rz")
FORMATS = ("csv", "mot", "sto")

_PRISMATIC = re.compile(r"^JointModelP(X|Y|Z|rismatic)")


@dataclass(frozen=True)
class EstimateColumns:
    """The joints of an estimates CSV and the form each is in.

    Attributes:
        header: every column name, in file order.
        scalar: 1-DoF joints: a column ``J`` [rad or m] with ``J_std``.
        quaternion: ball joints or a moving root: ``J_qw, J_qx, J_qy, J_qz`` (unit
            quaternion, scalar first).
    """

    header: tuple[str, ...]
    scalar: tuple[str, ...]
    quaternion: tuple[str, ...]

    @classmethod
    def from_header(cls, header: Sequence[str]) -> EstimateColumns:
        names = set(header)
        scalar = tuple(c for c in header if f"{c}_std" in names and c != "time")
        quaternion = tuple(
            c[: -len("_qw")]
            for c in header
            if c.endswith("_qw") and all(c[:-3] + s in names for s in QUAT_SUFFIXES)
        )
        return cls(tuple(header), scalar, quaternion)

    @property
    def joints(self) -> tuple[str, ...]:
        return self.scalar + self.quaternion


def format_for(path: str | Path, fmt: str | None = None) -> str:
    """The output format: ``fmt`` if given, else from the suffix (``.mot``, ``.sto``; else csv)."""
    if fmt is not None:
        if fmt not in FORMATS:
            raise LimbtrackError(f"--format must be one of {', '.join(FORMATS)}, got {fmt!r}")
        return fmt
    suffix = Path(path).suffix.lower().lstrip(".")
    return suffix if suffix in ("mot", "sto") else "csv"


# ---------------------------------------------------------------------- reading estimates
def _read_header(path: Path) -> list[str]:
    try:
        with open(path, newline="") as f:
            first = f.readline()
    except OSError as e:
        raise RecordingError(f"cannot read estimates {path}: {e}") from None
    header = [c.strip() for c in first.strip().split(",")] if first.strip() else []
    if "time" not in header:
        raise RecordingError(f"{path} is not an estimates CSV: no 'time' column in its header")
    return header


def iter_estimates(path: str | Path, chunk_rows: int = 20000) -> Iterator[np.ndarray]:
    """Rows of an estimates CSV in chunks, each shape (n, len(header)); bounded memory."""
    path = Path(path)
    _read_header(path)
    with open(path, newline="") as f:
        f.readline()
        while True:
            lines = [line for line in (f.readline() for _ in range(chunk_rows)) if line.strip()]
            if not lines:
                return
            try:
                yield np.loadtxt(_io.StringIO("".join(lines)), delimiter=",", ndmin=2)
            except ValueError as e:
                raise RecordingError(f"{path}: not an estimates CSV: {e}") from None


def read_estimates(path: str | Path) -> tuple[EstimateColumns, np.ndarray]:
    """A whole estimates CSV: its columns and its table, shape (N, len(header))."""
    columns = EstimateColumns.from_header(_read_header(Path(path)))
    chunks = list(iter_estimates(path))
    if not chunks:
        raise RecordingError(f"{path} has a header but no rows")
    return columns, np.concatenate(chunks)


def _count_rows(path: Path) -> int:
    with open(path, "rb") as f:
        f.readline()
        return sum(1 for line in f if line.strip())


# ---------------------------------------------------------------------- posing the limb
def check_columns(limb: Limb, columns: EstimateColumns) -> None:
    """Raise unless the estimates hold every joint of ``limb``'s model in the right form."""
    model = limb.model
    missing = []
    for j in range(1, model.njoints):
        name, jm = model.names[j], model.joints[j]
        wanted = name in columns.scalar if jm.nv == 1 else name in columns.quaternion
        if not wanted:
            missing.append(name if jm.nv == 1 else ",".join(name + s for s in QUAT_SUFFIXES))
    if missing:
        raise RecordingError(
            f"the estimates have no column(s) {', '.join(missing)} for the limb's joints; "
            f"joints in the file: {', '.join(columns.joints) or '(none)'}"
        )


def _pinocchio_configuration(limb: Limb, row: Mapping[str, float]) -> np.ndarray:
    """Pinocchio configuration q, shape (model.nq,), of one estimates row.

    Args:
        limb: the limb whose ``model`` is posed.
        row: column name -> value of one row of the estimates CSV.

    1-DoF joints: ``J`` [rad] (revolute, continuous) or [m] (prismatic). Ball joints and a
    moving root: ``J_qw, J_qx, J_qy, J_qz`` (scalar first), normalised. The limb turns that
    configuration into Pinocchio's (:meth:`~limbtrack.limb.Limb.configuration`: a
    continuous joint as (cos, sin), a floating root at the origin).
    """
    q = limb.neutral()
    for joint in limb.joints:
        name = joint.name
        if not joint.is_rotation:
            q[joint.idx_q] = float(row[name])
            continue
        quat_wxyz = np.array([row[name + s] for s in QUAT_SUFFIXES], dtype=float)
        norm = float(np.linalg.norm(quat_wxyz))
        if not norm > 0:
            raise RecordingError(f"joint {name!r}: quaternion {quat_wxyz} is not a rotation")
        q[joint.idx_q : joint.idx_q + 4] = np.roll(quat_wxyz / norm, -1)  # (x, y, z, w)
    return limb.configuration(q)


def segment_frames(limb: Limb) -> list[tuple[str, int]]:
    """Per IMU: (segment name, frame id) of the link the IMU is fixed to.

    An IMU frame that is a link fixed to another link (the URDF's usual IMU link) is on
    that other link; an IMU that is itself a moving link is its own segment; an
    :class:`~limbtrack.limb.ImuSite` is on the frame it was attached to (for a joint frame:
    the link that joint moves).
    """
    model = limb.model
    frames = model.frames
    out = []
    for imu in limb.imus:
        fid = imu.frame_id
        frame = frames[fid]
        if frame.type == pin.FrameType.BODY:
            if frames[frame.parentFrame].type == pin.FrameType.FIXED_JOINT:
                fid = frames[frame.parentFrame].parentFrame
        else:
            fid = frame.parentFrame
        if frames[fid].type == pin.FrameType.JOINT:  # the link that joint moves
            fid = next(
                (
                    k
                    for k, f in enumerate(frames)
                    if f.type == pin.FrameType.BODY and f.parentFrame == fid
                ),
                fid,
            )
        while frames[fid].type not in (pin.FrameType.BODY, pin.FrameType.JOINT) and fid > 0:
            fid = frames[fid].parentFrame
        out.append((frames[fid].name, fid))
    return out


def orientation_columns(limb: Limb) -> list[str]:
    """OpenSense column names, ``<segment>_imu``; ``<segment>_<imu>_imu`` where two share one."""
    segments = [s for s, _ in segment_frames(limb)]
    return [
        f"{s}_imu" if segments.count(s) == 1 else f"{s}_{imu.name}_imu"
        for s, imu in zip(segments, limb.imus)
    ]


def _quat_wxyz(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a rotation matrix, w >= 0."""
    quat_xyzw = pin.Quaternion(R).normalized().coeffs()
    quat_wxyz = np.roll(np.asarray(quat_xyzw, dtype=float), 1)
    return quat_wxyz if quat_wxyz[0] >= 0 else -quat_wxyz


def euler_xyz(quat_wxyz: np.ndarray) -> np.ndarray:
    """Body-fixed X-Y-Z Euler angles [rad] of unit quaternions (w, x, y, z), shape (N, 3).

    R = Rx(a) Ry(b) Rz(c), the rotation sequence of OpenSim's BallJoint and FreeJoint.
    """
    from scipy.spatial.transform import Rotation

    quat_wxyz = np.atleast_2d(quat_wxyz)
    with warnings.catch_warnings():  # at gimbal lock the angles are still a valid set
        warnings.simplefilter("ignore", UserWarning)
        return Rotation.from_quat(np.roll(quat_wxyz, -1, axis=1)).as_euler("XYZ")


#: The axes of a rotation's 1-sigma in the estimates CSV (``J_std_x, J_std_y, J_std_z``,
#: see :mod:`limbtrack.io`): ``"child"`` (R_true = R exp(e)) or ``"parent"``
#: (R_true = exp(e) R; the world's for a root).
ROTATION_STD_AXES = "parent"


def euler_xyz_std(
    quat_wxyz: np.ndarray, std_xyz: np.ndarray, axes: str = ROTATION_STD_AXES
) -> np.ndarray:
    """1-sigma [rad] of the body-fixed X-Y-Z Euler angles of rotations whose error is a
    rotation vector with independent 1-sigma ``std_xyz`` [rad], in the child's axes
    (R_true = R exp(e)) or the parent's (R_true = exp(e) R, that is e_child = R^T e).

    With R = Rx(a) Ry(b) Rz(c), a small turn d in the child's axes moves the angles by
    E^-1 d, where the child-axes rate is ``omega = E (da, db, dc)`` with the columns of E
    ``Rz(c)^T Ry(b)^T x``, ``Rz(c)^T y`` and ``z``; with J = E^-1 (or E^-1 R^T for the
    parent's axes), var(angle_i) = sum_k J_ik^2 std_k^2 (first order; the estimates keep no
    correlations between the three). At gimbal lock (b = +-90 deg) E is singular: the angles
    are then not known, and their 1-sigma is capped at :data:`MAX_EULER_STD`.

    Args:
        quat_wxyz: unit quaternions (w, x, y, z), shape (N, 4).
        std_xyz: 1-sigma of the rotation vector [rad], shape (N, 3).
        axes: ``"child"`` or ``"parent"``, the axes of ``std_xyz``.

    Returns:
        Shape (N, 3) [rad].
    """
    if axes not in ("child", "parent"):
        raise ValueError(f"axes must be 'child' or 'parent', got {axes!r}")
    quat_wxyz = np.atleast_2d(np.asarray(quat_wxyz, dtype=float))
    angles = euler_xyz(quat_wxyz)
    b, c = angles[:, 1], angles[:, 2]
    n = len(angles)
    E = np.zeros((n, 3, 3))
    # Rz(c)^T Ry(b)^T x, Rz(c)^T y, z
    E[:, 0, 0], E[:, 1, 0], E[:, 2, 0] = np.cos(b) * np.cos(c), -np.cos(b) * np.sin(c), np.sin(b)
    E[:, 0, 1], E[:, 1, 1] = np.sin(c), np.cos(c)
    E[:, 2, 2] = 1.0
    out = np.full((n, 3), MAX_EULER_STD)
    ok = np.abs(np.cos(b)) > 1e-9
    if ok.any():
        J = np.linalg.inv(E[ok])
        if axes == "parent":
            from scipy.spatial.transform import Rotation

            R = Rotation.from_quat(np.roll(quat_wxyz[ok], -1, axis=1)).as_matrix()
            J = J @ np.transpose(R, (0, 2, 1))
        variance = np.einsum("nik,nk->ni", J**2, np.asarray(std_xyz, float)[ok] ** 2)
        out[ok] = np.minimum(np.sqrt(variance), MAX_EULER_STD)
    return out


#: Largest 1-sigma of an Euler angle written [rad]: beyond half a turn the angle is unknown.
MAX_EULER_STD = math.pi


def std_motion_path(motion: str | Path) -> Path:
    """The 1-sigma companion of a motion: ``angles.mot`` -> ``angles_std.mot``."""
    motion = Path(motion)
    return motion.with_name(f"{motion.stem}_std{motion.suffix}")


def motion_columns(limb: Limb, columns: EstimateColumns) -> list[str]:
    """Coordinate names of the motion file, in the limb's joint order."""
    names = []
    for j in range(1, limb.model.njoints):
        name = limb.model.names[j]
        if limb.model.joints[j].nv == 1:
            names.append(name)
        else:
            names.extend(name + s for s in EULER_SUFFIXES)
    return names


class _MotionRows:
    """Coordinates of estimates rows in OpenSim's units, continuous Euler angles across chunks."""

    def __init__(self, limb: Limb, columns: EstimateColumns) -> None:
        index = {c: i for i, c in enumerate(columns.header)}
        self.parts: list[tuple[str, list[int], float]] = []  # kind, column indices, scale
        self.stds: list[list[int]] = []  # the 1-sigma columns of each part
        for j in range(1, limb.model.njoints):
            name, jm = limb.model.names[j], limb.model.joints[j]
            if jm.nv == 1:
                prismatic = bool(_PRISMATIC.match(jm.shortname()))
                self.parts.append(("scalar", [index[name]], 1.0 if prismatic else 180 / math.pi))
                self.stds.append([index.get(f"{name}_std", -1)])
            else:
                self.parts.append(("quat", [index[name + s] for s in QUAT_SUFFIXES], 180 / math.pi))
                self.stds.append([index.get(f"{name}_std_{a}", -1) for a in "xyz"])
        self.previous: dict[int, np.ndarray] = {}

    def std(self, table: np.ndarray) -> np.ndarray:
        """The 1-sigma of each coordinate, in the motion's units (degrees, metres); NaN
        where the estimates have none."""
        out = []
        for (kind, cols, scale), stds in zip(self.parts, self.stds):
            sigma = np.column_stack(
                [table[:, k] if k >= 0 else np.full(len(table), np.nan) for k in stds]
            )
            if kind == "scalar":
                out.append(sigma * scale)
            else:
                out.append(euler_xyz_std(table[:, cols], sigma) * scale)
        return np.hstack(out)

    def __call__(self, table: np.ndarray) -> np.ndarray:
        out = []
        for k, (kind, cols, scale) in enumerate(self.parts):
            if kind == "scalar":
                out.append(table[:, cols[0] : cols[0] + 1] * scale)
                continue
            angles = euler_xyz(table[:, cols])
            if k in self.previous:  # continue the unwrapping from the previous chunk
                angles = np.unwrap(np.vstack([self.previous[k], angles]), axis=0)[1:]
            else:
                angles = np.unwrap(angles, axis=0)
            self.previous[k] = angles[-1:]
            out.append(angles * scale)
        return np.hstack(out)


def _format_rows(table: np.ndarray, cell: str = "%.10g") -> str:
    row = "\t".join([cell] * table.shape[1]) + "\n"
    return (row * len(table)) % tuple(table.ravel().tolist())


def _motion_header(path: Path, n_rows: int, coordinates: Sequence[str]) -> str:
    return (
        f"{path.stem}\nversion=1\nnRows={n_rows}\nnColumns={1 + len(coordinates)}\n"
        "inDegrees=yes\nendheader\n" + "\t".join(["time", *coordinates]) + "\n"
    )


def write_opensim(
    estimates: str | Path,
    limb: Limb,
    motion: str | Path | None = None,
    orientations: str | Path | None = None,
    chunk_rows: int = 20000,
    std_motion: str | Path | None = None,
    coordinate_map: CoordinateMap | None = None,
) -> int:
    """Convert an estimates CSV into an OpenSim motion, its 1-sigma companion, and/or an
    OpenSense orientation table.

    Args:
        estimates: the estimates CSV (format in :mod:`limbtrack.io`).
        limb: the limb the estimates are of (its model is posed for the orientations; its
            joint kinds choose degrees or metres).
        motion: the ``.mot``/``.sto`` motion file to write (None: none).
        orientations: the OpenSense quaternion ``.sto`` to write (None: none).
        chunk_rows: rows converted at a time.
        std_motion: the motion's 1-sigma companion to write, same columns and units (None:
            none; the command line writes :func:`std_motion_path` beside every motion). A
            rotation's Euler angles get their 1-sigma by :func:`euler_xyz_std`.
        coordinate_map: motion columns onto another model's coordinates, applied to the
            motion and its companion (:class:`~limbtrack.coordinate_map.CoordinateMap`).

    Returns:
        The number of rows written.

    Raises:
        RecordingError: the estimates lack a joint of the limb, or are not an estimates CSV.
        CoordinateMapError: the map names a joint the limb has not.
        OutputError: an output is not a regular file or a new name, or is the estimates.
    """
    estimates = Path(estimates)
    columns = EstimateColumns.from_header(_read_header(estimates))
    check_columns(limb, columns)
    outputs = [(p, what) for p, what in ((motion, "motion"), (std_motion, "1-sigma motion"),
               (orientations, "orientations")) if p is not None]  # fmt: skip
    reads = [(estimates, "estimates")]
    writer.check_outputs(outputs, reads)
    n_rows = _count_rows(estimates)
    time_index = columns.header.index("time")
    coordinates = motion_columns(limb, columns)
    names = coordinates
    if coordinate_map is not None:
        coordinate_map.check(coordinates, limb.urdf_joint_names)
        names = coordinate_map.names(coordinates)
    to_motion = _MotionRows(limb, columns)
    segments = segment_frames(limb)
    model, data = limb.model, limb.model.createData()
    with contextlib.ExitStack() as stack:

        def opened(path: str | Path | None, what: str) -> TextIO | None:
            if path is None:
                return None
            return stack.enter_context(atomic_text(Path(path), reads, what))

        mot, std, ori = (
            opened(motion, "motion"),
            opened(std_motion, "1-sigma motion"),
            opened(orientations, "orientations"),
        )
        for f, path in ((mot, motion), (std, std_motion)):
            if f is not None:
                f.write(_motion_header(Path(path), n_rows, names))  # type: ignore[arg-type]
        first = True
        for table in iter_estimates(estimates, chunk_rows):
            time = table[:, time_index : time_index + 1]
            for f, values in ((mot, to_motion), (std, to_motion.std)):
                if f is None:
                    continue
                converted = values(table)
                if coordinate_map is not None:
                    converted = coordinate_map.apply(coordinates, converted, std=f is std)
                f.write(_format_rows(np.hstack([time, converted])))
            if ori is None:
                continue
            if first:
                steps = np.diff(time[:, 0])
                rate = 1.0 / float(np.median(steps)) if steps.size else 0.0
                ori.write(f"DataRate={rate:.6f}\nDataType=Quaternion\nversion=3\nendheader\n")
                ori.write("\t".join(["time", *orientation_columns(limb)]) + "\n")
                first = False
            lines = []
            for row in table:
                q = _pinocchio_configuration(limb, dict(zip(columns.header, row)))
                pin.framesForwardKinematics(model, data, q)
                cells = [
                    ",".join(f"{c:.10g}" for c in _quat_wxyz(data.oMf[fid].rotation))
                    for _, fid in segments
                ]
                lines.append("\t".join([f"{row[time_index]:.10g}", *cells]) + "\n")
            ori.write("".join(lines))
    return n_rows


def track_to_files(
    tracker: Tracker,
    recording: str | Path,
    out: str | Path,
    fmt: str | None = None,
    orientations: str | Path | None = None,
    std_motion: str | Path | bool = True,
    coordinate_map: CoordinateMap | None = None,
    plot: str | Path | None = None,
    on_estimates: Callable[[Path], object] | None = None,
    **track_options: object,
) -> TrackReport:
    """:func:`limbtrack.pipeline.track_file` into a CSV, a motion file and/or orientations.

    Args:
        tracker, recording: as for :func:`~limbtrack.pipeline.track_file`.
        out: the estimates file; its format from ``fmt`` or its suffix (:func:`format_for`).
        fmt: ``"csv"``, ``"mot"`` or ``"sto"`` (None: from the suffix).
        orientations: an OpenSense orientation table to write as well (None: none).
        std_motion: with a motion ``out``, its 1-sigma companion: True for
            :func:`std_motion_path` beside it (the default), a path, or False for none.
        coordinate_map: applied to the motion and its companion (see :func:`write_opensim`).
        plot: a figure to write as well, by ``on_estimates`` (checked with the outputs).
        on_estimates: called with the estimates CSV once tracking succeeded, before a
            temporary one is removed (the command line draws ``plot`` with it).
        track_options: passed to ``track_file`` (progress, options, smooth, ...).

    A CSV is streamed as always. A motion file is made from a temporary estimates CSV in
    ``out``'s folder once tracking ends. If tracking stops early (a malformed row, Ctrl-C),
    the rows estimated so far are still converted into complete files, and the error is
    raised again. The report's ``companions`` name the files written beside ``out``.
    """
    from limbtrack.fit import fit_path
    from limbtrack.pipeline import track_file

    out = Path(out)
    kind = format_for(out, fmt)
    track_options.setdefault("fit_json", fit_path(out))  # beside out, not the temporary CSV
    companion: Path | None = None
    if kind != "csv" and std_motion is not False:
        companion = std_motion_path(out) if std_motion is True else Path(std_motion)
    if kind == "csv" and coordinate_map is not None:
        raise LimbtrackError(
            f"a coordinate map renames the columns of an OpenSim motion; {out} is a CSV "
            "(give --out NAME.mot, or --format mot)"
        )
    outputs: list = [(out, "output"), (track_options["fit_json"], "fit summary")]
    outputs += [(p, what) for p, what in ((companion, "1-sigma motion"),
                (orientations, "--orientations"), (plot, "figure")) if p is not None]  # fmt: skip
    writer.check_outputs(outputs, [(recording, "recording")])
    if kind == "csv" and orientations is None:
        report = track_file(tracker, recording, out, **track_options)  # type: ignore[arg-type]
        _after(out, plot, on_estimates, report)
        return report
    writer.make_parent(out)
    if kind == "csv":
        csv_path, temporary = out, False
    else:
        csv_path = writer.temporary_file(out.parent, prefix=f".{out.name}.", suffix=".csv")
        temporary = True
    motion = out if kind != "csv" else None

    def convert() -> None:
        write_opensim(csv_path, tracker.user_limb, motion, orientations, std_motion=companion,
                      coordinate_map=coordinate_map)  # fmt: skip

    try:
        try:
            report = track_file(tracker, recording, csv_path, **track_options)  # type: ignore[arg-type]
        except BaseException:
            if csv_path.is_file() and _count_rows(csv_path) > 0:
                convert()
            raise
        convert()
        _after(csv_path, plot, on_estimates, report)
    finally:
        if temporary:
            with contextlib.suppress(OSError):
                csv_path.unlink()
    report.out = out
    if companion is not None:
        what = (
            "1-sigma of every coordinate [deg"
            + ("; m if prismatic" if _any_prismatic(tracker.limb) else "")
            + "]"
        )
        report.companions.append((what, companion))
    return report


def _any_prismatic(limb: Limb) -> bool:
    return any(j.kind == "prismatic" for j in limb.joints)


def _after(
    estimates: Path,
    plot: str | Path | None,
    on_estimates: Callable[[Path], object] | None,
    report: TrackReport,
) -> None:
    if on_estimates is not None:
        on_estimates(estimates)
    if plot is not None:
        report.companions.append(("figure", Path(plot)))
