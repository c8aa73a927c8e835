"""track_many on a real LocalCluster: good recordings tracked, a broken one reported."""

from __future__ import annotations

import builtins
import json
import pickle

import numpy as np
import pytest
from conftest import rmse_deg

from limbtrack.io import read_estimates_csv
from limbtrack.limb import ImuSite
from limbtrack.measurement import SensorNoise
from limbtrack.simulate import imu_readings, random_trajectory
from limbtrack.tracker import FilterSettings

pytest.importorskip("dask.distributed")

from limbtrack.batch import BatchJob, run_job, track_many  # noqa: E402

NOISE = SensorNoise(0.01, 0.05)


def _job(recording, out, **kw):
    return BatchJob(
        urdf="elbow_forearm",
        imus={"wrist": "wrist_imu"},
        recording=recording,
        out=out,
        settings=FilterSettings(noise=NOISE),
        **kw,
    )


@pytest.fixture(scope="module")
def recordings(tmp_path_factory, elbow):
    """Two good 8 s recordings (and their truths) and one with a time stamp going backwards."""
    folder = tmp_path_factory.mktemp("batch")
    good = []
    for seed in (21, 23):
        truth = random_trajectory(elbow, 8.0, 100.0, seed=seed, start={"elbow_flexion": 0.7})
        rec = imu_readings(elbow, truth, NOISE, seed=seed + 1)
        path = folder / f"good_{seed}.csv"
        rec.to_csv(path)
        good.append((path, truth))
    truth = random_trajectory(elbow, 8.0, 100.0, seed=25)
    rec = imu_readings(elbow, truth, NOISE, seed=26)
    rec.time[300] = rec.time[298]  # data row 301 goes back in time
    broken = folder / "broken.csv"
    rec.to_csv(broken)
    return folder, good, broken


def test_local_cluster_tracks_good_recordings_and_reports_the_broken_one(recordings):
    folder, good, broken = recordings
    jobs = [
        _job(good[0][0], folder / "out" / "a.csv"),
        _job(broken, folder / "out" / "broken.csv"),
        _job(good[1][0], folder / "out" / "b.csv"),
    ]
    results = track_many(jobs, n_workers=2, progress=False)

    assert [r.job for r in results] == jobs  # the order of the jobs
    bad = results[1]
    assert not bad.ok and bad.rows == 300 and bad.realtime_factor == 0.0
    assert "time stamps must increase strictly; data row 301" in bad.error
    # every row before the bad one is tracked and written, and summarised as a partial run
    assert len(read_estimates_csv(folder / "out" / "broken.csv")["time"]) == 300
    partial = json.loads((folder / "out" / "broken.fit.json").read_text())
    assert partial["partial"] is True and partial["rows"] == 300
    assert "data row 301" in partial["stopped"] and bad.fit_verdict is None
    for result, (_, truth) in zip([results[0], results[2]], good, strict=True):
        assert result.ok and result.error is None, result.error
        assert result.rows == len(truth.time)
        assert result.duration == pytest.approx(truth.time[-1])
        assert result.seconds > 0 and result.realtime_factor == pytest.approx(
            result.duration / result.seconds
        )
        cols = read_estimates_csv(result.job.out)
        assert len(cols["time"]) == len(truth.time)
        assert np.allclose(cols["time"], truth.time, atol=1e-6)
        est = np.column_stack([cols["elbow_flexion"], cols["forearm_pronation"]])
        assert np.all(rmse_deg(est, truth.theta, skip=100) < 0.5)


