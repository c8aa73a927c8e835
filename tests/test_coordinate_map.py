"""Coordinate maps: limbtrack's motion columns onto another model's coordinates (name,
scale, offset), the shipped maps of the arm and the leg onto Rajagopal et al. (2016), their
refusals by message, and, where Rajagopal2016.osim is at hand
($LIMBTRACK_RAJAGOPAL_OSIM; opensim-org/opensim-models, Models/Rajagopal), each map's signs
and offsets against that model itself."""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from conftest import import_opensim, write_motion_csv
from conftest import run_cli as run

from limbtrack import opensim as lo
from limbtrack.coordinate_map import CoordinateMap, CoordinateMapError
from limbtrack.limb import Limb
from limbtrack.simulate import random_trajectory

ARM_IMUS = {"upper": "upper_arm_imu", "wrist": "wrist_imu", "hand": "hand_imu"}

#: The shipped maps as the README documents them: joint -> (coordinate, scale, offset [deg]).
RAJAGOPAL = {
    "arm_rajagopal2016": {
        "shoulder_flexion": ("arm_flex_r", 1.0, 0.0),
        "shoulder_abduction": ("arm_add_r", -1.0, 0.0),
        "shoulder_rotation": ("arm_rot_r", 1.0, 0.0),
        "elbow_flexion": ("elbow_flex_r", 1.0, 0.0),
        "forearm_pronation": ("pro_sup_r", 1.0, 90.0),
        "wrist_flexion": ("wrist_flex_r", 1.0, 0.0),
        "wrist_deviation": ("wrist_dev_r", 1.0, 0.0),
    },
    "leg_rajagopal2016": {
        "hip_flexion": ("hip_flexion_r", 1.0, 0.0),
        "hip_adduction": ("hip_adduction_r", 1.0, 0.0),
        "hip_rotation": ("hip_rotation_r", 1.0, 0.0),
        "knee_flexion": ("knee_angle_r", 1.0, 0.0),
        "ankle_dorsiflexion": ("ankle_angle_r", 1.0, 0.0),
        "ankle_inversion": ("subtalar_angle_r", 1.0, 0.0),
    },
}


@pytest.mark.parametrize("name", list(RAJAGOPAL))
def test_the_shipped_maps_are_as_documented(name):
    cmap = CoordinateMap.read(name)
    assert {e[0]: e[1:] for e in cmap.entries} == RAJAGOPAL[name]
    limb = Limb(name.split("_")[0], imus={"x": "foot_imu" if "leg" in name else "hand_imu"})
    assert {e[0] for e in cmap.entries} == set(limb.joint_names)  # every joint mapped


@pytest.fixture(scope="module")
def arm_estimates(tmp_path_factory) -> tuple[Path, Limb]:
    limb = Limb("arm", imus=ARM_IMUS)
    truth = random_trajectory(limb, 2.0, 50.0, seed=5)
    std = np.radians(np.linspace(0.5, 2.0, len(truth.time)))[:, None] * np.ones(limb.nv)
    path = tmp_path_factory.mktemp("map") / "arm.csv"
    return write_motion_csv(path, limb, truth, std), limb


def test_the_map_renames_and_rescales_the_motion_and_its_std(arm_estimates, tmp_path):
    osim = import_opensim()
    estimates, limb = arm_estimates
    cmap = CoordinateMap.read("arm_rajagopal2016")
    lo.write_opensim(estimates, limb, tmp_path / "r.mot", std_motion=tmp_path / "r_std.mot",
                     coordinate_map=cmap)  # fmt: skip
    columns, table = lo.read_estimates(estimates)
    index = {c: i for i, c in enumerate(columns.header)}
    for path, std in ((tmp_path / "r.mot", False), (tmp_path / "r_std.mot", True)):
        read = osim.TimeSeriesTable(str(path))
        labels = list(read.getColumnLabels())
        values = np.array(read.getMatrix().to_numpy()).reshape(read.getNumRows(), -1)
        assert labels == [RAJAGOPAL["arm_rajagopal2016"][j][0] for j in limb.joint_names]
        for joint, (coordinate, scale, offset) in RAJAGOPAL["arm_rajagopal2016"].items():
            mine = np.degrees(table[:, index[f"{joint}_std" if std else joint]])
            expected = abs(scale) * mine if std else scale * mine + offset
            assert np.allclose(values[:, labels.index(coordinate)], expected, atol=1e-6)


