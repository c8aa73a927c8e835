"""File in, file out: units, saturation, gaps, bad rows, interrupted runs, bounded memory."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
import tracemalloc

import numpy as np
import pytest
from conftest import rmse_deg

from limbtrack.errors import OutputError, RecordingError
from limbtrack.io import read_estimates_csv
from limbtrack.measurement import SensorNoise
from limbtrack.pipeline import InputOptions, track_file
from limbtrack.simulate import imu_readings, random_trajectory
from limbtrack.tracker import FilterSettings, Flag, Tracker


def _run(*args):
    return subprocess.run(
        [sys.executable, "-m", "limbtrack", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=300,
    )


@pytest.fixture(scope="module")
def truth_and_csv(tmp_path_factory, elbow):
    truth = random_trajectory(elbow, 20.0, 100.0, seed=41)
    rec = imu_readings(elbow, truth, SensorNoise(0.01, 0.05), seed=42)
    path = tmp_path_factory.mktemp("p") / "rec.csv"
    rec.to_csv(path)
    return truth, rec, path


def _angles(path):
    cols = read_estimates_csv(path)
    return cols, np.column_stack([cols["elbow_flexion"], cols["forearm_pronation"]])


def test_gyro_in_degrees_is_refused_with_the_fix_and_accepted_with_it(tmp_path, truth_and_csv):
    truth, rec, _ = truth_and_csv
    deg = rec.slice(0, len(rec))
    deg.gyro = np.degrees(deg.gyro)
    deg.to_csv(tmp_path / "deg.csv")
    res = _run(
        "track",
        tmp_path / "deg.csv",
        "--urdf",
        "elbow_forearm",
        "--imu",
        "wrist=wrist_imu",
        "--out",
        tmp_path / "e.csv",
    )
    assert (
        res.returncode == 1
        and "probably in deg/s" in res.stderr
        and "--gyro-unit deg/s" in res.stderr
    )
    res = _run(
        "track",
        tmp_path / "deg.csv",
        "--urdf",
        "elbow_forearm",
        "--imu",
        "wrist=wrist_imu",
        "--gyro-unit",
        "deg/s",
        "--out",
        tmp_path / "e.csv",
    )
    assert res.returncode == 0, res.stderr
    assert np.all(rmse_deg(_angles(tmp_path / "e.csv")[1], truth.theta, skip=100) < 0.5)


def test_accelerometer_in_g_is_refused_with_the_fix(tmp_path, truth_and_csv):
    _, rec, _ = truth_and_csv
    g = rec.slice(0, len(rec))
    g.accel = g.accel / 9.80665
    g.to_csv(tmp_path / "g.csv")
    res = _run(
        "track",
        tmp_path / "g.csv",
        "--urdf",
        "elbow_forearm",
        "--imu",
        "wrist=wrist_imu",
        "--out",
        tmp_path / "e.csv",
    )
    assert (
        res.returncode == 1
        and "it is in g, not m/s^2" in res.stderr
        and "--accel-unit g" in res.stderr
    )
    res = _run(
        "track",
        tmp_path / "g.csv",
        "--urdf",
        "elbow_forearm",
        "--imu",
        "wrist=wrist_imu",
        "--accel-unit",
        "g",
        "--out",
        tmp_path / "e.csv",
    )
    assert res.returncode == 0, res.stderr


def test_missing_rows_are_written_and_flagged(tmp_path, elbow, truth_and_csv):
    truth, rec, _ = truth_and_csv
    bad = rec.slice(0, len(rec))
    bad.gyro[500:520] = np.nan
    bad.accel[500:520] = np.nan
    bad.to_csv(tmp_path / "nan.csv")
    report = track_file(Tracker(elbow), tmp_path / "nan.csv", tmp_path / "e.csv")
    cols, angle = _angles(tmp_path / "e.csv")
    assert len(cols["time"]) == len(rec) == report.rows
    flags = cols["flags"].astype(int)
    assert np.all(flags[500:520] & Flag.PREDICT_ONLY) and not np.any(
        flags[600:700] & Flag.PREDICT_ONLY
    )
    assert report.flag_counts["PREDICT_ONLY"] == 20
    assert np.all(np.isfinite(angle)) and np.all(rmse_deg(angle, truth.theta, skip=100) < 1.0)


def test_saturated_samples_are_flagged_and_left_out(tmp_path, elbow, truth_and_csv):
    truth, rec, _ = truth_and_csv
    clipped = rec.slice(0, len(rec))
    limit = 0.6 * np.abs(clipped.gyro).max()
    clipped.gyro = np.clip(clipped.gyro, -limit, limit)
    clipped.to_csv(tmp_path / "sat.csv")
    plain = track_file(
        Tracker(elbow),
        tmp_path / "sat.csv",
        tmp_path / "plain.csv",
        options=InputOptions(check_units=True),
    )
    ranged = track_file(
        Tracker(elbow),
        tmp_path / "sat.csv",
        tmp_path / "ranged.csv",
        options=InputOptions(gyro_range=limit),
    )
    assert ranged.flag_counts["SATURATED"] > 0 and plain.flag_counts["SATURATED"] == 0
    err_plain = rmse_deg(_angles(tmp_path / "plain.csv")[1], truth.theta, skip=100)
    err_ranged = rmse_deg(_angles(tmp_path / "ranged.csv")[1], truth.theta, skip=100)
    assert err_ranged.max() < err_plain.max()
    assert err_ranged.max() < 1.0


@pytest.mark.parametrize(
    ("spoil", "message"),
    [
        ("time", "time stamps must increase strictly; data row 1501 has time"),
        ("cell", "data row 1501, column 3: 'oops' is not a number"),
    ],
)
def test_a_bad_row_is_named_after_every_row_before_it_is_written(
    tmp_path, elbow, truth_and_csv, spoil, message
):
    """The bad row sits in the middle of the second chunk: its first 500 rows are kept too."""
    _, rec, _ = truth_and_csv
    bad = rec.slice(0, len(rec))
    if spoil == "time":
        bad.time[1500] = bad.time[1499]
    bad.to_csv(tmp_path / "bad.csv")
    if spoil == "cell":
        lines = (tmp_path / "bad.csv").read_text().splitlines()
        cells = lines[1501].split(",")
        cells[2] = "oops"
        lines[1501] = ",".join(cells)
        (tmp_path / "bad.csv").write_text("\n".join(lines) + "\n")
    with pytest.raises(RecordingError, match=message):
        track_file(Tracker(elbow), tmp_path / "bad.csv", tmp_path / "e.csv", chunk_rows=1000)
    cols, _ = _angles(tmp_path / "e.csv")
    assert len(cols["time"]) == 1500  # every row before the bad one
    assert np.allclose(cols["time"], rec.time[:1500], atol=1e-6)
    res = _run(
        "track",
        tmp_path / "bad.csv",
        "--urdf",
        "elbow_forearm",
        "--imu",
        "wrist=wrist_imu",
        "--out",
        tmp_path / "e2.csv",
    )
    assert res.returncode == 1 and message in res.stderr and "Traceback" not in res.stderr
    assert "line 1502 of the file" in res.stderr
    assert len(_angles(tmp_path / "e2.csv")[0]["time"]) == 1500  # one 20000-row chunk


def test_progress_bar_on_request(tmp_path, elbow, truth_and_csv, capsys):
    _, rec, path = truth_and_csv
    track_file(Tracker(elbow), path, tmp_path / "e.csv", chunk_rows=500, progress=True)
    err = capsys.readouterr().err
    assert "100%" in err and f"{len(rec)}/{len(rec)}" in err
    track_file(Tracker(elbow), path, tmp_path / "e.csv", chunk_rows=500)  # not a terminal
    assert capsys.readouterr().err == ""


def test_output_that_is_the_recording_by_identity_is_refused(tmp_path, elbow, truth_and_csv):
    """A hard link or a symbolic link to the recording is the recording: never written."""
    _, _, path = truth_and_csv
    before = path.read_bytes()
    (tmp_path / "hard.csv").hardlink_to(path)
    (tmp_path / "soft.csv").symlink_to(path)
    for out in (tmp_path / "hard.csv", tmp_path / "soft.csv", path):
        with pytest.raises(OutputError, match=r"is the recording .*choose another file"):
            track_file(Tracker(elbow), path, out)
        res = _run(
            "track", path, "--urdf", "elbow_forearm", "--imu", "wrist=wrist_imu", "--out", out
        )
        assert res.returncode == 1 and "Traceback" not in res.stderr
        assert (
            res.stderr.startswith("limbtrack: error: output ") and "is the recording" in res.stderr
        )
    assert path.read_bytes() == before


def test_outlier_is_rejected_by_the_gate(tmp_path, elbow, truth_and_csv):
    truth, rec, _ = truth_and_csv
    spiky = rec.slice(0, len(rec))
    spiky.accel[[300, 900, 1400], 0, 1] += 60.0
    est = Tracker(elbow).track(spiky)
    assert all(est.flags[k] & Flag.OUTLIER for k in (300, 900, 1400))
    assert np.count_nonzero(est.flags & Flag.OUTLIER) <= 6
    assert np.all(rmse_deg(est.angle, truth.theta, skip=100) < 0.5)


def test_divergence_is_detected_restarted_and_reported(tmp_path, elbow, truth_and_csv):
    """Readings of another motion spliced in, jumping 70 deg: the filter restarts, not locks out."""
    truth, rec, _ = truth_and_csv
    assert truth.theta[1000, 0] < 0.0
    other_truth = random_trajectory(
        elbow, 10.0, 100.0, seed=77, start={"elbow_flexion": 0.7, "forearm_pronation": 1.1}
    )
    other = imu_readings(elbow, other_truth, SensorNoise(0.01, 0.05), seed=78)
    spliced = rec.slice(0, len(rec))
    spliced.gyro[1000:] = other.gyro[: len(rec) - 1000]
    spliced.accel[1000:] = other.accel[: len(rec) - 1000]
    spliced.to_csv(tmp_path / "splice.csv")
    tracker = Tracker(elbow, FilterSettings(noise=SensorNoise(0.01, 0.05)))  # the data's noise
    report = track_file(tracker, tmp_path / "splice.csv", tmp_path / "e.csv")
    assert report.restarts and 1000 <= report.restarts[0][0] < 1100
    assert "diverging" in report.restarts[0][1]
    assert any("filter restarted at row" in line for line in report.lines())
    cols, angle = _angles(tmp_path / "e.csv")
    assert cols["flags"].astype(int)[report.restarts[0][0]] & Flag.REINITIALIZED
    assert np.all(rmse_deg(angle[1300:], other_truth.theta[300 : len(rec) - 1000]) < 1.0)


def test_smoothing_lowers_the_error(tmp_path, elbow):
    noise = SensorNoise(0.05, 0.3)
    truth = random_trajectory(elbow, 30.0, 100.0, seed=51)
    rec = imu_readings(elbow, truth, noise, seed=52)
    rec.to_csv(tmp_path / "noisy.csv")
    settings = FilterSettings(noise=noise)
    track_file(Tracker(elbow, settings), tmp_path / "noisy.csv", tmp_path / "f.csv")
    track_file(Tracker(elbow, settings), tmp_path / "noisy.csv", tmp_path / "s.csv", smooth=True)
    filtered = rmse_deg(_angles(tmp_path / "f.csv")[1], truth.theta, skip=100)
    smoothed = rmse_deg(_angles(tmp_path / "s.csv")[1], truth.theta, skip=100)
    print("filtered", filtered, "smoothed", smoothed)
    assert np.all(smoothed < 0.9 * filtered)


def test_interrupted_run_leaves_a_valid_partial_file(tmp_path, elbow):
    # long enough that the run is still going when the interrupt comes (the filter does
    # 100 k rows a second): 2000 s, 200 k rows
    truth = random_trajectory(elbow, 2000.0, 100.0, seed=61)
    imu_readings(elbow, truth, SensorNoise(0.01, 0.05), seed=62).to_csv(tmp_path / "long.csv")
    out = tmp_path / "partial.csv"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "limbtrack",
            "track",
            str(tmp_path / "long.csv"),
            "--urdf",
            "elbow_forearm",
            "--imu",
            "wrist=wrist_imu",
            "--no-zupt",
            "--out",
            str(out),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.time() + 120
    while time.time() < deadline and (not out.exists() or out.stat().st_size < 200_000):
        time.sleep(0.2)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and "rows written so far are kept" in err, err
    cols = read_estimates_csv(out)
    rows = len(cols["time"])
    assert 0 < rows < len(truth.time) and rows % 20000 == 0
    assert np.all(np.isfinite(cols["elbow_flexion"]))


def test_streaming_memory_does_not_grow_with_the_recording(tmp_path, elbow):
    """Peak traced memory of a 4x longer recording stays within 25 % of the short one's."""
    truth = random_trajectory(elbow, 2000.0, 100.0, seed=71)
    rec = imu_readings(elbow, truth, SensorNoise(0.01, 0.05), seed=72)
    rec.slice(0, 50_000).to_csv(tmp_path / "short.csv")
    rec.to_csv(tmp_path / "long.csv")
    del rec, truth
    peaks = []
    for name in ("short.csv", "long.csv"):
        tracker = Tracker(elbow)
        tracemalloc.start()
        track_file(tracker, tmp_path / name, tmp_path / "e.csv", chunk_rows=10_000)
        peaks.append(tracemalloc.get_traced_memory()[1])
        tracemalloc.stop()
    print("peak traced memory [MB]: short", peaks[0] / 1e6, "long (4x)", peaks[1] / 1e6)
    assert peaks[1] < 1.25 * peaks[0]


