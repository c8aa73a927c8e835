"""Time per filter step of the fast engine for chains of 2 to 7 joints (one quick table).

For each chain: 120 s of simulated motion at 100 Hz (gyro 0.005 rad/s, accelerometer
0.03 m/s^2), tracked from its known starting pose (the elbow from an unknown one), the
start-up fit included; best of three runs after a warm-up. A printed figure, not a test.

Run: ``python benchmarks/bench_chains.py``
"""

from __future__ import annotations

import time

import limbtrack as lt
from limbtrack.simulate import imu_readings, random_trajectory

NOISE = lt.SensorNoise(0.005, 0.03)
HUMAN_ARM = [
    "left_shoulder_Z",
    "left_shoulder_X",
    "left_shoulder_Y",
    "left_elbow_Z",
    "left_elbow_Y",
]


def chains() -> dict[str, lt.Limb]:
    return {
        "elbow, 2 joints, 1 IMU": lt.Limb("elbow_forearm", imus={"w": "wrist_imu"}),
        "human arm, 5 joints, 2 IMUs": lt.Limb(
            "human",
            imus={
                "upper": lt.ImuSite("left_upperarm", (0.0, -0.15, 0.05)),
                "fore": lt.ImuSite("left_lowerarm", (0.0, -0.2, 0.03)),
            },
            joints=HUMAN_ARM,
            gravity=(0, -9.81, 0),
        ),
        "leg, 6 joints, 3 IMUs": lt.Limb(
            "leg", imus={"t": "thigh_imu", "s": "shank_imu", "f": "foot_imu"}
        ),
        "UR5, 6 joints, 2 IMUs": lt.Limb(
            "ur5",
            imus={
                "a": lt.ImuSite("forearm_link", (0.1, 0.0, 0.05)),
                "b": lt.ImuSite("wrist_3_link", (0.0, 0.05, 0.03)),
            },
        ),
        "arm, 7 joints, 3 IMUs": lt.Limb(
            "arm", imus={"u": "upper_arm_imu", "w": "wrist_imu", "h": "hand_imu"}
        ),
    }


def main() -> None:
    print(f"{'chain':<30}{'us/step':>10}{'real time':>12}")
    for name, limb in chains().items():
        truth = random_trajectory(limb, 120.0, 100.0, seed=1)
        rec = imu_readings(limb, truth, NOISE, seed=2)
        start = dict(zip(limb.joint_names, truth.theta[0])) if limb.nv > 2 else None
        tracker = lt.Tracker(limb, lt.FilterSettings(noise=NOISE), start)
        tracker.track(rec.slice(0, 50))  # warm-up: numba cache load
        best = float("inf")
        for _ in range(3):
            t0 = time.perf_counter()
            tracker.track(rec)
            best = min(best, time.perf_counter() - t0)
        print(f"{name:<30}{1e6 * best / len(rec):>10.1f}{len(rec) / 100.0 / best:>11.0f}x")


if __name__ == "__main__":
    main()
