"""Recording file in, estimates file out: the streaming pipeline behind ``limbtrack track``.

The recording is read in chunks, each chunk is filtered as soon as it is read, and its rows
are appended to the estimates CSV and flushed, so memory stays bounded for recordings of
any length and an interrupted run leaves a valid partial file.
"""

from __future__ import annotations

import sys
import time as _time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from limbtrack.io import EstimatesWriter, Recording, iter_recording_csv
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
    """

    rows: int = 0
    duration: float = 0.0
    seconds: float = 0.0
    flag_counts: dict[str, int] = field(default_factory=dict)
    gyro_bias: dict[str, list[float]] | None = None
    out: Path | None = None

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
        for name, count in self.flag_counts.items():
            if count:
                out.append(f"  {count} rows flagged {name}")
        if self.gyro_bias:
            for imu, b in self.gyro_bias.items():
                out.append(
                    f"  gyro bias {imu}: " + ", ".join(f"{v:+.4f}" for v in b) + " rad/s (x, y, z)"
                )
        return out


def _estimate_rows(path: Path) -> int:
    """Rows of a CSV estimated from its size and the length of its first lines."""
    with open(path, "rb") as f:
        f.readline()
        head = [f.readline() for _ in range(200)]
    lengths = [len(line) for line in head if line]
    if not lengths:
        return 1
    return max(1, int(path.stat().st_size / (sum(lengths) / len(lengths))))


class _Progress:
    """A one-line progress bar on stderr, shown only on a terminal."""

    def __init__(self, total_rows: int, enabled: bool | None = None) -> None:
        self.total = max(total_rows, 1)
        self.enabled = sys.stderr.isatty() if enabled is None else enabled

    def update(self, fraction: float, rows: int) -> None:
        if not self.enabled:
            return
        n = int(30 * min(fraction, 1.0))
        sys.stderr.write(f"\r[{'#' * n}{'.' * (30 - n)}] {100 * fraction:5.1f}%  {rows} rows")
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")


def track_file(
    tracker: Tracker,
    recording: str | Path,
    out: str | Path,
    chunk_rows: int = 20000,
    progress: bool | None = None,
    on_chunk: Callable[[int], None] | None = None,
) -> TrackReport:
    """Track a recording CSV into an estimates CSV, chunk by chunk.

    Args:
        tracker: a tracker for the limb whose IMU names are the recording's column prefixes.
        recording: the recording CSV (format in :mod:`limbtrack.io`).
        out: the estimates CSV to write.
        chunk_rows: rows per chunk (memory is proportional to it, not to the file).
        progress: show a progress bar (default: when stderr is a terminal).
        on_chunk: called with the number of rows done after each chunk.

    Returns:
        A :class:`TrackReport`.
    """
    start = _time.perf_counter()
    tracker.reset()
    report = TrackReport(out=Path(out))
    counts = dict.fromkeys((f.name for f in Flag if f.value), 0)
    chunks = iter_recording_csv(recording, tracker.limb.imu_names, chunk_rows)
    first = next(chunks)  # validates the file before the output is created
    bar = _Progress(_estimate_rows(Path(recording)), progress)
    t0 = float(first.time[0])
    t_last = t0
    with EstimatesWriter(out, tracker.limb.joint_names) as writer:
        chunk: Recording | None = first
        while chunk is not None:
            est = tracker.process(chunk)
            writer.write(est.time, est.angle, est.angle_std, est.flags)
            for f in Flag:
                if f.value:
                    counts[f.name or str(f.value)] += int(np.count_nonzero(est.flags & f.value))
            t_last = float(est.time[-1])
            report.rows = writer.rows
            if on_chunk is not None:
                on_chunk(writer.rows)
            bar.update(writer.rows / bar.total, writer.rows)
            chunk = next(chunks, None)
    bar.close()
    report.flag_counts = counts
    report.duration = t_last - t0
    report.seconds = _time.perf_counter() - start
    if tracker.state is not None and tracker.layout.gyro_bias:
        b = tracker.state.x[tracker.layout.bias].reshape(-1, 3)
        report.gyro_bias = {name: [float(v) for v in b[i]] for i, name in enumerate(tracker.limb.imu_names)}
    return report
