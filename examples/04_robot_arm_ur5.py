"""04 - A robot arm as validation rig: the UR5's six joints from two IMUs.

El-Gohary & McNames validated their tracker by strapping the IMUs to a robot arm, whose
encoders give the true joint angles. limbtrack takes the robot's URDF the same way it takes
a limb's: here the UR5 of example-robot-data (``find_urdf("ur5")``, z-up, gravity
``(0, 0, -9.81)``), all six revolute joints, and two IMUs attached in code with
:class:`~limbtrack.ImuSite` - one on the forearm (``forearm_link``, 0.2 m along it) and one
on the tool flange (``wrist_3_link``). The robot starts from a pose its controller reports
(``initial_pose``); that matters for ``shoulder_pan_joint``, whose vertical axis turns the
whole arm about gravity (heading) - the observability warning is printed first. A second
warning names ``shoulder_lift_joint`` and ``elbow_joint``: their axes are parallel and both
IMUs sit beyond them, so their difference turns no IMU and only the accelerometers' lever
arms tell the two apart. Here the simulation knows the IMU positions exactly and they come
out within a degree; on a real rig, with positions known to a few centimetres, they would
not (an IMU on ``upper_arm_link`` would fix it).

The motion is simulated (smooth random joint motion of up to +-1.3 rad about zero); on a
real rig, replace the simulation by ``lt.read_recording_csv(path, ["forearm", "wrist"])``
and the truth by the encoder log. The URDF's +-2 pi limits are far wider than the motion.

Run::

    python examples/04_robot_arm_ur5.py            # 60 s of motion
    python examples/04_robot_arm_ur5.py --fast     # 10 s
    python examples/04_robot_arm_ur5.py --out DIR  # where figure.png goes

From the command line::

    START=shoulder_pan_joint=0.5,shoulder_lift_joint=-1.0,elbow_joint=1.2
    START=$START,wrist_1_joint=-1.0,wrist_2_joint=-1.2,wrist_3_joint=0.3
    limbtrack track recording.csv --urdf ur5 \\
        --imu forearm=forearm_link@0,0,0.2 --imu wrist=wrist_3_link@0,0.06,0 \\
        --gyro-noise 0.005 --accel-noise 0.03 --initial $START --out estimates.csv
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import limbtrack as lt
from limbtrack.catalog import find_urdf
from limbtrack.demo import report, save_figure
from limbtrack.simulate import imu_readings, random_trajectory

DEFAULT_OUT = Path(tempfile.gettempdir()) / "limbtrack-examples" / Path(__file__).stem
FULL_DURATION = 60.0  # [s]
FAST_DURATION = 10.0  # [s]

IMUS = {
    "forearm": lt.ImuSite("forearm_link", xyz=(0.0, 0.0, 0.2)),
    "wrist": lt.ImuSite("wrist_3_link", xyz=(0.0, 0.06, 0.0)),
}
#: The pose the robot controller reports at the start [rad].
START_POSE = {
    "shoulder_pan_joint": 0.5,
    "shoulder_lift_joint": -1.0,
    "elbow_joint": 1.2,
    "wrist_1_joint": -1.0,
    "wrist_2_joint": -1.2,
    "wrist_3_joint": 0.3,
}
NOISE = lt.SensorNoise(gyro=0.005, accel=0.03)  # [rad/s], [m/s^2] per sample at 100 Hz


def main(fast: bool = False, out_dir: Path | None = None) -> dict:
    """Simulate and track the UR5; returns RMSE and mean 1-sigma per joint [deg] and more."""
    duration = FAST_DURATION if fast else FULL_DURATION
    limb = lt.Limb(find_urdf("ur5"), imus=IMUS)  # default joints: the six between base and IMUs
    tracker = lt.Tracker(limb, lt.FilterSettings(noise=NOISE), initial_pose=START_POSE)
    messages = tracker.observability.messages()
    for message in messages:
        print(f"warning: {message}")

    truth = random_trajectory(limb, duration, 100.0, seed=5, start=START_POSE)
    recording = imu_readings(limb, truth, NOISE, seed=6)
    t0 = time.perf_counter()
    est = tracker.track(recording)
    seconds = time.perf_counter() - t0
    rmse, mean_std = report(est, truth, f"{duration:g} s at 100 Hz, 2 IMUs, known starting pose")
    print(f"tracked in {seconds:.2f} s, {len(tracker.restarts)} restarts")

    figure = save_figure(truth, est, out_dir, "UR5 validation rig, forearm + flange IMUs")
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
    parser = argparse.ArgumentParser(description="The UR5 as a validation rig, two IMUs.")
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
