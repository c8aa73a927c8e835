"""Fast refusals and clear messages: a --rate the readings refute, --initial given in
degrees, missing options and bad values named by their option with plain numbers, one
'limbtrack: error:' line of at most about 200 characters first, exit status 1; no library
warning on the terminal; and every chain with one tracked joint in track, plan, view and
osim."""

from __future__ import annotations

import re
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import run_cli as run

from limbtrack.errors import RecordingError
from limbtrack.io import Recording
from limbtrack.limb import Limb
from limbtrack.measurement import SensorNoise
from limbtrack.rate_check import check_rate, suggested_rate
from limbtrack.simulate import imu_readings, random_trajectory

ELBOW = ["--urdf", "elbow_forearm", "--imu", "wrist=wrist_imu"]


def refusal(res: subprocess.CompletedProcess) -> list[str]:
    """The lines of a refusal: exit 1, every line limbtrack's, the first one 'limbtrack:
    error:' and at most about 200 characters, no traceback, no usage dump."""
    assert res.returncode == 1, (res.stdout, res.stderr)
    lines = res.stderr.strip().splitlines()
    assert lines[0].startswith("limbtrack: error: "), res.stderr
    assert all(line.startswith("limbtrack:") for line in lines), res.stderr
    assert len(lines[0]) <= 200, lines[0]
    assert "usage:" not in res.stderr and "Traceback" not in res.stderr
    return lines


@pytest.fixture(scope="module")
def folder(tmp_path_factory, elbow_recording) -> Path:
    rec, _ = elbow_recording
    path = tmp_path_factory.mktemp("refusals")
    rec.slice(0, 1500).to_csv(path / "rec.csv")
    lines = (path / "rec.csv").read_text().splitlines()
    (path / "no_time.csv").write_text("\n".join(line.split(",", 1)[1] for line in lines) + "\n")
    flipped = rec.slice(0, 1500)
    flipped.accel *= -1
    flipped.to_csv(path / "flipped.csv")
    huge = rec.slice(0, 1500)
    huge.accel[100:103, 0, 0] = 1e300
    huge.to_csv(path / "huge.csv")
    return path


# ---------------------------------------------------------------------- --rate
def test_a_rate_the_readings_refute_is_refused_at_once_with_the_rate_they_suggest(folder):
    start = time.perf_counter()
    res = run("track", "no_time.csv", *ELBOW, "--rate", "200", "--out", "e.csv", cwd=folder)
    seconds = time.perf_counter() - start
    (line,) = refusal(res)
    assert "no_time.csv: --rate 200 Hz does not fit the readings: the gyros and the " in line
    # the true 100 Hz, within its estimate, and the usual rate near it
    assert re.search(
        r"accelerometers agree at about (9\d|1[01]\d)(\.\d)? Hz \(perhaps 100 Hz\)", line
    )
    assert not (folder / "e.csv").exists()
    print(f"\nrefused after {seconds:.1f} s (interpreter, imports and tracker included)")
    assert seconds < 60  # before tracking: the run itself takes far longer on a busy machine
    res = run("track", "no_time.csv", *ELBOW, "--rate", "200", "--no-unit-check",
              "--out", "e.csv", cwd=folder)  # fmt: skip
    assert res.returncode == 0, res.stderr  # the check can be turned off


def test_the_true_rate_and_rates_nearby_pass(elbow_recording):
    rec, _ = elbow_recording
    for rate in (100.0, 80.0, 125.0):
        scaled = Recording(np.arange(len(rec)) / rate, rec.imu_names, rec.gyro, rec.accel, "sim")
        check_rate(scaled, rate)
    twice = Recording(np.arange(len(rec)) / 200.0, rec.imu_names, rec.gyro, rec.accel, "sim")
    assert suggested_rate(twice, 200.0) == pytest.approx(100.0, rel=0.1)
    with pytest.raises(RecordingError, match=r"sim: --rate 200 Hz does not fit the readings"):
        check_rate(twice, 200.0)


