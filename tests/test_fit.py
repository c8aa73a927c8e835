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
from limbtrack.limb import ImuSite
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
    # readable as the estimates are (the temporary file's 0600 does not outlive it)
    mode = (tmp_path / "angles.csv").stat().st_mode & 0o777
    assert report.fit_json.stat().st_mode & 0o777 == mode


def test_summary_says_what_noise_was_used_and_the_gyro_noise_measured_at_rest(elbow_case, tmp_path):
    """The recording starts still for 2 s; the gyro at rest reads 0.002 rad/s of noise."""
    rec, _ = elbow_case
    rec = copy(rec)
    rng = np.random.default_rng(5)
    still = 200
    rec.gyro[:still] = 0.004 + 0.002 * rng.normal(size=rec.gyro[:still].shape)
    up = rec.accel[still - 1]
    rec.accel[:still] = 9.81 * up / np.linalg.norm(up, axis=-1, keepdims=True)
    rec.accel[:still] += 0.01 * rng.normal(size=rec.accel[:still].shape)
    path = tmp_path / "rec.csv"
    rec.to_csv(path)
    res = cli_track(path, tmp_path / "angles.csv")
    assert res.returncode == 0, res.stderr
    line = next(x for x in res.stdout.splitlines() if x.startswith("  noise:"))
    # the elbow's root is fixed: the accelerometer's default is the fixed root's, and said
    assert "gyro 0.03 rad/s, accel 2 m/s^2 (the default for a fixed root) in motion" in line, line
    used = json.loads((tmp_path / "angles.fit.json").read_text())["settings_used"]
    assert used["gyro_noise"] == 0.03 and used["accel_noise"] == 2.0
    assert used["accel_noise_source"] == "fixed root"
    assert 150 < used["still_samples"] < still
    assert used["gyro_noise_at_rest"]["wrist"] == pytest.approx(0.003)  # floor: 0.03 / 10
    assert used["mounting_calibrated"] is False
    assert "(measured over" in line and "0.0030" in line
    # told the noise at rest: it is used as given, below the floor too
    rec_t = lt.Tracker(lt.Limb("elbow_forearm", {"wrist": "wrist_imu"}),
                       lt.FilterSettings(noise=lt.SensorNoise(gyro_rest=0.001)))  # fmt: skip
    rec_t.track(rec)
    assert rec_t.rest_gyro_noise[0] == 0.001 and rec_t.rest_gyro_samples == 0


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
    # The elbow's fixed root has an accelerometer noise of 2 m/s^2: the flipped gravity's
    # NIS per channel has a median of 10.6 (376 at 0.3), past the poor verdict's 2, and
    # every row is beyond its 99 % quantile.
    assert "limbtrack: warning: the recording fits the model poorly" in res.stderr
    assert "the angles and their std are not to be trusted" in res.stderr
    assert json.loads((tmp_path / "angles.fit.json").read_text())["verdict"] == "poor"


def test_gravity_along_the_wrong_axis_past_the_checks_is_poor_by_its_accelerometer(
    elbow_case, tmp_path
):
    """Past --no-fit-check, gravity given along x: the elbow's wrist IMU reads 2.5 m/s^2 RMS
    more than the model explains, but at the fixed root's accelerometer noise of 2 m/s^2
    its NIS is small (median 0.94: 'ok' before). The accelerometer's RMS innovation, above
    what any pose explains, makes it poor and names the IMU."""
    path = tmp_path / "rec.csv"
    elbow_case[0].to_csv(path)
    res = cli_track(path, tmp_path / "angles.csv", "--no-fit-check", "--gravity", "9.81,0,0")
    assert res.returncode == 0, res.stderr
    assert "limbtrack: warning: the recording fits the model poorly" in res.stderr
    assert "IMU 'wrist': its accelerometer departs from the model by 2.5 m/s^2 RMS" in res.stderr
    summary = json.loads((tmp_path / "angles.fit.json").read_text())
    assert summary["verdict"] == "poor"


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
    # honest during the gap (the std grows); a dropout longer than max_gap restarts the
    # filter from the readings after it, as a time gap does, so that the first rows after
    # it are neither off (an update from a 60 deg spread lands 20-40 deg off) nor confident
    assert flags[900] & Flag.REINITIALIZED and not (flags[1:900] & Flag.REINITIALIZED).any()
    assert [(k, r.split(", longer")[0]) for k, r in elbow_tracker.restarts] == [
        (900, "IMU 'wrist' read again after 1.000 s without a gyro reading (t = 9.000 s)")
    ]
    for i, name in enumerate(["elbow_flexion", "forearm_pronation"]):
        err = np.abs(cols[name] - truth.q[:, i])
        assert (err[800:] < 3 * cols[name + "_std"][800:]).all(), name
        assert np.degrees(err[900:]).max() < 1.0, name


