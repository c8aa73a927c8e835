"""Speed of the tracker: the filterpy baseline, the compiled engine, and ``limbtrack track``.

For three chains —

* ``elbow``: the paper's elbow/forearm (``elbow_forearm.urdf``), 2 joints, 1 wrist IMU;
* ``human_arm5``: example-robot-data's human, left arm, 5 joints, 2 IMUs attached in code;
* ``arm7``: the shipped ``arm.urdf``, 7 joints, 3 IMUs —

one recording is simulated (``random_trajectory`` + ``imu_readings``, SensorNoise(0.005, 0.03),
100 Hz) and every estimator gets the same readings, in the same run:

* baseline: ``FilterSettings(engine="filterpy")``, filterpy's UnscentedKalmanFilter calling
  Pinocchio once per sigma point, on the first ``--baseline-seconds`` (default 10 s) of it;
* fast: ``engine="fast"`` (numba), after a warm-up so that compiling is excluded (reported
  separately), on the same first seconds (to check it equals the baseline within 1e-6 rad)
  and on the whole recording (``--seconds``, default 600 s) for the timing;
* end to end: the whole recording written as a CSV and tracked by ``limbtrack track`` in a
  subprocess (process start-up, CSV read, tracking, CSV write), and by ``track_file`` in
  this process (the same without the process start-up).

"us/step" is the time of the filter steps alone: wall time of ``Tracker.track`` minus the
time spent estimating the starting state (``Tracker._start_state``: a multi-start least
squares, run at the first sample and at every restart, the same Python code for both
engines). Real-time factors (RTF) are recording seconds per wall-clock second with
everything included, start-ups too. The process is pinned to one core (``--no-pin`` to
not) and BLAS to one thread.

Run:  python benchmarks/bench_tracker.py [--seconds S] [--baseline-seconds S] [--quick]
Exit status 1 if the fast engine's angles differ from the baseline's by 1e-6 rad or more.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # single core: before numpy is imported

import argparse  # noqa: E402
import re  # noqa: E402
import resource  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable, Sequence  # noqa: E402
from dataclasses import dataclass  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

import limbtrack as lt  # noqa: E402
from limbtrack.catalog import find_urdf  # noqa: E402
from limbtrack.io import Recording, read_estimates_csv  # noqa: E402
from limbtrack.pipeline import track_file  # noqa: E402
from limbtrack.simulate import Trajectory, imu_readings, random_trajectory  # noqa: E402

RATE_HZ = 100.0
NOISE = lt.SensorNoise(gyro=0.005, accel=0.03)  # [rad/s], [m/s^2]
EQUALITY_TOL = 1e-6  # [rad]
SPEEDUP_TARGET = 5.0
HUMAN_ARM = [
    "left_shoulder_Z",
    "left_shoulder_X",
    "left_shoulder_Y",
    "left_elbow_Z",
    "left_elbow_Y",
]


@dataclass(frozen=True)
class ChainSpec:
    """A chain to benchmark: how to build it in Python and the same through the CLI."""

    name: str
    build: Callable[[], lt.Limb]
    cli_args: tuple[str, ...]
    rtf_target: float


def _elbow() -> lt.Limb:
    return lt.Limb("elbow_forearm", imus={"wrist": "wrist_imu"})


def _human_arm5() -> lt.Limb:
    return lt.Limb(
        find_urdf("human"),
        imus={
            "upper": lt.ImuSite("left_upperarm", (0.0, -0.15, 0.05)),
            "fore": lt.ImuSite("left_lowerarm", (0.0, -0.2, 0.03)),
        },
        joints=HUMAN_ARM,
        gravity=(0.0, -9.81, 0.0),
    )


def _arm7() -> lt.Limb:
    return lt.Limb("arm", imus={"u": "upper_arm_imu", "w": "wrist_imu", "h": "hand_imu"})


CHAINS = (
    ChainSpec("elbow", _elbow, ("--urdf", "elbow_forearm", "--imu", "wrist=wrist_imu"), 300.0),
    ChainSpec(
        "human_arm5",
        _human_arm5,
        (
            "--urdf",
            "human",
            "--imu",
            "upper=left_upperarm@0,-0.15,0.05",
            "--imu",
            "fore=left_lowerarm@0,-0.2,0.03",
            "--joints",
            ",".join(HUMAN_ARM),
            "--gravity",
            "0,-9.81,0",
        ),
        150.0,
    ),
    ChainSpec(
        "arm7",
        _arm7,
        (
            "--urdf",
            "arm",
            "--imu",
            "u=upper_arm_imu",
            "--imu",
            "w=wrist_imu",
            "--imu",
            "h=hand_imu",
        ),
        100.0,
    ),
)


@dataclass
class Timing:
    """One ``Tracker.track`` run: wall time, time in start-ups, steps."""

    wall: float  # [s]
    startup: float  # [s], first start and restarts
    starts: int
    steps: int
    duration: float  # recording length [s]

    @property
    def us_per_step(self) -> float:
        """Filter steps alone [us]."""
        return 1e6 * (self.wall - self.startup) / self.steps

    @property
    def rtf(self) -> float:
        """Recording seconds per wall second, start-ups included."""
        return self.duration / self.wall

    @property
    def rtf_steps(self) -> float:
        """Real-time factor of the filter steps alone (100 Hz: 10 ms per step)."""
        return 1e6 / RATE_HZ / self.us_per_step


@dataclass
class ChainResult:
    spec: ChainSpec
    nv: int
    n_imu: int
    baseline: Timing
    fast_short: Timing
    fast: Timing
    warmup: float  # [s] first fast run in this process (numba: cache load or compile)
    max_diff: float  # [rad] fast vs baseline angles
    flags_equal: bool
    rmse_deg: np.ndarray
    restarts: list[tuple[int, str]]
    cli_wall: float  # [s] subprocess, everything
    cli_seconds: float  # [s] track_file time printed by the CLI (no process start-up)
    inproc_seconds: float  # [s] track_file in this process
    cli_vs_memory: float  # [rad] CLI output vs in-memory fast estimates (CSV-rounded input)
    cli_vs_inproc: float  # [rad] CLI output vs track_file in this process (same CSV)

    @property
    def duration(self) -> float:
        return self.fast.duration


def timed_track(tracker: lt.Tracker, recording: Recording) -> tuple[lt.Estimates, Timing]:
    """Track the whole recording, timing the start-ups separately.

    The start-up fit is ``Tracker._start_state`` (private): if it is renamed, the start-ups
    are counted as filter steps (``starts`` is then 0) rather than the benchmark failing.
    """
    spent = [0.0, 0]
    original = getattr(tracker, "_start_state", None)
    if original is None:
        t0 = time.perf_counter()
        est = tracker.track(recording)
        wall = time.perf_counter() - t0
        duration = float(recording.time[-1] - recording.time[0])
        return est, Timing(wall, 0.0, 0, len(recording), duration)

    def start_state(*args: Any, **kwargs: Any) -> Any:
        t0 = time.perf_counter()
        try:
            return original(*args, **kwargs)
        finally:
            spent[0] += time.perf_counter() - t0
            spent[1] += 1

    tracker._start_state = start_state  # type: ignore[method-assign]  # shadows the method
    try:
        t0 = time.perf_counter()
        est = tracker.track(recording)
        wall = time.perf_counter() - t0
    finally:
        del tracker._start_state
    duration = float(recording.time[-1] - recording.time[0])
    return est, Timing(wall, spent[0], int(spent[1]), len(recording), duration)


def simulate(limb: lt.Limb, seconds: float, seed: int) -> tuple[Trajectory, Recording]:
    truth = random_trajectory(limb, seconds, RATE_HZ, seed=seed)
    return truth, imu_readings(limb, truth, NOISE, seed=seed + 1)


def head(truth: Trajectory, recording: Recording, seconds: float) -> tuple[Trajectory, Recording]:
    n = min(len(recording), int(round(seconds * RATE_HZ)) + 1)
    t = Trajectory(
        truth.time[:n], truth.joint_names, truth.theta[:n], truth.dtheta[:n], truth.ddtheta[:n]
    )
    return t, recording.slice(0, n)


_REPORT_LINE = re.compile(r"of recording in ([0-9.]+) s")


def run_cli(
    spec: ChainSpec, csv: Path, out: Path, initial: dict[str, float] | None
) -> tuple[float, float]:
    """``limbtrack track`` in a subprocess: (wall time [s], the run's own seconds [s])."""
    start = (
        ["--initial", ",".join(f"{j}={float(v)!r}" for j, v in initial.items())] if initial else []
    )
    cmd = [
        sys.executable,
        "-m",
        "limbtrack",
        "track",
        str(csv),
        *spec.cli_args,
        *start,
        "--gyro-noise",
        str(NOISE.gyro),
        "--accel-noise",
        str(NOISE.accel),
        "--out",
        str(out),
        "--no-progress",
    ]
    t0 = time.perf_counter()
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=3600)
    wall = time.perf_counter() - t0
    if res.returncode != 0:
        raise RuntimeError(f"limbtrack track failed ({res.returncode}): {res.stderr.strip()}")
    m = _REPORT_LINE.search(res.stdout)
    return wall, float(m.group(1)) if m else float("nan")


