"""02 - A human arm: shoulder (3 DoF) and elbow (2 DoF) from two IMUs, API and CLI.

The left arm of example-robot-data's human model (``find_urdf("human")``, an ISB model
with 36 joints, y-up) with five tracked joints - ``left_shoulder_Z`` (flexion),
``left_shoulder_X`` (abduction), ``left_shoulder_Y`` (rotation), ``left_elbow_Z`` (flexion),
``left_elbow_Y`` (pronation); every other joint is locked at zero - and two IMUs attached in
code with :class:`~limbtrack.ImuSite`: one on the lateral upper arm, one on the forearm.

Two points it makes:

* **Gravity in the model's frame.** The human model is y-up, so ``gravity=(0, -9.81, 0)``.
* **Heading.** A rotation of the whole arm about the vertical changes no reading: the
  tracker's observability analysis says so (printed below), and the remedy is a known
  starting pose. Here the subject starts still in a calibration pose - arm hanging at the
  side, elbow bent 90 deg - passed as ``initial_pose``; the gyroscopes carry the heading
  from there. Noise is that of a good MEMS IMU at 100 Hz: gyro 0.005 rad/s, accelerometer
  0.03 m/s^2.

The same recording is then tracked by the command line: the script writes it with
``Recording.to_csv``, runs ``limbtrack track`` in a subprocess, reads the estimates back
with :func:`limbtrack.io.read_estimates_csv` and prints the largest difference from the
Python API's estimates (the CSV keeps 8 significant digits). Both smooth: the command line
does by default, a recording analysed after the fact, and the API with ``smooth=True``
(``--no-smooth`` and the API's default filter, as in real time). The command it runs::

    SHOULDER=left_shoulder_Z,left_shoulder_X,left_shoulder_Y
    START=left_shoulder_Z=0,left_shoulder_X=0.1,left_shoulder_Y=0,left_elbow_Z=1.57
    limbtrack track DIR/recording.csv --urdf human \\
        --imu upper=left_upperarm@0,-0.15,0.05 --imu fore=left_lowerarm@0,-0.2,0.03 \\
        --joints $SHOULDER,left_elbow_Z,left_elbow_Y --gravity 0,-9.81,0 \\
        --gyro-noise 0.005 --accel-noise 0.03 --initial $START,left_elbow_Y=0.5 \\
        --out DIR/estimates.csv

Run::

    python examples/02_human_arm_two_imus.py            # 60 s of motion
    python examples/02_human_arm_two_imus.py --fast     # 10 s
    python examples/02_human_arm_two_imus.py --out DIR  # figure.png, recording.csv, estimates.csv
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import limbtrack as lt
from limbtrack.catalog import find_urdf
from limbtrack.demo import report
from limbtrack.io import read_estimates_csv
from limbtrack.plot import plot_angles
from limbtrack.simulate import imu_readings, random_trajectory

DEFAULT_OUT = Path(tempfile.gettempdir()) / "limbtrack-examples" / Path(__file__).stem
FULL_DURATION = 60.0  # [s]
FAST_DURATION = 10.0  # [s]

JOINTS = ["left_shoulder_Z", "left_shoulder_X", "left_shoulder_Y", "left_elbow_Z", "left_elbow_Y"]
GRAVITY = (0.0, -9.81, 0.0)  # [m/s^2] the human model is y-up
#: IMU placements in their segment's frame [m] (y runs along the segment, up at rest).
IMUS = {
    "upper": lt.ImuSite("left_upperarm", xyz=(0.0, -0.15, 0.05)),
    "fore": lt.ImuSite("left_lowerarm", xyz=(0.0, -0.2, 0.03)),
}
#: The calibration pose the subject starts from [rad]: arm hanging at the side, elbow at
#: 90 deg, forearm half pronated.
START_POSE = {
    "left_shoulder_Z": 0.0,
    "left_shoulder_X": 0.1,
    "left_shoulder_Y": 0.0,
    "left_elbow_Z": 1.57,
    "left_elbow_Y": 0.5,
}
NOISE = lt.SensorNoise(gyro=0.005, accel=0.03)  # [rad/s], [m/s^2] per sample at 100 Hz


def track_with_cli(recording_csv: Path, estimates_csv: Path) -> dict[str, np.ndarray]:
    """Run ``limbtrack track`` on the recording; returns the estimates CSV's columns."""
    site = {name: f"{s.parent}@{','.join(repr(v) for v in s.xyz)}" for name, s in IMUS.items()}
    # fmt: off
    cmd = [
        sys.executable, "-m", "limbtrack", "track", str(recording_csv),
        "--urdf", "human",
        *[arg for name, spec in site.items() for arg in ("--imu", f"{name}={spec}")],
        "--joints", ",".join(JOINTS),
        f"--gravity={','.join(repr(g) for g in GRAVITY)}",
        "--gyro-noise", repr(NOISE.gyro),
        "--accel-noise", repr(NOISE.accel),
        f"--initial={','.join(f'{j}={v!r}' for j, v in START_POSE.items())}",
        "--out", str(estimates_csv),
    ]
    # fmt: on
    print("\n$ limbtrack " + " ".join(cmd[3:]))
    done = subprocess.run(cmd, capture_output=True, text=True, check=False)
    print(done.stdout.rstrip())
    if done.stderr.strip():
        print(done.stderr.rstrip())
    if done.returncode != 0:
        raise RuntimeError(f"limbtrack track failed with status {done.returncode}")
    return read_estimates_csv(estimates_csv)


