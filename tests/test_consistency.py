"""Uncertainty that means what it says: the normalised estimation error squared (NEES) of the
tracked angles over many seeded simulations falls in its chi-square band, filtered and
smoothed, across a gap in the recording and where the joints stop hard at their limits.

For each seed the elbow/forearm moves randomly for
20 s (sensor noise as the filter is told, gyro biases within the filter's prior), a 0.2 s
gap is cut out at 10 s (predicted through), and the NEES of the two angles, ``e^T P^-1 e``
with P the covariance the tracker reports (its own, times the misfit factor squared), is
averaged over the seeds at every sample. The start is stated as a user states it, with its
accuracy (``(value, std)``), the stated value drawn from that std; the sites are vouched
for (``mounting=False``: the simulation's are exact). With N seeds and d = 2 angles, N
times that mean is chi-square with N d degrees of freedom: the test asserts that its time
average lies in the two-sided 95 % band, and that at most 10 % of the samples (5 %
expected, correlated in time) fall outside the per-sample band.
"""

from __future__ import annotations

import functools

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
#: Std [rad] of the stated starting angles, and of the error they are drawn with.
STATED_STD = np.radians(2.0)


def stated_start(limb: Limb, q0: np.ndarray, seed: int) -> dict:
    """The true first configuration stated as a user would: each angle off by a draw of
    its stated std, stated with it."""
    rng = np.random.default_rng(10_000 + seed)
    return {
        name: (float(q0[i] + rng.normal(0.0, STATED_STD)), float(STATED_STD))
        for i, name in enumerate(limb.joint_names)
    }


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
        start = stated_start(limb, truth.q[0], seed)
        settings = FilterSettings(noise=NOISE, joint_limits=False, mounting=False)
        tracker = Tracker(limb, settings, start)
        tracker.record = True
        est = tracker.track(rec)
        rec_out = tracker.last_out
        x, P = rec_out["x"], rec_out["P"]
        if smooth:
            x, P, _ = rts_smooth(tracker, rec.time, rec_out)
        e = x[:, :2] - q_true
        Pqq = P[:, :2, :2] * est.misfit[:, None, None] ** 2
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
        start = stated_start(limb, truth.q[0], seed)
        settings = FilterSettings(noise=NOISE, mounting=False)
        est = Tracker(limb, settings, start).track(rec, smooth=smooth)
        nees.append(np.sum(((est.q - truth.q) / est.q_std) ** 2, axis=1))
        near.append(np.minimum(truth.q - lower, upper - truth.q).min(axis=1) < np.radians(5.0))
    return np.array(nees), np.array(near)


@pytest.mark.slow
@pytest.mark.parametrize("smooth", [False, True], ids=["filtered", "smoothed"])
def test_nees_at_hard_joint_limits_is_in_its_band(smooth):
    """A joint that stops dead at its limit breaks the process model for a step. The
    filter's std covers it; the smoother, which pulls the rows around the stop, carries
    the excess of its difference from the filter (:mod:`limbtrack.smoothcheck`).
    Measured: filtered NEES 2.21 overall, 2.44 within 5 deg of a limit; smoothed 2.02
    and 2.46 (4.8 and 12.6 without the smoother's check).
    """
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


#: The shoulder cases: a flexion-abduction-rotation triple (the 7-joint arm's shoulder and
#: elbow, IMUs on the upper arm and the wrist) and a ball joint (a hip as one ball joint and
#: a knee, IMUs on thigh and shank), both under a fixed root: the heading about gravity is
#: fixed only by the stated start.
SHOULDER_SECONDS, SHOULDER_RATE, STILL_SECONDS = 120.0, 25.0, 3.0


def _shoulder_limb(case: str) -> Limb:
    from conftest import HIP_BALL

    if case == "triple":
        joints = ["shoulder_flexion", "shoulder_abduction", "shoulder_rotation", "elbow_flexion"]
        return Limb("arm", {"upper": "upper_arm_imu", "wrist": "wrist_imu"}, joints=joints)
    return Limb(HIP_BALL, {"thigh": "thigh_imu", "shank": "shank_imu"})


def _still_then(trajectory, rows: int, rate: float):
    """The trajectory after ``rows`` samples held still at its first configuration."""
    from limbtrack.simulate import Trajectory

    idx = np.r_[np.zeros(rows, dtype=int), np.arange(len(trajectory.time))]
    v, a = trajectory.v[idx].copy(), trajectory.a[idx].copy()
    v[:rows], a[:rows] = 0.0, 0.0
    return Trajectory(np.arange(len(idx)) / rate, trajectory.joint_names, trajectory.q[idx], v, a)


