"""Many recordings at once: one recording per worker on Dask's distributed scheduler.

Each :class:`BatchJob` holds plain, picklable data — the URDF, the IMUs, the joints, the
settings, the recording and output paths — and the worker builds the
:class:`~limbtrack.limb.Limb` and :class:`~limbtrack.tracker.Tracker` itself (Pinocchio
models cannot be pickled), then runs :func:`~limbtrack.pipeline.track_file`. A recording
that fails (a missing column, time stamps that go backwards, a filter that cannot start,
or a bug) becomes a :class:`BatchResult` with ``ok=False`` and the error's message; the
others still finish.

Needs the ``batch`` extra (``pip install 'limbtrack[batch]'``, i.e. ``dask[distributed]``),
imported only when :func:`track_many` runs.

Example::

    from limbtrack import FilterSettings, SensorNoise
    from limbtrack.batch import BatchJob, track_many

    settings = FilterSettings(noise=SensorNoise(gyro=0.01, accel=0.1))
    jobs = [
        BatchJob(urdf="arm", imus={"u": "upper_arm_imu", "w": "wrist_imu"},
                 recording=f"session/{name}.csv", out=f"angles/{name}.csv", settings=settings)
        for name in ("s01", "s02", "s03")
    ]
    if __name__ == "__main__":  # the worker processes import this script again
        for r in track_many(jobs):  # a LocalCluster on all cores, closed afterwards
            print(r.job.recording, f"{r.rows} rows, {r.realtime_factor:.0f}x" if r.ok else r.error)

On a cluster of your own, ``track_many(jobs, scheduler="tcp://10.0.0.5:8786")``; the paths
must then be readable and writable by every worker (a shared file system).
"""

from __future__ import annotations

import logging
import math
import os
import sys
import time as _time
import traceback as _traceback
from collections.abc import Iterator, Mapping, Sequence
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType

from tqdm import tqdm

from limbtrack.errors import LimbtrackError, quiet_libraries
from limbtrack.limb import STANDARD_GRAVITY, ImuSite
from limbtrack.pipeline import InputOptions
from limbtrack.tracker import FilterSettings

__all__ = ["BatchJob", "BatchResult", "check_jobs", "run_job", "track_many"]

ImuSpec = str | ImuSite


def _require_distributed() -> ModuleType:
    """dask.distributed, or an ImportError that names the extra to install."""
    try:
        from dask import distributed
    except ImportError as e:
        raise ImportError(
            "limbtrack.batch needs dask[distributed]: pip install 'limbtrack[batch]'"
        ) from e
    return distributed


def _pairs(value: Mapping | Sequence | None, what: str) -> tuple:
    """A mapping (or (key, value) pairs) as a tuple of pairs: immutable, hashable, picklable."""
    if value is None:
        return ()
    items = list(value.items()) if isinstance(value, Mapping) else [tuple(p) for p in value]
    if not all(len(p) == 2 and isinstance(p[0], str) for p in items):
        raise ValueError(f"{what} must map names to values, got {value!r}")
    keys = [k for k, _ in items]
    if len(set(keys)) != len(keys):
        raise ValueError(f"{what} names a key twice: {keys}")
    return tuple(items)


def _path(value: str | os.PathLike) -> Path:
    """An absolute path (workers may run in another directory)."""
    return Path(os.fspath(value)).expanduser().absolute()


