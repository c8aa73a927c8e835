"""OpenSim output: motion files and OpenSense orientation tables, read back by OpenSim itself.

The reference for the orientations is yourdfpy's forward kinematics (an implementation
independent of Pinocchio); the reference for the ball-joint Euler angles is the rotation
matrix rebuilt from them.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from conftest import ROOT
from scipy.spatial.transform import Rotation

from limbtrack import opensim as lo
from limbtrack.catalog import find_urdf
from limbtrack.errors import RecordingError
from limbtrack.limb import ImuSite, Limb


def _import_opensim():
    """opensim, imported in a scratch folder: importing it creates ./opensim.log."""
    import tempfile

    here = os.getcwd()
    with tempfile.TemporaryDirectory() as scratch:
        os.chdir(scratch)
        try:
            module = pytest.importorskip(
                "opensim", reason="pip install 'limbtrack[opensim]' to read the files back"
            )
            module.Logger.removeFileSink()
        finally:
            os.chdir(here)
    return module


osim = _import_opensim()

ELBOW = ["--urdf", "elbow_forearm", "--imu", "wrist=wrist_imu"]


def run(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    """The command line in a subprocess, importing this checkout's limbtrack from any cwd."""
    env = dict(
        os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])
    )
    return subprocess.run(
        [sys.executable, "-m", "limbtrack", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        env=env,
        timeout=300,
    )


def table_values(table) -> tuple[np.ndarray, np.ndarray]:
    """(time, values) of an opensim.TimeSeriesTable."""
    time = np.array(table.getIndependentColumn())
    return time, np.array(table.getMatrix().to_numpy()).reshape(len(time), -1)


def quaternions(table) -> np.ndarray:
    """Cells of an opensim.TimeSeriesTableQuaternion as (N, n_columns, 4), w first."""
    out = np.empty((table.getNumRows(), table.getNumColumns(), 4))
    for i in range(table.getNumRows()):
        row = table.getRowAtIndex(i)
        for k in range(table.getNumColumns()):
            quat = row.getElt(0, k)
            out[i, k] = [quat.get(c) for c in range(4)]
    return out


@pytest.fixture(scope="module")
def tracked(tmp_path_factory, elbow_recording):
    """The elbow recording tracked into a CSV, a .mot and an orientation table."""
    rec, _ = elbow_recording
    folder = tmp_path_factory.mktemp("opensim")
    rec.slice(0, 600).to_csv(folder / "rec.csv")
    for out, extra in (("a.csv", []), ("a.mot", ["--orientations", "o.sto"])):
        done = run("track", "rec.csv", *ELBOW, "--out", out, *extra, cwd=folder)
        assert done.returncode == 0, done.stderr
    return folder


def test_motion_is_read_by_opensim_in_degrees(tracked):
    header, csv = lo.read_estimates(tracked / "a.csv")
    table = osim.TimeSeriesTable(str(tracked / "a.mot"))
    assert list(table.getColumnLabels()) == ["elbow_flexion", "forearm_pronation"]
    assert table.getTableMetaDataAsString("inDegrees") == "yes"
    assert table.getTableMetaDataAsString("nRows") == str(len(csv))
    assert table.getTableMetaDataAsString("nColumns") == "3"
    assert table.getTableMetaDataAsString("header") == "a"
    time, values = table_values(table)
    index = {c: i for i, c in enumerate(header.header)}
    expected = np.degrees(csv[:, [index["elbow_flexion"], index["forearm_pronation"]]])
    assert len(time) == 600
    assert np.max(np.abs(time - csv[:, index["time"]])) < 1e-9
    assert np.max(np.abs(np.radians(values) - np.radians(expected))) < 1e-6
    # Radians would be 57x smaller: the file really is in degrees.
    assert np.max(np.abs(values)) > 10
    assert osim.Storage(str(tracked / "a.mot")).isInDegrees()


def test_orientations_match_independent_forward_kinematics(tracked):
    import yourdfpy

    columns, csv = lo.read_estimates(tracked / "a.csv")
    table = osim.TimeSeriesTableQuaternion(str(tracked / "o.sto"))
    assert list(table.getColumnLabels()) == ["forearm_imu"]
    # OpenSim consumes DataType when it picks the cell type; the header must say it.
    assert "DataType=Quaternion" in (tracked / "o.sto").read_text().split("endheader")[0]
    assert float(table.getTableMetaDataAsString("DataRate")) == pytest.approx(100.0)
    quat_wxyz = quaternions(table)[:, 0]
    assert np.allclose(np.linalg.norm(quat_wxyz, axis=1), 1.0, atol=1e-9)
    robot = yourdfpy.URDF.load(str(find_urdf("elbow_forearm")), load_meshes=False)
    index = {c: i for i, c in enumerate(columns.header)}
    worst = 0.0
    for i in range(0, len(csv), 37):
        cfg = {j: csv[i, index[j]] for j in ("elbow_flexion", "forearm_pronation")}
        robot.update_cfg(cfg)
        R_world_forearm = robot.get_transform("forearm", "world")[:3, :3]
        w, x, y, z = quat_wxyz[i]
        R = Rotation.from_quat([x, y, z, w]).as_matrix()
        worst = max(worst, float(np.max(np.abs(R - R_world_forearm))))
    assert worst < 1e-6


def test_format_option_and_sto_suffix_write_the_same_motion(tracked):
    for out, extra in (("b.sto", []), ("b.txt", ["--format", "mot"])):
        done = run("track", "rec.csv", *ELBOW, "--out", out, *extra, cwd=tracked)
        assert done.returncode == 0, done.stderr
        body = (tracked / out).read_text().split("endheader\n", 1)[1]
        assert body == (tracked / "a.mot").read_text().split("endheader\n", 1)[1]
    # No temporary estimates left behind.
    assert sorted(p.name for p in tracked.iterdir() if p.name.startswith(".")) == []


def test_csv_with_orientations_keeps_the_csv(tracked):
    done = run("track", "rec.csv", *ELBOW, "--out", "c.csv", "--orientations", "c.sto", cwd=tracked)
    assert done.returncode == 0, done.stderr
    assert (tracked / "c.csv").read_text() == (tracked / "a.csv").read_text()
    assert (tracked / "c.sto").read_text() == (tracked / "o.sto").read_text()


PRISMATIC_URDF = """<robot name="slider">
  <link name="base"/>
  <joint name="slide" type="prismatic"><parent link="base"/><child link="carriage"/>
    <axis xyz="1 0 0"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
  <link name="carriage"/>
  <joint name="turn" type="revolute"><parent link="carriage"/><child link="arm"/>
    <axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <link name="arm"/>
  <joint name="imu_fixed" type="fixed"><parent link="arm"/><child link="arm_sensor"/>
    <origin xyz="0.3 0 0"/></joint>
  <link name="arm_sensor"/>
</robot>"""


def _write_estimates(path: Path, header: list[str], table: np.ndarray) -> Path:
    lines = [",".join(header)] + [",".join(f"{v:.12g}" for v in row) for row in table]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_prismatic_in_metres_revolute_in_degrees(tmp_path):
    limb = Limb(PRISMATIC_URDF, imus={"s": "arm_sensor"})
    t = np.arange(5) * 0.02
    slide, turn = 0.1 * t + 0.05, np.linspace(-2.5, 2.5, 5)
    header = ["time", "slide", "turn", "slide_std", "turn_std", "flags"]
    table = np.column_stack([t, slide, turn, 0 * t + 1e-3, 0 * t + 1e-2, 0 * t])
    est = _write_estimates(tmp_path / "e.csv", header, table)
    assert lo.write_opensim(est, limb, motion=tmp_path / "m.mot") == 5
    _, values = table_values(osim.TimeSeriesTable(str(tmp_path / "m.mot")))
    assert np.max(np.abs(values[:, 0] - slide)) < 1e-9  # metres, unchanged
    assert np.max(np.abs(np.radians(values[:, 1]) - turn)) < 1e-6


BALL_LEG = """<robot name="ball_leg">
  <link name="world"/>
  <joint name="pelvis" type="floating"><parent link="world"/><child link="pelvis_link"/></joint>
  <link name="pelvis_link"/>
  <joint name="hip" type="ball"><parent link="pelvis_link"/><child link="thigh"/></joint>
  <link name="thigh"/>
  <joint name="knee" type="revolute"><parent link="thigh"/><child link="shank"/>
    <origin xyz="0 0 -0.4"/><axis xyz="0 1 0"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <link name="shank"/>
</robot>"""


def _ball_limb() -> Limb:
    """A floating pelvis, a ball hip and a revolute knee (a URDF ``type="ball"`` joint), IMUs
    on the thigh and the shank."""
    site = {"xyz": (0.05, 0.0, -0.2), "rpy": (0.1, 0.2, 0.3)}
    return Limb(BALL_LEG, {"t": ImuSite("thigh", **site), "s": ImuSite("shank", **site)})


def test_ball_joint_and_root_as_body_fixed_xyz_euler(tmp_path):
    limb = _ball_limb()
    n = 40
    t = np.arange(n) * 0.01
    # The hip turns through +-180 deg about x: the Euler angles must stay continuous.
    hip = Rotation.from_rotvec(
        np.column_stack([np.linspace(2.5, 3.8, n), 0.2 + 0 * t, 0 * t - 0.3])
    )
    pelvis = Rotation.from_euler("ZYX", np.column_stack([np.linspace(0, 1, n), 0 * t + 0.1, 0 * t]))
    knee = np.linspace(0.1, 1.2, n)

    def wxyz(rot: Rotation) -> np.ndarray:
        return np.roll(rot.as_quat(), 1, axis=1)

    header = (
        ["time"] + [f"pelvis{s}" for s in lo.QUAT_SUFFIXES] + [f"hip{s}" for s in lo.QUAT_SUFFIXES]
    )
    header += ["knee", "knee_std", "pelvis_std_x", "pelvis_std_y", "pelvis_std_z"]
    header += ["hip_std_x", "hip_std_y", "hip_std_z", "flags"]
    table = np.column_stack([t, wxyz(pelvis), wxyz(hip), knee, np.full((n, 7), 0.01), 0 * t])
    est = _write_estimates(tmp_path / "e.csv", header, table)
    mot, ori = tmp_path / "m.mot", tmp_path / "o.sto"
    lo.write_opensim(est, limb, motion=mot, orientations=ori, chunk_rows=7)  # type: ignore[arg-type]

    motion = osim.TimeSeriesTable(str(mot))
    labels = list(motion.getColumnLabels())
    assert labels == ["pelvis_rx", "pelvis_ry", "pelvis_rz", "hip_rx", "hip_ry", "hip_rz", "knee"]
    _, values = table_values(motion)
    for k, rot in ((0, pelvis), (3, hip)):
        back = Rotation.from_euler("XYZ", values[:, k : k + 3], degrees=True)
        assert np.max(np.abs(back.as_matrix() - rot.as_matrix())) < 1e-6
        assert np.max(np.abs(np.diff(values[:, k : k + 3], axis=0))) < 10  # no 360 deg jumps
    assert np.max(np.abs(np.radians(values[:, 6]) - knee)) < 1e-6

    table_q = osim.TimeSeriesTableQuaternion(str(ori))
    assert list(table_q.getColumnLabels()) == ["thigh_imu", "shank_imu"]
    got = quaternions(table_q)
    R_world_thigh = pelvis * hip
    R_world_shank = R_world_thigh * Rotation.from_rotvec(np.column_stack([0 * t, knee, 0 * t]))
    for k, rot in ((0, R_world_thigh), (1, R_world_shank)):
        back = Rotation.from_quat(np.roll(got[:, k], -1, axis=1))
        assert np.max(np.abs(back.as_matrix() - rot.as_matrix())) < 1e-6
        assert np.all(got[:, k, 0] >= 0)


def test_missing_joint_column_is_an_error_and_writes_nothing(tmp_path):
    limb = Limb(PRISMATIC_URDF, imus={"s": "arm_sensor"})
    est = _write_estimates(
        tmp_path / "e.csv", ["time", "slide", "slide_std", "flags"], np.zeros((3, 4))
    )
    with pytest.raises(RecordingError, match=r"no column\(s\) turn .*joints in the file: slide"):
        lo.write_opensim(est, limb, motion=tmp_path / "m.mot")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["e.csv"]


def test_a_failure_midway_keeps_the_previous_file(tmp_path, monkeypatch):
    limb = Limb(PRISMATIC_URDF, imus={"s": "arm_sensor"})
    header = ["time", "slide", "turn", "slide_std", "turn_std", "flags"]
    est = _write_estimates(
        tmp_path / "e.csv", header, np.column_stack([np.arange(50.0), np.zeros((50, 5))])
    )
    (tmp_path / "m.mot").write_text("previous\n")
    calls = []

    def failing(table, cell="%.10g"):
        calls.append(len(table))
        if len(calls) == 2:
            raise OSError("disk full")
        return "x\n" * len(table)

    monkeypatch.setattr(lo, "_format_rows", failing)
    with pytest.raises(OSError, match="disk full"):
        lo.write_opensim(est, limb, motion=tmp_path / "m.mot", chunk_rows=10)
    assert (tmp_path / "m.mot").read_text() == "previous\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["e.csv", "m.mot"]


def test_a_bad_row_in_the_recording_still_gives_complete_files(tmp_path, elbow, elbow_recording):
    from limbtrack.errors import TimeStampError
    from limbtrack.tracker import Tracker

    rec, _ = elbow_recording
    rec.slice(0, 300).to_csv(tmp_path / "rec.csv")
    lines = (tmp_path / "rec.csv").read_text().splitlines()
    lines[251] = lines[249]  # data row 251 repeats row 249's time stamp
    (tmp_path / "rec.csv").write_text("\n".join(lines) + "\n")
    with pytest.raises(TimeStampError, match="data row 251"):
        lo.track_to_files(
            Tracker(elbow),
            tmp_path / "rec.csv",
            tmp_path / "a.mot",
            orientations=tmp_path / "o.sto",
            chunk_rows=100,
        )
    table = osim.TimeSeriesTable(str(tmp_path / "a.mot"))
    # every row before the bad one is kept (250), not only whole chunks
    assert table.getTableMetaDataAsString("nRows") == "250" and table.getNumRows() == 250
    assert osim.TimeSeriesTableQuaternion(str(tmp_path / "o.sto")).getNumRows() == 250
    # nothing else but the motion's 1-sigma and the fit summary of the rows tracked, partial
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "a.fit.json", "a.mot", "a_std.mot", "o.sto", "rec.csv"
    ]  # fmt: skip
    assert osim.TimeSeriesTable(str(tmp_path / "a_std.mot")).getNumRows() == 250
    fit = json.loads((tmp_path / "a.fit.json").read_text())
    assert fit["partial"] is True and fit["rows"] == 250 and "251" in fit["stopped"]


