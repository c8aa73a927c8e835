"""The OpenSim model limbtrack writes, read by the real ``opensim`` package: the motion
``limbtrack track`` writes, set on it, puts every IMU frame where the orientation table
says; OpenSense's IMU inverse kinematics with it and that table gives the motion back;
the IMU placer, on the model's default pose (the motion's first row), places the frames
where they are. On a hinge chain, a ball joint and a floating root, end to end through the
command line (skipped where opensim has no wheel)."""

from __future__ import annotations

import math
import subprocess
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from conftest import HIP_BALL, import_opensim, run_cli
from scipy.spatial.transform import Rotation

from limbtrack.errors import RecordingError
from limbtrack.limb import Limb
from limbtrack.measurement import SensorNoise
from limbtrack.opensim import euler_xyz, orientation_columns, segment_frames
from limbtrack.osim_model import PLACEHOLDER_MASS, first_pose, osim_model
from limbtrack.simulate import imu_readings, random_trajectory

osim = import_opensim()

#: Round-trip tolerance of the issue: every IMU frame within 0.05 deg of the table.
TOLERANCE_DEG = 0.05

#: Accuracy given to OpenSense's inverse kinematics solver.
SOLVER_ACCURACY = 1e-10
#: What OpenSim's IMU IK tool reaches at its fixed accuracy (1e-4) [deg].
TOOL_TOLERANCE_DEG = 0.1

#: name -> (URDF, --imu specs, extra track options, simulated seconds, rate [Hz])
CHAINS = {
    "hinge chain": ("leg", ["t=thigh_imu", "s=shank_imu", "f=foot_imu"], [], 4.0, 50.0),
    "ball joint": (HIP_BALL, ["t=thigh_imu", "s=shank_imu"], [], 4.0, 50.0),
    "floating root": ("ring_chain", [f"imu{k}=imu{k}" for k in range(1, 6)], [], 4.0, 40.0),
}


def run(*args: object, cwd: Path) -> subprocess.CompletedProcess:
    done = run_cli(*args, cwd=cwd, timeout=600)
    assert done.returncode == 0, done.stderr
    return done


@pytest.fixture(scope="module", params=list(CHAINS))
def tracked(request, tmp_path_factory):
    """A simulated recording tracked by ``limbtrack track`` into a .mot and a .sto, and the
    model ``limbtrack osim`` writes for it (default pose: the motion's first row)."""
    urdf, imus, extra, seconds, rate = CHAINS[request.param]
    folder = tmp_path_factory.mktemp(request.param.replace(" ", "_"))
    if "<robot" in urdf:
        (folder / "limb.urdf").write_text(urdf)
        urdf = str(folder / "limb.urdf")
    limb = Limb(urdf, imus=dict(spec.split("=") for spec in imus))
    truth = random_trajectory(limb, seconds, rate, seed=7)
    imu_readings(limb, truth, SensorNoise(0.01, 0.05), seed=8).to_csv(folder / "rec.csv")
    imu_args = [a for spec in imus for a in ("--imu", spec)]
    run("track", "rec.csv", "--urdf", urdf, *imu_args, *extra, "--out", "a.mot",
        "--orientations", "o.sto", cwd=folder)  # fmt: skip
    done = run(
        "osim", "--urdf", urdf, *imu_args, "--motion", "a.mot", "--out", "m.osim", cwd=folder
    )
    assert "default pose: the first row of a.mot" in done.stdout
    return request.param, folder, limb


def _rotation(frame, state) -> np.ndarray:
    R = frame.getTransformInGround(state).R()
    return np.array([[R.get(i, j) for j in range(3)] for i in range(3)])


def _frames(model, names):
    found = {}
    for component in model.getComponentsList():
        if component.getName() in names:
            assert component.getName() not in found, f"two components named {component.getName()}"
            found[component.getName()] = osim.Frame.safeDownCast(component)
    assert set(found) == set(names), (sorted(found), names)
    return found


def _motion(path: Path) -> tuple[list[str], np.ndarray]:
    table = osim.TimeSeriesTable(str(path))
    values = np.array(table.getMatrix().to_numpy()).reshape(table.getNumRows(), -1)
    return list(table.getColumnLabels()), values


def _quaternions(path: Path) -> tuple[list[str], np.ndarray]:
    table = osim.TimeSeriesTableQuaternion(str(path))
    out = np.empty((table.getNumRows(), table.getNumColumns(), 4))
    for i in range(table.getNumRows()):
        row = table.getRowAtIndex(i)
        for k in range(table.getNumColumns()):
            out[i, k] = [row.getElt(0, k).get(c) for c in range(4)]
    return list(table.getColumnLabels()), out


