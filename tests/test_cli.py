"""The command-line tool through a subprocess: demo, track, inspect, and bad input."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import numpy as np
import pytest
from conftest import ROOT, rmse_deg

import limbtrack as lt
from limbtrack.io import read_estimates_csv
from limbtrack.measurement import SensorNoise


def run(*args, cwd=None):
    return subprocess.run(
        [sys.executable, "-m", "limbtrack", *map(str, args)],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=600,
    )


@pytest.fixture(scope="module")
def recording(tmp_path_factory, elbow_recording):
    rec, truth = elbow_recording
    path = tmp_path_factory.mktemp("rec") / "recording.csv"
    rec.to_csv(path)
    return path, truth


def _track(recording, out, *extra):
    return run(
        "track",
        recording,
        "--urdf",
        ROOT / "urdf" / "elbow_forearm.urdf",
        "--imu",
        "wrist=wrist_imu",
        "--out",
        out,
        *extra,
    )


def test_help_on_every_command():
    commands = ["demo", "track", "batch", "convert", "inspect", "models", "plan", "view", "plot"]
    for cmd in ([], *([c] for c in commands), ["osim"]):
        res = run(*cmd, "--help")
        assert res.returncode == 0 and "usage: limbtrack" in res.stdout


def test_track_writes_one_row_per_input_row(recording, tmp_path):
    path, truth = recording
    out = tmp_path / "est.csv"
    res = _track(path, out, "--gyro-noise", "0.01", "--accel-noise", "0.05")
    assert res.returncode == 0, res.stderr
    cols = read_estimates_csv(out)
    assert list(cols)[:5] == [
        "time",
        "elbow_flexion",
        "forearm_pronation",
        "elbow_flexion_std",
        "forearm_pronation_std",
    ]
    assert len(cols["time"]) == len(truth.time)
    est = np.column_stack([cols["elbow_flexion"], cols["forearm_pronation"]])
    assert np.all(rmse_deg(est, truth.theta, skip=100) < 0.5)
    assert "wrote 2001 rows" in res.stdout


def test_track_smooths_by_default_and_no_smooth_gives_the_filter_alone(recording, tmp_path):
    """A recording file is analysed after the fact: the default estimates are the API's
    smoothed ones, --no-smooth its filtered ones, and the summary and fit.json say which."""
    from limbtrack.io import read_recording_csv
    from limbtrack.limb import Limb
    from limbtrack.tracker import FilterSettings, Tracker

    path, truth = recording
    noise = ["--gyro-noise", "0.01", "--accel-noise", "0.05", "--no-calibrate-mounting"]
    res = _track(path, tmp_path / "s.csv", *noise)
    assert res.returncode == 0, res.stderr
    assert "  estimates: smoothed (each row also uses the rows after it; --no-smooth" in res.stdout
    assert json.loads((tmp_path / "s.fit.json").read_text())["settings_used"]["smoothed"] is True
    res = _track(path, tmp_path / "f.csv", *noise, "--no-smooth")
    assert res.returncode == 0, res.stderr
    assert "  estimates: filtered (each row from the rows up to it" in res.stdout
    assert json.loads((tmp_path / "f.fit.json").read_text())["settings_used"]["smoothed"] is False
    limb = Limb(ROOT / "urdf" / "elbow_forearm.urdf", {"wrist": "wrist_imu"})
    rec = read_recording_csv(path, ["wrist"])
    settings = FilterSettings(noise=SensorNoise(0.01, 0.05), mounting=False)
    for name, smooth in (("s.csv", True), ("f.csv", False)):
        api = Tracker(limb, settings).track(rec, smooth=smooth)
        cols = read_estimates_csv(tmp_path / name)
        cli = np.column_stack([cols[j] for j in limb.joint_names])
        assert np.abs(cli - api.angle).max() < 1e-6, name
    smoothed, filtered = (
        read_estimates_csv(tmp_path / "s.csv"),
        read_estimates_csv(tmp_path / "f.csv"),
    )
    assert np.abs(smoothed["elbow_flexion"] - filtered["elbow_flexion"]).max() > 1e-4


def test_a_reader_that_leaves_stops_the_summary_quietly(recording, tmp_path):
    """``limbtrack track ... | head -1``: the estimates are complete, no error is printed,
    and the status is a shell's for a broken pipe (128 + SIGPIPE)."""
    path, truth = recording
    out = tmp_path / "est.csv"
    cmd = [sys.executable, "-m", "limbtrack", "track", str(path), "--urdf", "elbow_forearm",
           "--imu", "wrist=wrist_imu", "--out", str(out)]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()  # the reader is gone before the summary is printed
    stderr = proc.stderr.read().decode()
    assert proc.wait(timeout=600) == 141, stderr
    assert "error" not in stderr and "Traceback" not in stderr, stderr
    assert len(read_estimates_csv(out)["time"]) == len(truth.time)
    assert (tmp_path / "est.fit.json").is_file()


