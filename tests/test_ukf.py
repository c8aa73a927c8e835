"""The compiled filter against the textbook reference (tests/reference_filter.py).

One implementation of the estimator lives in the package (:mod:`limbtrack.ukf`); the
reference is filterpy's UnscentedKalmanFilter in error-state form with Pinocchio's readings
and a finite-difference transition. They must agree, step by step, on chains of every
joint kind, with the sensor states on.
"""

from __future__ import annotations

import numpy as np
import pytest
from reference_filter import ReferenceFilter
from test_kinematics import EVERY_KIND, IMUS

from limbtrack.limb import Limb
from limbtrack.measurement import SensorNoise
from limbtrack.ring import IMUS as RING_IMUS
from limbtrack.simulate import imu_readings, random_trajectory
from limbtrack.tracker import FilterSettings, Tracker

NOISE = SensorNoise(0.02, 0.2)
PLAIN = dict(noise=NOISE, gate=None, robust_threshold=None, zupt=False, divergence_nis=None)


def cases():
    return {
        "elbow": (Limb("elbow_forearm", {"wrist": "wrist_imu"}), {}),
        "elbow_all_sensor_states": (
            Limb("elbow_forearm", {"wrist": "wrist_imu"}),
            dict(accel_bias=True, mounting=True),
        ),
        "ball_and_prismatic": (
            Limb(EVERY_KIND, {k: v for k, v in IMUS.items() if k != "trunk"}, base="fixed"),
            {},
        ),
        "every_kind_floating": (Limb(EVERY_KIND, IMUS), {}),
        "ring_chain": (Limb("ring_chain", RING_IMUS), {}),
    }


@pytest.mark.parametrize("name", list(cases()))
def test_compiled_filter_equals_reference(name):
    limb, extra = cases()[name]
    truth = random_trajectory(limb, 1.5, 50.0, seed=4)
    rec = imu_readings(limb, truth, NOISE, seed=5)
    tracker = Tracker(limb, FilterSettings(**PLAIN, **extra))
    tracker.record = True
    est = tracker.track(rec)
    out = tracker.last_out
    ref = ReferenceFilter(tracker)
    x0 = out["x_start"]
    P0 = out["P_start"]
    xs, Ps = ref.run(x0, P0, rec.time, rec.measurements(limb.imu_names))
    dx = np.array([ref.minus(a, b) for a, b in zip(out["x"], xs)])
    print(
        f"{name}: mean {np.abs(dx).max():.1e}, step size {np.abs(np.diff(xs, axis=0)).max():.2f}",
        end=" ",
    )
    assert np.abs(dx).max() < 1e-6, f"{name}: mean differs by {np.abs(dx).max():.2e}"
    rel = np.abs(out["P"] - Ps).max() / np.abs(Ps).max()
    print(f"covariance {rel:.1e}")
    assert rel < 1e-6, f"{name}: covariance differs by {rel:.2e} (relative)"
    assert np.isfinite(est.q).all()


@pytest.mark.parametrize("n", [1, 9, 45])
def test_sigma_weights_are_filterpys(n):
    from filterpy.kalman import MerweScaledSigmaPoints

    from limbtrack.ukf import sigma_weights

    for alpha, beta, kappa in ((1.0, 2.0, 0.0), (0.5, 2.0, 1.0), (1e-3, 2.0, 0.0)):
        points = MerweScaledSigmaPoints(n, alpha=alpha, beta=beta, kappa=kappa)
        lam, wm0, wc0, wi = sigma_weights(n, alpha, beta, kappa)
        assert np.isclose(wm0, points.Wm[0]) and np.isclose(wc0, points.Wc[0])
        assert np.allclose(points.Wm[1:], wi) and np.allclose(points.Wc[1:], wi)
        assert np.isclose(lam, alpha**2 * (n + kappa) - n)
