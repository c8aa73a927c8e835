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

``--motion model`` draws the motions from the tracker's own process model instead
(``model_motions``: every joint's acceleration Gauss-Markov, 3 rad/s^2 over 0.3 s, a moving
root's 1 m/s^2 over 0.3 s; from the first pose of a smooth motion, inside the limits; tracked
without joint limits, which these random walks of the rates leave): the bound's own
assumptions. There the E[J] column is Tichavsky's Bayesian bound proper, which the RMSE must
not go below.

A printed figure, not a test. Run::

    python benchmarks/bench_bound.py                  # 6 motions x 30 s per case
    python benchmarks/bench_bound.py --fast           # 3 x 10 s
    python benchmarks/bench_bound.py --cases elbow,leg --motions 8 --duration 20
    python benchmarks/bench_bound.py --cases moving_base_arm --duration 40 --skip 10
    python benchmarks/bench_bound.py --motion model --motions 8 --duration 10 --skip 3
    python benchmarks/bench_bound.py --smoothed        # the smoother against its bound
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np

import limbtrack as lt
from limbtrack.bound import joint_angle_bound
from limbtrack.plan import FilterComparison, filter_against_bound, model_motions, synthetic_motions
from limbtrack.simulate import Trajectory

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


#: The process model the ``--motion model`` motions are drawn from and tracked with.
MODEL_PROCESS = lt.ProcessModel(
    accel_std=3.0, accel_time_constant=0.3, base_accel_std=1.0, base_accel_time_constant=0.3
)


def case_motions(
    limb: lt.Limb, kind: str, n_motions: int, duration: float, seed: int
) -> list[Trajectory]:
    """Smooth random motions, or (``kind="model"``) motions drawn from MODEL_PROCESS."""
    if kind == "model":
        start = synthetic_motions(limb, 1.0, 100.0, n_motions=1, seed=seed)[0].q[0]
        return model_motions(
            limb, duration, 100.0, MODEL_PROCESS, n_motions=n_motions, seed=seed, start=start
        )
    return synthetic_motions(limb, duration, 100.0, n_motions=n_motions, seed=seed)


def run_case(
    name: str,
    n_motions: int,
    duration: float,
    seed: int,
    skip_s: float = 1.0,
    kind: str = "smooth",
    smooth: bool = False,
) -> tuple[FilterComparison, list[Trajectory]]:
    make, noise, known = CASES[name]
    limb = make()
    motions = case_motions(limb, kind, n_motions, duration, seed)
    model = kind == "model"
    c = filter_against_bound(
        limb,
        motions,
        noise,
        MODEL_PROCESS if model else None,
        known_start=known,
        seed=seed,
        skip_s=skip_s,
        joint_limits=not model,
        exclude_restarted=True,
        smooth=smooth,
    )
    return c, motions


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
        "--motion",
        choices=("smooth", "model"),
        default="smooth",
        help="smooth random motions (default) or motions drawn from the process model",
    )
    parser.add_argument(
        "--smoothed",
        action="store_true",
        help="the tracker's smoothed estimates against the smoother's bound (default: the "
        "filter against the filter's bound)",
    )
    parser.add_argument(
        "--skip", type=float, default=1.0, help="seconds left out of RMSE and bound (default 1)"
    )
    args = parser.parse_args()
    if args.fast:
        args.motions, args.duration = 3, 10.0
    what = "drawn from the process model" if args.motion == "model" else "smooth random"
    if args.smoothed:
        print("smoothed: the tracker's smoothed estimates against the smoother's bound")
    print(
        f"{args.motions} {what} motions x {args.duration:g} s per case, 100 Hz; RMSE and "
        f"bound over t >= {args.skip:g} s [deg]; +- is the Monte-Carlo standard error"
    )
    w = max(len(n) for n in CASES)
    print(
        f"{'case':<{w}} {'coordinate':<22} {'RMSE':>15} {'bound':>8} {'RMSE/bound':>11}"
        f" {'E[J] bound':>11}"
    )
    for name in args.cases.split(","):
        name = name.strip()
        t0 = time.perf_counter()
        c, motions = run_case(
            name, args.motions, args.duration, args.seed, args.skip, args.motion, args.smoothed
        )
        make, noise, known = CASES[name]
        limb = make()
        process = MODEL_PROCESS if args.motion == "model" else None
        motions = [m for m, r in zip(motions, c.restarted) if not r] or motions
        rotations = any(j.is_rotation for j in limb.joints)
        tb = ["n/a"] * len(c.joint_names)  # a rotation's F depends on the motion: no E[J]
        if not rotations:
            textbook = joint_angle_bound(
                limb,
                motions,
                noise,
                process,
                known_start=known,
                average="information",
                smoothed=args.smoothed,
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