@pytest.mark.parametrize("case", ["frozen", "dead gyro"])
def test_a_frozen_or_dead_sensor_is_missing_and_said(arm, arm_case, case, tmp_path):
    """The hand IMU of three repeats its last packet (both sensors), or its gyro reads
    zeros, from 10 s on while the arm moves: those readings are taken as missing."""
    rec, truth = arm_case
    rec = copy(rec)
    rec.gyro[1000:, 2] = 0.0 if case == "dead gyro" else rec.gyro[999, 2]
    if case == "frozen":
        rec.accel[1000:, 2] = rec.accel[999, 2]
    path = tmp_path / "rec.csv"
    rec.to_csv(path)
    out = tmp_path / "angles.csv"
    start = {j: float(truth.q[0, i]) for i, j in enumerate(arm.joint_names)}
    report = track_file(lt.Tracker(arm, initial_pose=start), path, out)
    # the repeats are missing: from row 1000 (row 999's packet again), or from row 1001
    # (the first zero is a reading like any other)
    which, t0 = ("gyro and accelerometer", "10.000") if case == "frozen" else ("gyro", "10.010")
    said = [w for w in report.warnings if w.startswith("IMU 'hand': its ")]
    stuck = (
        f"IMU 'hand': its {which} repeated one reading exactly, on all three axes, for more "
        f"than 0.25 s while the IMU moved (a frozen stream or a dead sensor), from t = {t0} "
        f"s: {2001 - int(float(t0) * 100)} rows taken as missing for it and flagged MISSING"
    )
    # with its gyro dead, the hand's accelerometer alone sees the wrist: said so
    alone = (
        "IMU 'hand': its gyro gave no reading in 1000 rows (from t = 10.010 s) while its "
        "accelerometer did, and it alone sees joints 'wrist_flexion', 'wrist_deviation': an "
        "accelerometer cannot tell a turn about gravity, so those angles may be far off there "
        "at a std too small to show it"
    )
    assert said == ([stuck, alone] if case == "dead gyro" else [stuck])
    cols = read_estimates_csv(out)
    flags = cols["flags"].astype(int)
    first = int(round(float(t0) * 100))
    assert (flags[first:] & Flag.MISSING).all() and not (flags[:first] & Flag.MISSING).any()
    # Measured: "frozen" all within 0.9 sigma (the wrist's std grows with what it lost);
    # before, the fit did not fit (5 restarts) and the wrist was 111 deg off at 128 sigma.
    # A dead gyro leaves the hand's accelerometer: 5 deg at most on the other joints.
    err = np.abs(np.column_stack([cols[n] for n in arm.joint_names]) - truth.q)
    std = np.column_stack([cols[n + "_std"] for n in arm.joint_names])
    if case == "frozen":
        assert (err < 3 * std).all()
        assert report.fit.verdict == "ok" and report.restarts == []
    else:  # (or within 3 sigma: the shoulder passes its gimbal lock, where its Euler
        # angles trade off at a std that says so)
        assert (err[:, :5] < np.maximum(np.radians(8.0), 3 * std[:, :5])).all()


