"""Peak memory and speed of ``limbtrack track`` on a long recording (default 10 hours).

Writes a synthetic elbow/forearm recording of ``--hours`` at 100 Hz piece by piece (the
motion is continuous across pieces: ``random_trajectory(..., t0=...)``), runs the command
line on it in a child process, and prints the wall time, the real-time factor and the
child's peak resident memory. The point: memory stays bounded whatever the length, since
the tracker streams the file chunk by chunk.

Run: ``python benchmarks/bench_long_recording.py [--hours 10] [--dir DIR] [--keep]``
(10 h needs about 0.4 GB of disk for the recording and as much for the estimates).
"""

from __future__ import annotations

import argparse
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from limbtrack.io import imu_columns
from limbtrack.limb import Limb
from limbtrack.measurement import SensorNoise
from limbtrack.simulate import imu_readings, random_trajectory

PIECE_S = 600.0
RATE_HZ = 100.0


def write_recording(path: Path, hours: float) -> int:
    limb = Limb("elbow_forearm", imus={"wrist": "wrist_imu"})
    noise = SensorNoise(0.01, 0.05)
    rows = 0
    with open(path, "w") as f:
        f.write(",".join(["time", *imu_columns("wrist")]) + "\n")
        pieces = int(np.ceil(hours * 3600.0 / PIECE_S))
        for i in range(pieces):
            n = int(PIECE_S * RATE_HZ)
            traj = random_trajectory(limb, (n - 1) / RATE_HZ, RATE_HZ, seed=7, t0=i * PIECE_S)
            rec = imu_readings(limb, traj, noise, seed=100 + i)
            table = np.column_stack([rec.time, rec.measurements()])
            np.savetxt(f, table, delimiter=",", fmt="%.6f")
            rows += n
            print(
                f"\rwriting recording: {i + 1}/{pieces} pieces", end="", file=sys.stderr, flush=True
            )
    print(file=sys.stderr)
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--hours", type=float, default=10.0)
    parser.add_argument(
        "--dir", type=Path, default=None, help="where to write (default: a temp folder)"
    )
    parser.add_argument("--keep", action="store_true", help="keep the files")
    args = parser.parse_args(argv)
    folder = Path(tempfile.mkdtemp(dir=args.dir))
    try:
        rec = folder / "long.csv"
        t0 = time.perf_counter()
        rows = write_recording(rec, args.hours)
        print(
            f"recording: {rows} rows, {rec.stat().st_size / 1e6:.0f} MB, "
            f"written in {time.perf_counter() - t0:.0f} s"
        )
        cmd = [
            sys.executable,
            "-m",
            "limbtrack",
            "track",
            str(rec),
            "--urdf",
            "elbow_forearm",
            "--imu",
            "wrist=wrist_imu",
            "--no-progress",
            "--out",
            str(folder / "estimates.csv"),
        ]
        t0 = time.perf_counter()
        res = subprocess.run(cmd, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        peak_mb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0
        if res.returncode != 0:
            print(res.stderr, file=sys.stderr)
            return 1
        print(res.stdout.strip())
        duration = rows / RATE_HZ
        print(
            f"{args.hours:g} h at 100 Hz: wall {wall:.1f} s, "
            f"{duration / wall:.0f}x real time end to end, "
            f"peak RSS of the tracking process {peak_mb:.0f} MB"
        )
    finally:
        if not args.keep:
            shutil.rmtree(folder, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