def test_running_scheduler_address_and_missing_column(recordings, capfd):
    from dask.distributed import LocalCluster

    folder, good, _ = recordings
    jobs = [
        _job(good[0][0], folder / "addr" / "a.csv"),
        # the recording has no "fore" IMU: its columns are missing
        BatchJob(
            urdf="elbow_forearm",
            imus={"wrist": "wrist_imu", "fore": ImuSite("forearm", (0, 0, 0.1))},
            recording=good[1][0],
            out=folder / "addr" / "b.csv",
        ),
    ]
    with LocalCluster(
        n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        results = track_many(jobs, scheduler=cluster.scheduler_address, progress=True)
    assert results[0].ok and results[0].rows == len(good[0][1].time)
    assert not results[1].ok
    assert "missing column(s) fore_gyr_x" in results[1].error and "fore_acc_z" in results[1].error
    assert not (folder / "addr" / "b.csv").exists()
    err = capfd.readouterr().err  # not a terminal: one line per finished job
    assert "ok good_21.csv: 801 rows" in err
    assert "[1/2] " in err and "[2/2] " in err  # counted even without a bar
    assert "FAILED good_23.csv: " in err and "missing column(s) fore_gyr_x" in err


def test_run_job_in_process_reports_a_missing_file_and_keeps_bug_tracebacks(tmp_path, monkeypatch):
    result = run_job(_job(tmp_path / "nope.csv", tmp_path / "out.csv"))
    assert not result.ok and "nope.csv does not exist" in result.error and result.traceback is None

    import limbtrack.pipeline

    def boom(*args, **kwargs):
        raise ZeroDivisionError("simulated bug")

    (tmp_path / "rec.csv").write_text("time\n0\n")
    monkeypatch.setattr(limbtrack.pipeline, "track_file", boom)
    result = run_job(_job(tmp_path / "rec.csv", tmp_path / "out.csv"))
    assert not result.ok and result.error == "ZeroDivisionError: simulated bug"
    assert "simulated bug" in result.traceback


def test_jobs_are_plain_immutable_data(tmp_path):
    job = BatchJob(
        urdf="arm",
        imus={"w": "wrist_imu", "h": ImuSite("hand", (0, 0, 0.05))},
        recording="rec.csv",
        out=tmp_path / "o.csv",
        joints=["elbow_flexion"],
        initial_pose={"elbow_flexion": 0.3},
        gravity=[0, 0, -9.81],
    )
    assert pickle.loads(pickle.dumps(job)) == job
    assert hash(job) == hash(pickle.loads(pickle.dumps(job)))
    assert job.recording.is_absolute() and dict(job.imus)["w"] == "wrist_imu"
    assert job.gravity == (0.0, 0.0, -9.81) and job.joints == ("elbow_flexion",)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"imus": {}}, "at least one IMU"),
        ({"imus": {"w": 3}}, "frame name or an ImuSite"),
        ({"gravity": (0, -9.81)}, "gravity must be 3 finite numbers"),
        ({"out": "rec.csv"}, "is the recording itself"),
        ({"joints": "elbow_flexion"}, "sequence of names"),
        ({"chunk_rows": 0}, "chunk_rows must be a positive integer"),
    ],
)
def test_bad_jobs_are_rejected_with_their_reason(kwargs, message):
    args = {
        "urdf": "elbow_forearm",
        "imus": {"wrist": "wrist_imu"},
        "recording": "rec.csv",
        "out": "est.csv",
        **kwargs,
    }
    with pytest.raises(ValueError, match=message):
        BatchJob(**args)


def test_track_many_argument_errors(tmp_path):
    job = _job(tmp_path / "r.csv", tmp_path / "o.csv")
    with pytest.raises(ValueError, match="n_workers is for the local cluster"):
        track_many([job], scheduler="tcp://127.0.0.1:1", n_workers=2)
    with pytest.raises(ValueError, match="n_workers must be a positive integer"):
        track_many([job], n_workers=0)
    with pytest.raises(TypeError, match="BatchJob"):
        track_many([{"recording": "r.csv"}])
    assert track_many([]) == []


def test_missing_dask_names_the_extra(monkeypatch, tmp_path):
    real_import = builtins.__import__

    def no_dask(name, *args, **kwargs):
        if name == "dask" or name.startswith(("dask.", "distributed")):
            raise ModuleNotFoundError(f"No module named {name!r}")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_dask)
    with pytest.raises(ImportError, match=r"pip install 'limbtrack\[batch\]'") as info:
        track_many([_job(tmp_path / "r.csv", tmp_path / "o.csv")])
    assert isinstance(info.value.__cause__, ModuleNotFoundError)


def test_cli_batch_tracks_good_recordings_and_reports_the_bad_one(tmp_path, elbow_recording):
    import subprocess
    import sys

    rec, truth = elbow_recording
    rec.to_csv(tmp_path / "good.csv")
    (tmp_path / "bad.csv").write_text("time,wrist_gyr_x\n0,1\n")
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "limbtrack",
            "batch",
            str(tmp_path / "good.csv"),
            str(tmp_path / "bad.csv"),
            "--urdf",
            "elbow_forearm",
            "--imu",
            "wrist=wrist_imu",
            "--workers",
            "2",
            "--no-progress",
            "--out-dir",
            str(tmp_path / "out"),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert res.returncode == 1, res.stderr
    assert "1 of 2 recordings tracked" in res.stdout
    assert "bad.csv" in res.stderr and "missing column(s)" in res.stderr
    from limbtrack.io import read_estimates_csv

    cols = read_estimates_csv(tmp_path / "out" / "good_angles.csv")
    assert len(cols["time"]) == len(rec)
    fit = json.loads((tmp_path / "out" / "good_angles.fit.json").read_text())
    assert fit["settings_used"]["smoothed"] is True  # as `limbtrack track`, by default


