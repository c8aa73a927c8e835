"""Recordings in, estimates out.

A recording CSV has a header row, a ``time`` column [s] and, for each IMU ``NAME``, the
columns ``NAME_gyr_x, NAME_gyr_y, NAME_gyr_z`` [rad/s] and ``NAME_acc_x, NAME_acc_y,
NAME_acc_z`` [m/s^2], in the IMU's own axes. Other columns are ignored. Empty cells and
``nan`` are missing samples: the tracker predicts through them and flags the row.

The estimates CSV has ``time`` [s], one column per 1-DoF joint named as in the URDF [rad]
(or [m] for a prismatic joint) and, per ball joint or moving root ``J``, its orientation as
a unit quaternion ``J_qw, J_qx, J_qy, J_qz`` (child in parent axes; a root in the world);
then the 1-sigma of each: ``JOINT_std`` [rad] for a 1-DoF joint, ``J_std_x, J_std_y,
J_std_z`` [rad] for a rotation (its error as a rotation vector in the child's axes); and a
``flags`` column (see :class:`limbtrack.tracker.Flag`); one row per input row. It is
written chunk by chunk as the tracker produces it, so an interrupted run leaves a valid
partial file.
"""

from __future__ import annotations

import csv
import io as _io
import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TextIO

import numpy as np

from limbtrack.errors import MissingColumns, RecordingError, TimeStampError

AXES = ("x", "y", "z")


def imu_columns(name: str) -> list[str]:
    """The six CSV columns of IMU ``name``: gyro x, y, z then accelerometer x, y, z."""
    return [f"{name}_gyr_{a}" for a in AXES] + [f"{name}_acc_{a}" for a in AXES]


@dataclass
class Recording:
    """Time-stamped readings of one or more IMUs.

    Attributes:
        time: sample times [s], shape (N,), strictly increasing.
        imu_names: one name per IMU.
        gyro: angular rate in the IMU's axes [rad/s], shape (N, n_imu, 3); NaN = missing.
        accel: specific force in the IMU's axes [m/s^2], shape (N, n_imu, 3); NaN = missing.
        source: where it came from, for messages.
    """

    time: np.ndarray
    imu_names: list[str]
    gyro: np.ndarray
    accel: np.ndarray
    source: str = "<memory>"
    first_row: int = field(default=0, repr=False)

    def __post_init__(self) -> None:
        self.time = np.asarray(self.time, dtype=float).reshape(-1)
        n = len(self.time)
        self.gyro = np.asarray(self.gyro, dtype=float).reshape(n, len(self.imu_names), 3)
        self.accel = np.asarray(self.accel, dtype=float).reshape(n, len(self.imu_names), 3)

    def __len__(self) -> int:
        return len(self.time)

    @property
    def rate_hz(self) -> float:
        """Median sampling rate [Hz]."""
        if len(self.time) < 2:
            return float("nan")
        return float(1.0 / np.median(np.diff(self.time)))

    def measurements(self, imu_names: Sequence[str] | None = None) -> np.ndarray:
        """Stacked ``[gyr xyz, acc xyz]`` per IMU in the given order, shape (N, 6 n_imu)."""
        names = list(imu_names) if imu_names is not None else self.imu_names
        missing = [n for n in names if n not in self.imu_names]
        if missing:
            cols = [c for n in missing for c in imu_columns(n)]
            have = [c for n in self.imu_names for c in imu_columns(n)]
            raise MissingColumns(self.source, cols, ["time", *have])
        idx = [self.imu_names.index(n) for n in names]
        both = np.concatenate([self.gyro[:, idx], self.accel[:, idx]], axis=2)
        return both.reshape(len(self), 6 * len(idx))

    def slice(self, start: int, stop: int) -> Recording:
        """Rows start:stop as a new recording (a copy: changing it leaves this one as is)."""
        return Recording(
            self.time[start:stop].copy(),
            list(self.imu_names),
            self.gyro[start:stop].copy(),
            self.accel[start:stop].copy(),
            self.source,
            self.first_row + start,
        )

    def to_csv(self, path: str | Path) -> None:
        """Write in the recording CSV format (see the module docstring)."""
        header = ["time"] + [c for n in self.imu_names for c in imu_columns(n)]
        table = np.column_stack([self.time, self.measurements()])
        with open(path, "w", newline="") as f:
            f.write(",".join(header) + "\n")
            np.savetxt(f, table, delimiter=",", fmt="%.10g")


def _check_time(time: np.ndarray, path: str, first_row: int, previous: float) -> None:
    if np.any(~np.isfinite(time)):
        bad = int(np.flatnonzero(~np.isfinite(time))[0])
        raise RecordingError(
            f"{path}: data row {first_row + bad + 1} has no valid time stamp; "
            "every row needs a finite time [s]"
        )
    steps = np.diff(np.concatenate([[previous], time]))
    bad_steps = np.flatnonzero(steps <= 0)
    if bad_steps.size:
        i = int(bad_steps[0])
        prev = previous if i == 0 else float(time[i - 1])
        raise TimeStampError(path, first_row + i + 1, prev, float(time[i]))


