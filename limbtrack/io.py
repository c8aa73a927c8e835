"""Recordings in, estimates out.

A recording CSV has a header row, a ``time`` column [s] and, for each IMU ``NAME``, the
columns ``NAME_gyr_x, NAME_gyr_y, NAME_gyr_z`` [rad/s] and ``NAME_acc_x, NAME_acc_y,
NAME_acc_z`` [m/s^2], in the IMU's own axes. Other columns are ignored. Empty cells and
``nan`` are missing samples: the tracker predicts through them and flags the row. Without a
``time`` column, a sampling rate gives the time (``rate_hz``). The reader takes files as
ordinary tools write them — a UTF-8 byte-order mark, ``#`` comment lines, bytes that are not
UTF-8 in ignored columns, empty rows before the readings, cells separated by ``;`` with
decimal commas (Excel where the comma is the decimal separator) or by tabs — see
:func:`iter_recording_csv`.

The estimates CSV has ``time`` [s], one column per 1-DoF joint named as in the URDF [rad]
(or [m] for a prismatic joint) and, per ball joint or moving root ``J``, its orientation as
a unit quaternion ``J_qw, J_qx, J_qy, J_qz`` (child in parent axes; a root in the world);
then the 1-sigma of each: ``JOINT_std`` [rad] for a 1-DoF joint, ``J_std_x, J_std_y,
J_std_z`` [rad] for a rotation (its error as a rotation vector in the parent's axes, the
world's for a root: ``q_true = exp(e) q_est``); and a
``flags`` column (see :class:`limbtrack.tracker.Flag`); one row per input row. It is
written chunk by chunk as the tracker produces it, so an interrupted run leaves a valid
partial file. The output is never one of the inputs (:func:`check_outputs` compares files
by identity), and a failed write is an :class:`~limbtrack.errors.OutputError` naming it.
"""

from __future__ import annotations

import bisect
import csv
import math
import numbers
from array import array
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, TextIO

import numpy as np

from limbtrack import writer
from limbtrack.errors import (
    MissingColumns,
    NoTimeColumn,
    OutputError,
    RecordingError,
    TimeStampError,
)

if TYPE_CHECKING:
    import pandas as pd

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
        with writer.open_text(path, what="recording") as f:
            f.write(",".join(header) + "\n")
            np.savetxt(f, table, delimiter=",", fmt="%.10g")


#: Cells read as a missing sample besides pandas' defaults ("", "nan", "NaN", "NA", "null", ...).
_NA_CELLS = ["na", "Na", "NAN", "Nan", "Null"]
#: The first character of a line that may be a comment or an empty row (the fast path skips
#: every other line without looking further).
_MAYBE_SPECIAL = frozenset("#,; \t\r\n")
#: Largest sampling rate accepted for a recording without time stamps [Hz].
MAX_RATE_HZ = 1e6


def _encoding(path: str | Path) -> str:
    """``utf-16`` for a file that starts with a UTF-16 byte-order mark, else ``utf-8-sig``
    (UTF-8 with or without Excel's BOM)."""
    with open(path, "rb") as f:
        head = f.read(2)
    return "utf-16" if head in (b"\xff\xfe", b"\xfe\xff") else "utf-8-sig"


def _open_text(path: str | Path) -> TextIO:
    """The file as text. A byte that is not UTF-8 becomes U+FFFD instead of failing: in an
    ignored column (a latin-1 note) it does no harm, in a column that is read it makes that
    cell non-numeric, which is reported with its row and column."""
    try:
        return open(path, encoding=_encoding(path), errors="replace")
    except FileNotFoundError:
        raise RecordingError(f"recording {path} does not exist") from None
    except OSError as e:
        raise RecordingError(f"cannot read recording {path}: {e.strerror or e}") from None


def _kind(line: str) -> str:
    """``"comment"`` (first non-blank character ``#``), ``"empty"`` (nothing but commas and
    white space) or ``"data"``."""
    if line[0] not in _MAYBE_SPECIAL:
        return "data"
    if line.lstrip(" \t").startswith("#"):
        return "comment"
    return "empty" if not line.strip(" \t\r\n,;") else "data"


