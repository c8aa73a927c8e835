"""Vendor exports in, :class:`~limbtrack.io.Recording` out.

Readers for three formats found in public IMU datasets, and :func:`convert_to_csv`, which
backs ``limbtrack convert``. Every reader returns SI units in each IMU's own axes (gyro
[rad/s], accel [m/s^2], time [s]) and raises :class:`~limbtrack.errors.RecordingError` for a
missing file, an unparsable header, an unknown unit or sensor, with one line naming the
fault and the valid choices.

- Xsens MT Manager text export (``read_xsens_txt``): one file per IMU, ``//`` comment lines
  (``// Update Rate: 100.0Hz``), a header row with ``PacketCounter``, ``Acc_X..Z`` [m/s^2],
  ``Gyr_X..Z`` [rad/s]; tab, comma, semicolon or space separated.
- APDM Opal CSV (``read_apdm_csv``): ``Sample Rate:`` line, columns ``LABEL/Acceleration/X``
  and ``LABEL/Angular Velocity/X``, then a units row (``m/s^2``, ``rad/s``, ...).
- OpenAXES ``synced_imu`` CSV (``read_openaxes``): index, ``acc_x..z`` [m/s^2],
  ``gyr_x..z`` [rad/s] on the 125 Hz ground-truth time base.

Files without declared units are checked for plausibility: a median accelerometer magnitude
between 0.3 and 3 means g, a gyro peak above 40 rad/s (~2300 deg/s, beyond the +-2000 deg/s
range of Xsens MTw and APDM Opal) means deg/s; both raise rather than guess.
"""

from __future__ import annotations

import csv
import math
import os
import re
from collections.abc import Mapping, Sequence
from functools import reduce
from pathlib import Path

import numpy as np

from limbtrack.errors import MissingColumns, OutputError, RecordingError, TimeStampError, _listing
from limbtrack.io import AXES, Recording

StrPath = str | os.PathLike[str]

KINDS = ("apdm", "openaxes", "xsens")
STANDARD_GRAVITY = 9.80665  # [m/s^2]
_COUNTER_RANGE = 1 << 16  # the Xsens PacketCounter is 16 bits wide
_GYRO_MAX = 40.0  # [rad/s]
_ACCEL_UNITS = {"m/s^2": 1.0, "m/s2": 1.0, "g": STANDARD_GRAVITY, "mg": STANDARD_GRAVITY / 1e3}
_GYRO_UNITS = {"rad/s": 1.0, "deg/s": math.pi / 180, "dps": math.pi / 180}
_TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6}
_XSENS_RATE = re.compile(r"(?:update|sample)\s*rate\s*:\s*([0-9]+(?:\.[0-9]*)?)\s*hz", re.I)
_UNIT_SUFFIX = re.compile(r"^(.*?)\s*[\[(]([^\])]*)[\])]\s*$")  # "Acc_X [g]", "Gyr_X (deg/s)"
_APDM_QUANTITY = {
    "acceleration": "acc",
    "accelerometer": "acc",
    "angular velocity": "gyr",
    "gyroscope": "gyr",
}


def _read_lines(path: StrPath, what: str) -> list[str]:
    try:
        raw = Path(path).read_bytes()
    except FileNotFoundError:
        raise RecordingError(f"{what} file {path} does not exist") from None
    except OSError as e:
        raise RecordingError(f"cannot read {what} file {path}: {e}") from None
    try:
        return raw.decode("utf-8-sig").splitlines()
    except UnicodeDecodeError:
        return raw.decode("latin-1").splitlines()


def _unit_scale(unit: str, table: Mapping[str, float], quantity: str, where: str) -> float:
    """Factor from ``unit`` to SI; an empty unit means SI already."""
    u = unit.strip().lower().replace(" ", "").replace("²", "^2").replace("°", "deg")
    u = u.replace("µ", "u").replace("μ", "u").replace("sec", "s")
    if u == "":
        return 1.0
    if u not in table:
        raise RecordingError(
            f"{where}: unknown {quantity} unit {unit!r}; known units: {', '.join(table)}"
        )
    return table[u]