def test_a_map_row_for_a_locked_joint_is_skipped(tmp_path):
    limb = Limb("arm", imus={"w": "wrist_imu"})  # the wrist joints are not tracked
    truth = random_trajectory(limb, 0.5, 20.0, seed=1)
    estimates = write_motion_csv(tmp_path / "e.csv", limb, truth)
    lo.write_opensim(estimates, limb, tmp_path / "m.mot",
                     coordinate_map=CoordinateMap.read("arm_rajagopal2016"))  # fmt: skip
    header = (tmp_path / "m.mot").read_text().split("endheader\n")[1].splitlines()[0]
    assert header.split("\t")[1:] == ["arm_flex_r", "arm_add_r", "arm_rot_r", "elbow_flex_r",
                                      "pro_sup_r"]  # fmt: skip


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("joint,coord,scale,offset\n", r"the first line must be the header joint,coordinate"),
        ("joint,coordinate,scale,offset\nelbow_flexion,e,0,0\n", r"scale must be a non-zero"),
        ("joint,coordinate,scale,offset\nelbow_flexion,e,x,0\n", r"row 2: scale and offset must"),
        ("joint,coordinate,scale,offset\nelbow_flexion,e,1\n", r"row 2 must be joint,coordinate"),
        (
            "joint,coordinate,scale,offset\nelbow_flexion,e,1,0\nforearm_pronation,e,1,0\n",
            r"coordinate 'e' is the target twice",
        ),
        ("# a comment\njoint,coordinate,scale,offset\nknee,k,1,0\n", r"maps knee, which the limb"),
    ],
)
def test_bad_maps_are_refused_by_message(text, message, tmp_path):
    limb = Limb("elbow_forearm", imus={"w": "wrist_imu"})
    (tmp_path / "map.csv").write_text(text)
    truth = random_trajectory(limb, 0.2, 20.0, seed=1)
    estimates = write_motion_csv(tmp_path / "e.csv", limb, truth)
    with pytest.raises(CoordinateMapError, match=message):
        lo.write_opensim(estimates, limb, tmp_path / "m.mot",
                         coordinate_map=CoordinateMap.read(tmp_path / "map.csv"))  # fmt: skip
    assert not (tmp_path / "m.mot").exists()


def test_the_command_line_refuses_a_map_for_a_csv_and_an_unknown_map(tmp_path, elbow_recording):
    rec, _ = elbow_recording
    rec.slice(0, 100).to_csv(tmp_path / "rec.csv")
    base = ["track", "rec.csv", "--urdf", "elbow_forearm", "--imu", "wrist=wrist_imu"]
    res = run(*base, "--out", "a.csv", "--coordinate-map", "arm_rajagopal2016", cwd=tmp_path)
    assert res.returncode == 1 and res.stderr.startswith(
        "limbtrack: error: --coordinate-map renames the columns of an OpenSim motion: give --out"
    )
    res = run(*base, "--out", "a.mot", "--coordinate-map", "nope", cwd=tmp_path)
    assert res.returncode == 1
    assert (
        "no coordinate map 'nope': give a CSV file" in res.stderr
        and "arm_rajagopal2016" in res.stderr
    )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rec.csv"]


