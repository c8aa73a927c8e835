"""Speed of the filter and of ``limbtrack track``, with the textbook reference in the same run.

Chains (simulated, 100 Hz, ``SensorNoise(0.005, 0.03)``, seed 0; every chain starts from
its known pose so the numbers are the filter's, not the start-up's):

* ``elbow``: the paper's ``elbow_forearm``, one wrist IMU (2 joints);
* ``arm7``: the shipped ``arm``, 7 joints, IMUs ``upper_arm_imu``, ``wrist_imu``, ``hand_imu``;
* ``ring``: the RING chain (``ring_chain``: floating root, ball joint, 3 hinges), 5 IMUs.

What is measured, in one process pinned to one core:

* ``us/step``: the compiled filter alone (:func:`limbtrack.ukf.run` over the whole
  recording from a given first state: prediction, sigma points, update, gating; no start-up
  fit, no Python per sample), best of 3; ``RTF`` = 10 ms / us/step at 100 Hz;
* ``reference``: the textbook error-state UKF of ``tests/reference_filter.py`` (filterpy +
  Pinocchio per sigma point) on the first 2 s, its us/step and the speed-up; the two must
  agree (exit 1 if the angles differ by 1e-6 rad or more);
* end to end: ``limbtrack track`` in a subprocess on an elbow recording of ``--e2e-seconds``
  (default 1800: 30 min) written as CSV: interpreter start, imports, numba cache load, CSV
  read, start-up fit, mounting calibration, filtering and smoothing, CSV write; RTF =
  recording seconds / wall seconds; then the same with ``--no-smooth``.

    python benchmarks/bench_tracker.py             # ~2 min
    python benchmarks/bench_tracker.py --quick     # ~30 s
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import limbtrack as lt
from limbtrack import ukf
from limbtrack.ring import IMUS as RING_IMUS
from limbtrack.simulate import imu_readings, random_trajectory

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
NOISE = lt.SensorNoise(0.005, 0.03)
CHAINS = {
    "elbow": ("elbow_forearm", {"wrist": "wrist_imu"}),
    "arm7": ("arm", {"upper": "upper_arm_imu", "wrist": "wrist_imu", "hand": "hand_imu"}),
    "ring": ("ring_chain", RING_IMUS),
}
#: Targets of issue 8 (real-time factors at 100 Hz).
TARGETS = {"elbow": 1500.0, "arm7": 300.0, "ring": 150.0, "e2e_elbow": 1000.0}


def pin_to_one_core() -> None:
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})


def setup(name: str, seconds: float):
    urdf, imus = CHAINS[name]
    limb = lt.Limb(urdf, imus)
    truth = random_trajectory(limb, seconds, 100.0, seed=0)
    rec = imu_readings(limb, truth, NOISE, seed=1)
    start = {j.name: truth.q[0, j.idx_q] for j in limb.joints if not j.is_rotation}
    return limb, truth, rec, start


def filter_steps(tracker: lt.Tracker, rec: lt.Recording) -> tuple[float, np.ndarray]:
    """Best-of-3 us/step of the compiled filter over the recording, and its means."""
    first = tracker.initial(rec)
    time_ = np.ascontiguousarray(rec.time)
    Z = np.ascontiguousarray(rec.measurements(tracker.limb.imu_names))
    L = tracker.layout
    n = len(time_)
    m, p = L.size, tracker._consider.G.shape[2]
    out = ukf.Outputs(
        np.empty((n, L.mean_size)),
        np.empty((n, m)),
        np.zeros((n, L.nv)),
        np.zeros(n, dtype=np.int64),
        np.empty(n),
        np.zeros(n),
        np.empty(n),
        np.zeros((Z.shape[1], ukf.INNOVATION_SUMS)),
        False,
        np.empty((1, 1, 1)),
        np.empty((1, 1, 1)),
        np.empty((n, sum(j.is_rotation for j in tracker.limb.joints), 2, 3, 3)),
    )
    rest = tracker._rest_mask(Z, time_, first.x, first.monitor.copy(), None)
    best = np.inf
    for _ in range(3):
        x, P, monitor = first.x.copy(), first.P.copy(), first.monitor.copy()
        Sc = np.zeros((m, p))
        t0 = time.perf_counter()
        code, k = ukf.run(
            x, P, Sc, monitor, False, 0.0, time_, Z, rest, 0, 0, tracker.model.chain,
            tracker._layout_c, tracker._pp, tracker._params, tracker._consider,
            tracker._scratch, out,
        )  # fmt: skip
        best = min(best, time.perf_counter() - t0)
        if int(code) != ukf.DONE:
            raise RuntimeError(f"the filter stopped at sample {int(k)} (code {int(code)})")
    return best / n * 1e6, out.x.copy()


def reference_steps(tracker: lt.Tracker, rec: lt.Recording, x_fast: np.ndarray):
    from reference_filter import ReferenceFilter

    plain = tracker.with_settings(gate=None, robust_threshold=None, zupt=False, divergence_nis=None)
    plain.record = True
    plain.track(rec)
    out = plain.last_out
    ref = ReferenceFilter(plain)
    t0 = time.perf_counter()
    Z = rec.measurements(plain.limb.imu_names)
    xs, _ = ref.run(out["x_start"], out["P_start"], rec.time, Z)
    us = (time.perf_counter() - t0) / len(rec) * 1e6
    # the angles (the tangent's joint coordinates), as the check promises: the other states
    # are in their own units (a floating root's acceleration in m/s^2, with a 5 m/s^2 prior)
    nv = plain.limb.nv
    diff = max(np.abs(ref.minus(a, b)[:nv]).max() for a, b in zip(out["x"], xs))
    return us, float(diff)


def end_to_end(seconds: float, *extra: str) -> tuple[float, float]:
    limb, _, rec, start = setup("elbow", seconds)
    with tempfile.TemporaryDirectory() as tmp:
        csv = Path(tmp) / "rec.csv"
        rec.to_csv(csv)
        initial = ",".join(f"{k}={v}" for k, v in start.items())
        cmd = [
            sys.executable, "-m", "limbtrack", "track", str(csv), "--urdf", "elbow_forearm",
            "--imu", "wrist=wrist_imu", "--gyro-noise", "0.005", "--accel-noise", "0.03",
            "--initial", initial, "--out", str(Path(tmp) / "est.csv"), *extra,
        ]  # fmt: skip
        subprocess.run(cmd, check=True, capture_output=True)  # warm the numba cache
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True)
        wall = time.perf_counter() - t0
    return seconds / wall, wall


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=120.0, help="recording per chain [s]")
    parser.add_argument("--e2e-seconds", type=float, default=1800.0, help="end-to-end [s]")
    parser.add_argument("--quick", action="store_true", help="20 s chains, 120 s end to end")
    args = parser.parse_args()
    if args.quick:
        args.seconds, args.e2e_seconds = 20.0, 120.0
    pin_to_one_core()
    print(f"limbtrack {lt.__version__}, one core, 100 Hz, {args.seconds:g} s per chain")
    print(f"{'chain':<7}{'n':>4}{'us/step':>10}{'RTF':>9}{'target':>8}{'ref us/step':>13}"
          f"{'speed-up':>10}{'max diff':>10}")  # fmt: skip
    worst = 0.0
    misses = []
    for name in CHAINS:
        limb, _, rec, start = setup(name, args.seconds)
        tracker = lt.Tracker(limb, lt.FilterSettings(noise=NOISE), start)
        tracker.track(rec.slice(0, 20))  # compile / load the cache
        us, x_fast = filter_steps(tracker, rec)
        ref_us, diff = reference_steps(tracker, rec.slice(0, 200), x_fast)
        worst = max(worst, diff)
        rtf = 1e4 / us
        if rtf < TARGETS[name]:
            misses.append(name)
        print(f"{name:<7}{tracker.layout.size:>4}{us:>10.1f}{rtf:>9.0f}{TARGETS[name]:>8.0f}"
              f"{ref_us:>13.0f}{ref_us / us:>10.0f}{diff:>10.1e}")  # fmt: skip
    rtf_e2e, wall = end_to_end(args.e2e_seconds)
    if rtf_e2e < TARGETS["e2e_elbow"]:
        misses.append("e2e_elbow")
    print(f"end to end: limbtrack track, elbow {args.e2e_seconds:g} s recording: {wall:.2f} s, "
          f"{rtf_e2e:.0f}x real time (target {TARGETS['e2e_elbow']:.0f}x)")  # fmt: skip
    for flags, what in ((["--no-smooth"], "--no-smooth (filtered, as in real time)"),):
        rtf_plain, wall_plain = end_to_end(args.e2e_seconds, *flags)
        print(f"  the same with {what}: {wall_plain:.2f} s, {rtf_plain:.0f}x real time")
    print("targets missed: " + (", ".join(misses) if misses else "none"))
    if worst >= 1e-6:
        print(f"FAIL: the compiled filter and the reference differ by {worst:.1e}")
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