@dataclass(frozen=True, kw_only=True)
class BatchJob:
    """One recording to track, as plain data that a worker process can rebuild from.

    The arguments mirror :class:`~limbtrack.limb.Limb`, :class:`~limbtrack.tracker.Tracker`
    and ``limbtrack track``. Mappings are stored as tuples of ``(name, value)`` pairs (so a
    job is immutable and hashable); relative paths are made absolute against the current
    directory when the job is created.

    Attributes:
        urdf: a URDF file, a model name (``limbtrack models``) or URDF XML text.
        imus: IMU name -> frame name (the sensor's axes) or :class:`~limbtrack.limb.ImuSite`;
            the names are the recording's column prefixes.
        recording: the recording CSV (format in :mod:`limbtrack.io`).
        out: the estimates CSV to write (its folder is created).
        joints: joints to track (default: every joint between the root and the IMUs).
        reference_pose: joint name -> angle [rad] at which untracked joints are locked.
        gravity: gravity in the URDF root frame [m/s^2].
        settings: the filter settings (:class:`~limbtrack.tracker.FilterSettings`).
        initial_pose: joint name -> angle [rad] known at the first sample.
        chunk_rows: rows read and filtered at a time (bounds each worker's memory).
        options: units and sensor ranges (:class:`~limbtrack.pipeline.InputOptions`).
        smooth: Rauch-Tung-Striebel smoothing, as ``limbtrack track --smooth``.
    """

    urdf: str | Path
    imus: Mapping[str, ImuSpec] | tuple[tuple[str, ImuSpec], ...]
    recording: str | Path
    out: str | Path
    joints: Sequence[str] | None = None
    reference_pose: Mapping[str, float] | tuple[tuple[str, float], ...] | None = None
    gravity: tuple[float, float, float] = (0.0, 0.0, -STANDARD_GRAVITY)
    settings: FilterSettings = field(default_factory=FilterSettings)
    initial_pose: Mapping[str, float] | tuple[tuple[str, float], ...] | None = None
    chunk_rows: int = 20000
    options: InputOptions = field(default_factory=InputOptions)
    smooth: bool = False

    def __post_init__(self) -> None:
        def put(name: str, value: object) -> None:
            object.__setattr__(self, name, value)

        urdf = self.urdf
        if isinstance(urdf, os.PathLike) or (
            isinstance(urdf, str) and "<robot" not in urdf and Path(urdf).expanduser().is_file()
        ):
            put("urdf", _path(urdf))  # a file: absolute; a model name or XML text: as given
        elif not isinstance(urdf, str):
            raise ValueError(f"urdf must be a path, a model name or URDF text, got {urdf!r}")
        imus = _pairs(self.imus, "imus")
        if not imus:
            raise ValueError("a job needs at least one IMU (name -> frame or ImuSite)")
        for name, spec in imus:
            if not isinstance(spec, (str, ImuSite)):
                raise ValueError(f"IMU {name!r} must be a frame name or an ImuSite, got {spec!r}")
        put("imus", imus)
        put("recording", _path(self.recording))
        put("out", _path(self.out))
        if self.out == self.recording:
            raise ValueError(f"out {self.out} is the recording itself; choose another file")
        if self.joints is not None:
            if isinstance(self.joints, str):
                raise ValueError(
                    f"joints must be a sequence of names, got the string {self.joints!r}"
                )
            put("joints", tuple(self.joints))
        put("reference_pose", _pairs(self.reference_pose, "reference_pose") or None)
        put("initial_pose", _pairs(self.initial_pose, "initial_pose") or None)
        try:
            gravity = tuple(float(g) for g in self.gravity)
        except (TypeError, ValueError):
            gravity = ()
        if len(gravity) != 3 or not all(map(math.isfinite, gravity)):
            raise ValueError(f"gravity must be 3 finite numbers [m/s^2], got {self.gravity!r}")
        put("gravity", gravity)
        if not isinstance(self.settings, FilterSettings):
            raise ValueError(
                f"settings must be a FilterSettings, got {type(self.settings).__name__}"
            )
        if not (isinstance(self.chunk_rows, int) and self.chunk_rows >= 1):
            raise ValueError(f"chunk_rows must be a positive integer, got {self.chunk_rows!r}")


@dataclass(frozen=True)
class BatchResult:
    """What became of one job.

    Attributes:
        job: the job.
        ok: the whole recording was tracked and written.
        error: why not (one line, as ``limbtrack track`` prints it), else None.
        rows: estimate rows written (on failure, those written before it: the partial file
            is valid).
        seconds: wall-clock time of the job in its worker, building the limb and tracker
            included [s].
        realtime_factor: recording duration over ``seconds`` (0 for a failed job).
        duration: recording duration tracked [s] (0 for a failed job).
        traceback: the traceback of an unexpected exception (not a LimbtrackError), else None.
        fit_verdict: the fit summary's verdict (``"ok"``, ``"poor"``, ``"does not fit"``;
            :class:`~limbtrack.fit.FitSummary`) of a tracked job, else None.
        worst_imu: the IMU that fits worst (:attr:`~limbtrack.fit.FitSummary.worst_imu`).
        fit_brief: one phrase on a verdict other than ok (:meth:`~limbtrack.fit.FitSummary.
            brief`), else None.
        fit_json: the job's fit summary, ``OUT.fit.json`` beside its output (a job that
            stops early writes a partial one there too).
    """

    job: BatchJob
    ok: bool
    error: str | None
    rows: int
    seconds: float
    realtime_factor: float
    duration: float = 0.0
    traceback: str | None = field(default=None, repr=False)
    fit_verdict: str | None = None
    worst_imu: str | None = None
    fit_brief: str | None = None
    fit_json: Path | None = None