def test_a_gyro_missing_in_the_file_leaves_the_accelerometer_alone_and_says_so(
    arm, arm_case, tmp_path
):
    """The hand's gyro columns empty from 15 s on (its accelerometer still reads), and the
    upper arm's gyro empty for 0.2 s only: the hand is said to see the wrist by its
    accelerometer alone; the brief gap and the shoulder (other IMUs see it) are not."""
    rec, truth = arm_case
    rec = copy(rec)
    rec.gyro[1500:, 2] = np.nan
    rec.gyro[500:520, 0] = np.nan
    rec.to_csv(tmp_path / "rec.csv")
    start = {j: float(truth.q[0, i]) for i, j in enumerate(arm.joint_names)}
    report = track_file(
        lt.Tracker(arm, initial_pose=start), tmp_path / "rec.csv", tmp_path / "angles.csv"
    )
    said = [w for w in report.warnings if "gyro gave no reading" in w]
    assert said == [
        "IMU 'hand': its gyro gave no reading in 501 rows (from t = 15.000 s) while its "
        "accelerometer did, and it alone sees joints 'wrist_flexion', 'wrist_deviation': an "
        "accelerometer cannot tell a turn about gravity, so those angles may be far off there "
        "at a std too small to show it"
    ]
    # the run is counted the same when the recording comes in chunks
    alone = fit.AccelerometerAlone(3)
    for lo, hi in ((0, 700), (700, 1600), (1600, 2001)):
        alone.add(rec.slice(lo, hi))
    assert alone.rows.tolist() == [0, 0, 501] and alone.first_time[2] == pytest.approx(15.0)


def test_readings_that_hold_still_are_not_frozen():
    """A noiseless limb at rest repeats its readings exactly; both sensors hold still, so
    nothing is taken as missing. A frozen run is found the same when the recording comes
    in chunks."""
    n = 400
    time = np.arange(n) / 100.0
    gyro = np.zeros((n, 1, 3))
    accel = np.tile([0.0, 0.0, 9.81], (n, 1, 1))
    rest = lt.Recording(time, ["a"], gyro, accel)
    found = fit.StuckReadings(1)
    assert not found.apply(rest.slice(0, n)).any() and found.warnings(["a"]) == []
    moving = lt.Recording(time, ["a"], gyro.copy(), accel.copy())
    moving.gyro[:] = [0.3, -0.2, 0.1]  # a constant nonzero rate, and gravity never turns
    whole = fit.StuckReadings(1).apply(moving.slice(0, n))
    assert not whole[0].any() and whole[1:].all()  # every repeat, from the run's start
    parts = fit.StuckReadings(1)
    halves = [parts.apply(moving.slice(0, 200)), parts.apply(moving.slice(200, n))]
    assert np.array_equal(np.concatenate(halves), whole)
    assert parts.rows.tolist() == [[n - 1, n - 1]]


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
                 "noise", "frozen", "fit.json"):  # fmt: skip
        assert case in section, case


# ---------------------------------------------------------------- per IMU: which sensor
@pytest.fixture(scope="module")
def two_imus():
    """The elbow with a second IMU on the forearm (tilted, off the axis), 20 s."""
    limb = lt.Limb(
        "elbow_forearm",
        imus={"wrist": "wrist_imu", "fore": ImuSite("forearm", (0, 0.03, 0.1), (0.3, 0, 0))},
    )
    truth = random_trajectory(limb, 20.0, 100.0, seed=31)
    return limb, imu_readings(limb, truth, NOISE, seed=32)


