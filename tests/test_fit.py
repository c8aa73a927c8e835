"""Recordings that do not fit the model: refused with the cause, or warned about and flagged.

Each case is a simulated recording broken in one way (issue 9, item 3); the checks before
the run (:func:`limbtrack.fit.check_recording`) and the fit summary after it
(:class:`limbtrack.fit.FitSummary`) are checked by their messages, through the API and, for
four cases, through the command line.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from conftest import ROOT

import limbtrack as lt
from limbtrack import fit
from limbtrack.checks import check_units
from limbtrack.errors import RecordingError
from limbtrack.io import read_estimates_csv
from limbtrack.pipeline import track_file
from limbtrack.simulate import imu_readings, random_trajectory
from limbtrack.tracker import Flag

NOISE = lt.SensorNoise(0.01, 0.05)


@pytest.fixture(scope="module")
def elbow_case(elbow):
    truth = random_trajectory(elbow, 20.0, 100.0, seed=11)
    return imu_readings(elbow, truth, NOISE, seed=12), truth


@pytest.fixture(scope="module")
def elbow_tracker(elbow):
    return lt.Tracker(elbow)


@pytest.fixture(scope="module")
def arm():
    return lt.Limb("arm", imus={"upper": "upper_arm_imu", "wrist": "wrist_imu", "hand": "hand_imu"})


@pytest.fixture(scope="module")
def arm_case(arm):
    truth = random_trajectory(arm, 20.0, 100.0, seed=3)
    return imu_readings(arm, truth, NOISE, seed=4), truth


def copy(rec):
    return rec.slice(0, len(rec))


def cli_track(path, out, *extra):
    return subprocess.run(
        [sys.executable, "-m", "limbtrack", "track", str(path), "--urdf", "elbow_forearm",
         "--imu", "wrist=wrist_imu", "--out", str(out), *map(str, extra)],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip


# ---------------------------------------------------------------- clean: ok, summary written
def test_clean_recording_fits_and_summary_is_written_beside_the_estimates(
    elbow_case, elbow_tracker, tmp_path
):
    rec, _ = elbow_case
    path = tmp_path / "rec.csv"
    rec.to_csv(path)
    out = tmp_path / "angles.csv"
    report = track_file(elbow_tracker, path, out)
    assert report.warnings == []
    assert report.fit is not None and report.fit.verdict == "ok"
    assert report.fit_json == tmp_path / "angles.fit.json"
    data = json.loads(report.fit_json.read_text())
    assert data["verdict"] == "ok" and data["rows"] == len(rec) == data["updated_rows"]
    assert 0 < data["median_nis_per_channel"] < 1 and data["fraction_above_99"] < 0.02
    assert any(line.startswith("  fit: ok; NIS per channel") for line in report.lines())
    # atomic: nothing but the estimates and the summary in the folder
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "angles.csv",
        "angles.fit.json",
        "rec.csv",
    ]


def test_summary_over_chunks_equals_one_chunk_and_median_matches(
    elbow_case, elbow_tracker, tmp_path
):
    rec, _ = elbow_case
    path = tmp_path / "rec.csv"
    rec.to_csv(path)
    one = track_file(elbow_tracker, path, tmp_path / "one.csv").fit
    many = track_file(elbow_tracker, path, tmp_path / "many.csv", chunk_rows=300).fit
    assert one is not None and many is not None
    assert many.rows == one.rows and many.updated_rows == one.updated_rows
    assert many.mean_nis_per_channel == pytest.approx(one.mean_nis_per_channel, rel=1e-6)
    assert many.median_nis_per_channel == one.median_nis_per_channel
    nis = elbow_tracker.track(rec).nis / 6
    assert one.median_nis_per_channel == pytest.approx(np.median(nis), rel=0.07)
    assert one.fraction_above_99 == pytest.approx(np.mean(nis * 6 > fit.chi2_quantile(6)))


def test_noise_settings_too_small_are_poor_not_ok(elbow, elbow_case):
    rec, _ = elbow_case
    tracker = lt.Tracker(elbow, lt.FilterSettings(noise=lt.SensorNoise(0.005, 0.025)))
    est = tracker.track(rec)
    acc = fit.FitAccumulator()
    acc.add(est, np.full(len(est), 6))
    summary = acc.summary(len(tracker.restarts))
    assert summary.verdict == "poor"
    assert "raise --gyro-noise / --accel-noise" in (summary.warning() or "")


# ---------------------------------------------------------------- accelerometer sign
def test_accel_sign_flipped_is_refused(elbow_case, elbow_tracker):
    rec = copy(elbow_case[0])
    rec.accel *= -1.0
    with pytest.raises(RecordingError, match="the accelerometer sign is flipped"):
        fit.check_recording(elbow_tracker, rec)


def test_accel_sign_flipped_on_the_arm_is_caught_by_the_fit(arm, arm_case, tmp_path):
    """The arm's IMUs can take almost any orientation: at rest a flipped accelerometer is a
    pose, so the check before the run lets it through; in motion the centripetal terms
    disagree and the fit summary says so (median NIS per channel 27, 1 expected)."""
    rec = copy(arm_case[0])
    rec.accel *= -1.0
    tracker = lt.Tracker(arm)
    assert all("flipped" not in w for w in fit.check_recording(tracker, rec))
    path = tmp_path / "rec.csv"
    rec.to_csv(path)
    report = track_file(tracker, path, tmp_path / "angles.csv")
    assert report.fit is not None and report.fit.verdict == "poor"  # median NIS 27: not ok
    assert report.warnings[-1].startswith("the recording fits the model poorly (NIS per")
    assert "a model error the checks before the run missed (an axis" in report.warnings[-1]


def test_no_fit_check_still_warns_through_the_cli(elbow_case, tmp_path):
    rec = copy(elbow_case[0])
    rec.accel *= -1.0
    path = tmp_path / "flipped.csv"
    rec.to_csv(path)
    res = cli_track(path, tmp_path / "angles.csv", "--no-fit-check")
    assert res.returncode == 0, res.stderr
    assert "limbtrack: warning: the recording does not fit the model" in res.stderr
    assert json.loads((tmp_path / "angles.fit.json").read_text())["verdict"] == "does not fit"


# ---------------------------------------------------------------- swapped axes
@pytest.mark.parametrize("sensor", ["gyro", "accel"])
def test_two_axes_swapped_on_one_sensor_are_refused(elbow_case, elbow_tracker, sensor):
    rec = copy(elbow_case[0])
    values = getattr(rec, sensor)
    values[:, :, [0, 1]] = values[:, :, [1, 0]]
    with pytest.raises(RecordingError, match=f"IMU 'wrist'.*the {sensor} x/y swapped"):
        fit.check_recording(elbow_tracker, rec)


def test_left_handed_frame_on_both_sensors_is_refused(elbow_case, elbow_tracker):
    rec = copy(elbow_case[0])
    rec.gyro[:, :, [0, 1]] = rec.gyro[:, :, [1, 0]]
    rec.accel[:, :, [0, 1]] = rec.accel[:, :, [1, 0]]
    with pytest.raises(RecordingError, match="turn in opposite senses.*left-handed frame"):
        fit.check_recording(elbow_tracker, rec)


def test_swap_on_one_imu_of_the_arm_names_that_imu(arm, arm_case):
    tracker = lt.Tracker(arm)
    assert fit.check_recording(tracker, arm_case[0]) == []
    rec = copy(arm_case[0])
    rec.gyro[:, 2, [0, 1]] = rec.gyro[:, 2, [1, 0]]
    with pytest.raises(RecordingError, match="IMU 'hand'.*the gyro x/y swapped"):
        fit.check_recording(tracker, rec)


# ---------------------------------------------------------------- units
def test_accel_unit_g_on_data_in_m_s2_is_refused_by_the_cli(elbow_case, tmp_path):
    path = tmp_path / "rec.csv"
    elbow_case[0].to_csv(path)
    out = tmp_path / "angles.csv"
    res = cli_track(path, out, "--accel-unit", "g")
    assert res.returncode == 1
    assert "after --accel-unit g" in res.stderr and "Drop --accel-unit g" in res.stderr
    assert not out.exists()


def test_gyro_in_deg_s_on_slow_motion_is_refused_by_the_cli(elbow, tmp_path):
    slow = random_trajectory(elbow, 20.0, 100.0, seed=11, max_frequency=0.08, range_fraction=0.3)
    rec = imu_readings(elbow, slow, NOISE, seed=12)
    rec.gyro *= 180.0 / np.pi
    check_units(rec)  # the range check alone misses it: slow motion stays under 35 "rad/s"
    path = tmp_path / "slow.csv"
    rec.to_csv(path)
    res = cli_track(path, tmp_path / "angles.csv")
    assert res.returncode == 1
    assert "the gyro is in deg/s, not rad/s. Pass --gyro-unit deg/s" in res.stderr


def test_gyro_unit_deg_s_on_rad_s_data_is_refused(elbow_case, elbow_tracker):
    rec = copy(elbow_case[0])
    rec.gyro *= np.pi / 180.0  # what --gyro-unit deg/s does to data already in rad/s
    with pytest.raises(RecordingError, match="Drop --gyro-unit deg/s"):
        fit.check_recording(elbow_tracker, rec)


# ---------------------------------------------------------------- gravity
def test_gravity_pointing_up_is_refused_by_the_cli(elbow_case, tmp_path):
    path = tmp_path / "rec.csv"
    elbow_case[0].to_csv(path)
    res = cli_track(path, tmp_path / "angles.csv", "--gravity", "0,0,9.81")
    assert res.returncode == 1
    assert "the gravity you gave (--gravity) points up" in res.stderr


def test_gravity_along_the_wrong_axis_is_refused(elbow_case):
    limb = lt.Limb("elbow_forearm", imus={"wrist": "wrist_imu"}, gravity=(9.81, 0, 0))
    with pytest.raises(RecordingError, match=r"no pose of the limb.*check --gravity.*9\.81,0,0"):
        fit.check_recording(lt.Tracker(limb), copy(elbow_case[0]))


# ---------------------------------------------------------------- dropouts, noise
def test_dropout_written_as_zeros_is_missing_and_flagged(elbow_case, elbow_tracker, tmp_path):
    rec, truth = elbow_case
    rec = copy(rec)
    rec.gyro[800:900] = 0.0
    rec.accel[800:900] = 0.0
    path = tmp_path / "rec.csv"
    rec.to_csv(path)
    out = tmp_path / "angles.csv"
    report = track_file(elbow_tracker, path, out)
    assert report.fit is not None and report.fit.zero_dropout_rows == 100
    assert report.warnings == [
        "100 rows where IMU wrist read exactly 0 on all six channels (a dropout written as "
        "zeros; no accelerometer reads 0, 0, 0): taken as missing and flagged MISSING"
    ]
    cols = read_estimates_csv(out)
    flags = cols["flags"].astype(int)
    assert (flags[800:900] & Flag.MISSING).all() and not (flags[:800] & Flag.MISSING).any()
    # honest during the gap (the std grows), back on track after it
    err = np.abs(cols["elbow_flexion"] - truth.q[:, 0])
    assert (err[800:900] < 3 * cols["elbow_flexion_std"][800:900]).all()
    assert np.degrees(err[1000:]).max() < 1.0


def test_pure_noise_is_refused(elbow_case, elbow_tracker):
    rec = copy(elbow_case[0])
    rng = np.random.default_rng(5)
    rec.gyro = rng.normal(0.0, 1.0, rec.gyro.shape)
    rec.accel = rng.normal(0.0, 6.0, rec.accel.shape)  # |f| has median 9.2: looks like g
    with pytest.raises(RecordingError, match="the readings look like noise"):
        fit.check_recording(elbow_tracker, rec)


def test_fit_summary_of_the_cli_reaches_the_warning_line():
    summary = fit.FitSummary(rows=10, updated_rows=10, median_nis_per_channel=500.0,
                             fraction_above_99=1.0)  # fmt: skip
    summary.judge()
    assert summary.verdict == "does not fit"
    assert summary.warning().startswith("the recording does not fit the model (NIS per channel")


def test_readme_lists_every_case():
    text = (ROOT / "README.md").read_text()
    section = text.split("### When the recording does not fit")[1].split("\n## ")[0]
    for case in ("sign flipped", "swapped", "--accel-unit g", "deg/s", "--gravity", "zeros",
                 "noise", "fit.json"):  # fmt: skip
        assert case in section, case
