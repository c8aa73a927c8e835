"""01 - Your own limb: a URDF written inline, an IMU added in code, scaled to a subject.

A seated knee-extension exercise: the thigh rests on a bench and is held still, the shank
swings about the knee and the foot about the ankle. The limb is described by a short URDF
written below as XML text, which shows everything limbtrack reads from a URDF:

* links (``thigh`` is the root, fixed to the world; ``shank``, ``foot``) - no inertia,
  visuals or meshes are needed, only kinematics;
* joints with an ``<origin>`` (where the joint sits in its parent link [m]), an ``<axis>``
  (the sign convention of the angle) and ``<limit lower upper>`` [rad] (the tracker keeps
  its estimates inside them);
* an IMU frame: a link attached by a ``fixed`` joint whose axes are the sensor's axes
  (``shank_imu``).

Then it shows

* :func:`limbtrack.scaling.scale_urdf`: the model is built for a 1.75 m subject; the shank
  (knee axis -> ankle axis) is rescaled to the subject's measured 0.40 m, IMU mount
  included, and the result is plain URDF text that :class:`~limbtrack.Limb` accepts;
* :class:`~limbtrack.ImuSite`: a second IMU on the foot, attached in code with a placement
  in the ``foot`` frame, without editing the URDF;
* ``tracker.observability.messages()``: with the shank IMU alone the ankle angle affects
  no reading, and limbtrack says so and what to do; with the foot IMU every angle is
  observable (both axes are horizontal, so gravity fixes them: no starting pose needed).

It simulates motion within the limits, tracks it with the two IMUs, prints the RMSE per
joint and writes ``figure.png``, the scaled URDF ``knee_ankle.urdf`` and the simulated
``recording.csv`` into the output folder, so the same run works from the command line::

    limbtrack track DIR/recording.csv --urdf DIR/knee_ankle.urdf \\
        --imu shank=shank_imu --imu foot=foot@0.07,0,-0.01 \\
        --gyro-noise 0.01 --accel-noise 0.05 --out DIR/estimates.csv

Run::

    python examples/01_custom_urdf.py            # 60 s of motion
    python examples/01_custom_urdf.py --fast     # 10 s
    python examples/01_custom_urdf.py --out DIR
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import limbtrack as lt
from limbtrack.demo import report
from limbtrack.plot import plot_angles
from limbtrack.scaling import scale_urdf, segment_lengths
from limbtrack.simulate import imu_readings, random_trajectory

DEFAULT_OUT = Path(tempfile.gettempdir()) / "limbtrack-examples" / Path(__file__).stem
FULL_DURATION = 60.0  # [s]
FAST_DURATION = 10.0  # [s]
NOISE = lt.SensorNoise(gyro=0.01, accel=0.05)  # [rad/s], [m/s^2] per sample at 100 Hz

# A seated subject's lower leg, for a 1.75 m subject. Frames: thigh = world (x forward,
# y to the left, z up; gravity (0, 0, -9.81)); at zero angles the shank hangs vertically
# (knee at 90 deg on the bench) and the foot is horizontal with the toes along +x.
KNEE_ANKLE_URDF = """<?xml version="1.0"?>
<robot name="knee_ankle">
  <link name="thigh"/>
  <link name="shank"/>
  <link name="foot"/>
  <link name="shank_imu"/>

  <!-- Knee axis at the thigh frame origin. About -y: + swings the foot forward and up
       (knee extension from the seated 90 deg). -->
  <joint name="knee_extension" type="revolute">
    <parent link="thigh"/>
    <child link="shank"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-0.3" upper="1.5" effort="0" velocity="10"/>
  </joint>

  <!-- Ankle axis 0.43 m below the knee (0.246 x 1.75 m, Winter). About -y: + lifts the
       toes (dorsiflexion), - points them (plantarflexion). -->
  <joint name="ankle_dorsiflexion" type="revolute">
    <parent link="shank"/>
    <child link="foot"/>
    <origin xyz="0 0 -0.43" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-0.8" upper="0.35" effort="0" velocity="10"/>
  </joint>

  <!-- An IMU on the front of the shin, 0.18 m below the knee, 0.03 m in front of the
       tibia. Its axes are those of the shank frame (x forward, z up along the shank). -->
  <joint name="shank_imu_mount" type="fixed">
    <parent link="shank"/>
    <child link="shank_imu"/>
    <origin xyz="0.03 0 -0.18" rpy="0 0 0"/>
  </joint>