def _set(model, state, labels: list[str], row_deg: np.ndarray) -> None:
    coordinates = model.getCoordinateSet()
    for label, value in zip(labels, row_deg):
        coordinate = coordinates.get(label)
        rotational = coordinate.getMotionType() == 1  # Rotational
        coordinate.setValue(state, math.radians(value) if rotational else value, False)
    model.realizePosition(state)


def _angle_deg(R: np.ndarray, quat_wxyz: np.ndarray) -> float:
    w, x, y, z = quat_wxyz
    R_table = Rotation.from_quat([x, y, z, w]).as_matrix()
    return float(np.degrees(np.linalg.norm(pin.log3(R.T @ R_table))))


def test_the_motion_on_the_model_puts_every_imu_frame_where_the_table_says(tracked):
    name, folder, limb = tracked
    model = osim.Model(str(folder / "m.osim"))
    state = model.initSystem()
    labels, values = _motion(folder / "a.mot")
    columns, quats = _quaternions(folder / "o.sto")
    assert columns == orientation_columns(limb)
    frames = _frames(model, columns)
    worst = 0.0
    for i in range(len(values)):
        _set(model, state, labels, values[i])
        for k, column in enumerate(columns):
            worst = max(worst, _angle_deg(_rotation(frames[column], state), quats[i, k]))
    print(f"\n{name}: worst IMU frame vs the .sto over {len(values)} rows: {worst:.2g} deg")
    assert worst < TOLERANCE_DEG


def _ik(folder: Path, model: str, out: str) -> tuple[list[str], np.ndarray]:
    """OpenSense's IMU inverse kinematics tool on the orientation table: its motion."""
    tool = osim.IMUInverseKinematicsTool()
    tool.set_model_file(str(folder / model))
    tool.set_orientations_file(str(folder / "o.sto"))
    tool.set_sensor_to_opensim_rotations(osim.Vec3(0, 0, 0))  # ground is the URDF's root
    tool.set_results_directory(str(folder / out))
    tool.set_time_range(0, -math.inf)
    tool.set_time_range(1, math.inf)
    tool.run(False)
    return _motion(folder / out / "ik_o.mot")


def _solve(folder: Path, model_file: str) -> tuple[list[str], np.ndarray]:
    """OpenSense's inverse kinematics solver on the orientation table, frame by frame from
    the previous frame, at :data:`SOLVER_ACCURACY`: the coordinates [deg, m]."""
    model = osim.Model(str(folder / model_file))
    state = model.initSystem()
    table = osim.TimeSeriesTableQuaternion(str(folder / "o.sto"))
    rotations = osim.OpenSenseUtilities.convertQuaternionsToRotations(table)
    solver = osim.InverseKinematicsSolver(
        model, osim.MarkersReference(), osim.OrientationsReference(rotations),
        osim.SimTKArrayCoordinateReference(), math.inf,
    )  # fmt: skip
    solver.setAccuracy(SOLVER_ACCURACY)
    coordinates = model.getCoordinateSet()
    labels = [coordinates.get(i).getName() for i in range(coordinates.getSize())]
    rows = []
    for k, time in enumerate(table.getIndependentColumn()):
        state.setTime(time)
        solver.assemble(state) if k == 0 else solver.track(state)
        row = []
        for i in range(coordinates.getSize()):
            c = coordinates.get(i)
            rotational = c.getMotionType() == 1
            row.append(math.degrees(c.getValue(state)) if rotational else c.getValue(state))
        rows.append(row)
    return labels, np.array(rows)


def _worst_difference(limb: Limb, folder: Path, ik: tuple[list[str], np.ndarray]) -> float:
    """Largest difference [deg] between limbtrack's motion and OpenSense's, per joint: the
    angle of a 1-DoF joint, the rotation between the two for a ball joint or root."""
    labels, mine = _motion(folder / "a.mot")
    ik_labels, theirs = ik
    assert len(theirs) == len(mine)
    column = {c: i for i, c in enumerate(ik_labels)}
    worst = 0.0
    for joint in limb.joints:
        if joint.is_rotation:
            cols = [f"{joint.name}_r{a}" for a in "xyz"]
            a = Rotation.from_euler("XYZ", mine[:, [labels.index(c) for c in cols]], degrees=True)
            b = Rotation.from_euler("XYZ", theirs[:, [column[c] for c in cols]], degrees=True)
            worst = max(worst, float(np.degrees(np.max((a.inv() * b).magnitude()))))
        else:
            diff = mine[:, labels.index(joint.name)] - theirs[:, column[joint.name]]
            worst = max(worst, float(np.max(np.abs(diff))))
    return worst


