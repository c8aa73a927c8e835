"""Nothing destroyed: every file limbtrack writes goes through limbtrack.writer, which refuses
devices, FIFOs, sockets and folders, and any path that is one of the run's inputs or another
of its outputs. A device node made in a temporary folder stands in for /dev/full (making one
needs root: those tests skip otherwise); each command's destructive path is run through the
command line and checked by its message and by the node or file left as it was."""

from __future__ import annotations

import os
import socket
import stat
import subprocess
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT, write_motion_csv
from conftest import run_cli as run

from limbtrack import writer
from limbtrack.errors import OutputError
from limbtrack.limb import Limb
from limbtrack.simulate import random_trajectory

ELBOW = ["--urdf", "elbow_forearm", "--imu", "wrist=wrist_imu"]


def refusal(res: subprocess.CompletedProcess) -> str:
    """The one error line of a refused run: exit 1, no traceback, nothing else on stderr."""
    assert res.returncode == 1, (res.stdout, res.stderr)
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("limbtrack: error: "), res.stderr
    return lines[0]


def device(folder: Path, name: str = "full") -> Path:
    """A character device node with /dev/full's numbers (1, 7), in ``folder``."""
    path = folder / name
    try:
        os.mknod(path, 0o666 | stat.S_IFCHR, os.makedev(1, 7))
    except PermissionError:
        pytest.skip("making a device node needs root")
    return path


def still_a_device(path: Path) -> bool:
    return stat.S_ISCHR(os.lstat(path).st_mode)


@pytest.fixture
def unix_socket(tmp_path):
    path = tmp_path / "sock"
    server = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    server.bind(str(path))
    yield path
    server.close()


@pytest.fixture(scope="module")
def recording(tmp_path_factory, elbow_recording) -> Path:
    rec, _ = elbow_recording
    folder = tmp_path_factory.mktemp("writer")
    rec.slice(0, 300).to_csv(folder / "rec.csv")
    return folder / "rec.csv"


@pytest.fixture(scope="module")
def estimates(tmp_path_factory) -> Path:
    limb = Limb("elbow_forearm", imus={"wrist": "wrist_imu"})
    truth = random_trajectory(limb, 2.0, 50.0, seed=4)
    path = tmp_path_factory.mktemp("writer_est") / "est.csv"
    return write_motion_csv(path, limb, truth, np.full_like(truth.theta, 0.01))


# ---------------------------------------------------------------------- the primitives
def test_every_primitive_refuses_a_device_and_leaves_it(tmp_path):
    node = device(tmp_path)
    for attempt in (
        lambda: writer.open_text(node),
        lambda: writer.write_text(node, "x"),
        lambda: writer.write_bytes(node, b"x"),
        lambda: writer.check_outputs([node]),
    ):
        with pytest.raises(OutputError, match=r"full is a character device, not a regular file"):
            attempt()
        assert still_a_device(node)


def test_fifo_is_refused_without_waiting_for_a_reader(tmp_path):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    with pytest.raises(OutputError, match=r"pipe is a FIFO \(named pipe\), not a regular file"):
        writer.open_text(fifo)
    with pytest.raises(OutputError, match=r"is a FIFO"):
        writer.write_text(fifo, "x")
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)


def test_socket_and_folder_are_refused(tmp_path, unix_socket):
    with pytest.raises(OutputError, match=r"sock is a socket, not a regular file"):
        writer.write_text(unix_socket, "x")
    assert stat.S_ISSOCK(os.lstat(unix_socket).st_mode)
    with pytest.raises(OutputError, match=r"is a folder; give a file name"):
        writer.open_text(tmp_path)


def test_a_symbolic_link_is_judged_by_what_it_points_to(tmp_path):
    node = device(tmp_path)
    (tmp_path / "link").symlink_to(node)
    with pytest.raises(OutputError, match=r"link is a character device"):
        writer.write_text(tmp_path / "link", "x")
    assert still_a_device(node) and (tmp_path / "link").is_symlink()


def test_regular_files_and_new_names_are_written(tmp_path):
    (tmp_path / "old.txt").write_text("old\n")
    writer.write_text(tmp_path / "old.txt", "new\n")
    assert (tmp_path / "old.txt").read_text() == "new\n"
    with writer.open_text(tmp_path / "stream.txt") as f:
        f.write("a\n")
    assert (tmp_path / "stream.txt").read_text() == "a\n"
    writer.write_bytes(tmp_path / "new" / "deep" / "b.bin", b"\x00")  # folders are made
    assert (tmp_path / "new" / "deep" / "b.bin").read_bytes() == b"\x00"
    # nothing left behind by the atomic writes
    assert not [p for p in tmp_path.rglob(".*") if p.name.endswith(".part")]


def test_inputs_are_compared_by_identity(tmp_path):
    source = tmp_path / "rec.csv"
    source.write_text("readings\n")
    (tmp_path / "hard.csv").hardlink_to(source)
    (tmp_path / "soft.csv").symlink_to(source)
    for out in (source, tmp_path / "hard.csv", tmp_path / "soft.csv"):
        with pytest.raises(OutputError, match=r"is the recording .*choose another file"):
            writer.write_text(out, "x", inputs=[source])
        with pytest.raises(OutputError, match=r"is the estimates"):
            writer.check_outputs([out], [(source, "estimates")])
    with writer.reading([(source, "URDF")]):  # the run's inputs, for every writer inside
        with pytest.raises(OutputError, match=r"hard.csv is the URDF "):
            writer.open_text(tmp_path / "hard.csv")
    writer.write_text(tmp_path / "other.csv", "x", inputs=[source])  # outside: fine
    assert source.read_text() == "readings\n"