def _delimiter(header_line: str) -> str:
    """The cell separator of a CSV, from its header: ``,``; or ``;`` (the CSV of Excel
    where the decimal separator is a comma) or a tab when the header holds no comma."""
    if "," in header_line:
        return ","
    if ";" in header_line:
        return ";"
    return "\t" if "\t" in header_line else ","


def _header(f: TextIO, path: str) -> tuple[list[str], int, str]:
    """The column names, the file line (1-based) of the header (the first line that is
    neither a comment nor empty) and the cell separator (:func:`_delimiter`)."""
    number = 0
    for line in f:
        number += 1
        if _kind(line) != "data":
            continue
        if "\x00" in line:
            raise RecordingError(
                f"{path} looks like UTF-16 text without a byte-order mark; "
                "save it as CSV UTF-8 (or plain CSV)"
            )
        sep = _delimiter(line)
        return [c.strip() for c in next(csv.reader([line], delimiter=sep))], number, sep
    if number == 0:
        raise RecordingError(f"{path} is empty; expected a header row with a 'time' column")
    raise RecordingError(
        f"{path} is empty (only comments or empty rows); expected a header row with a 'time' column"
    )


def read_header(path: str | Path) -> list[str]:
    """Column names of a recording CSV (the first line that is neither a ``#`` comment nor
    empty; a UTF-8 byte-order mark is dropped)."""
    try:
        with _open_text(path) as f:
            return _header(f, str(path))[0]
    except UnicodeError as e:  # only a malformed UTF-16 file gets here
        raise RecordingError(f"cannot decode recording {path}: {e}") from None


class _DataLines:
    """The data lines of a recording as one text stream for pandas, and the file line of each.

    Comment lines (``#`` first) are dropped wherever they are. Empty rows (nothing but commas
    and white space) are dropped before the first row of readings and after the last; between
    readings they are dropped too when the file has time stamps, and kept as a missing sample
    when the time comes from the row index (``keep_gaps``), so that later rows keep their time.
    The line of each data row is kept as the few places where the numbering jumps, so memory
    grows with the number of comment and empty lines, not with the rows.
    """

    def __init__(self, f: TextIO, after_line: int, keep_gaps: bool) -> None:
        self._lines = iter(f)
        self._number = after_line  # file line of the last line read
        self._keep_gaps = keep_gaps
        self._pending: list[int] = []  # lines of empty rows not yet known to be inside
        self.rows = 0  # data rows handed to the reader
        self._jump_rows = array("q")
        self._jump_lines = array("q")

    def _emit(self, out: list[str], text: str, number: int) -> None:
        if not self._jump_rows or number - self.rows != self._jump_lines[-1] - self._jump_rows[-1]:
            self._jump_rows.append(self.rows)
            self._jump_lines.append(number)
        out.append(text)
        self.rows += 1

    def read(self, size: int = -1) -> str:
        out: list[str] = []
        length = 0
        limit = size if size is not None and size > 0 else math.inf
        while length < limit:
            line = next(self._lines, None)
            if line is None:
                break
            self._number += 1
            kind = _kind(line)
            if kind == "comment":
                continue
            if kind == "empty":
                if self.rows and self._keep_gaps:
                    self._pending.append(self._number)
                continue
            for number in self._pending:  # empty rows between readings: missing samples
                self._emit(out, ",\n", number)
            self._pending.clear()
            if not line.endswith("\n"):
                line += "\n"
            self._emit(out, line, self._number)
            length += len(line)
        return "".join(out)

    def line_of(self, row: int) -> int:
        """The file line (1-based) of data row ``row`` (0-based)."""
        k = bisect.bisect_right(self._jump_rows, row) - 1
        return int(self._jump_lines[k] + row - self._jump_rows[k])