def test_the_rate_of_real_recordings(shared_data):
    """RING's five real IMUs at their 40 Hz, rigid and on foam: the true rate passes, twice
    and half of it are refused with about 40 Hz."""
    from limbtrack.ring import load_ring

    for mounting in ("rigid", "nonrigid"):
        rec = load_ring(shared_data, mounting=mounting).recording.slice(0, 4000)
        check_rate(rec, 40.0)
        for wrong in (80.0, 20.0):
            timed = Recording(np.arange(len(rec)) / wrong, rec.imu_names, rec.gyro, rec.accel, "r")
            with pytest.raises(RecordingError, match=r"agree at about (3[4-9]|4[0-6])\.?\d* Hz"):
                check_rate(timed, wrong)


def test_a_rate_without_evidence_is_taken_as_stated():
    """A limb at rest: no IMU's gyro explains anything; the rate cannot be judged."""
    n = 500
    still = Recording(np.arange(n) / 50.0, ["w"], np.zeros((n, 1, 3)),
                      np.tile([0.0, 0.0, 9.81], (n, 1, 1)), "still")  # fmt: skip
    assert suggested_rate(still, 50.0) is None
    check_rate(still, 50.0)


@pytest.mark.parametrize("value", ["0", "-5", "nan", "1e9", "abc"])
def test_a_bad_rate_is_named_by_its_option_with_plain_numbers(folder, value):
    (line,) = refusal(run("track", "no_time.csv", *ELBOW, "--rate", value, "--out", "e.csv",
                          cwd=folder))  # fmt: skip
    assert line == (
        f"limbtrack: error: track: argument --rate: expected a sampling rate above 0 "
        f"and at most 1000000 Hz, got '{value}' (see 'limbtrack track --help')"
    )


# ---------------------------------------------------------------------- other options
def test_initial_angles_in_degrees_are_named_as_such(folder):
    (line,) = refusal(
        run(
            "track",
            "rec.csv",
            *ELBOW,
            "--initial",
            "elbow_flexion=60,forearm_pronation=-30",
            "--out",
            "e.csv",
            cwd=folder,
        )  # fmt: skip
    )
    assert line == (
        "limbtrack: error: --initial elbow_flexion=60 is outside elbow_flexion's limits "
        "[-1.571, 0.9599] rad; were they degrees? --initial takes radians (60 deg is 1.047 rad)"
    )


def test_a_missing_option_is_one_line_naming_it(folder):
    (line,) = refusal(run("track", "rec.csv", "--urdf", "elbow_forearm", "--out", "e.csv",
                          cwd=folder))  # fmt: skip
    assert line == ("limbtrack: error: track: missing --imu (see 'limbtrack track --help')")
    (line,) = refusal(run("track", "rec.csv", cwd=folder))
    assert "missing --out, --urdf, --imu" in line
    (line,) = refusal(run("frobnicate", cwd=folder))
    assert "argument COMMAND: invalid choice: 'frobnicate'" in line


def test_gravity_and_seed_are_named_with_plain_numbers(folder):
    (line,) = refusal(run("track", "rec.csv", *ELBOW, "--gravity", "0,0,0", "--out", "e.csv",
                          cwd=folder))  # fmt: skip
    assert line == (
        "limbtrack: error: --gravity 0,0,0 has magnitude 0 m/s^2; give gravity in m/s^2, "
        "about 9.81 (0,0,-9.81 for the shipped models)"
    )
    assert "np.float64" not in line
    (line,) = refusal(run("demo", "--seed", "-1", "--out", "d", cwd=folder))
    assert "argument --seed: expected a whole number, 0 or more, got '-1'" in line
    (line,) = refusal(run("view", "x.csv", "--urdf", "arm", "--port", "70000", cwd=folder))
    assert "argument --port: expected a whole number from 0 to 65535, got '70000'" in line
    (line,) = refusal(run("track", "rec.csv", *ELBOW, "--limit-margin", "-1", "--out", "e.csv",
                          cwd=folder))  # fmt: skip
    assert "argument --limit-margin: expected a number, 0 or more, got '-1'" in line