def test_track_with_initial_pose_joint_subset_and_gravity(recording, tmp_path):
    path, truth = recording
    out = tmp_path / "est.csv"
    res = _track(
        path,
        out,
        "--joints",
        "elbow_flexion,forearm_pronation",
        "--gravity",
        "0,0,-9.81",
        "--initial",
        f"elbow_flexion={truth.theta[0, 0]},forearm_pronation={truth.theta[0, 1]}",
    )
    assert res.returncode == 0, res.stderr
    cols = read_estimates_csv(out)
    assert abs(cols["elbow_flexion"][0] - truth.theta[0, 0]) < np.radians(1)


def test_track_accepts_a_model_name_and_an_imu_placement(recording, tmp_path):
    path, _ = recording
    out = tmp_path / "est.csv"
    res = run(
        "track", path, "--urdf", "elbow_forearm", "--imu", "wrist=forearm@0,0,0.2555", "--out", out
    )
    assert res.returncode == 0, res.stderr


def test_demo_writes_its_three_outputs(tmp_path):
    res = run("demo", "--out", tmp_path / "demo", "--duration", "20")
    assert res.returncode == 0, res.stderr
    summary = json.loads((tmp_path / "demo" / "summary.json").read_text())
    assert set(summary["rmse_deg"]) == {"elbow_flexion", "forearm_pronation"}
    assert all(v < 1.0 for v in summary["rmse_deg"].values())
    assert (tmp_path / "demo" / "figure.png").read_bytes()[:4] == b"\x89PNG"
    header = (tmp_path / "demo" / "angles.csv").read_text().splitlines()[0]
    assert header.startswith("time,elbow_flexion_true,elbow_flexion,elbow_flexion_std")
    assert "2.1" in res.stdout and "3.1" in res.stdout


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--imu", "wrist=wrist"], "no frame 'wrist' in the URDF; frames: "),
        (
            ["--imu", "wrist=wrist_imu", "--joints", "elbow"],
            "no movable joint 'elbow' in the URDF; movable joints: elbow_flexion",
        ),
        (["--imu", "hand=wrist_imu"], r"missing column(s) hand_gyr_x"),
        (
            ["--imu", "wrist=wrist_imu", "--gravity", "0,-9.81"],
            "--gravity must be 3 comma-separated numbers",
        ),
        (
            ["--imu", "wrist=wrist_imu", "--initial", "elbow_flexion"],
            "--initial must look like JOINT=RAD",
        ),
        (["--imu", "wrist=wrist_imu", "--initial", "elbow=0.2"], "no movable joint 'elbow'"),
        (["--imu", "wrist"], "--imu must be NAME=FRAME or NAME=PARENT_LINK@x,y,z"),
        (["--imu", "wrist=forearm@1,2"], "not PARENT@x,y,z"),
    ],
)
def test_user_mistakes_get_one_clear_line(recording, tmp_path, args, message):
    path, _ = recording
    res = run("track", path, "--urdf", "elbow_forearm", "--out", tmp_path / "e.csv", *args)
    assert res.returncode == 1
    assert "Traceback" not in res.stderr
    lines = [line for line in res.stderr.splitlines() if line.startswith("limbtrack: error:")]
    assert len(lines) == 1 and message in lines[0], res.stderr


