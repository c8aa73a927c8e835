"""Speed-up of ``limbtrack.batch.track_many`` over tracking the same recordings one by one.

Simulates ``--recordings`` recordings (default 4) of ``--seconds`` each (default 60 s, 100 Hz)
for one chain of ``bench_tracker.py`` (default ``arm7``), writes them as CSVs, and times

* sequential: :func:`limbtrack.batch.run_job` on each in this process, one after the other
  (numba already loaded: a warm-up job runs first);
* track_many, cold: ``track_many(jobs, n_workers=N)``, starting and closing its own
  LocalCluster (worker start-up, imports and numba cache loads included);
* track_many, warm: the same jobs on a LocalCluster that is already running and has run a
  short warm-up job per worker (the steady state of a long batch).

and checks that every output file equals its sequential counterpart.

Run:  python benchmarks/bench_batch.py [--recordings 4] [--seconds 60] [--chain arm7]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one thread per job, as in the Dask workers

import argparse  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from collections.abc import Sequence  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_tracker import CHAINS, NOISE, ChainSpec, simulate  # noqa: E402

import limbtrack as lt  # noqa: E402
from limbtrack.batch import BatchJob, BatchResult, run_job, track_many  # noqa: E402
from limbtrack.io import read_estimates_csv  # noqa: E402


def job_kwargs(spec: ChainSpec) -> dict:
    """BatchJob arguments that rebuild the chain's Limb in a worker."""
    limb = spec.build()
    imus: dict = {}
    for imu in limb.imus:
        if imu.frame.startswith("limbtrack_imu_"):  # an ImuSite: rebuild it from the spec
            imus[imu.name] = lt.ImuSite.parse(_cli_value(spec, imu.name))
        else:
            imus[imu.name] = imu.frame
    urdf = spec.cli_args[spec.cli_args.index("--urdf") + 1]
    kwargs: dict = {"urdf": urdf, "imus": imus, "settings": lt.FilterSettings(noise=NOISE)}
    if "--joints" in spec.cli_args:
        kwargs["joints"] = spec.cli_args[spec.cli_args.index("--joints") + 1].split(",")
    if "--gravity" in spec.cli_args:
        g = spec.cli_args[spec.cli_args.index("--gravity") + 1]
        kwargs["gravity"] = tuple(float(v) for v in g.split(","))
    return kwargs


def _cli_value(spec: ChainSpec, imu: str) -> str:
    for i, arg in enumerate(spec.cli_args):
        if arg == "--imu" and spec.cli_args[i + 1].startswith(f"{imu}="):
            return spec.cli_args[i + 1].partition("=")[2]
    raise KeyError(imu)


def _check(results: Sequence[BatchResult], what: str) -> None:
    bad = [r for r in results if not r.ok]
    if bad:
        raise SystemExit(f"{what}: {len(bad)} job(s) failed: {bad[0].error}")


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--recordings", type=int, default=4, help="number of recordings (4)")
    parser.add_argument("--seconds", type=float, default=60.0, help="length of each [s] (60)")
    parser.add_argument("--chain", default="arm7", choices=[c.name for c in CHAINS])
    parser.add_argument("--workers", type=int, default=None, help="workers (default: cores)")
    args = parser.parse_args(argv)
    spec = next(c for c in CHAINS if c.name == args.chain)
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    workers = args.workers or min(cores or 1, args.recordings)
    print(
        f"{args.recordings} recordings x {args.seconds:g} s of {spec.name}, {cores} cores, "
        f"{workers} workers"
    )
    kwargs = job_kwargs(spec)
    limb = spec.build()
    with tempfile.TemporaryDirectory(prefix="limbtrack-bench-batch-") as tmp:
        folder = Path(tmp)
        jobs = {kind: [] for kind in ("seq", "cold", "warm")}
        for i in range(args.recordings):
            _, rec = simulate(limb, args.seconds, seed=100 + 2 * i)
            rec.to_csv(folder / f"rec{i}.csv")
            for kind, js in jobs.items():
                js.append(
                    BatchJob(
                        recording=folder / f"rec{i}.csv",
                        out=folder / kind / f"est{i}.csv",
                        **kwargs,
                    )
                )
        _, short = simulate(limb, 1.0, seed=1)
        short.to_csv(folder / "warmup.csv")
        warm_jobs = [
            BatchJob(recording=folder / "warmup.csv", out=folder / f"warm{i}.csv", **kwargs)
            for i in range(workers)
        ]

        run_job(warm_jobs[0])  # numba and the URDF in this process
        t0 = time.perf_counter()
        seq = [run_job(j) for j in jobs["seq"]]
        t_seq = time.perf_counter() - t0
        _check(seq, "sequential")

        t0 = time.perf_counter()
        cold = track_many(jobs["cold"], n_workers=workers, progress=False)
        t_cold = time.perf_counter() - t0
        _check(cold, "track_many cold")

        from dask.distributed import Client, LocalCluster

        t0 = time.perf_counter()
        with LocalCluster(
            n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None
        ) as cluster:
            with Client(cluster) as client:
                t_up = time.perf_counter() - t0
                # one warm-up job pinned to each worker: imports limbtrack, loads numba's cache
                futures = [
                    client.submit(run_job, j, workers=[w], pure=False)
                    for j, w in zip(warm_jobs, client.scheduler_info()["workers"], strict=False)
                ]
                warmed = client.gather(futures)
                t_first = time.perf_counter() - t0 - t_up
            t0 = time.perf_counter()
            warm = track_many(jobs["warm"], scheduler=cluster.scheduler_address, progress=False)
            t_warm = time.perf_counter() - t0
        _check(warm, "track_many warm")

        diff = 0.0
        for a, b, c in zip(seq, cold, warm, strict=True):
            ea, eb, ec = (read_estimates_csv(r.job.out) for r in (a, b, c))
            for name in limb.joint_names:
                diff = max(
                    diff,
                    float(np.abs(ea[name] - eb[name]).max()),
                    float(np.abs(ea[name] - ec[name]).max()),
                )
    total = args.recordings * args.seconds
    busy = sum(r.seconds for r in seq)
    print(f"{'run':<38}{'wall [s]':>9}{'RTF':>8}{'speed-up':>10}")
    for label, t in (
        ("sequential, in process", t_seq),
        ("track_many, own LocalCluster (cold)", t_cold),
        ("track_many, running warm cluster", t_warm),
    ):
        print(f"{label:<38}{t:>9.2f}{total / t:>7.0f}x{t_seq / t:>9.2f}x")
    print(
        f"per job (sequential): {', '.join(f'{r.seconds:.2f}' for r in seq)} s "
        f"(sum {busy:.2f} s); in the warm workers: "
        f"{', '.join(f'{r.seconds:.2f}' for r in warm)} s"
    )
    print(
        f"cold-start costs: LocalCluster + Client up in {t_up:.2f} s; first 1 s job per worker "
        f"{t_first:.2f} s (in the worker {', '.join(f'{r.seconds:.2f}' for r in warmed)} s)"
    )
    print(f"outputs equal to the sequential ones: max |angle diff| {diff:.1e} rad")
    return 0 if diff == 0.0 else 1


if __name__ == "__main__":  # the workers are spawned processes and import this module
    sys.exit(main())
