"""Recording file in, estimates file out: the streaming pipeline behind ``limbtrack track``.

The recording is read in chunks, each chunk is filtered as soon as it is read, and its rows
are appended to the estimates CSV and flushed, so memory stays bounded for recordings of
any length and an interrupted run leaves a valid partial file. A bad row (a non-numeric
cell, a time stamp going back) ends the run with an error naming it, after every row before
it has been tracked and written. A run that stops early (a bad row, Ctrl-C, a failed
write) still writes the fit summary of the rows written, marked partial, before the error
goes on. A progress bar (tqdm) shows on a terminal.
"""

from __future__ import annotations

import sys
import time as _time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from limbtrack.errors import interrupted
from limbtrack.fit import (
    AccelerometerAlone,
    FitAccumulator,
    FitSummary,
    StuckReadings,
    check_recording,
    fit_path,
    zero_dropouts,
)
from limbtrack.io import (
    EstimatesWriter,
    Recording,
    check_outputs,
    iter_recording_csv,
    prepare_output,
)
from limbtrack.observability import joints_only_seen_by
from limbtrack.rate_check import check_rate
from limbtrack.tracker import Flag, Tracker


@dataclass
class TrackReport:
    """What a run did: rows written, flagged rows by kind, timing and final estimates.

    Attributes:
        rows: rows written.
        duration: recording length [s].
        seconds: wall-clock time of the run [s].
        flag_counts: flag name -> number of rows carrying it.
        gyro_bias: final gyro bias estimate per IMU [rad/s] (None if not estimated).
        out: the estimates file.
        sensors: final estimates of every sensor state block (gyro_bias [rad/s], accel_bias
            [m/s^2], mount_rotation [rad], mount_offset [m]) per IMU.
        restarts: (row, reason) of every filter restart.
        skipped_rows: rows at the start with no reading, left out (the recording starts
            when the readings begin).
        fit: how well the readings fit the model (:class:`~limbtrack.fit.FitSummary`).
        fit_json: where the fit summary was written (``ESTIMATES.fit.json``).
        warnings: one line each: what the checks before the run suspect, dropouts read as
            zeros, and a fit verdict other than ok.
        companions: (what, path) of the files written beside ``out`` (a motion's 1-sigma
            companion, the orientations, the figure), named in :meth:`lines`.
        settings_used: what the filter ran with where the defaults depend on the
            recording or the limb: ``gyro_noise`` [rad/s], ``accel_noise`` [m/s^2] and
            ``accel_noise_source`` (``"given"``, ``"fixed root"``, ``"floating root"`` or
            ``"lever arms"``:
            :func:`~limbtrack.measurement.accel_noise_source`), ``gyro_noise_at_rest``
            per IMU [rad/s] and ``still_samples`` it was measured from (0: not measured),
            ``mounting_calibrated`` (bool: a fitted mounting was kept), ``smoothed``
            (bool: Rauch-Tung-Striebel smoothed, or filtered) and ``mounting``
            (``"given, exact"`` or the mountings' record,
            :meth:`~limbtrack.mounting.MountingEstimate.as_dict`), and where their
            uncertainty widened the std, ``mounting_std_deg`` per joint (RMS [deg];
            ``Estimates.mounting_std``).
    """

    rows: int = 0
    duration: float = 0.0
    seconds: float = 0.0
    flag_counts: dict[str, int] = field(default_factory=dict)
    gyro_bias: dict[str, list[float]] | None = None
    out: Path | None = None
    sensors: dict[str, dict[str, list[float]]] = field(default_factory=dict)
    restarts: list[tuple[int, str]] = field(default_factory=list)
    skipped_rows: int = 0
    fit: FitSummary | None = None
    fit_json: Path | None = None
    warnings: list[str] = field(default_factory=list)
    settings_used: dict = field(default_factory=dict)
    companions: list[tuple[str, Path]] = field(default_factory=list)

    @property
    def realtime_factor(self) -> float:
        """Recording duration over wall-clock time."""
        return self.duration / self.seconds if self.seconds > 0 else float("inf")

    def lines(self) -> list[str]:
        """Human-readable summary lines."""
        out = [
            f"wrote {self.rows} rows to {self.out} ({self.duration:.1f} s of recording in "
            f"{self.seconds:.2f} s, {self.realtime_factor:.0f}x real time)"
        ]
        for what, path in self.companions:
            out.append(f"  {what}: {path}")
        if self.skipped_rows:
            out.append(f"  {self.skipped_rows} rows before the first reading left out")
        for name, count in self.flag_counts.items():
            if count:
                out.append(f"  {count} rows flagged {name}")
        units = {
            "gyro_bias": ("gyro bias", "rad/s", 1.0),
            "accel_bias": ("accel bias", "m/s^2", 1.0),
            "mount_rotation": ("mounting rotation", "deg", 180 / np.pi),
            "mount_offset": ("mounting offset", "mm", 1000.0),
        }
        for block, per_imu in self.sensors.items():
            label, unit, scale = units[block]
            for imu, v in per_imu.items():
                out.append(
                    f"  {label} {imu}: "
                    + ", ".join(f"{scale * c:+.4f}" for c in v)
                    + f" {unit} (x, y, z)"
                )
        for row, reason in self.restarts:
            out.append(f"  filter restarted at row {row + 1}: {reason}")
        used = self.settings_used
        if used:
            rest = ", ".join(f"{v:.4f}" for v in used["gyro_noise_at_rest"].values())
            where = (
                f"measured over {used['still_samples']} still samples"
                if used["still_samples"]
                else "no still period measured: the motion noise"
            )
            why = ACCEL_NOISE_WHY[used.get("accel_noise_source", "given")]
            out.append(
                f"  noise: gyro {used['gyro_noise']:g} rad/s, accel {used['accel_noise']:g} "
                f"m/s^2{why} in motion; gyro at rest {rest} rad/s ({where})"
            )
            if "smoothed" in used:
                out.append(
                    "  estimates: smoothed (each row also uses the rows after it; --no-smooth: "
                    "the filter alone, as in real time)"
                    if used["smoothed"]
                    else "  estimates: filtered (each row from the rows up to it, as in real time)"
                )
            out.append(f"  mounting: {used['mounting_line']}")
            if used.get("start_line"):
                out.append(f"  start: {used['start_line']}")
        if self.fit is not None:
            out += self.fit.lines()
        if self.fit_json is not None:
            out.append(f"  fit summary: {self.fit_json}")
        return out