def test_opensense_inverse_kinematics_reproduces_the_motion(tracked):
    """OpenSense's solver on the model and the table gives limbtrack's motion back within
    0.05 deg (measured: 1e-6 deg and below)."""
    name, folder, limb = tracked
    worst = _worst_difference(limb, folder, _solve(folder, "m.osim"))
    print(f"\n{name}: OpenSense IK solver vs limbtrack's .mot, worst joint: {worst:.2g} deg")
    assert worst < TOLERANCE_DEG


def test_the_imu_inverse_kinematics_tool_reproduces_the_motion(tracked):
    """The tool users run: OpenSim 4.6's IMUInverseKinematicsTool solves every frame to a
    fixed accuracy of 1e-4 (its accuracy property is not used), which leaves a few
    thousandths of a degree on the two-segment chains and up to 0.08 deg on RING's five."""
    name, folder, limb = tracked
    worst = _worst_difference(limb, folder, _ik(folder, "m.osim", "ik"))
    print(f"\n{name}: OpenSense IMU IK tool vs limbtrack's .mot, worst joint: {worst:.2g} deg")
    assert worst < TOOL_TOLERANCE_DEG


def test_the_imu_placer_on_the_default_pose_then_ik_reproduces_the_motion(tracked):
    """The README's route: IMUPlacer (the model stands in the recording's first pose), then
    IMU inverse kinematics on the calibrated model."""
    name, folder, limb = tracked
    placer = osim.IMUPlacer()
    placer.set_model_file(str(folder / "m.osim"))
    placer.set_orientation_file_for_calibration(str(folder / "o.sto"))
    placer.set_sensor_to_opensim_rotations(osim.Vec3(0, 0, 0))
    placer.run(False)
    placer.getCalibratedModel().printToXML(str(folder / "placed.osim"))
    worst = _worst_difference(limb, folder, _solve(folder, "placed.osim"))
    tool = _worst_difference(limb, folder, _ik(folder, "placed.osim", "ik_placed"))
    print(f"\n{name}: IMU placer + IK vs limbtrack's .mot, worst joint: solver {worst:.2g} deg,"
          f" tool {tool:.2g} deg")  # fmt: skip
    assert worst < TOLERANCE_DEG and tool < TOOL_TOLERANCE_DEG


def test_the_default_pose_is_the_first_row_and_coordinates_are_the_columns(tracked):
    _, folder, limb = tracked
    model = osim.Model(str(folder / "m.osim"))
    model.initSystem()
    labels, values = _motion(folder / "a.mot")
    coordinates = model.getCoordinateSet()
    for label, value in zip(labels, values[0]):
        coordinate = coordinates.get(label)
        scale = 180 / math.pi if coordinate.getMotionType() == 1 else 1.0
        assert coordinate.getDefaultValue() * scale == pytest.approx(value, abs=1e-6)
        assert not coordinate.getDefaultLocked() and not coordinate.getDefaultClamped()
    assert model.getGravity().get(2) == pytest.approx(-9.81)


# ---------------------------------------------------------------------- the model itself
def _load(text: str, folder: Path):
    (folder / "m.osim").write_text(text)
    model = osim.Model(str(folder / "m.osim"))
    return model, model.initSystem()


def test_joint_types_limits_and_inertias_follow_the_urdf(tmp_path):
    limb = Limb("ring_chain", imus={"i3": "imu3"})
    model, _ = _load(osim_model(limb), tmp_path)
    joint_set = model.getJointSet()
    joints = {
        joint_set.get(i).getName(): joint_set.get(i).getConcreteClassName()
        for i in range(joint_set.getSize())
    }
    assert joints["seg1_free"] == "FreeJoint" and joints["seg2_ball"] == "BallJoint"
    assert joints["seg3_rx"] == joints["seg4_ry"] == joints["seg5_rz"] == "PinJoint"
    assert joints["imu1_fixed"] == joints["imu3_fixed"] == "WeldJoint"
    body = model.getBodySet().get("seg2")
    assert body.getMass() == pytest.approx(1.0)
    assert [body.getMassCenter().get(i) for i in range(3)] == pytest.approx([0.1, 0.0, 0.0])
    inertia = body.getInertia().getMoments()
    assert [inertia.get(i) for i in range(3)] == pytest.approx([0.0004, 0.0035, 0.0035])
    leg = Limb("leg", imus={"s": "shank_imu"})
    model, _ = _load(osim_model(leg), tmp_path)
    knee = model.getCoordinateSet().get("knee_flexion")
    assert (knee.getRangeMin(), knee.getRangeMax()) == pytest.approx((0.0, 2.3562))
    assert model.getBodySet().get("shank").getMass() == PLACEHOLDER_MASS  # no URDF inertial
    # The URDF's IMU link shank_imu bears the orientation table's column name: the IMU
    # frame stands for it (OpenSense finds frames by name); other fixed links are welded.
    bodies = {model.getBodySet().get(i).getName() for i in range(model.getBodySet().getSize())}
    assert "shank_imu" not in bodies and {"thigh_imu", "heel", "toe"} <= bodies
    assert len(_frames(model, ["shank_imu"])) == 1


