"""Uncertainty that means what it says: the normalised estimation error squared (NEES) of the
tracked angles over many seeded simulations falls in its chi-square band, filtered and
smoothed, across a gap in the recording and where the joints stop hard at their limits.

For each seed the elbow/forearm moves randomly for
20 s (sensor noise as the filter is told, gyro biases within the filter's prior), a 0.2 s
gap is cut out at 10 s (predicted through), and the NEES of the two angles, ``e^T P^-1 e``
with P the covariance the tracker reports (its own, times the misfit factor squared, plus
the variance the model check adds), is averaged over the seeds at every sample. With N seeds
and d = 2 angles, N times that mean is chi-square with N d degrees of freedom: the test
asserts that its time average lies in the two-sided 95 % band, and that at most 10 % of the
samples (5 % expected, correlated in time) fall outside the per-sample band.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2

from limbtrack.limb import Limb
from limbtrack.measurement import SensorNoise
from limbtrack.simulate import imu_readings, random_trajectory
from limbtrack.smoother import rts_smooth
from limbtrack.tracker import FilterSettings, Tracker

N_SEEDS = 50
NOISE = SensorNoise(0.01, 0.05)


def nees_runs(smooth: bool) -> np.ndarray:
    limb = Limb("elbow_forearm", {"wrist": "wrist_imu"})
    out = []
    for seed in range(N_SEEDS):
        truth = random_trajectory(limb, 20.0, 100.0, seed=seed)
        bias = np.random.default_rng(seed).normal(0.0, 0.01, (1, 3))
        rec = imu_readings(limb, truth, NOISE, seed=1000 + seed, gyro_bias=bias)
        keep = np.ones(len(rec), dtype=bool)
        keep[1000:1020] = False  # a 0.2 s gap at 10 s
        rec = rec.slice(0, len(rec))
        rec.time, rec.gyro, rec.accel = rec.time[keep], rec.gyro[keep], rec.accel[keep]
        q_true = truth.q[keep]
        start = dict(zip(limb.joint_names, truth.q[0]))
        tracker = Tracker(limb, FilterSettings(noise=NOISE, joint_limits=False), start)
        tracker.record = True
        est = tracker.track(rec, smooth=smooth)
        rec_out = tracker.last_out
        x, P = rec_out["x"], rec_out["P"]
        if smooth:
            x, P = rts_smooth(tracker, rec.time, rec_out)
        e = x[:, :2] - q_true
        scale = est.misfit[:, None, None] ** 2
        Pqq = P[:, :2, :2] * scale
        Pqq[:, [0, 1], [0, 1]] += est.model_std**2  # what the model check added
        out.append(np.einsum("ni,nij,nj->n", e, np.linalg.inv(Pqq), e))
    return np.array(out)  # (N_SEEDS, N)


@pytest.mark.slow
@pytest.mark.parametrize("smooth", [False, True], ids=["filtered", "smoothed"])
def test_nees_of_the_angles_is_in_its_chi_square_band(smooth):
    nees = nees_runs(smooth)[:, 100:]  # after the first second
    d = 2
    mean_over_seeds = nees.mean(axis=0)
    lo, hi = chi2.ppf([0.025, 0.975], N_SEEDS * d) / N_SEEDS
    average = float(mean_over_seeds.mean())
    outside = float(np.mean((mean_over_seeds < lo) | (mean_over_seeds > hi)))
    print(
        f"{'smoothed' if smooth else 'filtered'}: mean NEES {average:.2f} (d = {d}), "
        f"band [{lo:.2f}, {hi:.2f}], samples outside {100 * outside:.1f} %"
    )
    assert lo < average < hi
    assert outside < 0.10


#: How far past its limits the motion of the hard-stop case would go [rad].
OVERSHOOT = np.radians(30.0)


def hard_stop_runs(smooth: bool) -> tuple[np.ndarray, np.ndarray]:
    """NEES of the reported angles' stds (seeds, N), ``sum_i (e_i / std_i)^2`` (2 expected),
    and the rows within 5 deg of a limit, for an elbow whose motion would go 30 deg past its
    limits and stops dead at them (angle held, rate and acceleration zero: about 9 % of the
    rows near a limit), tracked with the joint limits respected, as by default."""
    limb = Limb("elbow_forearm", {"wrist": "wrist_imu"})
    lower, upper = limb.lower, limb.upper
    nees, near = [], []
    for seed in range(N_SEEDS):
        ranges = {j.name: (j.lower - OVERSHOOT, j.upper + OVERSHOOT) for j in limb.joints}
        truth = random_trajectory(limb, 20.0, 100.0, seed=seed, ranges=ranges)
        stop = (truth.q < lower) | (truth.q > upper)
        truth.q = np.clip(truth.q, lower, upper)
        truth.v[stop], truth.a[stop] = 0.0, 0.0
        bias = np.random.default_rng(seed).normal(0.0, 0.01, (1, 3))
        rec = imu_readings(limb, truth, NOISE, seed=1000 + seed, gyro_bias=bias)
        start = dict(zip(limb.joint_names, truth.q[0]))
        est = Tracker(limb, FilterSettings(noise=NOISE), start).track(rec, smooth=smooth)
        nees.append(np.sum(((est.q - truth.q) / est.q_std) ** 2, axis=1))
        near.append(np.minimum(truth.q - lower, upper - truth.q).min(axis=1) < np.radians(5.0))
    return np.array(nees), np.array(near)


@pytest.mark.slow
@pytest.mark.parametrize("smooth", [False, True], ids=["filtered", "smoothed"])
def test_nees_at_hard_joint_limits_is_in_its_band(smooth):
    """A joint that stops dead at its limit breaks the process model for a step. The
    filter's std covers it; the smoother, which pulls the rows around the stop, carries
    the excess of its difference from the filter (``modelcheck.SMOOTH_CHECK_TIME``).
    Measured: filtered NEES 2.17 overall, 2.34 within 5 deg of a limit; smoothed 1.63 and
    2.26 (4.8 and 12.6 before the smoother's check)."""
    nees, near = hard_stop_runs(smooth)
    nees, near = nees[:, 100:], near[:, 100:]
    assert 0.05 < near.mean() < 0.2  # the case does reach its limits
    lo, hi = chi2.ppf([0.025, 0.975], N_SEEDS * 2) / N_SEEDS
    overall, at_limits = float(nees.mean()), float(nees[near].mean())
    print(
        f"mean NEES {overall:.2f}, within 5 deg of a limit {at_limits:.2f}, band {lo:.2f}-{hi:.2f}"
    )
    assert lo < overall < hi
    assert lo < at_limits < hi