#: What the summary's ``noise:`` line says of the accelerometer noise, by its source.
ACCEL_NOISE_WHY = {
    "given": "",
    "fixed root": " (the default for a fixed root)",
    "floating root": " (the default for a floating root)",
    "lever arms": " (the default where only lever arms tell joints apart)",
}


def settings_used(tracker: Tracker) -> dict:
    """What a tracker ran with where its defaults depend on the recording (see
    :attr:`TrackReport.settings_used`)."""
    noise = tracker.settings.noise
    rest = tracker.rest_gyro_noise
    if rest is None:
        rest = np.full(len(tracker.limb.imus), noise.gyro)
    return {
        "gyro_noise": noise.gyro,
        "accel_noise": noise.accel,
        "accel_noise_source": tracker.accel_noise_source,
        "gyro_noise_at_rest": {n: float(v) for n, v in zip(tracker.limb.imu_names, rest)},
        "still_samples": int(tracker.rest_gyro_samples),
        **_mounting_used(tracker),
        **_start_used(tracker),
    }


def _start_used(tracker: Tracker) -> dict:
    scores = tracker.start_scores
    if not scores:
        return {}
    pick = tracker.start_choice
    window = tracker.settings.start_window
    line = (
        f"{len(scores)} start-up poses fit the first readings; each tracked over the first "
        f"{window:g} s, the recording is tracked from the "
        + ("start-up fit's best" if pick == 0 else f"alternative {pick}")
        + " (summed NIS "
        + ", ".join("inf" if not np.isfinite(v) else f"{v:.0f}" for v in scores)
        + ")"
    )
    finite = [float(v) if np.isfinite(v) else None for v in scores]  # None: restarted
    return {"start_scores": finite, "start_choice": pick, "start_line": line}