</robot>
"""

#: The subject's measured shank length (knee axis -> ankle axis) [m].
SUBJECT_SHANK = 0.40
#: A second IMU on the dorsum of the foot, attached in code: 0.07 m in front of and 0.01 m
#: below the ankle axis, axes parallel to the foot frame.
FOOT_IMU = lt.ImuSite("foot", xyz=(0.07, 0.0, -0.01), rpy=(0.0, 0.0, 0.0))
JOINTS = ["knee_extension", "ankle_dorsiflexion"]


def main(fast: bool = False, out_dir: Path | None = None) -> dict:
    """Build, scale, check and track the custom limb; returns RMSE per joint [deg] and more."""
    duration = FAST_DURATION if fast else FULL_DURATION

    # Scale to the subject (height=... would scale every segment by height / 1.75 m).
    before = segment_lengths(KNEE_ANKLE_URDF)["shank"]
    urdf = scale_urdf(KNEE_ANKLE_URDF, segments={"shank": SUBJECT_SHANK})
    after = segment_lengths(urdf)["shank"]
    print(f"shank scaled from {before:.3f} m to {after:.3f} m (IMU mount moved with it)")

    # What one shank IMU can see when both joints are tracked.
    shank_only = lt.Limb(urdf, imus={"shank": "shank_imu"}, joints=JOINTS)
    shank_only_messages = lt.Tracker(shank_only).observability.messages()
    print("\nshank IMU only:")
    for message in shank_only_messages:
        print(f"  warning: {message}")

    # The foot IMU fixes that, without editing the URDF.
    limb = lt.Limb(urdf, imus={"shank": "shank_imu", "foot": FOOT_IMU}, joints=JOINTS)
    tracker = lt.Tracker(limb, lt.FilterSettings(noise=NOISE))  # starting pose not given
    messages = tracker.observability.messages()
    print("\nshank + foot IMUs:")
    print("\n".join(f"  warning: {m}" for m in messages) or "  every joint angle is observable")

    truth = random_trajectory(limb, duration, 100.0, seed=7, start={"knee_extension": 0.1})
    recording = imu_readings(limb, truth, NOISE, seed=8)
    t0 = time.perf_counter()
    est = tracker.track(recording)
    seconds = time.perf_counter() - t0
    rmse, mean_std = report(est, truth, f"{duration:g} s at 100 Hz, starting pose not given")
    print(f"tracked in {seconds:.2f} s")

    figure = None
    if out_dir is not None:
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        (out_dir / "knee_ankle.urdf").write_text(urdf)
        recording.to_csv(out_dir / "recording.csv")
        figure = plot_angles(
            truth.time,
            truth.theta,
            est.angle,
            est.joint_names,
            out_dir / "figure.png",
            title="Custom URDF: seated knee extension, shank + foot IMUs",
            std_rad=est.angle_std,
        )
        print(f"figure: {figure}\nscaled URDF and recording in {out_dir}")
    return {
        "rmse_deg": rmse,
        "mean_std_deg": mean_std,
        "shank_length_m": {"model": before, "scaled": after},
        "shank_only_messages": shank_only_messages,
        "observability_messages": messages,
        "samples": len(est),
        "seconds": seconds,
        "figure": figure,
    }


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description="A custom URDF, an ImuSite and scale_urdf.")
    parser.add_argument(
        "--fast", action="store_true", help=f"{FAST_DURATION:g} s instead of {FULL_DURATION:g} s"
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=DEFAULT_OUT,
        metavar="DIR",
        help="folder for figure.png, knee_ankle.urdf, recording.csv (default: %(default)s)",
    )
    args = parser.parse_args()
    main(fast=args.fast, out_dir=args.out)