def _numbers(
    frame: pd.DataFrame, decimal_comma: bool = False
) -> tuple[np.ndarray, int | None, int]:
    """The chunk as floats, and the first row and column (positions) of a cell that is not a
    number (None if every cell is a number or missing). With ``decimal_comma`` a column
    read as text has its decimal commas made points first."""
    import pandas as pd

    table = np.empty(frame.shape)
    bad_row, bad_col = None, 0
    for c in range(frame.shape[1]):
        column = frame.iloc[:, c]
        if column.dtype.kind in "fiu":
            table[:, c] = column.to_numpy(dtype=float)
            continue
        text = column.str.replace(",", ".", regex=False) if decimal_comma else column
        values = pd.to_numeric(text, errors="coerce")
        table[:, c] = values.to_numpy(dtype=float, na_value=np.nan)
        bad = np.flatnonzero(values.isna().to_numpy() & column.notna().to_numpy())
        if bad.size and (bad_row is None or bad[0] < bad_row):
            bad_row, bad_col = int(bad[0]), c
    return table, bad_row, bad_col


def iter_recording_csv(
    path: str | Path,
    imu_names: Sequence[str],
    chunk_rows: int = 20000,
    rate_hz: float | None = None,
) -> Iterator[Recording]:
    """Read a recording CSV in chunks of ``chunk_rows`` rows (bounded memory).

    The file may start with a UTF-8 byte-order mark (Excel's "CSV UTF-8") or be UTF-16 with
    one; bytes that are not valid UTF-8 are replaced, so a latin-1 note in an ignored column
    does no harm. Lines whose first non-blank character is ``#`` are comments, anywhere in
    the file (a ``#`` inside a line is data). Empty rows (nothing but commas and white space)
    before the header, before the first reading and after the last are skipped, and so are
    rows at the start that have a time stamp but no reading (the recording starts when the
    readings begin: ``first_row`` of the first chunk says how many); between
    readings they are skipped when the file has a ``time`` column and are a missing sample
    when the time comes from ``rate_hz`` (so that later rows keep their time). Cells may be
    empty or ``nan`` (a missing sample); extra cells beyond the header are ignored.

    Args:
        path: the CSV file (format in the module docstring).
        imu_names: the IMUs to read; each needs its six columns, found by name (other
            columns, e.g. magnetometers, are ignored).
        chunk_rows: rows per chunk.
        rate_hz: the sampling rate [Hz] of a recording without a ``time`` column: the time
            of data row k (0-based) is k / rate_hz [s]. A recording with a ``time`` column
            and a rate is refused (one of them would be ignored).

    Yields:
        :class:`Recording` chunks in file order. When a chunk holds a bad row, the rows
        before it are yielded first, then the error is raised, so a caller that writes
        each chunk loses nothing before the bad row.

    Raises:
        RecordingError: missing file or columns, no ``time`` column and no rate, a
            non-numeric cell, time stamps that do not strictly increase (naming the data
            row and the line of the file).
    """
    path_s = str(path)
    if rate_hz is not None and (
        isinstance(rate_hz, bool) or not isinstance(rate_hz, numbers.Real)
        or not 0 < rate_hz <= MAX_RATE_HZ
    ):  # fmt: skip
        raise ValueError(
            f"rate_hz must be a sampling rate in (0, {MAX_RATE_HZ:g}] Hz, got {rate_hz!r}"
        )
    f = _open_text(path)
    with f:
        try:
            yield from _read_chunks(f, path_s, list(imu_names), chunk_rows, rate_hz)
        except UnicodeError as e:  # only a malformed UTF-16 file gets here
            raise RecordingError(f"cannot decode recording {path_s}: {e}") from None
        except OSError as e:
            raise RecordingError(f"cannot read recording {path_s}: {e.strerror or e}") from None


