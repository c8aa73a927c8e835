"""The tracker against the posterior Cramér–Rao bound (limbtrack.bound), per joint.

For each case: M smooth random motions (``random_trajectory``, 100 Hz), readings with white
noise and a constant gyro bias per IMU axis drawn from the tracker's prior
(``ProcessModel.gyro_bias_std``), and, for a known start, a starting pose given with the
tracker's assumed error (``startup.KNOWN_ANGLE_STD``): the readings are what the bound
assumes. The tracker runs with its defaults and the same noise; the table prints, per
joint, its RMSE over the motions after the first second (with the Monte-Carlo standard
error), the bound over the same samples (``average="bound"``, the default), their ratio,
and the textbook bound with the information averaged over motions (``E[J]``), which is
optimistic where the heading depends on the pose.

For a ball joint or moving root the rows are the tangent coordinates (``J_x, J_y, J_z``:
the rotation vector of the error in the child's axes), then the root's heading about
gravity (no reading tells it: its bound is the start-up prior, and the filter's error is
whatever the start-up guessed) and its tilt; there is no E[J] column (a rotation's F
depends on the motion, so the motions share no transition).

A printed figure, not a test. Run::

    python benchmarks/bench_bound.py                  # 6 motions x 30 s per case
    python benchmarks/bench_bound.py --fast           # 3 x 10 s
    python benchmarks/bench_bound.py --cases elbow,leg --motions 8 --duration 20
    python benchmarks/bench_bound.py --cases moving_base_arm --duration 40 --skip 10
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np

import limbtrack as lt
from limbtrack.bound import joint_angle_bound
from limbtrack.plan import FilterComparison, filter_against_bound, synthetic_motions

HUMAN_ARM = [
    "left_shoulder_Z",
    "left_shoulder_X",
    "left_shoulder_Y",
    "left_elbow_Z",
    "left_elbow_Y",
]
ELBOW_NOISE = lt.SensorNoise(0.01, 0.05)  # as tests/conftest.py's elbow recording
NOISE = lt.SensorNoise(0.005, 0.03)  # as tests/test_multijoint.py and examples/04


def _elbow() -> lt.Limb:
    return lt.Limb("elbow_forearm", imus={"wrist": "wrist_imu"})


def _human_arm() -> lt.Limb:
    return lt.Limb(
        "human",
        imus={
            "upper": lt.ImuSite("left_upperarm", (0.0, -0.15, 0.05)),
            "fore": lt.ImuSite("left_lowerarm", (0.0, -0.2, 0.03)),
        },
        joints=HUMAN_ARM,
        gravity=(0, -9.81, 0),
    )


def _leg() -> lt.Limb:
    return lt.Limb("leg", imus={"thigh": "thigh_imu", "shank": "shank_imu", "foot": "foot_imu"})


def _moving_base_arm() -> lt.Limb:
    """The shipped arm on a moving, turning trunk (tests/test_moving_base.py)."""
    return lt.Limb(
        "arm",
        imus={"trunk": "trunk_imu", "upper": "upper_arm_imu", "wrist": "wrist_imu"},
        base="floating",
    )


def _ur5() -> lt.Limb:
    return lt.Limb(
        "ur5",
        imus={
            "forearm": lt.ImuSite("forearm_link", xyz=(0.0, 0.0, 0.2)),
            "wrist": lt.ImuSite("wrist_3_link", xyz=(0.0, 0.06, 0.0)),
        },
    )


#: name -> (limb factory, sensor noise, known start). The elbow starts unknown (the
#: tracker's default: gravity fixes both joints); the others from a given pose (heading;
#: the moving base's 1-DoF joints only: a rotation always starts from the readings).
CASES: dict[str, tuple[Callable[[], lt.Limb], lt.SensorNoise, bool]] = {
    "elbow": (_elbow, ELBOW_NOISE, False),
    "human_arm": (_human_arm, NOISE, True),
    "leg": (_leg, NOISE, True),
    "ur5": (_ur5, NOISE, True),
    "moving_base_arm": (_moving_base_arm, NOISE, True),
}


def run_case(
    name: str, n_motions: int, duration: float, seed: int, skip_s: float = 1.0
) -> FilterComparison:
    make, noise, known = CASES[name]
    limb = make()
    motions = synthetic_motions(limb, duration, 100.0, n_motions=n_motions, seed=seed)
    return filter_against_bound(
        limb, motions, noise, known_start=known, seed=seed, skip_s=skip_s, exclude_restarted=True
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--cases", default=",".join(CASES), help="comma-separated: " + ", ".join(CASES)
    )
    parser.add_argument("--motions", type=int, default=6, help="Monte-Carlo motions per case")
    parser.add_argument("--duration", type=float, default=30.0, help="seconds per motion")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--fast", action="store_true", help="3 motions x 10 s")
    parser.add_argument(
        "--skip", type=float, default=1.0, help="seconds left out of RMSE and bound (default 1)"
    )
    args = parser.parse_args()
    if args.fast:
        args.motions, args.duration = 3, 10.0
    print(
        f"{args.motions} motions x {args.duration:g} s per case, 100 Hz; RMSE and bound over "
        f"t >= {args.skip:g} s [deg]; +- is the Monte-Carlo standard error"
    )
    w = max(len(n) for n in CASES)
    print(
        f"{'case':<{w}} {'coordinate':<22} {'RMSE':>15} {'bound':>8} {'RMSE/bound':>11}"
        f" {'E[J] bound':>11}"
    )
    for name in args.cases.split(","):
        name = name.strip()
        t0 = time.perf_counter()
        c = run_case(name, args.motions, args.duration, args.seed, args.skip)
        make, noise, known = CASES[name]
        limb = make()
        motions = synthetic_motions(
            limb, args.duration, 100.0, n_motions=args.motions, seed=args.seed
        )
        motions = [m for m, r in zip(motions, c.restarted) if not r] or motions
        rotations = any(j.is_rotation for j in limb.joints)
        tb = ["n/a"] * len(c.joint_names)  # a rotation's F depends on the motion: no E[J]
        if not rotations:
            textbook = joint_angle_bound(
                limb, motions, noise, known_start=known, average="information"
            )
            tb = [f"{v:.3f}" for v in textbook.rms_deg(args.skip)]
        rows = list(zip(c.joint_names, c.rmse_deg, c.rmse_se_deg, c.bound_deg, c.ratio, tb))
        if c.root_rmse_deg is not None:
            root = limb.joints[0].name
            for i, what in enumerate(("heading", "tilt")):
                rows.append(
                    (
                        f"{root} {what}",
                        c.root_rmse_deg[i],
                        c.root_rmse_se_deg[i],
                        c.root_bound_deg[i],
                        c.root_ratio[i],
                        "n/a",
                    )
                )
        for joint, rmse, se, bound, ratio, textbook_deg in rows:
            print(
                f"{name:<{w}} {joint:<22} {rmse:>8.3f} +-{se:<5.3f}"
                f" {bound:>8.3f} {ratio:>11.2f} {textbook_deg:>11}"
            )
        diverged = [i for i, r in enumerate(c.restarted) if r]
        note = f"; left out: motions {diverged} (the filter restarted on them)" if diverged else ""
        print(
            f"{name:<{w}} RMSE/bound {np.min(c.ratio):.2f}..{np.max(c.ratio):.2f} over "
            f"{len(c.restarted) - len(diverged)} of {len(c.restarted)} motions{note}; "
            f"{time.perf_counter() - t0:.1f} s"
        )


if __name__ == "__main__":
    main()