def test_a_noisier_imu_is_singled_out_and_the_other_fits(two_imus, tmp_path):
    """A loose strap: IMU 'fore' reads 5x noisier accelerometers than the filter is told.
    Its accelerometer stands out (NIS per axis 3.5, 9 % beyond 3 sigma); 'wrist' stays near
    1 or below (accel 0.34, 0.1 % beyond; gyro 1.2, 3 %: both IMUs' gyros see the rate
    that the noisy accelerometer pulls, 'fore' gyro reads the same), and the RMS
    innovations are the sensors' noise plus the prediction's error."""
    limb, rec = two_imus
    rec = copy(rec)
    rec.accel[:, 1] += np.random.default_rng(3).normal(0.0, 0.25, rec.accel[:, 1].shape)
    path = tmp_path / "rec.csv"
    rec.to_csv(path)
    report = track_file(lt.Tracker(limb, lt.FilterSettings(noise=NOISE)), path, tmp_path / "a.csv")
    s = report.fit
    assert s is not None and set(s.imus) == {"wrist", "fore"}
    wrist, fore = s.imus["wrist"], s.imus["fore"]
    for sensor in ("gyro", "accel"):
        assert 0.05 < wrist[sensor].mean_nis_per_axis < 1.5, (sensor, wrist[sensor])
        assert wrist[sensor].fraction_beyond_3_sigma < 0.05
        assert wrist[sensor].samples == 3 * len(rec)
    assert fore["accel"].mean_nis_per_axis > 8 * wrist["accel"].mean_nis_per_axis
    assert fore["accel"].mean_nis_per_axis > 2 * max(wrist["gyro"].mean_nis_per_axis, 1.0)
    assert fore["accel"].fraction_beyond_3_sigma > 20 * wrist["accel"].fraction_beyond_3_sigma
    assert fore["accel"].fraction_beyond_3_sigma > 0.05
    assert 0.25 < fore["accel"].rms_innovation < 0.4  # its noise, sqrt(0.05^2 + 0.25^2)
    assert 0.05 < wrist["accel"].rms_innovation < 0.15 and wrist["accel"].unit == "m/s^2"
    assert 0.005 < wrist["gyro"].rms_innovation < 0.05 and wrist["gyro"].unit == "rad/s"
    assert s.worst_imu == "fore" and s.verdict == "poor"
    assert "; worst IMU 'fore': accel NIS per axis 3" in report.warnings[-1]
    assert "    fore accel NIS per axis" in "\n".join(report.lines())
    assert "  fits worst: IMU 'fore'" in report.lines()
    data = json.loads(report.fit_json.read_text())
    assert data["worst_imu"] == "fore" and data["partial"] is False and data["stopped"] is None
    accel = data["imus"]["fore"]["accel"]
    assert accel["mean_nis_per_axis"] == pytest.approx(fore["accel"].mean_nis_per_axis)
    assert len(accel["axis_mean_nis"]) == 3 and accel["unit"] == "m/s^2"
    assert set(accel) >= {"fraction_beyond_3_sigma", "rms_innovation", "samples"}


def test_swapped_accelerometer_axes_on_one_imu_name_that_imu(two_imus):
    """The check before the run refuses this swap; past it (--no-fit-check), the summary
    still says which IMU and which sensor: 'fore' accelerometer NIS per axis 12 (x 17,
    y 20) with the fixed root's accelerometer noise of 2 m/s^2, the others 0.06-0.14."""
    limb, rec = two_imus
    rec = copy(rec)
    rec.accel[:, 1, [0, 1]] = rec.accel[:, 1, [1, 0]]
    tracker = lt.Tracker(limb)
    est = tracker.track(rec)
    acc = fit.FitAccumulator(limb.imu_names)
    acc.add(est, np.isfinite(rec.measurements(limb.imu_names)).sum(axis=1))
    s = acc.summary(len(tracker.restarts))
    assert s.worst_imu == "fore" and s.verdict != "ok"
    bad = s.imus["fore"]["accel"].mean_nis_per_axis
    assert bad > 8
    assert all(bad > 20 * s.imus["wrist"][k].mean_nis_per_axis for k in ("gyro", "accel"))
    x, y, z = s.imus["fore"]["accel"].axis_mean_nis
    assert min(x, y) > 10 * z  # the swapped axes, not the third
    assert (s.brief() or "").startswith("fits the model poorly: NIS per channel median")
    assert "worst IMU 'fore': accel NIS per axis" in (s.brief() or "")