PRISMATIC = """<robot name="slider">
  <link name="base"/>
  <joint name="slide" type="prismatic"><parent link="base"/><child link="carriage"/>
    <origin xyz="0.1 0 0.2" rpy="0.3 0 0"/><axis xyz="0 1 1"/>
    <limit lower="-0.5" upper="0.5" effort="1" velocity="1"/></joint>
  <link name="carriage"/>
  <joint name="turn" type="revolute"><parent link="carriage"/><child link="arm"/>
    <origin xyz="0 0 0.1" rpy="0 0.4 1.0"/><axis xyz="1 -2 0.5"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <link name="arm"/>
  <joint name="imu_fixed" type="fixed"><parent link="arm"/><child link="arm_sensor"/>
    <origin xyz="0.3 0.01 -0.02" rpy="0.2 0.1 0"/></joint>
  <link name="arm_sensor"/>
</robot>"""


@pytest.mark.parametrize(
    ("urdf", "imus", "base"),
    [
        (PRISMATIC, {"s": "arm_sensor"}, "urdf"),  # a slider and an oblique hinge
        ("arm", {"t": "trunk_imu", "u": "upper_arm_imu", "w": "wrist_imu"}, "floating"),
        ("arm", {"w": "wrist_imu"}, "ball"),
    ],
)
def test_every_imu_frame_and_site_matches_pinocchio(urdf, imus, base, tmp_path):
    """Random configurations set on the model: the IMU frames' orientations are the
    segments' and their origins the IMU sites, as Pinocchio computes them."""
    limb = Limb(urdf, imus=imus, base=base)
    model, state = _load(osim_model(limb), tmp_path)
    frames = _frames(model, orientation_columns(limb))
    rng = np.random.default_rng(3)
    data = limb.model.createData()
    for _ in range(10):
        q = limb.random_configuration(rng)
        labels, row = [], []
        for joint in limb.joints:
            if joint.is_rotation:
                angles = euler_xyz(np.roll(q[joint.idx_q : joint.idx_q + 4], 1))[0]
                labels += [f"{joint.name}_r{a}" for a in "xyz"]
                row += list(np.degrees(angles))
            else:
                labels.append(joint.name)
                row.append(
                    q[joint.idx_q] if joint.kind == "prismatic" else np.degrees(q[joint.idx_q])
                )
        _set(model, state, labels, np.array(row))
        pin.framesForwardKinematics(limb.model, data, limb.configuration(q))
        for (_, fid), imu, column in zip(
            segment_frames(limb), limb.imus, orientation_columns(limb)
        ):
            frame = frames[column]
            R = _rotation(frame, state)
            assert np.degrees(np.linalg.norm(pin.log3(R.T @ data.oMf[fid].rotation))) < 1e-9
            p = frame.getPositionInGround(state)
            site = data.oMf[imu.frame_id].translation
            assert np.allclose([p.get(i) for i in range(3)], site, atol=1e-12)


def test_untracked_joints_are_locked_at_the_reference(tmp_path):
    limb = Limb("arm", imus={"w": "wrist_imu"}, joints=["elbow_flexion"],
                reference_pose={"shoulder_flexion": 0.3})  # fmt: skip
    model, _ = _load(osim_model(limb), tmp_path)
    flexion = model.getCoordinateSet().get("shoulder_flexion")
    assert flexion.getDefaultLocked() and flexion.getDefaultValue() == pytest.approx(0.3)
    assert not model.getCoordinateSet().get("elbow_flexion").getDefaultLocked()


def test_first_pose_of_a_file_without_a_tracked_joint_is_refused(tmp_path):
    limb = Limb("elbow_forearm", imus={"w": "wrist_imu"})
    (tmp_path / "m.mot").write_text(
        "m\nversion=1\nnRows=1\nnColumns=2\ninDegrees=yes\nendheader\ntime\telbow_flexion\n0\t30\n"
    )
    with pytest.raises(RecordingError, match=r"no column\(s\) forearm_pronation for the limb"):
        first_pose(limb, tmp_path / "m.mot")
    (tmp_path / "e.csv").write_text("time,knee,knee_std,flags\n0,0,0,0\n")
    with pytest.raises(RecordingError, match=r"no estimates of joint\(s\) elbow_flexion, forearm"):
        first_pose(limb, tmp_path / "e.csv")