def test_missing_recording_and_malformed_urdf(tmp_path, recording):
    res = run(
        "track",
        tmp_path / "none.csv",
        "--urdf",
        "elbow_forearm",
        "--imu",
        "w=wrist_imu",
        "--out",
        tmp_path / "e.csv",
    )
    assert res.returncode == 1 and "recording" in res.stderr and "does not exist" in res.stderr
    res = run("track", tmp_path, "--urdf", "elbow_forearm", "--imu", "w=wrist_imu",
              "--out", tmp_path / "e.csv")  # fmt: skip
    assert res.returncode == 1
    assert res.stderr == f"limbtrack: error: recording {tmp_path} is a folder, not a file\n"
    bad = tmp_path / "bad.urdf"
    bad.write_text(
        "<robot name='b'><joint name='j' type='revolute'><parent link='x'/></joint></robot>"
    )
    res = run(
        "track", recording[0], "--urdf", bad, "--imu", "w=wrist_imu", "--out", tmp_path / "e.csv"
    )
    assert (
        res.returncode == 1
        and f"{bad}: the robot has no <link>" in res.stderr
        and "Traceback" not in res.stderr
    )
    res = run(
        "track",
        recording[0],
        "--urdf",
        tmp_path / "nofile.urdf",
        "--imu",
        "w=wrist_imu",
        "--out",
        tmp_path / "e.csv",
    )
    assert res.returncode == 1 and "no URDF file" in res.stderr


def test_out_may_not_overwrite_the_recording(recording):
    path, _ = recording
    before = path.read_bytes()
    res = run("track", path, "--urdf", "elbow_forearm", "--imu", "wrist=wrist_imu", "--out", path)
    assert res.returncode == 1 and "is the recording itself" in res.stderr
    assert path.read_bytes() == before


def test_negative_gravity_value_as_separate_token(recording, tmp_path):
    path, _ = recording
    res = _track(path, tmp_path / "e.csv", "--gravity", "-0.0,0,-9.81")
    assert res.returncode == 0, res.stderr


def test_inspect_and_models():
    res = run("inspect", "elbow_forearm")
    assert res.returncode == 0 and "elbow_flexion" in res.stdout and "wrist_imu" in res.stdout
    res = run("models")
    assert res.returncode == 0 and "human" in res.stdout and "elbow_forearm" in res.stdout
    res = run("inspect", "no_such_model")
    assert res.returncode == 1 and "no URDF file 'no_such_model'" in res.stderr


def _error_line(res):
    """The one 'limbtrack: error:' line of a failed run (and no traceback)."""
    assert res.returncode == 1, (res.stdout, res.stderr)
    assert "Traceback" not in res.stderr
    lines = [line for line in res.stderr.splitlines() if line.startswith("limbtrack: error:")]
    assert len(lines) == 1, res.stderr
    return lines[0]


