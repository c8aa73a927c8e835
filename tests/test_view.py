"""The 3-D replay: the server-side pose, the saved HTML, the missing extra, and what a real
headless Chromium shows (skipped, with the reason, where /usr/bin/chromium is absent)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT, write_motion_csv

from limbtrack.limb import Limb
from limbtrack.opensim import read_estimates
from limbtrack.simulate import random_trajectory

ARM_IMUS = {"upper": "upper_arm_imu", "wrist": "wrist_imu", "hand": "hand_imu"}
CHROMIUM = "/usr/bin/chromium"


def run(
    *args: str, cwd: Path | None = None, code: str | None = None
) -> subprocess.CompletedProcess:
    env = dict(
        os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])
    )
    command = ["-c", code] if code else ["-m", "limbtrack"]
    return subprocess.run(
        [sys.executable, *command, *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        env=env,
        timeout=300,
    )


@pytest.fixture(scope="module")
def arm_estimates(tmp_path_factory) -> Path:
    """Estimates of the shipped arm: a known motion, 1-sigma growing from 0.5 to 3 deg."""
    limb = Limb("arm", imus=ARM_IMUS)
    truth = random_trajectory(limb, 4.0, 50.0, seed=3)
    std = np.radians(np.linspace(0.5, 3.0, len(truth.time)))[:, None] * np.ones(limb.nv)
    path = tmp_path_factory.mktemp("view") / "arm.csv"
    write_motion_csv(path, limb, truth, std)
    return path


@pytest.fixture
def replay(arm_estimates):
    pytest.importorskip("viser", reason='pip install "limbtrack[view]"')
    from limbtrack.view import Replay

    columns, table = read_estimates(arm_estimates)
    r = Replay(Limb("arm", imus=ARM_IMUS, joints=list(columns.joints)), columns, table, port=0)
    yield r
    r.stop()


def test_slider_poses_the_limb_by_forward_kinematics(replay, arm_estimates):
    limb = replay.limb
    columns, table = read_estimates(arm_estimates)
    index = {c: i for i, c in enumerate(columns.header)}
    hand_0 = replay.links["hand"].node.position.copy()
    replay.slider.value = 2.0  # server side, as a user's drag would
    i = replay.current
    assert replay.time[i] == pytest.approx(2.0)
    theta = table[i, [index[j] for j in limb.joint_names]]
    T_world_hand = limb.T_world_imu(theta)[2]  # hand_imu
    imu_node = replay.imu_nodes[2]
    assert np.allclose(imu_node.position, T_world_hand.translation, atol=1e-6)
    assert np.linalg.norm(replay.links["hand"].node.position - hand_0) > 0.05
    # The joint text follows: angle and 1-sigma at that row, in degrees.
    expected = np.degrees(table[i, index["elbow_flexion"]])
    sigma = np.degrees(table[i, index["elbow_flexion_std"]])
    assert replay.joint_text["elbow_flexion"].content == (
        f"**elbow_flexion**: {expected:+.1f}° ± {sigma:.1f}°"
    )
    assert sigma > 1.0  # the second half of the motion has the larger 1-sigma


def test_every_link_is_drawn_and_every_imu_has_axes(replay):
    names = set(replay.links)
    assert {"upper_arm", "forearm", "hand", "wrist_imu"} <= names
    assert [n.name for n in replay.imu_nodes] == ["/imu/upper", "/imu/wrist", "/imu/hand"]
    assert replay.server.get_host() == "127.0.0.1"  # loopback only


MESH_URDF = """<robot name="boxes">
  <link name="base"><visual><origin xyz="0 0 0.1"/><geometry><box size="0.1 0.1 0.2"/></geometry>
  </visual></link>
  <joint name="hinge" type="revolute"><parent link="base"/><child link="arm"/>
    <origin xyz="0 0 0.2"/><axis xyz="0 1 0"/><limit lower="-2" upper="2" effort="1" velocity="1"/>
  </joint>
  <link name="arm"/>
  <joint name="tip_fixed" type="fixed"><parent link="arm"/><child link="tip_imu"/>
    <origin xyz="0.3 0 0"/></joint>
  <link name="tip_imu"/>