def _parse_rows(lines: list[str], cols: list[int], path: str, first_row: int) -> np.ndarray:
    """Slow, careful parser used when the fast one meets a missing or malformed cell."""
    out = np.full((len(lines), len(cols)), np.nan)
    for r, row in enumerate(csv.reader(lines)):
        for c, col in enumerate(cols):
            cell = row[col].strip() if col < len(row) else ""
            if cell == "" or cell.lower() in ("nan", "na", "null"):
                continue
            try:
                out[r, c] = float(cell)
            except ValueError:
                where = f"data row {first_row + r + 1}, column {col + 1}"
                raise RecordingError(f"{path}: {where}: {cell!r} is not a number") from None
    return out


def read_header(path: str | Path) -> list[str]:
    """Column names of a recording CSV."""
    try:
        with open(path, newline="") as f:
            first = f.readline()
    except FileNotFoundError:
        raise RecordingError(f"recording {path} does not exist") from None
    except (OSError, UnicodeDecodeError) as e:
        raise RecordingError(f"cannot read recording {path}: {e}") from None
    if not first.strip():
        raise RecordingError(f"{path} is empty; expected a header row with a 'time' column")
    return [c.strip() for c in next(csv.reader([first]))]


def iter_recording_csv(
    path: str | Path, imu_names: Sequence[str], chunk_rows: int = 20000
) -> Iterator[Recording]:
    """Read a recording CSV in chunks of ``chunk_rows`` rows (bounded memory).

    Args:
        path: the CSV file (format in the module docstring).
        imu_names: the IMUs to read; each needs its six columns.
        chunk_rows: rows per chunk.

    Yields:
        :class:`Recording` chunks in file order.

    Raises:
        RecordingError: missing file or columns, a non-numeric cell, time stamps that do
            not strictly increase (naming the row).
    """
    path_s = str(path)
    header = read_header(path)
    if "time" not in header:
        raise MissingColumns(path_s, ["time"], header)
    wanted = ["time"] + [c for n in imu_names for c in imu_columns(n)]
    missing = [c for c in wanted if c not in header]
    if missing:
        raise MissingColumns(path_s, missing, header)
    cols = [header.index(c) for c in wanted]
    previous = -math.inf
    row0 = 0
    with open(path, newline="") as f:
        f.readline()
        while True:
            lines = [line for line in (f.readline() for _ in range(chunk_rows)) if line]
            lines = [line for line in lines if line.strip()]
            if not lines:
                break
            try:
                table = np.loadtxt(
                    _io.StringIO("".join(lines)), delimiter=",", usecols=cols, ndmin=2
                )
            except ValueError:
                table = _parse_rows(lines, cols, path_s, row0)
            time = table[:, 0]
            _check_time(time, path_s, row0, previous)
            previous = float(time[-1])
            data = table[:, 1:].reshape(len(lines), len(imu_names), 6)
            yield Recording(time, list(imu_names), data[:, :, :3], data[:, :, 3:], path_s, row0)
            row0 += len(lines)
    if row0 == 0:
        raise RecordingError(f"{path_s} has a header but no data rows")


def read_recording_csv(path: str | Path, imu_names: Sequence[str]) -> Recording:
    """Read a whole recording CSV into memory (see :func:`iter_recording_csv`)."""
    chunks = list(iter_recording_csv(path, imu_names))
    return Recording(
        np.concatenate([c.time for c in chunks]),
        list(imu_names),
        np.concatenate([c.gyro for c in chunks]),
        np.concatenate([c.accel for c in chunks]),
        str(path),
    )


class EstimatesWriter:
    """Writes the estimates CSV as rows are produced; usable as a context manager.

    Args:
        path: the file to write.
        columns: the value columns between ``time`` and ``flags``
            (:meth:`limbtrack.tracker.Estimates.column_names`).
    """

    def __init__(self, path: str | Path, columns: Sequence[str]) -> None:
        self.path = Path(path)
        self.columns = ["time", *columns, "flags"]
        try:
            self._file: TextIO = open(self.path, "w", newline="")
            self._file.write(",".join(self.columns) + "\n")
            self._file.flush()
        except OSError as e:
            raise RecordingError(f"cannot write estimates to {self.path}: {e}") from None
        self.rows = 0

    def write(self, time: np.ndarray, values: np.ndarray, flags: np.ndarray) -> None:
        """Append rows: time (N,) [s], values (N, n_columns), flags (N,)."""
        table = np.column_stack([np.asarray(time)[:, None], values, np.asarray(flags, dtype=float)])
        # One C-level format call for the whole chunk: np.savetxt formats row by row in Python.
        row = ",".join(["%.6f"] + ["%.8g"] * (table.shape[1] - 2) + ["%d"]) + "\n"
        try:
            self._file.write((row * len(table)) % tuple(table.ravel().tolist()))
            self._file.flush()
        except OSError as e:
            raise RecordingError(f"cannot write estimates to {self.path}: {e}") from None
        self.rows += len(time)

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> EstimatesWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def read_estimates_csv(path: str | Path) -> dict[str, np.ndarray]:
    """Columns of an estimates CSV by name (each shape (N,))."""
    header = read_header(path)
    table = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return {name: table[:, i] for i, name in enumerate(header)}