def test_a_bad_first_chunk_writes_no_file(tmp_path):
    (tmp_path / "rec.csv").write_text("time,w_gyr_x\n0,0\n")
    done = run("track", "rec.csv", *ELBOW, "--out", "a.mot", cwd=tmp_path)
    assert done.returncode == 1 and "missing column" in done.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rec.csv"]


def test_orientations_may_not_overwrite_the_motion(tracked):
    done = run("track", "rec.csv", *ELBOW, "--out", "x.mot", "--orientations", "x.mot", cwd=tracked)
    assert done.returncode == 1
    assert "outputs x.mot and x.mot (--orientations) are the same file" in done.stderr
    assert not (tracked / "x.mot").exists()


def test_format_for():
    assert lo.format_for("x.MOT") == "mot" and lo.format_for("x.sto") == "sto"
    assert lo.format_for("x.csv") == "csv" and lo.format_for("x") == "csv"
    assert lo.format_for("x.csv", "mot") == "mot"
    with pytest.raises(Exception, match="--format must be one of csv, mot, sto"):
        lo.format_for("x", "trc")


def test_euler_convention_is_opensims_body_fixed_xyz():
    a, b, c = 0.3, -0.4, 1.1
    R = pin.rpy.rpyToMatrix(0, 0, 0)
    Rx = Rotation.from_rotvec([a, 0, 0]).as_matrix()
    Ry = Rotation.from_rotvec([0, b, 0]).as_matrix()
    Rz = Rotation.from_rotvec([0, 0, c]).as_matrix()
    R = Rx @ Ry @ Rz
    quat_xyzw = Rotation.from_matrix(R).as_quat()
    got = lo.euler_xyz(np.roll(quat_xyzw, 1))[0]
    assert np.allclose(got, [a, b, c], atol=1e-12)
    assert math.isclose(float(np.degrees(got[2])), math.degrees(c))