</robot>"""


def test_urdf_visuals_are_drawn_and_bare_links_get_bones(tmp_path):
    pytest.importorskip("viser", reason='pip install "limbtrack[view]"')
    from limbtrack.view import Replay

    (tmp_path / "e.csv").write_text("time,hinge,hinge_std,flags\n0,0.5,0.01,0\n0.1,0.7,0.01,0\n")
    columns, table = read_estimates(tmp_path / "e.csv")
    limb = Limb(MESH_URDF, imus={"tip": "tip_imu"})
    r = Replay(limb, columns, table, urdf=MESH_URDF, port=0)
    try:
        assert r.drawn == {"base": ["visual_0"], "arm": ["bone_tip_imu"]}
        r.slider.value = 0.1
        position, _ = r.link_pose("tip_imu")
        assert np.allclose(position, [0.3 * np.cos(0.7), 0, 0.2 - 0.3 * np.sin(0.7)], atol=1e-9)
    finally:
        r.stop()


def test_save_writes_one_self_contained_html(arm_estimates, tmp_path):
    pytest.importorskip("viser", reason='pip install "limbtrack[view]"')
    done = run("view", str(arm_estimates), "--urdf", "arm", "--save", "replay.html", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    html = (tmp_path / "replay.html").read_text()
    assert "window.__VISER_EMBED_DATA__=" in html and "<script" in html
    assert 'src="http' not in html  # nothing fetched from elsewhere
    assert len(html) > 100_000


def test_view_without_viser_names_the_extra(arm_estimates):
    code = (
        "import sys; sys.modules['viser'] = None\n"
        "from limbtrack.cli import main\n"
        "sys.exit(main(sys.argv[1:]))"
    )
    done = run("view", str(arm_estimates), "--urdf", "arm", code=code)
    assert done.returncode == 1
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1, done.stderr
    assert lines[0].startswith("limbtrack: error: ")
    assert lines[0].endswith('pip install "limbtrack[view]"')


def test_view_of_a_file_without_the_limbs_joints(tmp_path):
    pytest.importorskip("viser", reason='pip install "limbtrack[view]"')
    (tmp_path / "e.csv").write_text("time,knee,knee_std,flags\n0,0,0,0\n")
    done = run("view", str(tmp_path / "e.csv"), "--urdf", "arm")
    assert done.returncode == 1
    assert done.stderr.startswith(
        "limbtrack: error: the estimates have joint(s) knee that arm has not"
    )


# ---------------------------------------------------------------------- in a real browser
def _screenshot(url: str, path: Path, profile: Path) -> np.ndarray:
    """A screenshot by headless Chromium after 5 s of the page's (virtual) time, as RGB."""
    from PIL import Image

    command = [
        CHROMIUM,
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--enable-unsafe-swiftshader",  # WebGL in software: three.js needs it
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        # Without it, virtual time can stall on a page that redraws on websocket messages.
        "--run-all-compositor-stages-before-draw",
        f"--screenshot={path}",
        "--window-size=800,600",
        "--virtual-time-budget=5000",
        url,
    ]
    for attempt in range(2):  # one retry: the machine is shared and Chromium can stall
        try:
            subprocess.run(
                [*command, f"--user-data-dir={profile}{attempt}"],
                capture_output=True,
                timeout=90,
                check=True,
            )
            break
        except subprocess.TimeoutExpired:
            if attempt:
                raise
    return np.asarray(Image.open(path).convert("RGB"), dtype=float)


@pytest.mark.skipif(not Path(CHROMIUM).exists(), reason=f"no {CHROMIUM} (apt-get install chromium)")
def test_browser_shows_the_limb_and_the_slider_moves_it(replay, tmp_path):
    pytest.importorskip("PIL", reason="Pillow reads the screenshots")
    url = f"http://127.0.0.1:{replay.port}/"
    shot = tmp_path / "replay.png"
    first = _screenshot(url, shot, tmp_path / "p1")

    # The reference: the same server and GUI with the limb and IMUs hidden.
    replay.set_limb_visible(False)
    empty = _screenshot(url, tmp_path / "empty.png", tmp_path / "p2")
    replay.set_limb_visible(True)

    replay.slider.value = 2.5
    moved = _screenshot(url, tmp_path / "moved.png", tmp_path / "p3")
    keep = os.environ.get("LIMBTRACK_KEEP_SCREENSHOTS")
    if keep:
        for p in ("replay.png", "empty.png", "moved.png"):
            shutil.copy(tmp_path / p, Path(keep) / p)

    scene = (slice(150, 600), slice(0, 460))  # left of the GUI panel, below the notice
    limb_pixels = np.abs(first[scene] - empty[scene]).sum(axis=2) > 60
    assert limb_pixels.sum() > 1500, "the limb does not show"
    # The limb's colour (the bones' tan) is there, and the empty scene is nearly white.
    assert (np.abs(empty[scene] - 255).sum(axis=2) < 30).mean() > 0.98
    moved_pixels = np.abs(moved[scene] - first[scene]).sum(axis=2) > 60
    assert moved_pixels.sum() > 500, "moving the slider did not move the limb"