def test_long_refusals_say_what_is_wrong_first(folder):
    """The refusals of a flipped accelerometer and of an upward gravity (305 and 342
    characters on one line before): the first line at most 200, the rest below it."""
    lines = refusal(run("track", "flipped.csv", *ELBOW, "--out", "e.csv", cwd=folder))
    assert "no pose of the limb explains the accelerometers" in lines[0]
    assert any("the accelerometer sign is flipped" in line for line in lines)
    lines = refusal(run("track", "rec.csv", *ELBOW, "--gravity", "0,0,9.81", "--out", "e.csv",
                        cwd=folder))  # fmt: skip
    assert "no pose of the limb explains the accelerometers" in lines[0]
    assert any("the gravity you gave (--gravity) points up" in line for line in lines)
    assert len(lines) == 2 and lines[1].startswith("limbtrack:   ")


def test_no_library_warning_reaches_the_terminal(folder):
    res = run("track", "huge.csv", *ELBOW, "--out", "huge_est.csv", cwd=folder)
    assert res.returncode == 0, res.stderr
    assert "Warning" not in res.stderr and "overflow" not in res.stderr, res.stderr
    assert all(line.startswith("limbtrack:") for line in res.stderr.splitlines()), res.stderr
    assert "rows flagged SATURATED" in res.stdout  # limbtrack says it, in its own words


def test_batch_shows_no_dask_or_numpy_lines(folder):
    res = run("batch", "rec.csv", "huge.csv", *ELBOW, "--out-dir", "batch", "--workers", "2",
              cwd=folder, timeout=600)  # fmt: skip
    assert res.returncode == 0, res.stderr
    for line in res.stderr.splitlines():
        assert line.startswith(("[", "limbtrack:")), res.stderr
    assert "2 of 2 recordings tracked" in res.stdout


# ---------------------------------------------------------------------- one joint
ONE_HINGE = """<robot name="one">
  <link name="base"/>
  <joint name="hinge" type="revolute"><parent link="base"/><child link="arm"/>
    <axis xyz="0 1 0"/><limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
  <link name="arm"/>
  <joint name="imu_fixed" type="fixed"><parent link="arm"/><child link="arm_imu"/>
    <origin xyz="0.2 0 0" rpy="0 0 0"/></joint>
  <link name="arm_imu"/>
</robot>"""


@pytest.fixture(scope="module")
def one_hinge(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("one")
    (path / "one.urdf").write_text(ONE_HINGE)
    limb = Limb(ONE_HINGE, imus={"s": "arm_imu"})
    truth = random_trajectory(limb, 10.0, 100.0, seed=2)
    imu_readings(limb, truth, SensorNoise(0.01, 0.05), seed=3).to_csv(path / "rec.csv")
    return path


def test_a_single_joint_chain_in_track_plan_view_and_osim(one_hinge):
    one = ["--urdf", "one.urdf"]
    res = run("track", "rec.csv", *one, "--imu", "s=arm_imu", "--out", "e.csv", cwd=one_hinge)
    assert res.returncode == 0, res.stderr
    assert "wrote 1001 rows" in res.stdout
    res = run("plan", *one, "--candidate", "s=arm_imu", "--duration", "5", "--motions", "1",
              cwd=one_hinge)  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert "hinge" in res.stdout
    res = run("osim", *one, "--imu", "s=arm_imu", "--motion", "e.csv", "--out", "one.osim",
              cwd=one_hinge)  # fmt: skip
    assert res.returncode == 0, res.stderr
    pytest.importorskip("viser", reason='pip install "limbtrack[view]"')
    res = run("view", "e.csv", *one, "--save", "r.html", cwd=one_hinge)
    assert res.returncode == 0, res.stderr


def test_one_tracked_joint_of_a_longer_chain(folder):
    res = run("track", "rec.csv", *ELBOW, "--joints", "elbow_flexion", "--out", "one.csv",
              "--no-fit-check", cwd=folder)  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert (folder / "one.csv").read_text().splitlines()[0] == (
        "time,elbow_flexion,elbow_flexion_std,flags"
    )
    res = run("plan", "--urdf", "elbow_forearm", "--candidate", "w=wrist_imu", "--joints",
              "elbow_flexion", "--duration", "5", "--motions", "1", cwd=folder)  # fmt: skip
    assert res.returncode == 0, res.stderr