def _read_chunks(
    f: TextIO, path: str, imu_names: list[str], chunk_rows: int, rate_hz: float | None
) -> Iterator[Recording]:
    import pandas as pd  # here, not at the top: 0.25 s that every other command would pay

    header, header_line, sep = _header(f, path)
    imu_cols = [c for n in imu_names for c in imu_columns(n)]
    missing = [c for c in imu_cols if c not in header]
    if missing:
        raise MissingColumns(path, missing, header)
    has_time = "time" in header
    if not has_time and rate_hz is None:
        raise NoTimeColumn(path, header)
    if has_time and rate_hz is not None:
        raise RecordingError(
            f"{path} has a 'time' column and a rate of {rate_hz:g} Hz was given: leave out "
            "the rate (--rate) to use the time stamps"
        )
    wanted = (["time"] if has_time else []) + imu_cols
    for name in wanted:
        if header.count(name) > 1:
            raise RecordingError(f"{path}: column {name!r} appears {header.count(name)} times")
    cols = [header.index(c) for c in wanted]
    order = np.argsort(cols)  # pandas returns usecols in file order
    rate = float(rate_hz) if rate_hz is not None else math.nan  # [Hz]
    lines = _DataLines(f, header_line, keep_gaps=not has_time)
    reader = pd.read_csv(
        lines,
        sep=sep,
        decimal="," if sep == ";" else ".",  # a cell with a point is still read (_numbers)
        header=None,
        names=list(range(len(header))),
        usecols=cols,
        index_col=False,
        skipinitialspace=True,
        skip_blank_lines=True,
        na_values=_NA_CELLS,
        chunksize=chunk_rows,
        engine="c",
    )
    previous = -math.inf
    row0 = 0
    started = False
    for frame in reader:
        raw, bad_row, bad_col = _numbers(frame, decimal_comma=sep == ";")
        table = np.empty_like(raw)
        table[:, order] = raw
        n = len(table)
        error: RecordingError | None = None
        stop = n if bad_row is None else bad_row
        if bad_row is not None:
            col = cols[int(order[bad_col])]
            cell = str(frame.iloc[bad_row, bad_col])
            error = RecordingError(
                f"{path}: data row {row0 + bad_row + 1}, column {col + 1}: {cell!r} is not a "
                f"number (column {header[col]!r}, line {lines.line_of(row0 + bad_row)} "
                "of the file)"
            )
        if has_time:
            time = table[:stop, 0]
            finite = np.isfinite(time)
            steps = np.diff(np.concatenate([[previous], time]))
            bad_time = np.flatnonzero(~finite | ~(steps > 0))
            if bad_time.size:
                i = int(bad_time[0])
                line = lines.line_of(row0 + i)
                if not finite[i]:
                    error = RecordingError(
                        f"{path}: data row {row0 + i + 1} has no valid time stamp (line {line} "
                        "of the file); every row needs a finite time [s]"
                    )
                else:
                    prev = previous if i == 0 else float(time[i - 1])
                    error = TimeStampError(path, row0 + i + 1, prev, float(time[i]), line)
                stop = i
            data = table[:stop, 1:]
        else:
            time = (row0 + np.arange(n, dtype=float)) / rate
            data = table[:stop]
        skip = 0
        if not started:  # the recording starts when the readings begin
            has_reading = np.isfinite(data[:stop]).any(axis=1)
            started = bool(has_reading.any())
            skip = int(np.argmax(has_reading)) if started else stop
        if stop > skip:
            data = data[skip:stop].reshape(stop - skip, len(imu_names), 6)
            yield Recording(
                time[skip:stop], list(imu_names), data[:, :, :3], data[:, :, 3:], path, row0 + skip
            )
        if stop:
            previous = float(time[stop - 1])
        if error is not None:
            raise error
        row0 += n
    if row0 == 0:
        raise RecordingError(f"{path} has a header but no data rows")
    if not started:
        raise RecordingError(
            f"{path} has no readings: the cells of {', '.join(imu_cols[:1])} ... "
            f"{imu_cols[-1]} are empty in all {row0} rows"
        )


def read_recording_csv(
    path: str | Path, imu_names: Sequence[str], rate_hz: float | None = None
) -> Recording:
    """Read a whole recording CSV into memory (see :func:`iter_recording_csv`)."""
    chunks = list(iter_recording_csv(path, imu_names, rate_hz=rate_hz))
    return Recording(
        np.concatenate([c.time for c in chunks]),
        list(imu_names),
        np.concatenate([c.gyro for c in chunks]),
        np.concatenate([c.accel for c in chunks]),
        str(path),
    )