def test_two_outputs_that_are_one_file_are_refused(tmp_path):
    with pytest.raises(OutputError, match=r"outputs .*a.csv and .*a.csv are the same file$"):
        writer.check_outputs([tmp_path / "a.csv", tmp_path / "d" / ".." / "a.csv"])
    with pytest.raises(
        OutputError,
        match=r"outputs .*e.fit.json \(fit summary\) and .*e.fit.json \(--orientations\) are "
        r"the same file; give each its own name",
    ):
        writer.check_outputs(
            [(tmp_path / "e.fit.json", "fit summary"), (tmp_path / "e.fit.json", "--orientations")]
        )


# ---------------------------------------------------------------------- through the commands
def test_track_motion_onto_a_device_is_refused(recording, tmp_path):
    node = device(tmp_path)
    line = refusal(run("track", recording, *ELBOW, "--out", node, "--format", "mot"))
    assert f"output {node} is a character device, not a regular file" in line
    assert still_a_device(node)


def test_track_orientations_onto_a_device_is_refused(recording, tmp_path):
    node = device(tmp_path)
    res = run("track", recording, *ELBOW, "--out", tmp_path / "a.mot", "--orientations", node)
    assert f"--orientations {node} is a character device" in refusal(res)
    assert still_a_device(node) and not (tmp_path / "a.mot").exists()


def test_track_onto_a_fifo_or_a_socket_is_refused_at_once(recording, tmp_path, unix_socket):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    line = refusal(run("track", recording, *ELBOW, "--out", fifo, timeout=120))
    assert f"output {fifo} is a FIFO (named pipe), not a regular file" in line
    line = refusal(
        run("track", recording, *ELBOW, "--out", tmp_path / "a.csv", "--plot", unix_socket)
    )
    assert f"--plot {unix_socket} is a socket, not a regular file" in line
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode) and stat.S_ISSOCK(os.lstat(unix_socket).st_mode)


def test_track_orientations_onto_the_fit_summary_is_refused(recording, tmp_path):
    out = tmp_path / "est.csv"
    res = run("track", recording, *ELBOW, "--out", out, "--orientations", tmp_path / "est.fit.json")
    line = refusal(res)
    assert (
        "outputs" in line
        and "est.fit.json (fit summary) and" in line
        and "(--orientations)" in line
    )
    assert not out.exists() and not (tmp_path / "est.fit.json").exists()


def test_track_onto_the_std_companion_or_the_urdf_is_refused(recording, tmp_path):
    res = run("track", recording, *ELBOW, "--out", tmp_path / "a.mot",
              "--orientations", tmp_path / "a_std.mot")  # fmt: skip
    assert "a_std.mot (1-sigma motion) and" in refusal(res)
    urdf = tmp_path / "limb.urdf"
    urdf.write_text((ROOT / "urdf" / "elbow_forearm.urdf").read_text())
    before = urdf.read_text()
    res = run("track", recording, "--urdf", urdf, "--imu", "wrist=wrist_imu", "--out", urdf)
    assert f"output {urdf} is the URDF itself" in refusal(res)
    assert urdf.read_text() == before


def test_view_save_onto_its_inputs_is_refused(estimates, recording):
    pytest.importorskip("viser", reason='pip install "limbtrack[view]"')
    before = estimates.read_bytes(), recording.read_bytes()
    line = refusal(run("view", estimates, "--urdf", "elbow_forearm", "--save", estimates))
    assert f"--save {estimates} is the estimates itself" in line
    res = run("view", estimates, "--urdf", "elbow_forearm", "--recording", recording,
              "--save", recording)  # fmt: skip
    assert f"--save {recording} is the recording itself" in refusal(res)
    assert (estimates.read_bytes(), recording.read_bytes()) == before


def test_view_save_onto_a_device_is_refused(estimates, tmp_path):
    pytest.importorskip("viser", reason='pip install "limbtrack[view]"')
    node = device(tmp_path)
    line = refusal(run("view", estimates, "--urdf", "elbow_forearm", "--save", node))
    assert f"--save {node} is a character device" in line and still_a_device(node)


def test_plot_and_osim_refuse_their_inputs_and_devices(estimates, tmp_path):
    before = estimates.read_bytes()
    assert f"figure {estimates} is the estimates itself" in refusal(
        run("plot", estimates, "--out", estimates)
    )
    node = device(tmp_path)
    assert "is a character device" in refusal(run("plot", estimates, "--out", node))
    assert "is a character device" in refusal(run("osim", *ELBOW, "--out", node))
    assert f"model {estimates} is the motion itself" in refusal(
        run("osim", *ELBOW, "--motion", estimates, "--out", estimates)
    )
    assert still_a_device(node) and estimates.read_bytes() == before


def test_convert_and_demo_refuse_special_files(tmp_path):
    fifo = tmp_path / "pipe.csv"
    os.mkfifo(fifo)
    export = tmp_path / "export.csv"
    export.write_text("some vendor export\n")
    line = refusal(run("convert", "apdm", export, "--out", fifo, timeout=120))
    assert f"output {fifo} is a FIFO" in line
    demo = tmp_path / "demo"
    demo.mkdir()
    os.mkfifo(demo / "angles.csv")
    res = run("demo", "--out", demo, "--duration", "1", timeout=120)
    assert "angles.csv is a FIFO (named pipe)" in refusal(res) and "simulating" not in res.stdout
    assert stat.S_ISFIFO(os.lstat(demo / "angles.csv").st_mode)


def test_batch_onto_a_device_is_refused_before_any_job(recording, tmp_path):
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    node = device(out_dir, "rec_angles.csv")
    res = run("batch", recording, *ELBOW, "--out-dir", out_dir, timeout=300)
    assert f"output {node} is a character device" in refusal(res)
    assert still_a_device(node)