def bench_chain(
    spec: ChainSpec, seconds: float, baseline_seconds: float, workdir: Path, seed: int = 0
) -> ChainResult:
    limb = spec.build()
    settings = lt.FilterSettings(noise=NOISE)
    truth, rec = simulate(limb, seconds, seed)
    truth_s, rec_s = head(truth, rec, baseline_seconds)
    # Multi-joint chains start from a known pose, as they must (their heading is unobservable
    # and gravity alone does not fix their starting pose); the elbow finds its own start.
    initial = dict(zip(limb.joint_names, truth.theta[0])) if limb.nv > 2 else None

    fast = lt.Tracker(limb, settings, initial)
    t0 = time.perf_counter()
    fast.track(rec_s.slice(0, 50))  # warm-up: numba compile or cache load
    warmup = time.perf_counter() - t0

    base = lt.Tracker(limb, lt.FilterSettings(noise=NOISE, engine="filterpy"), initial)
    est_base, t_base = timed_track(base, rec_s)
    est_fs, t_fs = timed_track(fast, rec_s)
    max_diff = float(np.abs(est_fs.angle - est_base.angle).max())
    flags_equal = bool(np.array_equal(est_fs.flags, est_base.flags))

    est_fast, t_fast = timed_track(fast, rec)
    skip = int(2 * RATE_HZ)
    rmse = np.degrees(np.sqrt(np.mean((est_fast.angle[skip:] - truth.theta[skip:]) ** 2, axis=0)))
    restarts = list(fast.restarts)

    csv = workdir / f"{spec.name}.csv"
    rec.to_csv(csv)
    out_cli = workdir / f"{spec.name}_cli.csv"
    cli_wall, cli_seconds = run_cli(spec, csv, out_cli, initial)
    out_inproc = workdir / f"{spec.name}_inproc.csv"
    report = track_file(lt.Tracker(limb, settings, initial), csv, out_inproc, progress=False)

    def angles(path: Path) -> np.ndarray:
        cols = read_estimates_csv(path)
        return np.column_stack([cols[j] for j in limb.joint_names])

    cli_angles = angles(out_cli)
    cli_vs_memory = float(np.abs(cli_angles - est_fast.angle).max())
    cli_vs_inproc = float(np.abs(cli_angles - angles(out_inproc)).max())
    return ChainResult(
        spec,
        limb.nv,
        len(limb.imus),
        t_base,
        t_fs,
        t_fast,
        warmup,
        max_diff,
        flags_equal,
        rmse,
        restarts,
        cli_wall,
        cli_seconds,
        report.seconds,
        cli_vs_memory,
        cli_vs_inproc,
    )


