"""Real sensors as they are: a gyro that clips with a noisy plateau, and a logger clocked
faster than its sensors, which holds each sample over several rows. Both generated with the
package's simulator (``imu_readings(gyro_range=..., hold=...)``), detected, flagged, and
kept out of the filter's updates: a clipped reading is not the motion, and a repeated one
is not a new reading.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import rmse_deg, run_cli

import limbtrack as lt
from limbtrack.checks import saturation_mask
from limbtrack.fit import StuckReadings
from limbtrack.io import read_estimates_csv
from limbtrack.simulate import imu_readings, random_trajectory

NOISE = lt.SensorNoise(0.01, 0.05)
#: The gyro's full scale [rad/s] in the clipped cases (above the level at which a plateau is
#: looked for unstated, ``checks.CLIP_LEVELS``: 4 rad/s).
FULL_SCALE = 4.5


@pytest.fixture(scope="module")
def elbow():
    return lt.Limb("elbow_forearm", {"wrist": "wrist_imu"})


def _fast(limb, seed, seconds=30.0):
    """Fast swings: the forearm's rates reach about 10 rad/s."""
    return random_trajectory(limb, seconds, 100.0, seed=seed, max_frequency=2.0)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_gyro_clipping_on_a_noisy_plateau_is_detected(elbow, seed):
    truth = _fast(elbow, seed)
    clean = imu_readings(elbow, truth, None)
    full_scale = FULL_SCALE
    assert np.abs(clean.gyro).max() > 1.2 * full_scale
    rec = imu_readings(elbow, truth, NOISE, seed=seed + 10, gyro_range=full_scale)
    mask = saturation_mask(rec)[:, 0, :3]
    beyond = np.abs(clean.gyro[:, 0]) > full_scale + 0.05  # clipped, past the noise
    below = np.abs(clean.gyro[:, 0]) < 0.95 * full_scale  # never near the ceiling
    print(f"range {full_scale:.2f} rad/s: {beyond.sum()} clipped samples, "
          f"{(mask & beyond).sum()} flagged, {(mask & below).sum()} flagged below it")  # fmt: skip
    assert beyond.sum() > 20
    assert (mask & beyond).sum() >= 0.9 * beyond.sum()
    assert not (mask & below).any()


@pytest.mark.parametrize(
    ("urdf", "imus"),
    [
        ("elbow_forearm", {"wrist": "wrist_imu"}),
        ("arm", {"upper": "upper_arm_imu", "wrist": "wrist_imu", "hand": "hand_imu"}),
        ("leg", {"thigh": "thigh_imu", "shank": "shank_imu", "foot": "foot_imu"}),
    ],
)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_no_false_alarm_on_fast_clean_motion(urdf, imus, seed):
    limb = lt.Limb(urdf, imus)
    rec = imu_readings(limb, _fast(limb, seed, 20.0), NOISE, seed=seed + 10)
    assert not saturation_mask(rec).any()
    stuck = StuckReadings(len(limb.imus))
    assert not stuck.apply(rec).any()
    assert stuck.warnings(rec.imu_names) == []


def test_held_samples_are_not_new_readings(elbow):
    """The gyro held over 2 rows and the accelerometer over 3: the repeats are made
    missing, the effective rates found (50 and 33 Hz at a 100 Hz row rate) and reported."""
    truth = random_trajectory(elbow, 20.0, 100.0, seed=4)
    rec = imu_readings(elbow, truth, NOISE, seed=5, hold=(2, 3))
    stuck = StuckReadings(1)
    stuck.apply(rec)
    fresh_gyro = np.isfinite(rec.gyro[:, 0, 0])
    fresh_accel = np.isfinite(rec.accel[:, 0, 0])
    n = len(rec)
    # every sample taken is kept once; every repeat is gone
    assert fresh_gyro.sum() == pytest.approx(n / 2, abs=2)
    assert fresh_accel.sum() == pytest.approx(n / 3, abs=2)
    assert np.all(np.flatnonzero(fresh_gyro) % 2 == 0)
    rates = stuck.effective_rate()[0]
    print("effective rates [Hz]", rates.round(1))
    assert rates == pytest.approx([50.0, 33.3], abs=0.5)
    [gyro_line, accel_line] = stuck.warnings(rec.imu_names)
    assert "its gyro holds each sample over several rows" in gyro_line
    assert "about 50 new readings per second" in gyro_line
    assert "its accelerometer holds" in accel_line and "about 33 new" in accel_line


def test_a_held_and_clipped_recording_through_the_cli(elbow, tmp_path):
    """``limbtrack track`` with nothing stated about either: the summary names both, the
    clipped rows are flagged SATURATED, and the elbow is tracked as well as from a
    recording without them, within a degree."""
    truth = _fast(elbow, 3)
    full_scale = FULL_SCALE
    assert np.abs(imu_readings(elbow, truth, None).gyro).max() > 1.2 * full_scale
    faulty = imu_readings(elbow, truth, NOISE, seed=7, gyro_range=full_scale, hold=(2, 3))
    faulty.to_csv(tmp_path / "faulty.csv")
    start = ",".join(f"{j}={v:.6f}" for j, v in zip(elbow.joint_names, truth.q[0]))
    res = run_cli("track", tmp_path / "faulty.csv", "--urdf", "elbow_forearm", "--imu",
                  "wrist=wrist_imu", "--initial", start, "--out", tmp_path / "e.csv")  # fmt: skip
    assert res.returncode == 0, res.stderr
    print(res.stdout, res.stderr)
    assert "its gyro holds each sample over several rows" in res.stderr
    assert "SATURATED" in res.stdout or "saturated" in res.stdout.lower()
    est = read_estimates_csv(tmp_path / "e.csv")
    angles = np.stack([est[j] for j in elbow.joint_names], axis=1)
    rmse = rmse_deg(angles, truth.q, skip=100)
    print("RMSE deg", rmse.round(2))
    assert (rmse < 1.0).all()