@functools.cache
def shoulder_nees(case: str, bias_in_data: bool) -> dict[str, np.ndarray]:
    """NEES (seeds, N) of the configuration, filtered and smoothed, in the estimator's own
    tangent (a rotation's error in its parent's axes), and of its heading about gravity
    alone (1 degree of freedom), with gyro bias states, a still start and the start
    stated: a 1-DoF angle off by a draw of its stated std, a ball's rotation turned by a
    draw of the default std about each axis."""
    import pinocchio as pin

    from limbtrack.manifold import difference
    from limbtrack.tracker import STATED_ANGLE_STD

    limb = _shoulder_limb(case)
    out: dict[str, list] = {k: [] for k in ("filtered", "smoothed", "heading_f", "heading_s")}
    for seed in range(N_SEEDS):
        rng = np.random.default_rng(seed)
        motion = random_trajectory(limb, SHOULDER_SECONDS, SHOULDER_RATE, seed=seed)
        truth = _still_then(motion, int(STILL_SECONDS * SHOULDER_RATE), SHOULDER_RATE)
        bias = rng.normal(0.0, 0.01, (len(limb.imus), 3)) if bias_in_data else None
        rec = imu_readings(limb, truth, NOISE, seed=1000 + seed, gyro_bias=bias)
        start: dict = {}
        for j in limb.joints:
            if j.nv == 1:
                value = truth.q[0, j.idx_q] + rng.normal(0.0, STATED_STD)
                start[j.name] = (float(value), float(STATED_STD))
            else:
                x, y, z, w = truth.q[0, j.idx_q : j.idx_q + 4]
                R = pin.exp3(rng.normal(0.0, STATED_ANGLE_STD, 3))
                R = R @ pin.Quaternion(w, x, y, z).toRotationMatrix()
                start[j.name] = pin.Quaternion(R).coeffs().copy()  # x, y, z, w
        settings = FilterSettings(noise=NOISE, joint_limits=False, mounting=False)
        tracker = Tracker(limb, settings, start)
        tracker.record = True
        tracker.track(rec)
        rec_out = tracker.last_out
        chain, L, nv = tracker.model.chain, tracker.layout, tracker.limb.nv
        q_true = truth.q if tracker.charts.identity else tracker.charts.to_estimator(truth.q)[0]
        d = tracker._heading_direction
        assert d is not None
        smoothed = rts_smooth(tracker, rec.time, rec_out)
        for key, (x, P) in (
            ("f", (rec_out["x"], rec_out["P"])),
            ("s", (smoothed[0], smoothed[1])),
        ):
            e = np.empty((len(x), nv))
            for k in range(len(x)):
                difference(chain.kind, chain.iq, chain.iv, x[k, L.q], q_true[k], e[k])
            C = P[:, :nv, :nv]
            out["filtered" if key == "f" else "smoothed"].append(
                np.einsum("ni,nij,nj->n", e, np.linalg.inv(C), e)
            )
            out[f"heading_{key}"].append((e @ d) ** 2 / np.einsum("i,nij,j->n", d, C, d))
    return {k: np.array(v)[:, int(SHOULDER_RATE) :] for k, v in out.items()}


def _shoulder_means(case: str, bias_in_data: bool) -> tuple[dict, tuple, tuple]:
    nees = shoulder_nees(case, bias_in_data)
    band = tuple(chi2.ppf([0.025, 0.975], N_SEEDS * 4) / N_SEEDS)  # d = 4
    band1 = tuple(chi2.ppf([0.025, 0.975], N_SEEDS) / N_SEEDS)
    means = {k: float(v.mean(axis=0).mean()) for k, v in nees.items()}
    print(
        f"{case}, {'bias' if bias_in_data else 'no bias'}: NEES filtered "
        f"{means['filtered']:.2f}, smoothed {means['smoothed']:.2f} (d = 4, band "
        f"[{band[0]:.2f}, {band[1]:.2f}]); heading filtered {means['heading_f']:.2f}, "
        f"smoothed {means['heading_s']:.2f} (band [{band1[0]:.2f}, {band1[1]:.2f}])"
    )
    return means, band, band1


@pytest.mark.slow
@pytest.mark.parametrize("bias_in_data", [True, False], ids=["gyro-bias", "no-bias"])
@pytest.mark.parametrize("case", ["triple", "ball"])
def test_nees_of_a_shoulder_with_an_unobserved_heading(case, bias_in_data):
    """Over 50 seeds of 2 min: the filtered configuration's NEES in its chi-square band;
    its heading about gravity, which no reading observes, never claimed better known than
    it is (its NEES, filtered and smoothed, at most the band's upper end: the std along it
    grows as the process model says, faster than this motion's heading drifts). Measured:
    filtered 4.17 / 4.44 (triple, bias / none), 4.39 / 4.48 (ball), band 3.25-4.82; heading
    0.39-0.83, band 0.65-1.43 (a stated ball was held to 0.57 deg instead of its 5 deg
    before: heading NEES 3.1)."""
    means, (lo, hi), (_, hi1) = _shoulder_means(case, bias_in_data)
    assert lo < means["filtered"] < hi
    assert means["heading_f"] < hi1 and means["heading_s"] < hi1


@pytest.mark.slow
@pytest.mark.xfail(
    strict=True,
    reason="open (issue 20): the smoothed NEES of a rotation is 5.6-6.1 for 4 degrees of "
    "freedom (band 3.25-4.82): the RTS pass is about 40 % overconfident in variance on a "
    "ball or a spherical triple (1-DoF chains are in their band)",
)
@pytest.mark.parametrize("bias_in_data", [True, False], ids=["gyro-bias", "no-bias"])
@pytest.mark.parametrize("case", ["triple", "ball"])
def test_smoothed_nees_of_a_shoulder_is_in_its_band(case, bias_in_data):
    means, (lo, hi), _ = _shoulder_means(case, bias_in_data)
    assert lo < means["smoothed"] < hi