def _parse(rows: Sequence[tuple[int, list[str]]], cols: Sequence[int], where: str) -> np.ndarray:
    """Numbers in columns ``cols`` of (line number, cells) rows; empty cell or NaN = missing."""
    out = np.full((len(rows), len(cols)), np.nan)
    for r, (line_no, cells) in enumerate(rows):
        for c, col in enumerate(cols):
            cell = cells[col].strip() if col < len(cells) else ""
            if cell:
                try:
                    out[r, c] = float(cell)
                except ValueError:
                    raise RecordingError(
                        f"{where}: line {line_no}, column {col + 1}: {cell!r} is not a number"
                    ) from None
    return out


def _pick_rate(stated: float | None, rate_hz: float | None, where: str, hint: str) -> float:
    """The file's stated rate [Hz], else ``rate_hz``; a contradiction raises."""
    if rate_hz is not None and not (math.isfinite(rate_hz) and rate_hz > 0):
        raise RecordingError(f"rate_hz must be a positive number of Hz, got {rate_hz!r}")
    if stated is not None and not (math.isfinite(stated) and stated > 0):
        raise RecordingError(f"{where} states a sample rate of {stated:g} Hz; it must be positive")
    if stated is not None and rate_hz is not None and not math.isclose(stated, rate_hz):
        raise RecordingError(f"{where} states {stated:g} Hz but rate_hz={rate_hz:g} was given")
    rate = stated if stated is not None else rate_hz
    if rate is None:
        raise RecordingError(f"{where} does not state its sample rate ({hint}); pass rate_hz")
    return rate


def _check_si(accel: np.ndarray, gyro: np.ndarray, names: Sequence[str], where: str) -> None:
    """Raise if readings look like g or deg/s; accel and gyro shaped (N, n_imu, 3)."""
    for k, name in enumerate(names):
        norm = np.linalg.norm(accel[:, k], axis=1)
        norm = norm[np.isfinite(norm)]
        if norm.size and 0.3 < float(np.median(norm)) < 3.0:
            raise RecordingError(
                f"{where}: IMU {name!r} has median accelerometer magnitude "
                f"{float(np.median(norm)):.2f}, which looks like g, not m/s^2 (about 9.8 at "
                "rest); export in m/s^2 or label the unit"
            )
        peak = float(np.nanmax(np.abs(gyro[:, k]))) if np.isfinite(gyro[:, k]).any() else 0.0
        if peak > _GYRO_MAX:
            raise RecordingError(
                f"{where}: IMU {name!r} has a gyro peak of {peak:.0f}, beyond {_GYRO_MAX:g} "
                "rad/s (~2300 deg/s), so the file is probably in deg/s; export in rad/s or "
                "label the unit"
            )


def _align(
    keys: Sequence[np.ndarray], sources: Sequence[str], what: str
) -> tuple[np.ndarray, list[np.ndarray]]:
    """Sample keys common to all files, and each file's row indices of them."""
    common = reduce(np.intersect1d, keys)
    if common.size == 0:
        spans = "; ".join(
            f"{s}: {int(k[0])}..{int(k[-1])}" for s, k in zip(sources, keys, strict=True)
        )
        raise RecordingError(f"the files share no {what} value, so cannot be aligned ({spans})")
    return common, [np.searchsorted(k, common) for k in keys]