def _mounting_used(tracker: Tracker) -> dict:
    """What the IMUs' mountings were taken as (:mod:`limbtrack.mounting`) and what their
    uncertainty added to the std per joint."""
    est = tracker.mounting
    if est is None:
        why = "as states" if tracker.settings.mounting == "states" else "--no-calibrate-mounting"
        return {
            "mounting_calibrated": False,
            "mounting": "given, exact",
            "mounting_line": f"the sites as given, exact ({why}): nothing carried in the std",
        }
    used = {
        "mounting_calibrated": est.kept,
        "mounting": est.as_dict(),
        "mounting_line": est.describe(),
    }
    added = tracker.mounting_std_added
    if added:
        prior = np.degrees(tracker.settings.process.mount_std)
        used["mounting_std_deg"] = {k: float(np.degrees(v)) for k, v in added.items()}
        used["mounting_line"] += (
            f"; the mountings' uncertainty (a turn about an IMU's own joint keeps its "
            f"{prior:.1f} deg prior unless that joint's starting angle is stated: --initial "
            "J=RAD+-SD) adds "
            + ", ".join(f"{k} {np.degrees(v):.1f} deg" for k, v in added.items())
            + " rms"
        )
    return used


def _estimate_rows(path: Path) -> int:
    """Rows of a CSV estimated from its size and the length of its first lines."""
    with open(path, "rb") as f:
        f.readline()
        head = [f.readline() for _ in range(200)]
    lengths = [len(line) for line in head if line]
    if not lengths:
        return 1
    return max(1, int(path.stat().st_size / (sum(lengths) / len(lengths))))


@dataclass(frozen=True)
class InputOptions:
    """How to read the recording's numbers.

    Attributes:
        gyro_unit: ``"rad/s"`` or ``"deg/s"``.
        accel_unit: ``"m/s2"`` or ``"g"``.
        gyro_range, accel_range: the sensors' full-scale range [rad/s], [m/s^2] (None:
            detect clipped flat tops instead).
        check_units: refuse readings that look like deg/s or g (see :mod:`limbtrack.checks`),
            and a ``rate_hz`` the readings refute (:mod:`limbtrack.rate_check`).
        check_fit: check that the first chunk fits the limb's model before tracking
            (:func:`limbtrack.fit.check_recording`: flipped or swapped axes, wrong units or
            gravity, noise); refuse what is certain, warn about the rest.
        rate_hz: the sampling rate [Hz] of a recording without a ``time`` column (see
            :func:`limbtrack.io.iter_recording_csv`).
    """

    gyro_unit: str = "rad/s"
    accel_unit: str = "m/s2"
    gyro_range: float | None = None
    accel_range: float | None = None
    check_units: bool = True
    rate_hz: float | None = None
    check_fit: bool = True


#: Memory budget of the smoother's covariances per chunk [bytes].
SMOOTHER_BYTES = 200e6


