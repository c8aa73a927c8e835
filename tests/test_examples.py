"""The numbered examples run in fast mode and reach the figures they promise.

Each example is imported by path (its file name starts with a digit) and its
``main(fast=True, out_dir=tmp_path)`` is run. Bounds are a few times the fast-mode figures
measured when the examples were written (in brackets below), so they catch a tracker that
is wrong by degrees, not noise in the last digit.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

import pytest
from conftest import ROOT

EXAMPLES = ROOT / "examples"


def load_example(stem: str) -> ModuleType:
    """Import examples/<stem>.py as a module."""
    path = EXAMPLES / f"{stem}.py"
    name = f"limbtrack_example_{stem}"
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None, f"cannot import {path}"
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def run_fast(stem: str, out_dir: Path) -> dict:
    result = load_example(stem).main(fast=True, out_dir=out_dir)
    figure = result["figure"]
    assert figure is not None and Path(figure).is_file() and Path(figure).stat().st_size > 10_000
    assert Path(figure).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    return result


def test_every_example_is_tested():
    tested = {
        "00_paper_elbow",
        "01_custom_urdf",
        "02_human_arm_two_imus",
        "03_leg_three_imus",
        "04_robot_arm_ur5",
    }
    assert {p.stem for p in EXAMPLES.glob("[0-9][0-9]_*.py")} == tested


def test_00_paper_elbow_beats_the_paper(tmp_path):
    result = run_fast("00_paper_elbow", tmp_path)
    rmse = result["rmse_deg"]
    assert set(rmse) == {"elbow_flexion", "forearm_pronation"}
    # measured [0.04, 0.06] deg; the paper reports 2.1 and 3.1
    assert rmse["elbow_flexion"] < 0.5 and rmse["forearm_pronation"] < 0.5
    assert all(rmse[j] < result["paper_rmse_deg"][j] for j in rmse)
    # the starting pose is found from the first samples, not given
    assert all(abs(e) < 5.0 for e in result["start_error_deg"].values())
    assert result["samples"] == 2001


def test_01_custom_urdf_scales_attaches_and_tracks(tmp_path):
    result = run_fast("01_custom_urdf", tmp_path)
    assert result["shank_length_m"]["model"] == pytest.approx(0.43)
    assert result["shank_length_m"]["scaled"] == pytest.approx(0.40, abs=1e-12)
    # one shank IMU cannot see the ankle; the foot ImuSite fixes it
    assert len(result["shank_only_messages"]) == 1
    assert "'ankle_dorsiflexion': no IMU sees it" in result["shank_only_messages"][0]
    assert result["observability_messages"] == []
    # measured [0.08, 0.12] deg, starting pose not given
    assert result["rmse_deg"]["knee_extension"] < 1.0
    assert result["rmse_deg"]["ankle_dorsiflexion"] < 1.0
    assert "<robot" in (tmp_path / "knee_ankle.urdf").read_text()
    assert (tmp_path / "recording.csv").is_file()


def test_02_human_arm_api_and_cli_agree(tmp_path):
    result = run_fast("02_human_arm_two_imus", tmp_path)
    shoulder = ["left_shoulder_Z", "left_shoulder_X", "left_shoulder_Y"]
    assert set(result["heading_joints"]) == set(shoulder)
    assert any(m.startswith("heading not observable") for m in result["observability_messages"])
    rmse = result["rmse_deg"]
    # measured shoulder [0.46, 0.09, 0.52], elbow [0.06, 0.07] deg
    assert all(rmse[j] < 3.0 for j in shoulder), rmse
    assert rmse["left_elbow_Z"] < 1.0 and rmse["left_elbow_Y"] < 1.0, rmse
    assert result["restarts"] == 0
    # the CLI's CSV keeps 8 significant digits: measured 3e-6 deg
    assert result["cli_max_diff_deg"] is not None and result["cli_max_diff_deg"] < 1e-3
    assert (tmp_path / "estimates.csv").is_file()


def test_03_leg_tracks_six_joints(tmp_path):
    result = run_fast("03_leg_three_imus", tmp_path)
    assert result["joint_names"] == [
        "hip_flexion",
        "hip_adduction",
        "hip_rotation",
        "knee_flexion",
        "ankle_dorsiflexion",
        "ankle_inversion",
    ]
    assert set(result["heading_joints"]) <= {"hip_flexion", "hip_adduction", "hip_rotation"}
    assert result["heading_joints"]
    rmse = result["rmse_deg"]
    # measured hip [0.12, 0.49, 0.46], knee 0.04, ankle [0.10, 0.07] deg
    assert all(rmse[j] < 3.0 for j in ("hip_flexion", "hip_adduction", "hip_rotation")), rmse
    assert all(rmse[j] < 1.0 for j in ("knee_flexion", "ankle_dorsiflexion", "ankle_inversion")), (
        rmse
    )
    assert result["restarts"] == 0


def test_04_ur5_validation_rig(tmp_path):
    result = run_fast("04_robot_arm_ur5", tmp_path)
    assert len(result["joint_names"]) == 6
    assert result["heading_joints"] == ["shoulder_pan_joint"]
    lever = [m for m in result["observability_messages"] if "turns none of the IMUs" in m]
    assert len(lever) == 1 and "'shoulder_lift_joint', 'elbow_joint'" in lever[0]
    rmse = result["rmse_deg"]
    # measured [0.10, 0.73, 0.73, 0.15, 0.11, 0.16] deg (lift and elbow: their split is
    # seen by the lever arms alone, exact in the simulation)
    assert all(value < 3.0 for value in rmse.values()), rmse
    assert result["restarts"] == 0
