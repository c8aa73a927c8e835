"""03 - A human leg: hip (3 DoF), knee and ankle (2 DoF) from thigh, shank and foot IMUs.

The shipped ``urdf/leg.urdf`` (Winter's segment lengths for a 1.75 m subject; see its
header for frames, sign conventions and limits) with its three IMU frames ``thigh_imu``,
``shank_imu`` and ``foot_imu``. The URDF's root is the pelvis, fixed to the world: this is
the set-up for exercises where the pelvis stays still - seated (as here: hip and knee at
about 90 deg) or lying. For a supine subject the pelvis' x axis points up, so gravity in
the pelvis frame is ``gravity=(-9.81, 0, 0)``; the default ``(0, 0, -9.81)`` is upright.

All six joints are tracked (``hip_flexion``, ``hip_adduction``, ``hip_rotation``,
``knee_flexion``, ``ankle_dorsiflexion``, ``ankle_inversion``). The heading (a rotation of
the leg about the vertical through the hip) changes no reading, so the tracker is told the
seated starting pose (``initial_pose``), as a clinician would record it at the start of
the exercise. The observability warning that motivates this is printed first.

Run::

    python examples/03_leg_three_imus.py            # 60 s of motion
    python examples/03_leg_three_imus.py --fast     # 10 s
    python examples/03_leg_three_imus.py --out DIR  # where figure.png goes

From the command line, on a recording with columns thigh_*, shank_*, foot_*::

    START=hip_flexion=1.4,hip_adduction=0,hip_rotation=0
    START=$START,knee_flexion=1.57,ankle_dorsiflexion=0,ankle_inversion=0
    limbtrack track recording.csv --urdf leg \\
        --imu thigh=thigh_imu --imu shank=shank_imu --imu foot=foot_imu \\
        --gyro-noise 0.005 --accel-noise 0.03 --initial $START --out estimates.csv
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import limbtrack as lt
from limbtrack.demo import report, save_figure
from limbtrack.simulate import imu_readings, random_trajectory

DEFAULT_OUT = Path(tempfile.gettempdir()) / "limbtrack-examples" / Path(__file__).stem
FULL_DURATION = 60.0  # [s]
FAST_DURATION = 10.0  # [s]

IMUS = {"thigh": "thigh_imu", "shank": "shank_imu", "foot": "foot_imu"}
#: Seated on a bench [rad]: hip flexed 80 deg, knee at 90 deg, foot flat.
START_POSE = {
    "hip_flexion": 1.4,
    "hip_adduction": 0.0,
    "hip_rotation": 0.0,
    "knee_flexion": 1.57,
    "ankle_dorsiflexion": 0.0,
    "ankle_inversion": 0.0,
}
NOISE = lt.SensorNoise(gyro=0.005, accel=0.03)  # [rad/s], [m/s^2] per sample at 100 Hz


def main(fast: bool = False, out_dir: Path | None = None) -> dict:
    """Simulate and track the leg; returns RMSE and mean 1-sigma per joint [deg] and more."""
    duration = FAST_DURATION if fast else FULL_DURATION
    limb = lt.Limb("leg", imus=IMUS)  # default joints: all six between the pelvis and the IMUs
    tracker = lt.Tracker(limb, lt.FilterSettings(noise=NOISE), initial_pose=START_POSE)
    messages = tracker.observability.messages()
    for message in messages:
        print(f"warning: {message}")

    truth = random_trajectory(limb, duration, 100.0, seed=3, start=START_POSE)
    recording = imu_readings(limb, truth, NOISE, seed=4)
    t0 = time.perf_counter()
    est = tracker.track(recording)
    seconds = time.perf_counter() - t0
    rmse, mean_std = report(
        est, truth, f"{duration:g} s at 100 Hz, 3 IMUs, pelvis still, known (seated) starting pose"
    )
    print(f"tracked in {seconds:.2f} s, {len(tracker.restarts)} restarts")

    figure = save_figure(truth, est, out_dir, "Human leg (pelvis still), thigh + shank + foot IMUs")
    return {
        "rmse_deg": rmse,
        "mean_std_deg": mean_std,
        "joint_names": list(limb.joint_names),
        "heading_joints": tracker.observability.heading_joints,
        "observability_messages": messages,
        "restarts": len(tracker.restarts),
        "samples": len(est),
        "seconds": seconds,
        "figure": figure,
    }


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description="A human leg with three IMUs, pelvis still.")
    parser.add_argument(
        "--fast", action="store_true", help=f"{FAST_DURATION:g} s instead of {FULL_DURATION:g} s"
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=DEFAULT_OUT,
        metavar="DIR",
        help="folder for figure.png (default: %(default)s)",
    )
    args = parser.parse_args()
    main(fast=args.fast, out_dir=args.out)