def track_file(
    tracker: Tracker,
    recording: str | Path,
    out: str | Path,
    chunk_rows: int = 20000,
    progress: bool | None = None,
    on_chunk: Callable[[int], None] | None = None,
    options: InputOptions | None = None,
    smooth: bool = False,
    fit_json: str | Path | None = None,
) -> TrackReport:
    """Track a recording CSV into an estimates CSV, chunk by chunk.

    Args:
        tracker: a tracker for the limb whose IMU names are the recording's column prefixes.
        recording: the recording CSV (format in :mod:`limbtrack.io`).
        out: the estimates CSV to write.
        chunk_rows: rows per chunk (memory is proportional to it, not to the file).
        progress: show a progress bar (default: when stderr is a terminal).
        on_chunk: called with the number of rows done after each chunk.
        options: units and sensor ranges of the recording (:class:`InputOptions`).
        smooth: Rauch-Tung-Striebel smoothing within each chunk (chunks shrink so that the
            covariances fit in :data:`SMOOTHER_BYTES`).
        fit_json: where to write the fit summary (default ``ESTIMATES.fit.json`` beside
            ``out``, :func:`limbtrack.fit.fit_path`), atomically. A run that stops early
            (any error below, or KeyboardInterrupt) writes it too, for the rows written,
            with ``partial`` true and ``stopped`` saying why; the error then carries a note
            (PEP 678, Python 3.11+) naming the file.

    Returns:
        A :class:`TrackReport`.

    Raises:
        RecordingError: a malformed recording (every row before the bad row is tracked and
            written first), or one that cannot fit the limb's model (before anything is
            written; see :func:`limbtrack.fit.check_recording`).
        OutputError: ``out`` or ``fit_json`` is the recording (by file identity: a hard or
            symbolic link to it counts), its folder cannot be created, or a write fails (a
            full disk).
    """
    from limbtrack.checks import check_units, convert_units, saturation_mask

    fit_file = fit_path(out) if fit_json is None else Path(fit_json)
    prepare_output(out, [recording])
    check_outputs([out, fit_file], [recording])  # the summary never overwrites the input
    opts = options or InputOptions()
    start = _time.perf_counter()
    tracker.reset()
    if smooth:
        n = tracker.layout.size
        chunk_rows = max(1000, min(chunk_rows, int(SMOOTHER_BYTES / (16 * n * n))))
    report = TrackReport(out=Path(out))
    counts: dict[str, int] = dict.fromkeys((str(f.name) for f in Flag if f.value), 0)
    chunks = iter_recording_csv(recording, tracker.limb.imu_names, chunk_rows, opts.rate_hz)
    first = next(chunks)  # validates the file before the output is created
    convert_units(first, opts.gyro_unit, opts.accel_unit)
    if opts.check_units:
        check_units(first, float(np.linalg.norm(tracker.limb.gravity_world)))
        if opts.rate_hz is not None:  # a stated rate the gyros and accelerometers refute
            check_rate(first, opts.rate_hz)
    zeros = zero_dropouts(first)  # before the checks: a dropout is not a reading
    stuck = StuckReadings(len(first.imu_names))
    stuck.apply(first)  # nor is a frozen sensor's
    gyro_gone = AccelerometerAlone(len(first.imu_names))
    n_zero = int(zeros.any(axis=1).sum())
    zero_imus = set(np.array(first.imu_names)[zeros.any(axis=0)])
    warnings = check_recording(tracker, first, opts.accel_unit) if opts.check_fit else []
    fit = FitAccumulator(tracker.limb.imu_names)
    bar = tqdm(
        total=_estimate_rows(Path(recording)),
        unit=" rows",
        file=sys.stderr,
        disable=not (sys.stderr.isatty() if progress is None else progress),
        dynamic_ncols=True,
    )
    t0 = float(first.time[0])
    t_last = t0
    from limbtrack.tracker import Estimates

    opened = False  # the estimates file exists: a run that stops now has rows to summarise
    try:
        with bar, EstimatesWriter(out, Estimates.column_names(tracker.user_limb.joints)) as writer:
            opened = True
            chunk: Recording | None = first
            while chunk is not None:
                saturated = saturation_mask(chunk, opts.gyro_range, opts.accel_range)
                sat_rows = saturated.any(axis=(1, 2))
                if sat_rows.any():  # left out of the update: a clipped reading is not a reading
                    chunk.gyro[saturated[:, :, :3]] = np.nan
                    chunk.accel[saturated[:, :, 3:]] = np.nan
                gyro_gone.add(chunk)  # what the filter gets: every non-reading made NaN
                valid = np.isfinite(chunk.measurements(tracker.limb.imu_names)).sum(axis=1)
                est = tracker.process(chunk, smooth=smooth)
                est.flags[sat_rows] |= int(Flag.SATURATED)
                writer.write(est.time, est.table(), est.flags)
                fit.add(est, valid)  # after the write: the summary covers the rows written
                for f in Flag:
                    if f.value:
                        counts[str(f.name)] += int(np.count_nonzero(est.flags & f.value))
                t_last = float(est.time[-1])
                report.rows = writer.rows
                if on_chunk is not None:
                    on_chunk(writer.rows)
                bar.total = max(bar.total, writer.rows)  # estimated from the size
                bar.update(len(est.time))
                chunk = next(chunks, None)
                if chunk is not None:
                    convert_units(chunk, opts.gyro_unit, opts.accel_unit)
                    zeros = zero_dropouts(chunk)
                    stuck.apply(chunk)
                    n_zero += int(zeros.any(axis=1).sum())
                    zero_imus |= set(np.array(chunk.imu_names)[zeros.any(axis=0)])
            bar.total = writer.rows
            bar.refresh()
    except BaseException as e:
        if opened:
            fit.zero_rows = n_zero
            _write_partial_fit(e, fit, len(tracker.restarts), warnings, fit_file)
        raise
    report.flag_counts = counts
    report.duration = t_last - t0
    report.seconds = _time.perf_counter() - start
    skipped = first.first_row  # rows before the readings begin (see iter_recording_csv)
    report.restarts = [(row + skipped, why) for row, why in tracker.restarts]
    report.skipped_rows = skipped
    fit.zero_rows = n_zero
    if n_zero:
        warnings.append(
            f"{n_zero} rows where IMU {', '.join(sorted(zero_imus))} read exactly 0 on all six "
            "channels (a dropout written as zeros; no accelerometer reads 0, 0, 0): taken as "
            "missing and flagged MISSING"
        )
    warnings += stuck.warnings(first.imu_names)
    warnings += gyro_gone.warnings(first.imu_names, joints_only_seen_by(tracker.user_limb))
    report.settings_used = {**settings_used(tracker), "smoothed": bool(smooth)}
    report.fit = fit.summary(len(tracker.restarts), warnings)
    report.fit.settings_used = report.settings_used
    verdict = report.fit.warning()
    report.warnings = warnings + ([verdict] if verdict else [])
    report.fit_json = report.fit.write_json(fit_file)
    if tracker.state is not None:
        L, x = tracker.layout, tracker.state.x
        names = tracker.limb.imu_names
        for block in ("gyro_bias", "accel_bias", "mount_rotation", "mount_offset"):
            values = (
                x[L.mean(L.block(block))].reshape(-1, 3)
                if L.block(block).stop > L.block(block).start
                else None
            )
            if values is not None:
                report.sensors[block] = {
                    n: [float(v) for v in values[i]] for i, n in enumerate(names)
                }
        report.gyro_bias = report.sensors.get("gyro_bias")
    return report


