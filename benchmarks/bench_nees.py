"""NEES of a shoulder whose heading no reading observes, over long recordings.

The cases of ``tests/test_consistency.py`` (a flexion-abduction-rotation triple and a ball
hip, gyro-bias states, a still start, the start stated, gyro bias in the data or not),
over ``--seconds`` (default 600: 10 min) instead of the test's 2 min, at the test's 25 Hz
and 50 seeds. Prints per case the mean NEES of the configuration (4 degrees of freedom),
filtered and smoothed, and of its heading about gravity alone (1), with their two-sided
95 % chi-square bands.

    python benchmarks/bench_nees.py                     # ~15 min on one core
    python benchmarks/bench_nees.py --cases triple-bias --seconds 120
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import test_consistency as tc  # noqa: E402

CASES = {
    "triple-bias": ("triple", True),
    "triple-none": ("triple", False),
    "ball-bias": ("ball", True),
    "ball-none": ("ball", False),
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=600.0, help="recording length [s]")
    parser.add_argument("--cases", default=",".join(CASES), help="comma-separated cases")
    args = parser.parse_args()
    tc.SHOULDER_SECONDS = args.seconds
    print(f"{tc.N_SEEDS} seeds, {args.seconds:.0f} s at {tc.SHOULDER_RATE:.0f} Hz per case")
    for name in args.cases.split(","):
        t0 = time.perf_counter()
        means, band, band1 = tc._shoulder_means(*CASES[name])
        print(
            f"  {name}: {time.perf_counter() - t0:.0f} s; configuration band "
            f"[{band[0]:.2f}, {band[1]:.2f}], heading band [{band1[0]:.2f}, {band1[1]:.2f}]"
        )


if __name__ == "__main__":
    main()