def _increasing_integers(values: np.ndarray, where: str, what: str, wrap: bool) -> np.ndarray:
    """``values`` as int64, unwrapped at 2**16 if ``wrap``; they must increase strictly."""
    if not np.all(np.isfinite(values)) or np.any(values != np.round(values)):
        bad = int(np.flatnonzero(~np.isfinite(values) | (values != np.round(values)))[0])
        raise RecordingError(f"{where}: data row {bad + 1} has no integer {what}")
    key = values.astype(np.int64)
    step = np.diff(key)
    if wrap and key.min() >= 0 and key.max() < _COUNTER_RANGE:
        step = np.where(step < -_COUNTER_RANGE // 2, step + _COUNTER_RANGE, step)
    if np.any(step <= 0):
        i = int(np.flatnonzero(step <= 0)[0]) + 1
        raise RecordingError(
            f"{where}: {what} goes from {key[i - 1]} to {key[i]} at data row {i + 1}; it must "
            "increase" + (" (wrapping at 65536)" if wrap else "")
        )
    return np.concatenate([key[:1], key[0] + np.cumsum(step)])


def _read_xsens_file(path: StrPath) -> tuple[np.ndarray, np.ndarray, np.ndarray, float | None]:
    """PacketCounter (unwrapped), gyro (N, 3) [rad/s], accel (N, 3) [m/s^2], stated rate."""
    lines = _read_lines(path, "Xsens")
    where, stated, head = str(path), None, None
    for i, line in enumerate(lines):
        if line.lstrip().startswith("//"):
            if m := _XSENS_RATE.search(line):
                stated = float(m.group(1))
        elif line.strip():
            head = i
            break
    if head is None:
        raise RecordingError(
            f"{where}: no header row after the '//' comments; expected columns "
            "PacketCounter, Acc_X..Z, Gyr_X..Z"
        )
    delim = next((d for d in ("\t", ",", ";") if d in lines[head]), None)
    header = [h.strip() for h in lines[head].split(delim)]
    columns: dict[str, tuple[int, str]] = {}
    for j, h in enumerate(header):
        m = _UNIT_SUFFIX.match(h)
        columns[m.group(1) if m else h] = (j, m.group(2) if m else "")
    if "PacketCounter" not in columns:
        raise RecordingError(
            f"{where}: line {head + 1} is not an Xsens header (no PacketCounter column): "
            f"{lines[head][:60]!r}; expected an MT Manager text export"
        )
    wanted = ["PacketCounter"] + [f"{q}_{a.upper()}" for q in ("Gyr", "Acc") for a in AXES]
    missing = [w for w in wanted if w not in columns]
    if missing:
        raise MissingColumns(where, missing, header)
    rows = [
        (n + 1, line.split(delim))
        for n, line in enumerate(lines)
        if n > head and line.strip() and not line.lstrip().startswith("//")
    ]
    if not rows:
        raise RecordingError(f"{where} has a header but no data rows")
    table = _parse(rows, [columns[w][0] for w in wanted], where)
    scale = [
        _unit_scale(columns[w][1], _GYRO_UNITS if w[0] == "G" else _ACCEL_UNITS, w, where)
        for w in wanted[1:]
    ]
    table[:, 1:] *= np.asarray(scale)
    counter = _increasing_integers(table[:, 0], where, "PacketCounter", wrap=True)
    return counter, table[:, 1:4], table[:, 4:7], stated


def read_xsens_txt(paths: Mapping[str, StrPath], rate_hz: float | None = None) -> Recording:
    """Read Xsens MT Manager text exports, one file per IMU, into one recording.

    Time is ``t_k = (c_k - c_0) / rate`` [s] from the PacketCounter ``c`` (16-bit, unwrapped
    where it falls by more than 32768), so t = 0 at the first packet all files share. Files
    are aligned on their common counter values; packets missing from any file are dropped.

    Args:
        paths: IMU name -> export file (``..._<DeviceID>.txt``).
        rate_hz: update rate [Hz], used when a header lacks ``// Update Rate: ...Hz``
            (MT Manager 2022 exports); it must agree with a header that states one.

    Returns:
        The recording; axes are each sensor's own, accel [m/s^2], gyro [rad/s]. A unit in
        the column name (``Acc_X [g]``, ``Gyr_X (deg/s)``) is converted.

    Raises:
        RecordingError: missing file or columns, no rate, counters that repeat or go back,
            files with no packet in common, readings that look like g or deg/s.
    """
    if not paths:
        raise RecordingError("read_xsens_txt needs at least one IMU name -> file")
    names, sources = list(paths), [str(p) for p in paths.values()]
    _check_names(names)
    parts = [_read_xsens_file(p) for p in paths.values()]
    stated = {s: part[3] for s, part in zip(sources, parts, strict=True) if part[3] is not None}
    if len(set(stated.values())) > 1:
        raise RecordingError(f"the files state different update rates: {stated}")
    rate = _pick_rate(
        next(iter(stated.values()), None),
        rate_hz,
        f"the header of {sources[0]}",
        "no '// Update Rate: ...Hz' line",
    )
    # Files started on either side of a counter wrap: shift by 65536 to the nearest start.
    counters = [part[0] for part in parts]
    ref = int(counters[0][0])
    if all(0 <= c[0] < _COUNTER_RANGE for c in counters):
        counters = [c + _COUNTER_RANGE * round((ref - c[0]) / _COUNTER_RANGE) for c in counters]
    common, rows = _align(counters, sources, "PacketCounter")
    gyro = np.stack([part[1][r] for part, r in zip(parts, rows, strict=True)], axis=1)
    accel = np.stack([part[2][r] for part, r in zip(parts, rows, strict=True)], axis=1)
    _check_si(accel, gyro, names, ", ".join(sources))
    return Recording((common - common[0]) / rate, names, gyro, accel, ", ".join(sources))


def read_apdm_csv(
    path: StrPath, sensors: Mapping[str, str] | None = None, rate_hz: float | None = None
) -> Recording:
    """Read an APDM Opal CSV export (``LABEL/Acceleration/X`` columns, one file, all sensors).

    Time is the ``Time`` column (scaled by its unit, as in the file) when there is one, else
    ``k / rate`` from the ``Sample Rate:`` line (or ``rate_hz``). The units row is honoured:
    ``g`` and ``deg/s`` are converted to m/s^2 and rad/s; an unknown unit raises.

    Args:
        path: the CSV file.
        sensors: APDM label -> IMU name, selecting and renaming sensors (default: every
            sensor that has acceleration and angular velocity, named by its label).
        rate_hz: sample rate [Hz] if the file states none; must agree with one it states.

    Returns:
        The recording; axes are each sensor's own, accel [m/s^2], gyro [rad/s].

    Raises:
        RecordingError: missing file, unsupported layout, unknown label or unit, a time
            column that contradicts the stated rate.
    """
    where = str(path)
    rows = list(csv.reader(_read_lines(path, "APDM")))
    if rows and rows[0] and rows[0][0].strip().lower().startswith("format="):
        raise RecordingError(
            f"{where}: the APDM {rows[0][0].strip()!r} layout (labels on their own row) is "
            "not supported; export with 'LABEL/Acceleration/X' column names"
        )
    head = next(
        (
            i
            for i, r in enumerate(rows[:30])
            if any(c.strip().lower().endswith("/acceleration/x") for c in r)
        ),
        None,
    )
    if head is None:
        raise RecordingError(
            f"{where}: no column names like 'Upper/Acceleration/X' in the first 30 lines; "
            "is this an APDM CSV export?"
        )
    stated = None
    for r in rows[:head]:
        if r and r[0].strip().lower().rstrip(":") == "sample rate":
            try:
                stated = float(r[1])
            except (IndexError, ValueError):
                raise RecordingError(f"{where}: cannot read the sample rate from {r[:3]}") from None
    header = [h.strip() for h in rows[head]]
    units, first = [""] * len(header), head + 1
    if first < len(rows) and any(c.strip() for c in rows[first]):
        if not any(_is_number(c) for c in rows[first]):
            units, first = [u.strip() for u in rows[first]] + [""] * len(header), first + 1
    cols: dict[str, dict[str, int]] = {}
    for j, h in enumerate(header):
        label, _, rest = h.rpartition("/")
        label, _, quantity = label.rpartition("/")
        q = _APDM_QUANTITY.get(quantity.strip().lower())
        if label and q and rest.strip().lower() in AXES:
            cols.setdefault(label, {})[f"{q}_{rest.strip().lower()}"] = j
    available = [lab for lab, c in cols.items() if len(c) == 6]
    chosen = dict(sensors) if sensors is not None else {lab: lab for lab in available}
    for label in chosen:
        if label not in available:
            raise RecordingError(
                f"{where}: no APDM sensor {label!r} with acceleration and angular velocity; "
                f"sensors: {_listing(available)}"
            )
    if not chosen:
        raise RecordingError(f"{where}: no sensor has both acceleration and angular velocity")
    _check_names(list(chosen.values()))
    data = [(n + 1, r) for n, r in enumerate(rows) if n >= first and any(c.strip() for c in r)]
    if not data:
        raise RecordingError(f"{where} has a header but no data rows")
    keys = [f"{q}_{a}" for q in ("gyr", "acc") for a in AXES]
    idx = [cols[lab][k] for lab in chosen for k in keys]
    table = _parse(data, idx, where).reshape(len(data), len(chosen), 6)
    for s, lab in enumerate(chosen):
        for k, key in enumerate(keys):
            j = cols[lab][key]
            unit_table = _GYRO_UNITS if key.startswith("gyr") else _ACCEL_UNITS
            table[:, s, k] *= _unit_scale(units[j], unit_table, header[j], where)
    time_col = next((j for j, h in enumerate(header) if h.lower() == "time"), None)
    if time_col is None:
        rate = _pick_rate(stated, rate_hz, where, "no Time column or 'Sample Rate:' line")
        time = np.arange(len(data)) / rate
    else:
        time = _parse(data, [time_col], where)[:, 0]
        time *= _unit_scale(units[time_col], _TIME_UNITS, "time", where)
        _check_time(time, where)
        if stated is not None or rate_hz is not None:
            rate = _pick_rate(stated, rate_hz, where, "")
            measured = 1.0 / float(np.median(np.diff(time))) if len(time) > 1 else rate
            if abs(measured / rate - 1) > 0.02:
                raise RecordingError(
                    f"{where}: the Time column steps at {measured:.4g} Hz but the sample "
                    f"rate is {rate:g} Hz"
                )
    names = list(chosen.values())
    _check_si(table[:, :, 3:], table[:, :, :3], names, where)
    return Recording(time, names, table[:, :, :3], table[:, :, 3:], where)


def read_openaxes(imu_csv_paths: Mapping[str, StrPath], rate_hz: float = 125.0) -> Recording:
    """Read OpenAXES ``synced_imu/*/<link>_adx.csv`` files, one per IMU.

    Time is ``index / rate_hz`` [s]: index 0 is the first ground-truth sample, so this equals
    ``(TIME - TIME[0]) * 1e-6`` of ``groundtruth/*/<link>.csv``. Files are aligned on their
    common index values.

    Args:
        imu_csv_paths: IMU name -> CSV with an index column, ``acc_x..z`` [m/s^2] and
            ``gyr_x..z`` [rad/s].
        rate_hz: rate of the ground-truth time base [Hz] (125 for the UR5 recordings).

    Returns:
        The recording; axes are each IMU's own (not aligned with its robot link).

    Raises:
        RecordingError: missing file or columns, an index that does not increase,
            readings that look like g or deg/s.
    """
    if not imu_csv_paths:
        raise RecordingError("read_openaxes needs at least one IMU name -> file")
    rate = _pick_rate(None, rate_hz, "OpenAXES", "the CSVs have an index column only")
    names, sources = list(imu_csv_paths), [str(p) for p in imu_csv_paths.values()]
    _check_names(names)
    keys, gyro, accel = [], [], []
    for src in sources:
        rows = [(n + 1, r) for n, r in enumerate(csv.reader(_read_lines(src, "OpenAXES"))) if r]
        if not rows:
            raise RecordingError(f"OpenAXES file {src} is empty")
        header = [h.strip() for h in rows[0][1]]
        wanted = [f"{q}_{a}" for q in ("gyr", "acc") for a in AXES]
        missing = [w for w in wanted if w not in header]
        if missing:
            raise MissingColumns(src, missing, header)
        if len(rows) < 2:
            raise RecordingError(f"{src} has a header but no data rows")
        index_col = 0 if header[0].lower() in ("", "index") else None
        table = _parse(rows[1:], [header.index(w) for w in wanted], src)
        index = np.arange(len(table)) if index_col is None else _parse(rows[1:], [0], src)[:, 0]
        keys.append(_increasing_integers(index, src, "index", wrap=False))
        gyro.append(table[:, :3])
        accel.append(table[:, 3:])
    common, rows_in = _align(keys, sources, "index")
    g = np.stack([x[r] for x, r in zip(gyro, rows_in, strict=True)], axis=1)
    a = np.stack([x[r] for x, r in zip(accel, rows_in, strict=True)], axis=1)
    _check_si(a, g, names, ", ".join(sources))
    return Recording(common / rate, names, g, a, ", ".join(sources))


def convert_to_csv(
    kind: str,
    sources: Sequence[StrPath],
    out: StrPath,
    names: Sequence[str] | None = None,
    rate_hz: float | None = None,
) -> Recording:
    """Read a vendor export and write it as a recording CSV (see :mod:`limbtrack.io`).

    Args:
        kind: ``"xsens"``, ``"apdm"`` or ``"openaxes"``.
        sources: input files. xsens: one MT Manager ``.txt`` per IMU; openaxes: one
            ``synced_imu`` CSV per IMU; apdm: exactly one CSV holding every sensor.
        out: the recording CSV to write (must not be one of the sources).
        names: xsens / openaxes: one IMU name per source, in the same order (default: the
            Xsens device ID ending the file name, e.g. ``00B421AF``; the OpenAXES file stem
            without ``_adx``, e.g. ``radius``). apdm: the sensors to keep, each ``LABEL``
            (named by its APDM label) or ``LABEL=NAME`` (renamed); default: all, by label.
        rate_hz: sample rate [Hz]. xsens: only needed if the header has no ``Update Rate``;
            apdm: only if the file has no ``Time`` column and no ``Sample Rate`` line;
            openaxes: default 125. When the file states a rate, the two must agree.

    Returns:
        The recording written to ``out``.

    Raises:
        RecordingError: unknown kind, wrong number of sources or names, any reader error,
            or ``out`` not writable.
    """
    kind_l = kind.strip().lower()
    if kind_l not in KINDS:
        raise RecordingError(f"unknown input kind {kind!r}; kinds: {', '.join(KINDS)}")
    srcs = [Path(s) for s in sources]
    if not srcs:
        raise RecordingError(f"convert {kind_l}: no input file given")
    if Path(out).resolve() in {s.resolve() for s in srcs}:
        raise RecordingError(f"convert {kind_l}: output {out} is also an input; choose another")
    if kind_l == "apdm":
        if len(srcs) != 1:
            raise RecordingError(f"convert apdm takes one CSV holding all sensors, got {len(srcs)}")
        sensors = None
        if names:
            pairs = [n.split("=", 1) for n in names]
            sensors = {p[0].strip(): p[-1].strip() for p in pairs}
        rec = read_apdm_csv(srcs[0], sensors, rate_hz)
    else:
        if names is None:
            names = [
                s.stem.rsplit("_", 1)[-1] if kind_l == "xsens" else s.stem.removesuffix("_adx")
                for s in srcs
            ]
        if len(names) != len(srcs):
            raise RecordingError(
                f"convert {kind_l}: {len(srcs)} file(s) but {len(names)} name(s); "
                "give one IMU name per file"
            )
        _check_names(names)
        paths = dict(zip(names, srcs, strict=True))
        if kind_l == "xsens":
            rec = read_xsens_txt(paths, rate_hz)
        else:
            rec = read_openaxes(paths, 125.0 if rate_hz is None else rate_hz)
    try:
        rec.to_csv(Path(out))
    except OutputError as e:  # from limbtrack.writer: already names the file
        raise RecordingError(str(e)) from None
    except OSError as e:
        raise RecordingError(f"cannot write recording {out}: {e}") from None
    return rec


def _check_names(names: Sequence[str]) -> None:
    for n in names:
        if not n or n != n.strip() or any(ch in n for ch in ',"\n\r'):
            raise RecordingError(
                f"IMU name {n!r} must be non-empty, without commas, quotes or surrounding "
                "spaces (it prefixes CSV column names)"
            )
    dup = sorted({n for n in names if list(names).count(n) > 1})
    if dup:
        raise RecordingError(f"IMU names must be unique; repeated: {', '.join(dup)}")


def _is_number(cell: str) -> bool:
    try:
        float(cell)
    except ValueError:
        return False
    return True


def _check_time(time: np.ndarray, where: str) -> None:
    if not np.all(np.isfinite(time)):
        bad = int(np.flatnonzero(~np.isfinite(time))[0])
        raise RecordingError(f"{where}: data row {bad + 1} has no valid time stamp")
    steps = np.flatnonzero(np.diff(time) <= 0)
    if steps.size:
        i = int(steps[0]) + 1
        raise TimeStampError(where, i + 1, float(time[i - 1]), float(time[i]))