def stop_reason(e: BaseException) -> str:
    """Why a run stopped early, in one line (for the partial fit summary)."""
    if interrupted(e):
        return "interrupted (Ctrl-C)"
    if isinstance(e, OSError):
        where = f"{e.filename}: " if e.filename else ""
        return f"{where}{e.strerror or e}"
    text = str(e).splitlines()[0] if str(e) else ""
    from limbtrack.errors import LimbtrackError

    return text if isinstance(e, LimbtrackError) and text else f"{type(e).__name__}: {text}"


def _write_partial_fit(
    e: BaseException, fit: FitAccumulator, restarts: int, warnings: list[str], path: Path
) -> None:
    """Write the fit summary of the rows written before ``e`` stopped the run, marked
    partial, and note it on ``e``; a failure to write it is noted, never raised (the error
    that stopped the run is the one to report)."""
    try:
        summary = fit.summary(restarts, warnings, stopped=stop_reason(e))
        summary.write_json(path)
        note = (
            f"fit summary of the {summary.rows} rows tracked before the run stopped "
            f"(partial; {summary.verdict}): {path}"
        )
    except Exception as failed:  # a full disk fails this write too
        reason = failed.strerror if isinstance(failed, OSError) else None
        note = f"the partial fit summary could not be written to {path}: {reason or failed}"
    if hasattr(e, "add_note"):  # Python 3.11+
        e.add_note(note)