# ---------------------------------------------------------------------- the 1-sigma motion
def test_the_std_companion_beside_the_motion_is_the_estimates_std_in_degrees(tracked):
    header, csv = lo.read_estimates(tracked / "a.csv")
    table = osim.TimeSeriesTable(str(tracked / "a_std.mot"))
    assert list(table.getColumnLabels()) == ["elbow_flexion", "forearm_pronation"]
    assert table.getTableMetaDataAsString("inDegrees") == "yes"
    _, values = table_values(table)
    index = {c: i for i, c in enumerate(header.header)}
    for k, joint in enumerate(("elbow_flexion", "forearm_pronation")):
        assert np.allclose(values[:, k], np.degrees(csv[:, index[f"{joint}_std"]]), atol=1e-6)
    assert values.min() > 0


def test_the_summary_names_the_std_companion(tmp_path, elbow_recording):
    rec, _ = elbow_recording
    rec.slice(0, 300).to_csv(tmp_path / "rec.csv")
    done = run("track", "rec.csv", *ELBOW, "--out", "m.sto", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert "  1-sigma of every coordinate [deg]: m_std.sto" in done.stdout.splitlines()
    assert (tmp_path / "m_std.sto").is_file()


def test_euler_std_agrees_with_sampled_rotations():
    """The first-order 1-sigma of X-Y-Z Euler angles against the spread of the angles of
    20,000 rotations R exp(d), d drawn with the stated 1-sigma in the child's axes."""
    rng = np.random.default_rng(2)
    for angles in ([0.3, -0.4, 1.1], [2.0, 1.1, -2.5], [-0.2, 0.05, 3.0]):
        R = Rotation.from_euler("XYZ", angles)
        sigma = np.array([0.01, 0.03, 0.02])
        samples = R * Rotation.from_rotvec(rng.normal(size=(20000, 3)) * sigma)
        spread = np.std(np.unwrap(samples.as_euler("XYZ") - angles, axis=0), axis=0)
        quat_wxyz = np.roll(R.as_quat(), 1)[None, :]
        predicted = lo.euler_xyz_std(quat_wxyz, sigma[None, :], axes="child")[0]
        assert np.allclose(predicted, spread, rtol=0.05), (angles, predicted, spread)
        # the same error in the parent's axes: R_true = exp(d) R
        samples = Rotation.from_rotvec(rng.normal(size=(20000, 3)) * sigma) * R
        spread = np.std(np.unwrap(samples.as_euler("XYZ") - angles, axis=0), axis=0)
        predicted = lo.euler_xyz_std(quat_wxyz, sigma[None, :], axes="parent")[0]
        assert np.allclose(predicted, spread, rtol=0.05), (angles, predicted, spread)
    # at gimbal lock the angles are unknown: capped, not infinite
    lock = np.roll(Rotation.from_euler("XYZ", [0.2, np.pi / 2, 0.1]).as_quat(), 1)[None, :]
    assert np.all(lo.euler_xyz_std(lock, sigma[None, :]) <= lo.MAX_EULER_STD)