def check_outputs(outputs: Sequence, inputs: Sequence = ()) -> None:
    """Raise if an output is not a regular file or a new name, is one of the inputs, or two
    outputs are one file (:func:`limbtrack.writer.check_outputs`; by identity: a hard link
    or a symbolic link to an input is that input).

    Raises:
        OutputError: naming the path(s).
    """
    writer.check_outputs(outputs, inputs)


def require_file(path: Path, what: str = "recording") -> None:
    """Raise RecordingError naming ``path`` unless it is a file: missing, or a folder."""
    if path.is_file():
        return
    if path.is_dir():
        raise RecordingError(f"{what} {path} is a folder, not a file")
    if path.exists():
        raise RecordingError(f"{what} {path} is not a regular file")
    raise RecordingError(f"{what} {path} does not exist")


#: A text file that appears complete or not at all (:func:`limbtrack.writer.atomic_text`).
atomic_text = writer.atomic_text


def prepare_output(out: str | Path, inputs: Sequence = ()) -> Path:
    """Check that ``out`` can be written without touching ``inputs``, and create its folder
    (and the folders above it) if they do not exist.

    Raises:
        OutputError: ``out`` is one of the inputs (by identity), is a folder, a device, a
            FIFO or a socket, or its folder cannot be created (a file in the way, no
            permission); one line naming the path.
    """
    out = Path(out)
    check_outputs([out], inputs)
    writer.make_parent(out)
    return out


class EstimatesWriter:
    """Writes the estimates CSV as rows are produced; usable as a context manager.

    Every chunk is flushed to the operating system once written. A write that fails (a full
    disk, a lost network drive) raises :class:`~limbtrack.errors.OutputError` naming the
    file; the rows written before it stay valid.

    Args:
        path: the file to write.
        columns: the value columns between ``time`` and ``flags``
            (:meth:`limbtrack.tracker.Estimates.column_names`).
    """

    def __init__(self, path: str | Path, columns: Sequence[str]) -> None:
        self.path = Path(path)
        self.columns = ["time", *columns, "flags"]
        self.rows = 0
        self._failed = False
        self._file: TextIO = writer.open_text(self.path, what="estimates")
        self._append(",".join(self.columns) + "\n")

    def _append(self, text: str) -> None:
        try:
            self._file.write(text)
            self._file.flush()
        except OSError as e:
            self._failed = True
            self._close_quietly()
            raise OutputError(
                f"cannot write estimates to {self.path}: {e.strerror or e} "
                f"({self.rows} rows written before)"
            ) from None

    def _close_quietly(self) -> None:
        try:
            self._file.close()
        except OSError:
            pass

    def write(self, time: np.ndarray, values: np.ndarray, flags: np.ndarray) -> None:
        """Append rows: time (N,) [s], values (N, n_columns), flags (N,)."""
        table = np.column_stack([np.asarray(time)[:, None], values, np.asarray(flags, dtype=float)])
        # One C-level format call for the whole chunk: np.savetxt formats row by row in Python.
        row = ",".join(["%.6f"] + ["%.8g"] * (table.shape[1] - 2) + ["%d"]) + "\n"
        self._append((row * len(table)) % tuple(table.ravel().tolist()))
        self.rows += len(time)

    def close(self) -> None:
        if self._failed or self._file.closed:
            return
        try:
            self._file.close()
        except OSError as e:
            self._failed = True
            raise OutputError(f"cannot write estimates to {self.path}: {e.strerror or e}") from None

    def __enter__(self) -> EstimatesWriter:
        return self

    def __exit__(self, exc_type: object, *exc: object) -> None:
        if exc_type is not None:  # an error is on its way: do not hide it behind another
            self._close_quietly()
        else:
            self.close()


def read_estimates_csv(path: str | Path) -> dict[str, np.ndarray]:
    """Columns of an estimates CSV by name (each shape (N,))."""
    header = read_header(path)
    table = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return {name: table[:, i] for i, name in enumerate(header)}
