"""The compiled engine against Pinocchio and against the filterpy reference filter."""

from __future__ import annotations

import numpy as np
import pytest

from limbtrack.catalog import find_urdf
from limbtrack.kernel import Chain, readings
from limbtrack.limb import ImuSite, Limb
from limbtrack.measurement import MeasurementModel, SensorNoise
from limbtrack.simulate import imu_readings, random_trajectory
from limbtrack.tracker import FilterSettings, Tracker

HUMAN_ARM = [
    "left_shoulder_Z",
    "left_shoulder_X",
    "left_shoulder_Y",
    "left_elbow_Z",
    "left_elbow_Y",
]


def _limbs():
    yield Limb("elbow_forearm", imus={"wrist": "wrist_imu"})
    yield Limb(
        find_urdf("human"),
        imus={
            "upper": ImuSite("left_upperarm", (0.04, -0.12, 0.03), (0.1, -0.2, 0.3)),
            "fore": ImuSite("left_lowerarm", (0.0, -0.2, 0.03), (-0.3, 0.1, 0.5)),
        },
        joints=HUMAN_ARM,
        gravity=(0, -9.81, 0),
    )
    yield Limb(
        "ur5",
        imus={
            "a": ImuSite("forearm_link", (0.1, 0.02, 0.05), (0.3, 0, 1)),
            "b": ImuSite("wrist_3_link", (0.01, 0.02, 0.03), (0, 1, 0)),
        },
    )


@pytest.mark.parametrize("limb", list(_limbs()), ids=["elbow", "human_arm", "ur5"])
def test_compiled_readings_equal_pinocchio(limb):
    h, chain = MeasurementModel(limb), Chain(limb)
    rng = np.random.default_rng(3)
    for _ in range(100):
        t, d, a = rng.normal(0, 2, (3, limb.nv))
        assert np.allclose(readings(chain, t, d, a), h(t, d, a), atol=1e-11, rtol=0)


def _equal_paths(limb, recording, **settings):
    results = {}
    for engine in ("filterpy", "fast"):
        tracker = Tracker(limb, FilterSettings(engine=engine, **settings))
        results[engine] = tracker.track(recording)
    ref, fast = results["filterpy"], results["fast"]
    assert np.abs(fast.angle - ref.angle).max() < 1e-6
    assert np.abs(fast.angle_std - ref.angle_std).max() < 1e-6
    assert np.array_equal(fast.flags, ref.flags)
    return ref


def test_fast_engine_equals_filterpy_with_gaps_outliers_and_limits(elbow):
    truth = random_trajectory(elbow, 6.0, 100.0, seed=5, range_fraction=1.0)
    rec = imu_readings(elbow, truth, SensorNoise(0.01, 0.05), seed=6)
    rec.gyro[100:110, 0, 1] = np.nan  # one channel missing: partial update
    rec.accel[200:205] = np.nan  # accelerometer missing
    rec.gyro[300:303] = np.nan
    rec.accel[300:303] = np.nan  # everything missing: predict only
    rec.accel[400, 0, 2] += 40.0  # an outlier the gate must reject
    ref = _equal_paths(elbow, rec)
    assert ref.flags[400] & 4 and ref.flags[301] & 2 and ref.flags[105] & 1


def test_fast_engine_equals_filterpy_on_human_arm():
    limb = list(_limbs())[1]
    truth = random_trajectory(limb, 2.0, 100.0, seed=7)
    rec = imu_readings(limb, truth, SensorNoise(0.005, 0.03), seed=8)
    start = dict(zip(limb.joint_names, truth.theta[0]))
    results = {}
    for engine in ("filterpy", "fast"):
        results[engine] = Tracker(limb, FilterSettings(engine=engine), initial_pose=start).track(
            rec
        )
    assert np.abs(results["fast"].angle - results["filterpy"].angle).max() < 1e-6


def test_fast_engine_equals_filterpy_with_heading_lock():
    """The leg's hip heading is pose-dependent: both engines lock it the same way."""
    limb = Limb("leg", imus={"thigh": "thigh_imu", "shank": "shank_imu"})
    truth = random_trajectory(limb, 3.0, 100.0, seed=9)
    rec = imu_readings(limb, truth, SensorNoise(0.005, 0.03), seed=10)
    start = dict(zip(limb.joint_names, truth.theta[0]))
    results = {}
    for engine in ("filterpy", "fast"):
        tracker = Tracker(
            limb, FilterSettings(engine=engine, heading_lock=True), initial_pose=start
        )
        assert tracker.heading_lock
        results[engine] = tracker.track(rec)
    assert np.abs(results["fast"].angle - results["filterpy"].angle).max() < 1e-6