def _cli_batch(*args):
    import subprocess
    import sys

    return subprocess.run(
        [sys.executable, "-m", "limbtrack", "batch", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=300,
    )


def _one_error_line(res):
    assert res.returncode == 1 and "Traceback" not in res.stderr, res.stderr
    lines = [line for line in res.stderr.splitlines() if line.startswith("limbtrack: error:")]
    assert len(lines) == 1, res.stderr
    return lines[0]


def test_unreachable_scheduler_is_one_line(recordings, tmp_path):
    _, good, _ = recordings
    res = _cli_batch(
        good[0][0], "--urdf", "elbow_forearm", "--imu", "wrist=wrist_imu",
        "--scheduler", "tcp://127.0.0.1:1", "--out-dir", tmp_path / "out",
    )  # fmt: skip
    line = _one_error_line(res)
    assert "cannot reach the Dask scheduler at tcp://127.0.0.1:1 within 10 s" in line


def test_outputs_colliding_with_inputs_or_each_other_are_refused(recordings, tmp_path):
    from limbtrack.errors import OutputError

    _, good, _ = recordings
    a, b = good[0][0], good[1][0]
    (tmp_path / "link.csv").hardlink_to(a)
    with pytest.raises(OutputError, match=r"output .*link.csv is the recording .*good_21.csv"):
        track_many([_job(b, tmp_path / "link.csv"), _job(a, tmp_path / "x.csv")])
    with pytest.raises(OutputError, match=r"outputs .*same.csv and .*same.csv are the same file"):
        track_many([_job(a, tmp_path / "same.csv"), _job(b, tmp_path / "d" / ".." / "same.csv")])
    # the CLI: OUT_DIR/good_21_angles.csv is a symbolic link to the input
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    (out_dir / "good_21_angles.csv").symlink_to(a)
    before = a.read_bytes()
    res = _cli_batch(
        a, b, "--urdf", "elbow_forearm", "--imu", "wrist=wrist_imu", "--out-dir", out_dir
    )
    assert "is the recording" in _one_error_line(res)
    assert a.read_bytes() == before and not (out_dir / "good_23_angles.csv").exists()


def test_run_job_with_a_rate_for_a_recording_without_time(recordings, tmp_path):
    from limbtrack.pipeline import InputOptions

    _, good, _ = recordings
    lines = good[0][0].read_text().splitlines()
    (tmp_path / "nt.csv").write_text("\n".join(line.split(",", 1)[1] for line in lines) + "\n")
    res = run_job(_job(tmp_path / "nt.csv", tmp_path / "o.csv", options=InputOptions(rate_hz=100)))
    assert res.ok, res.error
    assert np.allclose(read_estimates_csv(tmp_path / "o.csv")["time"], good[0][1].time, atol=1e-6)
    res = run_job(_job(tmp_path / "nt.csv", tmp_path / "o2.csv"))
    assert not res.ok and "no 'time' column: give --rate HZ" in res.error


@pytest.fixture(scope="module")
def noisy(recordings, elbow):
    """An 8 s recording whose accelerometer reads 6x noisier than NOISE says: poor fit."""
    folder, _, _ = recordings
    truth = random_trajectory(elbow, 8.0, 100.0, seed=27, start={"elbow_flexion": 0.7})
    rec = imu_readings(elbow, truth, NOISE, seed=28)
    rec.accel += np.random.default_rng(29).normal(0.0, 0.3, rec.accel.shape)
    path = folder / "noisy.csv"
    rec.to_csv(path)
    return path


def test_run_job_reports_the_fit_and_writes_its_summary(recordings, noisy, tmp_path):
    _, good, _ = recordings
    ok = run_job(_job(good[0][0], tmp_path / "good.csv"))
    assert ok.ok and ok.fit_verdict == "ok" and ok.fit_brief is None
    assert ok.fit_json == tmp_path / "good.fit.json" and ok.worst_imu == "wrist"
    poor = run_job(_job(noisy, tmp_path / "noisy.csv"))
    assert poor.ok and poor.fit_verdict == "poor" and poor.worst_imu == "wrist"
    assert poor.fit_brief.startswith("fits the model poorly: NIS per channel median")
    assert "worst IMU 'wrist': accel NIS per axis" in poor.fit_brief
    data = json.loads((tmp_path / "noisy.fit.json").read_text())
    assert data["verdict"] == "poor" and data["rows"] == poor.rows
    assert data["imus"]["wrist"]["accel"]["rms_innovation"] > 0.3  # the noise added


def test_cli_batch_prints_each_poor_fit_and_counts_the_verdicts(recordings, noisy, tmp_path):
    _, good, _ = recordings
    out = tmp_path / "out"
    res = _cli_batch(
        good[0][0], noisy, "--urdf", "elbow_forearm", "--imu", "wrist=wrist_imu",
        "--gyro-noise", NOISE.gyro, "--accel-noise", NOISE.accel, "--workers", 2,
        "--out-dir", out,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    warnings = [line for line in res.stderr.splitlines() if line.startswith("limbtrack: warning:")]
    assert len(warnings) == 1, res.stderr  # the good recording fits: no line for it
    assert warnings[0].startswith(f"limbtrack: warning: {noisy}: fits the model poorly: ")
    assert "worst IMU 'wrist': accel NIS per axis" in warnings[0]
    assert f"(fit summary: {out / 'noisy_angles.fit.json'})" in warnings[0]
    assert "ok noisy.csv: 801 rows" in res.stderr and "; fit poor" in res.stderr  # progress
    assert "2 of 2 recordings tracked; fit: 1 ok, 1 poor, 0 does not fit" in res.stdout
    verdicts = {p.name: json.loads(p.read_text())["verdict"] for p in out.glob("*.fit.json")}
    assert verdicts == {"good_21_angles.fit.json": "ok", "noisy_angles.fit.json": "poor"}