def run_job(job: BatchJob) -> BatchResult:
    """Track one job here, in this process; never raises for a failed recording.

    This is what each worker runs; call it directly to run jobs sequentially.
    """
    with quiet_libraries():  # a worker's numpy warnings would reach the user's terminal
        return _run_job(job)


def _run_job(job: BatchJob) -> BatchResult:
    from limbtrack.io import prepare_output, require_file
    from limbtrack.limb import Limb
    from limbtrack.pipeline import track_file
    from limbtrack.tracker import Tracker

    start = _time.perf_counter()
    written = [0]
    try:
        recording, out = Path(job.recording), Path(job.out)
        require_file(recording)
        limb = Limb(
            job.urdf,
            imus=dict(job.imus),
            joints=list(job.joints) if job.joints is not None else None,
            reference_pose=dict(job.reference_pose or ()),
            gravity=job.gravity,
        )
        tracker = Tracker(limb, job.settings, dict(job.initial_pose or ()))
        prepare_output(out, [recording])
        report = track_file(
            tracker,
            recording,
            out,
            chunk_rows=job.chunk_rows,
            progress=False,
            on_chunk=lambda rows: written.__setitem__(0, rows),
            options=job.options,
            smooth=job.smooth,
        )
    except LimbtrackError as e:  # a user's mistake: its message says what and what is valid
        seconds = _time.perf_counter() - start
        return BatchResult(job, False, str(e), written[0], seconds, 0.0)
    except Exception as e:  # a bug or an environment problem: keep the traceback
        seconds = _time.perf_counter() - start
        return BatchResult(
            job,
            False,
            f"{type(e).__name__}: {e}",
            written[0],
            seconds,
            0.0,
            traceback=_traceback.format_exc(),
        )
    seconds = _time.perf_counter() - start
    rtf = report.duration / seconds if seconds > 0 else math.inf
    fit = report.fit
    return BatchResult(
        job,
        True,
        None,
        report.rows,
        seconds,
        rtf,
        report.duration,
        fit_verdict=None if fit is None else fit.verdict,
        worst_imu=None if fit is None else fit.worst_imu,
        fit_brief=None if fit is None else fit.brief(),
        fit_json=report.fit_json,
    )


def _job_line(result: BatchResult, done: int, total: int) -> str:
    name = Path(result.job.recording).name
    if result.ok:
        misfit = f"; fit {result.fit_verdict}" if result.fit_verdict not in (None, "ok") else ""
        return (
            f"[{done}/{total}] ok {name}: {result.rows} rows, "
            f"{result.duration:.1f} s in {result.seconds:.1f} s "
            f"({result.realtime_factor:.0f}x real time){misfit}"
        )
    return f"[{done}/{total}] FAILED {name}: {result.error}"


def check_jobs(jobs: Sequence[BatchJob]) -> None:
    """Raise if any job's output is any job's recording, or two jobs write one file.

    Files are compared by identity (device and inode): a hard link or a symbolic link to a
    recording is that recording.

    Raises:
        OutputError: naming the paths.
    """
    from limbtrack.io import check_outputs

    check_outputs([j.out for j in jobs], [j.recording for j in jobs if Path(j.recording).exists()])