def main(fast: bool = False, out_dir: Path | None = None) -> dict:
    """Simulate and track the arm; returns RMSE per joint [deg], the heading joints, and the
    largest API/CLI difference [deg] when out_dir is given."""
    duration = FAST_DURATION if fast else FULL_DURATION
    limb = lt.Limb(find_urdf("human"), imus=IMUS, joints=JOINTS, gravity=GRAVITY)
    tracker = lt.Tracker(limb, lt.FilterSettings(noise=NOISE), initial_pose=START_POSE)
    messages = tracker.observability.messages()
    for message in messages:
        print(f"warning: {message}")

    truth = random_trajectory(limb, duration, 100.0, seed=1, start=START_POSE)
    recording = imu_readings(limb, truth, NOISE, seed=2)
    t0 = time.perf_counter()
    est = tracker.track(recording, smooth=True)  # offline, as `limbtrack track` by default
    seconds = time.perf_counter() - t0
    rmse, mean_std = report(est, truth, f"{duration:g} s at 100 Hz, 2 IMUs, known starting pose")
    print(f"tracked in {seconds:.2f} s, {len(tracker.restarts)} restarts")

    figure, cli_diff = None, None
    if out_dir is not None:
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        recording.to_csv(out_dir / "recording.csv")
        columns = track_with_cli(out_dir / "recording.csv", out_dir / "estimates.csv")
        cli_angle = np.column_stack([columns[name] for name in est.joint_names])
        cli_diff = float(np.degrees(np.abs(cli_angle - est.angle).max()))
        print(f"largest difference CLI - API: {cli_diff:.2g} deg over {len(cli_angle)} rows")
        figure = plot_angles(
            truth.time,
            truth.theta,
            est.angle,
            est.joint_names,
            out_dir / "figure.png",
            title="Human left arm, upper-arm + forearm IMUs",
            std_rad=est.angle_std,
        )
        print(f"figure: {figure}")
    return {
        "rmse_deg": rmse,
        "mean_std_deg": mean_std,
        "heading_joints": tracker.observability.heading_joints,
        "observability_messages": messages,
        "restarts": len(tracker.restarts),
        "cli_max_diff_deg": cli_diff,
        "samples": len(est),
        "seconds": seconds,
        "figure": figure,
    }


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description="A human arm with two IMUs, API and CLI.")
    parser.add_argument(
        "--fast", action="store_true", help=f"{FAST_DURATION:g} s instead of {FULL_DURATION:g} s"
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=DEFAULT_OUT,
        metavar="DIR",
        help="folder for figure.png, recording.csv, estimates.csv (default: %(default)s)",
    )
    args = parser.parse_args()
    main(fast=args.fast, out_dir=args.out)