def test_demo_writes_data_to_try_and_the_command_it_prints_tracks_it(tmp_path):
    res = run("demo", "--out", "demo", "--duration", "8", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    folder = tmp_path / "demo"
    assert (folder / "elbow_forearm.urdf").read_text() == (
        ROOT / "urdf" / "elbow_forearm.urdf"
    ).read_text()
    truth = np.loadtxt(folder / "truth.csv", delimiter=",", skiprows=1)
    header = (folder / "truth.csv").read_text().splitlines()[0]
    assert header == "time,elbow_flexion,forearm_pronation" and len(truth) == 801
    command = [line.strip() for line in res.stdout.splitlines() if "limbtrack track" in line]
    assert command == [
        "limbtrack track demo/recording.csv --urdf demo/elbow_forearm.urdf --imu wrist=wrist_imu "
        "--gyro-noise 0.01 --accel-noise 0.05 --no-calibrate-mounting --out demo/estimates.csv"
    ]
    tracked = run(*command[0].split()[1:], cwd=tmp_path)
    assert tracked.returncode == 0, tracked.stderr
    cols = read_estimates_csv(folder / "estimates.csv")
    assert np.allclose(cols["time"], truth[:, 0], atol=1e-6)
    est = np.column_stack([cols["elbow_flexion"], cols["forearm_pronation"]])
    assert np.all(rmse_deg(est, truth[:, 1:], skip=100) < 1.0)


def test_demo_output_is_checked_before_computing(tmp_path):
    (tmp_path / "file").write_text("keep me")
    line = _error_line(res := run("demo", "--out", tmp_path / "file"))
    assert "is a file; the demo writes a folder" in line and "simulating" not in res.stdout
    assert (tmp_path / "file").read_text() == "keep me"
    line = _error_line(res := run("demo", "--out", tmp_path / "file" / "demo"))
    assert f"{tmp_path / 'file'} is a file" in line and "simulating" not in res.stdout


def test_demo_into_a_read_only_folder(tmp_path):
    import os

    if os.geteuid() == 0:
        pytest.skip("root writes into read-only folders: cannot be produced as root")
    (tmp_path / "ro").mkdir(mode=0o500)
    line = _error_line(run("demo", "--out", tmp_path / "ro"))
    assert "cannot write into the folder" in line


def test_out_onto_a_device_is_refused_in_one_line(recording, tmp_path):
    """A device node in tmp_path stands in for /dev/full: refused, never filled or replaced."""
    import os
    import stat

    device = tmp_path / "full"
    try:
        os.mknod(device, 0o666 | stat.S_IFCHR, os.makedev(1, 7))
    except PermissionError:
        pytest.skip("making a device node needs root")
    line = _error_line(_track(recording[0], device))
    assert f"output {device} is a character device, not a regular file" in line
    assert stat.S_ISCHR(os.stat(device).st_mode)


def test_out_folder_that_cannot_be_created(recording, tmp_path):
    path, _ = recording
    (tmp_path / "plain").write_text("")
    line = _error_line(_track(path, tmp_path / "plain" / "sub" / "e.csv"))
    assert f"cannot create the folder {tmp_path / 'plain' / 'sub'}" in line
    assert f"{tmp_path / 'plain'} is a file" in line
    line = _error_line(_track(path, tmp_path))
    assert "is a folder; give a file name" in line
    res = _track(path, tmp_path / "new" / "deeper" / "e.csv")  # missing folders are created
    assert res.returncode == 0, res.stderr


@pytest.mark.parametrize("option", ["--gyro-noise", "--accel-noise"])
@pytest.mark.parametrize("value", ["1e200", "0", "nan", "-0.1"])
def test_noise_outside_its_range_is_refused_with_the_range(recording, tmp_path, option, value):
    line = _error_line(_track(recording[0], tmp_path / "e.csv", option, value))
    expected = "1e-05 and 10 rad/s" if option == "--gyro-noise" else "0.0001 and 100 m/s^2"
    assert f"{option} must be between {expected}" in line
    assert not (tmp_path / "e.csv").exists()


def test_track_with_rate_for_a_recording_without_time(recording, tmp_path):
    path, truth = recording
    lines = path.read_text().splitlines()
    no_time = tmp_path / "no_time.csv"
    no_time.write_text("\n".join(line.split(",", 1)[1] for line in lines) + "\n")
    line = _error_line(_track(no_time, tmp_path / "e.csv"))
    assert "no 'time' column: give --rate HZ" in line
    res = _track(no_time, tmp_path / "e.csv", "--rate", "100")
    assert res.returncode == 0, res.stderr
    cols = read_estimates_csv(tmp_path / "e.csv")
    assert np.allclose(cols["time"], np.arange(len(truth.time)) / 100.0, atol=1e-6)
    line = _error_line(_track(path, tmp_path / "e.csv", "--rate", "100"))
    assert "has a 'time' column and a rate of 100 Hz was given" in line


def test_convert_out_may_not_be_a_link_to_a_source(tmp_path):
    export = tmp_path / "export.csv"
    export.write_text("some vendor export\n")
    (tmp_path / "link.csv").symlink_to(export)
    line = _error_line(run("convert", "apdm", export, "--out", tmp_path / "link.csv"))
    assert "link.csv is the recording" in line and export.read_text() == "some vendor export\n"


def test_an_interrupt_wrapped_by_a_library_is_still_an_interrupt(monkeypatch, capsys):
    """Ctrl-C inside the CSV parser can surface as the parser's own error: exit 130 and the
    usual line, not a traceback or an error about the file."""
    from limbtrack import cli

    def parse_interrupted(args):
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as e:
            raise ValueError("Error tokenizing data") from e

    monkeypatch.setitem(cli.COMMANDS, "models", parse_interrupted)
    assert cli.main(["models"]) == 130
    assert "interrupted; rows written so far are kept" in capsys.readouterr().err


def test_an_interrupt_a_library_swallows_is_still_an_interrupt(monkeypatch, capsys):
    """What CI saw: a real SIGINT inside pandas' C tokenizer came back as a ParserError with
    no link to the KeyboardInterrupt ("Calling read(nbytes) on source failed")."""
    import os
    import signal

    from limbtrack import cli

    def parse_swallowed(args):
        try:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(1.0)  # the handler runs here
        except KeyboardInterrupt:
            pass
        raise ValueError("Error tokenizing data. C error: Calling read(nbytes) on source failed")

    monkeypatch.setitem(cli.COMMANDS, "models", parse_swallowed)
    assert cli.main(["models"]) == 130
    assert "interrupted; rows written so far are kept" in capsys.readouterr().err
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler

    # the next run starts clean: a plain error is an error again
    def plain_error(args):
        raise ValueError("not an interrupt")

    monkeypatch.setitem(cli.COMMANDS, "models", plain_error)
    assert cli.main(["models"]) == 1
    assert "limbtrack: error: not an interrupt" in capsys.readouterr().err


def test_initial_states_each_angle_with_its_accuracy(tmp_path, elbow_recording):
    """``--initial J=RAD+-SD``: the angle and its std [rad] reach the tracker; a value alone
    is known to the default 5 deg; a malformed accuracy is refused naming the form."""
    from limbtrack.cli import _parse_initial
    from limbtrack.tracker import STATED_ANGLE_STD, Tracker

    pose = _parse_initial("elbow_flexion=0.6+-0.002,forearm_pronation=-0.9")
    assert pose == {"elbow_flexion": (0.6, 0.002), "forearm_pronation": -0.9}
    assert _parse_initial("elbow_flexion=0.6±0.01") == {"elbow_flexion": (0.6, 0.01)}
    tracker = Tracker(lt.Limb("elbow_forearm", {"wrist": "wrist_imu"}), initial_pose=pose)
    assert tracker.initial_std == {"elbow_flexion": 0.002, "forearm_pronation": STATED_ANGLE_STD}
    rec, _ = elbow_recording
    rec.to_csv(tmp_path / "rec.csv")
    for bad in ("elbow_flexion=0.6+-", "elbow_flexion=0.6+-0", "elbow_flexion=0.6+-x"):
        res = run("track", tmp_path / "rec.csv", "--urdf", "elbow_forearm", "--imu",
                  "wrist=wrist_imu", "--initial", bad, "--out", tmp_path / "e.csv")  # fmt: skip
        assert res.returncode == 1, res.stderr
        assert "--initial must look like JOINT=RAD or JOINT=RAD+-STD" in res.stderr, res.stderr
        assert not (tmp_path / "e.csv").exists()