def cold_compile_seconds() -> float:
    """First fast-engine run in a fresh process with an empty numba cache [s]."""
    code = (
        "import time, limbtrack as lt\n"
        "from limbtrack.simulate import random_trajectory, imu_readings\n"
        "limb = lt.Limb('elbow_forearm', imus={'wrist': 'wrist_imu'})\n"
        "rec = imu_readings(limb, random_trajectory(limb, 0.5), lt.SensorNoise(0.005, 0.03))\n"
        "tr = lt.Tracker(limb)\n"
        "t0 = time.perf_counter(); tr.track(rec); t1 = time.perf_counter(); tr.track(rec)\n"
        "print(t1 - t0 - (time.perf_counter() - t1))\n"
    )
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        res = subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=600
        )
    if res.returncode != 0:
        return float("nan")
    return float(res.stdout.strip().splitlines()[-1])


def _fmt_rtf(x: float) -> str:
    return f"{x:,.0f}x"


def print_table(results: Sequence[ChainResult], seconds: float, baseline_seconds: float) -> None:
    print()
    print(
        f"recordings: baseline {baseline_seconds:g} s, fast and end to end {seconds:g} s; "
        f"{RATE_HZ:g} Hz; SensorNoise({NOISE.gyro}, {NOISE.accel})"
    )
    header = (
        "chain",
        "J",
        "IMU",
        "base us/step",
        "fast us/step",
        "speed-up",
        "base RTF",
        "fast RTF",
        "fast RTF steps",
        "e2e RTF",
        "e2e RTF no start-up",
    )
    rows = []
    for r in results:
        rows.append(
            (
                r.spec.name,
                str(r.nv),
                str(r.n_imu),
                f"{r.baseline.us_per_step:,.0f}",
                f"{r.fast.us_per_step:,.1f}",
                f"{r.baseline.us_per_step / r.fast.us_per_step:.1f}x",
                _fmt_rtf(r.baseline.rtf),
                _fmt_rtf(r.fast.rtf),
                _fmt_rtf(r.fast.rtf_steps),
                _fmt_rtf(r.duration / r.cli_wall),
                _fmt_rtf(r.duration / r.cli_seconds),
            )
        )
    widths = [max(len(h), *(len(row[i]) for row in rows)) for i, h in enumerate(header)]
    line = " | ".join(h.ljust(w) for h, w in zip(header, widths, strict=True))
    print(line)
    print("-|-".join("-" * w for w in widths))
    for row in rows:
        print(
            " | ".join(
                c.rjust(w) if i else c.ljust(w)
                for i, (c, w) in enumerate(zip(row, widths, strict=True))
            )
        )
    print()
    print("details per chain:")
    for r in results:
        print(
            f"  {r.spec.name}: start-ups {r.fast.starts} in {r.fast.startup:.2f} s "
            f"({1e3 * r.fast.startup / max(r.fast.starts, 1):.0f} ms each) of {r.fast.wall:.2f} s; "
            f"restarts {[k for k, _ in r.restarts]}; RMSE after 2 s [deg] "
            f"{np.array2string(r.rmse_deg, precision=2)}"
        )
        print(
            f"      fast vs baseline ({r.baseline.steps} steps): max |angle diff| = "
            f"{r.max_diff:.2e} rad, flags equal: {r.flags_equal}; fast on the short recording "
            f"{r.fast_short.us_per_step:.1f} us/step"
        )
        print(
            f"      end to end: subprocess {r.cli_wall:.2f} s, "
            f"its track_file {r.cli_seconds:.2f} s, "
            f"track_file in this process {r.inproc_seconds:.2f} s "
            f"({_fmt_rtf(r.duration / r.inproc_seconds)}); warm-up {r.warmup:.2f} s"
        )
        print(
            f"      CLI output vs track_file here {r.cli_vs_inproc:.1e} rad, vs the in-memory run "
            f"{r.cli_vs_memory:.1e} rad (input rounded to 10 digits in the CSV)"
        )