@contextmanager
def _quiet_dask() -> Iterator[None]:
    """Dask's log lines in this process (a worker killed at shutdown, a slow heartbeat) are
    its own business: each job's outcome is reported by limbtrack; only its errors pass."""
    loggers = [logging.getLogger(name) for name in ("distributed", "dask")]
    levels = [logger.level for logger in loggers]
    for logger in loggers:
        logger.setLevel(logging.CRITICAL)
    try:
        yield
    finally:
        for logger, level in zip(loggers, levels):
            logger.setLevel(level)


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def track_many(
    jobs: Sequence[BatchJob],
    scheduler: str | None = None,
    n_workers: int | None = None,
    progress: bool | None = None,
    connect_timeout: float = 10.0,
) -> list[BatchResult]:
    """Track many recordings in parallel, one recording per worker at a time.

    Args:
        jobs: the recordings and how to track each (:class:`BatchJob`).
        scheduler: None to start a ``dask.distributed.LocalCluster`` of worker processes
            (one thread each) for this call and close it afterwards; or the address of a
            running Dask scheduler (``"tcp://host:8786"``), whose workers must be able to
            import limbtrack and reach the paths.
        n_workers: worker processes of the local cluster (default: one per core, at most
            one per job). Only with ``scheduler=None``.
        progress: report finished jobs on stderr: a bar (tqdm) on a terminal, otherwise one
            line per job (default on; False: silent).
        connect_timeout: seconds to wait for the scheduler at ``scheduler`` to answer.

    Returns:
        One :class:`BatchResult` per job, in the order of ``jobs``. A failed recording is a
        result with ``ok=False`` and its message; the other jobs still run.

    Raises:
        ImportError: dask[distributed] is not installed (``pip install 'limbtrack[batch]'``).
        TypeError, ValueError: a job is not a BatchJob; n_workers < 1 or given with a
            scheduler address.
        OutputError: a job's output is a job's recording or another job's output
            (:func:`check_jobs`), checked before any job starts.
        LimbtrackError: the scheduler at ``scheduler`` does not answer within
            ``connect_timeout``.

    A script that calls this with ``scheduler=None`` must do so under
    ``if __name__ == "__main__":``: the worker processes are spawned and import the
    script's main module. Each worker loads the compiled filter from numba's cache on its
    first job (or compiles it, some seconds, when the cache is stale or not writable).
    """
    jobs = list(jobs)
    for job in jobs:
        if not isinstance(job, BatchJob):
            raise TypeError(f"jobs must be BatchJob instances, got {type(job).__name__}")
    if n_workers is not None:
        if scheduler is not None:
            raise ValueError(
                "n_workers is for the local cluster (scheduler=None); a running "
                "scheduler has the workers it has"
            )
        if not (isinstance(n_workers, int) and n_workers >= 1):
            raise ValueError(f"n_workers must be a positive integer, got {n_workers!r}")
    distributed = _require_distributed()
    if not jobs:
        return []
    check_jobs(jobs)
    results: list[BatchResult | None] = [None] * len(jobs)
    report = progress is not False
    done = 0
    bar = tqdm(
        total=len(jobs),
        unit=" recordings",
        file=sys.stderr,
        disable=not (report and sys.stderr.isatty()),
        dynamic_ncols=True,
    )
    with ExitStack() as stack:
        stack.enter_context(bar)
        stack.enter_context(_quiet_dask())
        if scheduler is None:
            cluster = stack.enter_context(
                distributed.LocalCluster(
                    n_workers=n_workers or min(_cores(), len(jobs)),
                    threads_per_worker=1,
                    processes=True,
                    dashboard_address=None,
                    silence_logs=logging.CRITICAL,  # workers' own logs: restarts, kills
                )
            )
            client = stack.enter_context(distributed.Client(cluster))
        else:
            try:
                client = stack.enter_context(distributed.Client(scheduler, timeout=connect_timeout))
            except (OSError, TimeoutError) as e:
                reason = str(e).splitlines()[0] if str(e) else type(e).__name__
                raise LimbtrackError(
                    f"cannot reach the Dask scheduler at {scheduler} within "
                    f"{connect_timeout:g} s ({reason}); is it running? Leave out the "
                    "scheduler (--scheduler) to start a local cluster"
                ) from None
        futures = client.map(run_job, jobs, pure=False)
        index = {f.key: i for i, f in enumerate(futures)}
        try:
            for future in distributed.as_completed(futures):
                i = index[future.key]
                try:
                    result = future.result()
                except Exception as e:  # the worker died, the job was cancelled, ...
                    result = BatchResult(
                        jobs[i],
                        False,
                        f"{type(e).__name__}: {e}",
                        0,
                        math.nan,
                        0.0,
                        traceback=_traceback.format_exc(),
                    )
                results[i] = result
                done += 1  # bar.n stays 0 when the bar is disabled
                if report:
                    line = _job_line(result, done, len(jobs))
                    if bar.disable:  # not a terminal: one line per finished job
                        sys.stderr.write(line + "\n")
                    elif not result.ok:  # failures stay on screen above the bar
                        bar.write(line, file=sys.stderr)
                bar.update(1)
        finally:
            client.cancel(futures)
    return [r for r in results if r is not None]