def test_time_in_milliseconds_is_refused_with_the_fix(tmp_path, truth_and_csv):
    _, rec, _ = truth_and_csv
    ms = rec.slice(0, len(rec))
    ms.time = ms.time * 1000.0
    ms.to_csv(tmp_path / "ms.csv")
    res = _run(
        "track",
        tmp_path / "ms.csv",
        "--urdf",
        "elbow_forearm",
        "--imu",
        "wrist=wrist_imu",
        "--out",
        tmp_path / "e.csv",
    )
    assert res.returncode == 1 and "looks like milliseconds, not seconds" in res.stderr


def test_a_genuine_2_hz_recording_is_not_taken_for_milliseconds(tmp_path, elbow):
    """The time unit is judged by the readings: at 2 Hz the gyros and the accelerometer agree
    on how far gravity turned; the same readings with stamps in ms or us do not."""
    from limbtrack.checks import check_units, time_unit_problem

    truth = random_trajectory(elbow, 60.0, 2.0, seed=3)
    rec = imu_readings(elbow, truth, SensorNoise(0.01, 0.05), seed=4)
    assert np.median(np.diff(rec.time)) == pytest.approx(0.5)
    check_units(rec)  # does not raise
    for scale, unit in ((1e3, "microseconds"), (1e6, "microseconds")):
        scaled = rec.slice(0, len(rec))
        scaled.time = scaled.time * scale
        assert f"looks like {unit}, not seconds" in time_unit_problem(scaled)
    # 1 kHz in ms (steps of exactly 1) with the limb at rest: whole-number steps decide
    n = 3000
    rng = np.random.default_rng(0)
    still = rec.slice(0, 1)
    still.time = np.arange(n, dtype=float)
    still.gyro = rng.normal(0, 0.003, (n, 1, 3))
    still.accel = rec.accel[:1] + rng.normal(0, 0.05, (n, 1, 3))
    assert "whole-number steps): it looks like milliseconds" in time_unit_problem(still)
    still.time = 0.5 * np.arange(n)  # 2 Hz in seconds at rest: passes
    assert time_unit_problem(still) is None


def test_rows_before_the_readings_begin_are_left_out(tmp_path, elbow, truth_and_csv):
    """A logger that stamps rows before its sensors deliver: the tracking starts at the first
    reading (it could not start from rows without one), and the summary says so."""
    truth, rec, _ = truth_and_csv
    late = rec.slice(0, len(rec))
    late.gyro[:5] = np.nan
    late.accel[:5] = np.nan
    late.to_csv(tmp_path / "late.csv")
    report = track_file(Tracker(elbow), tmp_path / "late.csv", tmp_path / "e.csv")
    cols, angle = _angles(tmp_path / "e.csv")
    assert report.skipped_rows == 5 and "5 rows before the first reading left out" in "\n".join(
        report.lines()
    )
    assert np.allclose(cols["time"], rec.time[5:], atol=1e-6)
    assert np.all(rmse_deg(angle, truth.theta[5:], skip=100) < 1.0)
    late.gyro[:] = np.nan
    late.accel[:] = np.nan
    late.to_csv(tmp_path / "none.csv")
    with pytest.raises(
        RecordingError, match=r"none.csv has no readings: .* empty in all 2001 rows"
    ):
        track_file(Tracker(elbow), tmp_path / "none.csv", tmp_path / "e2.csv")