def print_targets(results: Sequence[ChainResult]) -> None:
    print()
    print(
        "targets (RTF: fast engine, Tracker.track incl. start-ups; speed-up: us per filter step):"
    )
    for r in results:
        ok = r.fast.rtf >= r.spec.rtf_target
        print(
            f"  {r.spec.name:<11} >= {r.spec.rtf_target:g}x real time: {_fmt_rtf(r.fast.rtf):>8} "
            f"{'PASS' if ok else 'MISS'}   (filter steps alone {_fmt_rtf(r.fast.rtf_steps)}"
            f" {'PASS' if r.fast.rtf_steps >= r.spec.rtf_target else 'MISS'}; end to end "
            f"{_fmt_rtf(r.duration / r.cli_wall)})"
        )
    for r in results:
        speedup = r.baseline.us_per_step / r.fast.us_per_step
        print(
            f"  {r.spec.name:<11} >= {SPEEDUP_TARGET:g}x faster than baseline: {speedup:8.1f}x "
            f"{'PASS' if speedup >= SPEEDUP_TARGET else 'MISS'}   (whole track() incl. start-ups "
            f"on the same recording: {r.baseline.wall / r.fast_short.wall:.1f}x)"
        )


def _pin_to_one_core() -> str:
    if not hasattr(os, "sched_setaffinity"):
        return "not pinned (no sched_setaffinity)"
    cpus = sorted(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {cpus[-1]})
    return f"pinned to CPU {cpus[-1]} of {len(cpus)}"


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--seconds",
        type=float,
        default=600.0,
        help="recording for the fast engine and end to end [s] (default 600)",
    )
    parser.add_argument(
        "--baseline-seconds",
        type=float,
        default=10.0,
        help="recording for the filterpy baseline [s] (default 10)",
    )
    parser.add_argument(
        "--quick",
        action="store_true",
        help="smoke test: 2 s baseline, 20 s fast, no cold-compile run",
    )
    parser.add_argument(
        "--chains",
        default=",".join(c.name for c in CHAINS),
        help="comma-separated subset of chains",
    )
    parser.add_argument("--no-pin", action="store_true", help="do not pin the process to one core")
    args = parser.parse_args(argv)
    seconds, baseline_seconds = args.seconds, args.baseline_seconds
    if args.quick:
        seconds, baseline_seconds = min(seconds, 20.0), min(baseline_seconds, 2.0)
    baseline_seconds = min(baseline_seconds, seconds)
    wanted = [c.strip() for c in args.chains.split(",") if c.strip()]
    unknown = sorted(set(wanted) - {c.name for c in CHAINS})
    if unknown:
        names = ", ".join(c.name for c in CHAINS)
        parser.error(f"unknown chain(s) {', '.join(unknown)}; choose from {names}")
    pin = "not pinned" if args.no_pin else _pin_to_one_core()
    print(
        f"limbtrack {lt.__version__}, python {sys.version.split()[0]}, {os.cpu_count()} CPUs, {pin}"
    )

    compile_s = float("nan") if args.quick else cold_compile_seconds()
    results = []
    with tempfile.TemporaryDirectory(prefix="limbtrack-bench-") as tmp:
        for spec in CHAINS:
            if spec.name in wanted:
                print(f"benchmarking {spec.name} ...", flush=True)
                results.append(bench_chain(spec, seconds, baseline_seconds, Path(tmp)))
    print_table(results, seconds, baseline_seconds)
    if results:
        w = results[0].warmup
        how = "compiled: the cache was stale" if w > 3.0 else "loaded from the cache"
        print(
            f"\nnumba: compile from an empty cache {compile_s:.1f} s (fresh process, excluded "
            f"above); first call in this process {w:.2f} s ({how})"
        )
    print_targets(results)
    self_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    child_kb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    print(
        f"\npeak memory (ru_maxrss): this process {self_kb / 1024:.0f} MiB, "
        f"largest subprocess {child_kb / 1024:.0f} MiB"
    )
    worst = max((r.max_diff for r in results), default=0.0)
    print(
        f"equality: fast vs filterpy max |angle diff| {worst:.2e} rad "
        f"{'PASS' if worst < EQUALITY_TOL else 'FAIL'} (tolerance {EQUALITY_TOL:g} rad)"
    )
    return 0 if worst < EQUALITY_TOL else 1


if __name__ == "__main__":
    sys.exit(main())