# ---------------------------------------------------------------------- against Rajagopal
RAJAGOPAL_OSIM = os.environ.get("LIMBTRACK_RAJAGOPAL_OSIM")
#: Child body in Rajagopal2016.osim of each mapped coordinate.
RAJAGOPAL_BODY = {
    "arm_flex_r": "humerus_r", "arm_add_r": "humerus_r", "arm_rot_r": "humerus_r",
    "elbow_flex_r": "ulna_r", "pro_sup_r": "radius_r", "wrist_flex_r": "hand_r",
    "wrist_dev_r": "hand_r", "hip_flexion_r": "femur_r", "hip_adduction_r": "femur_r",
    "hip_rotation_r": "femur_r", "knee_angle_r": "tibia_r", "ankle_angle_r": "talus_r",
    "subtalar_angle_r": "calcn_r",
}  # fmt: skip
#: How far each Rajagopal axis lies from limbtrack's [deg]: its oblique elbow (the carrying
#: angle), radio-ulnar, wrist, knee and ankle axes, and the subtalar axis limbtrack
#: simplifies to the foot's long axis. A sign error would put them about 180 deg apart.
AXIS_OBLIQUITY_DEG = {"elbow_flex_r": 14, "knee_angle_r": 15, "ankle_angle_r": 13,
                      "subtalar_angle_r": 40}  # fmt: skip
#: limbtrack's world axes in OpenSim's: x forward, limbtrack's y (left) is -z, z (up) is y.
C_OPENSIM_LIMBTRACK = np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])


@pytest.mark.skipif(
    not (RAJAGOPAL_OSIM and Path(RAJAGOPAL_OSIM).is_file()),
    reason="set LIMBTRACK_RAJAGOPAL_OSIM to Rajagopal2016.osim (opensim-org/opensim-models)",
)
@pytest.mark.parametrize("name", list(RAJAGOPAL))
def test_each_mapped_joint_turns_rajagopals_segment_the_same_way(name):
    """From limbtrack's zero pose (mapped: Rajagopal's forearm at 90 deg, neutral), each
    joint alone by +20 deg turns the distal segment about an axis within its obliquity of
    Rajagopal's, by the same angle, the same way."""
    osim = import_opensim()
    model = osim.Model(RAJAGOPAL_OSIM)
    for coordinate in ("wrist_flex_r", "wrist_dev_r", "subtalar_angle_r"):
        model.getCoordinateSet().get(coordinate).set_locked(False)
    state = model.initSystem()
    cmap = CoordinateMap.read(name)
    limb = Limb(name.split("_")[0], imus={"x": "foot_imu" if "leg" in name else "hand_imu"})
    data = limb.model.createData()
    names, targets = limb.joint_names, cmap.names(limb.joint_names)

    def rajagopal(body: str, q_deg: np.ndarray) -> np.ndarray:
        for coordinate, value in zip(targets, cmap.apply(names, q_deg[None, :])[0]):
            model.getCoordinateSet().get(coordinate).setValue(state, math.radians(value), False)
        model.realizePosition(state)
        R = model.getBodySet().get(body).getTransformInGround(state).R()
        return np.array([[R.get(i, j) for j in range(3)] for i in range(3)])

    def limbtrack(k: int, q_deg: np.ndarray) -> np.ndarray:
        pin.framesForwardKinematics(limb.model, data, limb.configuration(np.radians(q_deg)))
        child = next(i for i, f in enumerate(limb.model.frames)
                     if f.parentJoint == k + 1 and f.type == pin.FrameType.BODY)  # fmt: skip
        return data.oMf[child].rotation.copy()

    for k, (joint, coordinate) in enumerate(zip(names, targets)):
        zero, moved = np.zeros(len(names)), np.zeros(len(names))
        moved[k] = 20.0
        body = RAJAGOPAL_BODY[coordinate]
        turn_theirs = pin.log3(rajagopal(body, moved) @ rajagopal(body, zero).T)
        turn_ours = C_OPENSIM_LIMBTRACK @ pin.log3(limbtrack(k, moved) @ limbtrack(k, zero).T)
        cos = turn_theirs @ turn_ours / np.linalg.norm(turn_theirs) / np.linalg.norm(turn_ours)
        apart = math.degrees(math.acos(np.clip(cos, -1, 1)))
        print(f"{joint} -> {coordinate}: axes {apart:.1f} deg apart")
        assert apart < AXIS_OBLIQUITY_DEG.get(coordinate, 4), (joint, coordinate, apart)
        assert math.degrees(np.linalg.norm(turn_theirs)) == pytest.approx(20, abs=1.5)
