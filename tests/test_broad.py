"""BROAD: one real IMU on a rigid body moved by hand, with optical orientation.

A single free segment (``ring_chain`` reduced to its floating root, the IMU at the root's
origin) is the orientation stage alone: its tilt against the optical truth checks the
floating root's model on real, fast hand motion (accelerations of 20-34 m/s^2 beyond g,
rates to 13 rad/s). Skips when ../shared/data/broad is absent.
"""

from __future__ import annotations

import numpy as np
import pytest

from limbtrack.io import Recording
from limbtrack.limb import ImuSite, Limb
from limbtrack.tracker import Tracker

SKIP_S = 5.0
# Measured tilt RMSE after 5 s: 0.63 deg (01, slow), 1.88 deg (21, fast); VQF 6D 0.5 / 1.4;
# the earlier body-axes Gauss-Markov acceleration (1 m/s^2, 0.1 s) 2.18 / 5.47.
TRIALS = {
    "01_undisturbed_slow_rotation_A.mat": 1.0,
    "21_undisturbed_fast_combined.mat": 2.5,
}


def _up_in_body(quat_wxyz: np.ndarray) -> np.ndarray:
    """The world's up (z) in the body's axes, (N, 3): the third row of R_world_body."""
    w, x, y, z = np.asarray(quat_wxyz, dtype=float).T
    return np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)


@pytest.mark.parametrize("name", list(TRIALS))
def test_a_hand_moved_body_keeps_its_tilt(name, shared_data):
    scipy_io = pytest.importorskip("scipy.io")
    path = shared_data / "broad" / name
    if not path.is_file():
        pytest.skip(f"{path} is not available")
    m = scipy_io.loadmat(path)
    rate = float(np.squeeze(m["sampling_rate"]))
    gyro, accel = m["imu_gyr"].astype(float), m["imu_acc"].astype(float)
    time = np.arange(len(gyro)) / rate
    rec = Recording(time, ["imu1"], gyro[:, None, :], accel[:, None, :], source=name)
    limb = Limb("ring_chain", joints=["seg1_free"], imus={"imu1": ImuSite("seg1")})
    est = Tracker(limb).track(rec)
    cos = np.sum(_up_in_body(est.joint("seg1_free")) * _up_in_body(m["opt_quat"]), axis=1)
    err = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
    ok = np.isfinite(err) & (time > SKIP_S)  # the optical truth has gaps
    rmse = float(np.sqrt(np.mean(err[ok] ** 2)))
    print(f"{name}: tilt RMSE {rmse:.2f} deg, max {err[ok].max():.1f} deg")
    assert ok.mean() > 0.8
    assert rmse < TRIALS[name]
