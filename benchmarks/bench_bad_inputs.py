"""What ``limbtrack track`` does with the defaults on recordings that do not fit the model.

Each case is a simulated elbow/forearm recording (20 s, 100 Hz, one wrist IMU) broken in one
way; the script runs the CLI on it and prints exit status, RMSE against the truth [deg],
median reported 1-sigma [deg] and the first warning or error line.

    python benchmarks/bench_bad_inputs.py                   # the defaults
    python benchmarks/bench_bad_inputs.py --no-fit-check    # extra options for every run
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

import limbtrack as lt
from limbtrack.io import read_estimates_csv
from limbtrack.simulate import imu_readings, random_trajectory

ROOT = Path(__file__).resolve().parents[1]


def cases(limb: lt.Limb, seed: int = 11):
    """name -> (recording, truth, extra CLI args)."""
    truth = random_trajectory(limb, 20.0, 100.0, seed=seed)
    slow = random_trajectory(limb, 20.0, 100.0, seed=seed, max_frequency=0.08, range_fraction=0.3)
    noise = lt.SensorNoise(0.01, 0.05)

    def rec(t=truth):
        return imu_readings(limb, t, noise, seed=seed + 1)

    out = {"clean": (rec(), truth, [])}
    r = rec()
    r.accel *= -1.0
    out["accel sign flipped"] = (r, truth, [])
    r = rec()
    r.gyro[:, :, [0, 1]] = r.gyro[:, :, [1, 0]]
    out["gyro x/y swapped"] = (r, truth, [])
    r = rec()
    r.accel[:, :, [0, 1]] = r.accel[:, :, [1, 0]]
    out["accel x/y swapped"] = (r, truth, [])
    out["--accel-unit g on m/s^2"] = (rec(), truth, ["--accel-unit", "g"])
    r = rec(slow)
    r.gyro *= 180.0 / np.pi
    out["gyro deg/s, slow motion"] = (r, slow, [])
    out["gravity +9.81"] = (rec(), truth, ["--gravity", "0,0,9.81"])
    out["gravity along x"] = (rec(), truth, ["--gravity", "9.81,0,0"])
    r = rec()
    r.gyro[800:900] = 0.0
    r.accel[800:900] = 0.0
    out["dropout as zeros (1 s)"] = (r, truth, [])
    r = rec()
    r.gyro[800:900] = r.gyro[799]
    r.accel[800:900] = r.accel[799]
    out["frozen stream (1 s)"] = (r, truth, [])
    rng = np.random.default_rng(5)
    r = rec()
    r.gyro = rng.normal(0.0, 1.0, r.gyro.shape)
    r.accel = rng.normal(0.0, 6.0, r.accel.shape)
    out["pure noise"] = (r, truth, [])
    return out


def run_case(rec, truth, extra, folder: Path, name: str):
    path = folder / f"{name.replace(' ', '_').replace('/', '')}.csv"
    rec.to_csv(path)
    out = path.with_name(path.stem + "_est.csv")
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "limbtrack",
            "track",
            str(path),
            "--urdf",
            "elbow_forearm",
            "--imu",
            "wrist=wrist_imu",
            "--out",
            str(out),
            *extra,
        ],
        capture_output=True,
        text=True,
    )
    err = std = float("nan")
    if res.returncode == 0 and out.is_file():
        cols = read_estimates_csv(out)
        names = ["elbow_flexion", "forearm_pronation"]
        est = np.column_stack([cols[n] for n in names])
        err = float(np.degrees(np.sqrt(np.mean((est[100:] - truth.q[100:]) ** 2))))
        std = float(np.degrees(np.median(np.column_stack([cols[n + "_std"] for n in names]))))
    said = [line for line in res.stderr.splitlines() if line.startswith("limbtrack:")]
    return res.returncode, err, std, said


def main() -> None:
    limb = lt.Limb("elbow_forearm", imus={"wrist": "wrist_imu"})
    with tempfile.TemporaryDirectory() as tmp:
        print("| case | exit | RMSE [deg] | median std [deg] | printed |")
        print("| --- | --- | --- | --- | --- |")
        for name, (rec, truth, extra) in cases(limb).items():
            code, err, std, said = run_case(rec, truth, extra + sys.argv[1:], Path(tmp), name)
            text = " / ".join(s[:150] for s in said) or "(nothing)"
            print(f"| {name} | {code} | {err:.1f} | {std:.2f} | {text} |", flush=True)


if __name__ == "__main__":
    main()