def test_rms_innovation_matches_the_readings_minus_the_predicted_readings(two_imus):
    """The compiled sums against an independent computation: z - h(predicted mean), per
    sensor, over every row (the filter's z_hat is the sigma points' mean, close to it)."""
    limb, rec = two_imus
    tracker = lt.Tracker(limb, lt.FilterSettings(noise=NOISE))
    tracker.record = True
    est = tracker.track(rec)
    from limbtrack.process import predict_mean

    xs, ch = tracker.last_out["x"], tracker.model.chain
    xp = np.empty_like(xs)  # each row's prediction from the one before, as the filter made it
    for k in range(1, len(xs)):
        dt = rec.time[k] - rec.time[k - 1]
        predict_mean(ch.kind, ch.iq, ch.iv, tracker._layout_c, tracker._pp, xs[k - 1], dt, xp[k])
    Z = rec.measurements(limb.imu_names)
    y = Z[1:] - np.array([tracker.predict_measurement(x) for x in xp[1:]])
    acc = fit.FitAccumulator(limb.imu_names)
    acc.add(est, np.full(len(est), 12))
    imus, _ = acc.per_imu()
    for k, name in enumerate(limb.imu_names):
        for j, sensor in enumerate(("gyro", "accel")):
            cols = y[:, 6 * k + 3 * j : 6 * k + 3 * j + 3]
            rms = float(np.sqrt(np.mean(cols**2)))
            assert imus[name][sensor].rms_innovation == pytest.approx(rms, rel=0.05), (name, sensor)


# ---------------------------------------------------------------- early stop: partial summary
def _partial(path):
    data = json.loads(path.read_text())
    assert data["partial"] is True, data
    return data


def test_a_bad_row_mid_file_leaves_a_partial_summary(elbow_case, elbow_tracker, tmp_path):
    rec = copy(elbow_case[0])
    rec.time[1500] = rec.time[1499]  # data row 1501 goes back in time
    path = tmp_path / "bad.csv"
    rec.to_csv(path)
    with pytest.raises(RecordingError, match="data row 1501") as info:
        track_file(elbow_tracker, path, tmp_path / "a.csv", chunk_rows=1000)
    data = _partial(tmp_path / "a.fit.json")
    written = len(read_estimates_csv(tmp_path / "a.csv")["time"])
    assert data["rows"] == data["updated_rows"] == 1500 == written
    assert "time stamps must increase strictly; data row 1501" in data["stopped"]
    assert data["verdict"] == "ok" and data["imus"]["wrist"]["gyro"]["samples"] == 3 * 1500
    if sys.version_info >= (3, 11):
        note, summary = info.value.__notes__[0], tmp_path / "a.fit.json"
        assert note.endswith(f"1500 rows tracked before the run stopped (partial; ok): {summary}")
    res = cli_track(path, tmp_path / "b.csv")
    assert res.returncode == 1 and "Traceback" not in res.stderr, res.stderr
    assert "limbtrack: error: " in res.stderr and "data row 1501" in res.stderr
    assert _partial(tmp_path / "b.fit.json")["rows"] == 1500
    if sys.version_info >= (3, 11):
        assert "limbtrack: fit summary of the 1500 rows tracked before the run" in res.stderr


