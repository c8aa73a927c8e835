"""00 - The paper's experiment: elbow flexion and forearm pronation from one wrist IMU.

El-Gohary & McNames track elbow flexion/extension and forearm pronation/supination with a
single gyroscope + accelerometer on the wrist, over five minutes of synthetic motion, and
report an RMSE of 2.1 deg (elbow) and 3.1 deg (forearm). This script reproduces that
experiment with :func:`limbtrack.demo.run_demo`: a smooth random trajectory within the
limits of the shipped ``urdf/elbow_forearm.urdf`` at 100 Hz, readings from the
Pinocchio-generated observation model plus white noise (gyro 0.01 rad/s, accelerometer
0.05 m/s^2), and the tracker with its default settings. The tracker is *not* told the
starting pose: it finds it from the first samples (gravity fixes both joints here).

It prints the RMSE per joint beside the paper's figures and the mean 1-sigma the filter
reports, and writes ``figure.png`` (true solid, estimate dashed, as the paper's Fig. 2).
Expect a far smaller error than the paper's: here the readings come from exactly the model
the filter uses (no soft-tissue motion, no misplaced sensor, white noise of known size), so
the figures measure the estimator, not a real recording.

Run::

    python examples/00_paper_elbow.py            # 300 s, as the paper
    python examples/00_paper_elbow.py --fast     # 20 s
    python examples/00_paper_elbow.py --out DIR  # where figure.png goes

The same experiment from the command line: ``limbtrack demo --out DIR``. To track a
recording of your own with this limb::

    limbtrack track recording.csv --urdf elbow_forearm --imu wrist=wrist_imu \\
        --gyro-noise 0.01 --accel-noise 0.05 --out estimates.csv
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

from limbtrack.demo import DEMO_NOISE, PAPER_RMSE_DEG, run_demo
from limbtrack.plot import plot_angles

DEFAULT_OUT = Path(tempfile.gettempdir()) / "limbtrack-examples" / Path(__file__).stem
FULL_DURATION = 300.0  # [s], the paper's five minutes
FAST_DURATION = 20.0  # [s]


def main(fast: bool = False, out_dir: Path | None = None) -> dict:
    """Run the experiment; returns RMSE and mean 1-sigma per joint [deg] and the timing."""
    duration = FAST_DURATION if fast else FULL_DURATION
    result = run_demo(duration=duration, rate_hz=100.0, seed=0, noise=DEMO_NOISE)
    est, truth = result.estimates, result.trajectory
    mean_std = {
        n: float(np.degrees(est.angle_std[:, j].mean())) for j, n in enumerate(est.joint_names)
    }
    start_error = {
        n: float(np.degrees(est.angle[0, j] - truth.theta[0, j]))
        for j, n in enumerate(est.joint_names)
    }

    print(f"{duration:g} s at {result.rate_hz:g} Hz, one wrist IMU, starting pose not given")
    print(f"{'joint':<20}{'RMSE [deg]':>12}{'paper [deg]':>13}{'mean 1-sigma [deg]':>20}")
    for name, value in result.rmse_deg.items():
        print(f"{name:<20}{value:>12.2f}{PAPER_RMSE_DEG[name]:>13.1f}{mean_std[name]:>20.2f}")
    print(f"tracked in {result.seconds:.2f} s ({result.realtime_factor:.0f}x real time)")

    figure = None
    if out_dir is not None:
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        figure = plot_angles(
            truth.time,
            truth.theta,
            est.angle,
            est.joint_names,
            out_dir / "figure.png",
            title="Synthetic elbow/forearm, one wrist IMU (El-Gohary & McNames, Fig. 2)",
            std_rad=est.angle_std,
        )
        print(f"figure: {figure}")
    return {
        "rmse_deg": result.rmse_deg,
        "paper_rmse_deg": dict(PAPER_RMSE_DEG),
        "mean_std_deg": mean_std,
        "start_error_deg": start_error,
        "samples": len(est),
        "seconds": result.seconds,
        "figure": figure,
    }


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description="The paper's elbow/forearm experiment.")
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