def test_an_interrupt_leaves_a_partial_summary(elbow_case, tmp_path, monkeypatch, capsys):
    """Ctrl-C during the third chunk: the two chunks written are summarised, in the API
    and through the command line (exit 130, no traceback)."""
    from limbtrack import cli, pipeline

    rec = elbow_case[0]
    path = tmp_path / "rec.csv"
    rec.to_csv(path)
    real = lt.Tracker.process
    calls = []

    depth = []

    def interrupted_third(self, *args, **kwargs):
        if depth:  # the probes a first chunk runs (its start, its mounting) are not chunks
            return real(self, *args, **kwargs)
        calls.append(1)
        if len(calls) % 10 == 3:
            raise KeyboardInterrupt
        depth.append(1)
        try:
            return real(self, *args, **kwargs)
        finally:
            depth.pop()

    monkeypatch.setattr(lt.Tracker, "process", interrupted_third)
    with pytest.raises(KeyboardInterrupt):
        track_file(lt.Tracker(lt.Limb("elbow_forearm", imus={"wrist": "wrist_imu"})), path,
                   tmp_path / "a.csv", chunk_rows=500)  # fmt: skip
    data = _partial(tmp_path / "a.fit.json")
    assert data["rows"] == 1000 == len(read_estimates_csv(tmp_path / "a.csv")["time"])
    assert data["stopped"] == "interrupted (Ctrl-C)"
    # the command line: the same, chunks of 500 rows
    calls.clear()
    chunked = pipeline.iter_recording_csv
    monkeypatch.setattr(
        pipeline, "iter_recording_csv", lambda p, names, rows, rate: chunked(p, names, 500, rate)
    )
    code = cli.main(["track", str(path), "--urdf", "elbow_forearm", "--imu", "wrist=wrist_imu",
                     "--out", str(tmp_path / "b.csv")])  # fmt: skip
    err = capsys.readouterr().err
    assert code == 130 and "interrupted; rows written so far are kept" in err, err
    assert _partial(tmp_path / "b.fit.json")["rows"] == 1000
    if sys.version_info >= (3, 11):
        assert "limbtrack: fit summary of the 1000 rows tracked before the run stopped" in err


def test_a_failed_write_leaves_a_partial_summary(elbow_case, elbow_tracker, tmp_path, monkeypatch):
    """A full disk on the second chunk of estimates: the summary covers the rows written;
    when the summary cannot be written either, the write error is still the one raised."""
    from limbtrack.errors import OutputError
    from limbtrack.io import EstimatesWriter

    path = tmp_path / "rec.csv"
    elbow_case[0].to_csv(path)
    real = EstimatesWriter.write

    def full_after_one(self, *args):
        if self.rows:
            raise OutputError(f"cannot write estimates to {self.path}: No space left on device")
        return real(self, *args)

    monkeypatch.setattr(EstimatesWriter, "write", full_after_one)
    with pytest.raises(OutputError, match="No space left"):
        track_file(elbow_tracker, path, tmp_path / "a.csv", chunk_rows=700)
    data = _partial(tmp_path / "a.fit.json")
    assert data["rows"] == 700 and "No space left on device" in data["stopped"]

    def no_space(self, p):
        raise OSError(28, "No space left on device", str(p))

    monkeypatch.setattr(fit.FitSummary, "write_json", no_space)
    with pytest.raises(OutputError, match="No space left") as info:
        track_file(elbow_tracker, path, tmp_path / "b.csv", chunk_rows=700)
    assert not (tmp_path / "b.fit.json").exists()
    if sys.version_info >= (3, 11):
        assert "the partial fit summary could not be written to" in info.value.__notes__[0]


def test_the_summary_never_overwrites_the_recording(elbow_case, elbow_tracker, tmp_path):
    from limbtrack.errors import OutputError

    path = tmp_path / "angles.fit.json"  # a recording named like the summary of angles.csv
    elbow_case[0].to_csv(path)
    before = path.read_bytes()
    with pytest.raises(OutputError, match="is the recording itself"):
        track_file(elbow_tracker, path, tmp_path / "angles.csv")
    assert path.read_bytes() == before and not (tmp_path / "angles.csv").exists()
