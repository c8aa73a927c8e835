"""The 3-D replay: the server-side pose, the saved HTML, the missing extra, and what a real
headless Chromium shows (skipped, with the reason, where /usr/bin/chromium is absent)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from conftest import ROOT, write_motion_csv

from limbtrack.limb import Limb
from limbtrack.opensim import _pinocchio_configuration, read_estimates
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
def _screenshot(
    url: str, path: Path, profile: Path, budget_ms: int = 5000, size: str = "800,600"
) -> np.ndarray:
    """A screenshot by headless Chromium after ``budget_ms`` of the page's (virtual) time,
    as RGB."""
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
        f"--window-size={size}",
        f"--virtual-time-budget={budget_ms}",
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


# ---------------------------------------------------------------------- every joint kind
RING_IMUS = {f"imu{k}": f"imu{k}" for k in range(1, 6)}
TRUNK_IMUS = {"trunk": "trunk_imu", "upper": "upper_arm_imu", "wrist": "wrist_imu"}
#: The shipped ring_chain (floating root, ball joint, three hinges) and the arm on a
#: floating trunk: (estimates fixture, URDF, IMUs, base).
JOINT_KINDS = pytest.mark.parametrize(
    ("fixture", "urdf", "imus", "base"),
    [("ring_estimates", "ring_chain", RING_IMUS, "urdf"),
     ("trunk_estimates", "arm", TRUNK_IMUS, "floating")],
)  # fmt: skip
needs_chromium = pytest.mark.skipif(
    not Path(CHROMIUM).exists(), reason=f"no {CHROMIUM} (apt-get install chromium)"
)


def _kinds_estimates(folder: Path, urdf: str, imus: dict, base: str = "urdf") -> Path:
    """Estimates of a known motion of a chain with ball joints or a moving root."""
    from conftest import write_estimates

    limb = Limb(urdf, imus=imus, base=base)
    truth = random_trajectory(limb, 4.0, 30.0, seed=3)
    return write_estimates(folder / f"{urdf}_{base}.csv", limb, truth, np.radians(1.0))


@pytest.fixture(scope="module")
def ring_estimates(tmp_path_factory) -> Path:
    return _kinds_estimates(tmp_path_factory.mktemp("ring"), "ring_chain", RING_IMUS)


@pytest.fixture(scope="module")
def trunk_estimates(tmp_path_factory) -> Path:
    return _kinds_estimates(tmp_path_factory.mktemp("trunk"), "arm", TRUNK_IMUS, "floating")


def _limb_pixels(shown: np.ndarray, empty: np.ndarray) -> int:
    scene = (slice(150, shown.shape[0] - 60), slice(0, 460))  # below the notice, left of GUI
    return int((np.abs(shown[scene] - empty[scene]).sum(axis=2) > 60).sum())


@JOINT_KINDS
def test_the_live_replay_poses_ball_joints_and_moving_roots(request, fixture, urdf, imus, base):
    """Server side: every IMU frame where Pinocchio puts it, for the ball joint and the
    floating root as for the hinges; the joint text gives the rotation's X-Y-Z angles."""
    pytest.importorskip("viser", reason='pip install "limbtrack[view]"')
    from limbtrack.view import Replay

    columns, table = read_estimates(request.getfixturevalue(fixture))
    limb = Limb(urdf, imus=imus, joints=list(columns.joints), base=base)
    replay = Replay(limb, columns, table, port=0)
    try:
        for t in (1.0, 3.0):
            replay.slider.value = t
            i = replay.current
            q = _pinocchio_configuration(limb, dict(zip(columns.header, table[i])))
            data = limb.model.createData()
            pin.framesForwardKinematics(limb.model, data, q)
            for imu, node in zip(limb.imus, replay.imu_nodes):
                assert np.allclose(node.position, data.oMf[imu.frame_id].translation, atol=1e-6)
        rotation = next(j for j in columns.quaternion)
        assert "(XYZ): " in replay.joint_text[rotation].content
    finally:
        replay.stop()


@needs_chromium
@JOINT_KINDS
def test_browser_shows_the_live_replay_of_every_joint_kind(
    request, tmp_path, fixture, urdf, imus, base
):
    pytest.importorskip("viser", reason='pip install "limbtrack[view]"')
    pytest.importorskip("PIL", reason="Pillow reads the screenshots")
    from limbtrack.view import Replay

    columns, table = read_estimates(request.getfixturevalue(fixture))
    limb = Limb(urdf, imus=imus, joints=list(columns.joints), base=base)
    replay = Replay(limb, columns, table, port=0)
    try:
        url = f"http://127.0.0.1:{replay.port}/"
        first = _screenshot(url, tmp_path / "first.png", tmp_path / "p1", 1000)
        replay.set_limb_visible(False)
        empty = _screenshot(url, tmp_path / "empty.png", tmp_path / "p2", 1000)
        replay.set_limb_visible(True)
        replay.slider.value = 3.0
        moved = _screenshot(url, tmp_path / "moved.png", tmp_path / "p3", 1000)
    finally:
        replay.stop()
    assert _limb_pixels(first, empty) > 1000, "the limb does not show"
    assert _limb_pixels(moved, first) > 300, "moving the slider did not move the limb"


@needs_chromium
@JOINT_KINDS
def test_browser_shows_the_saved_replay_of_every_joint_kind(
    request, tmp_path, fixture, urdf, imus, base
):
    """``view --save`` through the command line (a root_joint in the estimates: the URDF's
    root is floating without being told), against the same replay saved with the limb
    hidden."""
    pytest.importorskip("viser", reason='pip install "limbtrack[view]"')
    pytest.importorskip("PIL", reason="Pillow reads the screenshots")
    from limbtrack.view import Replay

    estimates = request.getfixturevalue(fixture)
    imu_args = [a for name, frame in imus.items() for a in ("--imu", f"{name}={frame}")]
    done = run("view", str(estimates), "--urdf", urdf, *imu_args, "--save", "shown.html",
               cwd=tmp_path)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert done.stderr == "" and "wrote shown.html" in done.stdout
    columns, table = read_estimates(estimates)
    hidden = Replay(Limb(urdf, imus=imus, joints=list(columns.joints), base=base), columns,
                    table, port=0)  # fmt: skip
    try:
        hidden.set_limb_visible(False)
        hidden.save_html(tmp_path / "hidden.html")
    finally:
        hidden.stop()
    # the player's first frames (software WebGL renders every frame of virtual time: slow)
    shown, empty = (
        _screenshot((tmp_path / f"{name}.html").as_uri(), tmp_path / f"{name}.png",
                    tmp_path / f"profile_{name}", budget_ms=100, size="640,480")
        for name in ("shown", "hidden")
    )  # fmt: skip
    assert _limb_pixels(shown, empty) > 1000, "the saved replay does not show the limb"


def test_estimates_of_another_urdf_are_refused_naming_the_joints(ring_estimates, tmp_path):
    pytest.importorskip("viser", reason='pip install "limbtrack[view]"')
    done = run("view", str(ring_estimates), "--urdf", "arm", "--save", "r.html", cwd=tmp_path)
    assert done.returncode == 1
    first = done.stderr.splitlines()[0]
    assert first.startswith("limbtrack: error: the estimates have joint(s) seg3_rx, seg4_ry, ")
    (tmp_path / "e.csv").write_text(
        "time,seg2_ball,seg2_ball_std,flags\n0,0.1,0.01,0\n"  # a ball joint as one angle
    )
    done = run("view", "e.csv", "--urdf", "ring_chain", "--save", "r.html", cwd=tmp_path)
    assert done.returncode == 1 and "joint(s) seg2_ball in another form" in done.stderr
    assert not (tmp_path / "r.html").exists()


def test_a_single_tracked_joint_is_replayed_with_a_note_on_the_others(tmp_path):
    pytest.importorskip("viser", reason='pip install "limbtrack[view]"')
    (tmp_path / "e.csv").write_text("time,elbow_flexion,elbow_flexion_std,flags\n0,0.5,0.01,0\n"
                                    "0.1,0.7,0.01,0\n")  # fmt: skip
    done = run("view", "e.csv", "--urdf", "elbow_forearm", "--save", "r.html", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert "note: the estimates have no joint(s) forearm_pronation of elbow_forearm" in done.stdout
    assert (tmp_path / "r.html").stat().st_size > 100_000


SLIDER = """<robot name="slider">
  <link name="base"/>
  <joint name="slide" type="prismatic"><parent link="base"/><child link="carriage"/>
    <axis xyz="1 0 0"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
  <link name="carriage"/>
  <joint name="turn" type="revolute"><parent link="carriage"/><child link="arm"/>
    <axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <link name="arm"/>
  <joint name="imu_fixed" type="fixed"><parent link="arm"/><child link="arm_imu"/>
    <origin xyz="0.3 0 0"/></joint>
  <link name="arm_imu"/>
</robot>"""


def test_the_replay_slides_a_prismatic_joint(tmp_path):
    """A prismatic joint [m] and a hinge: the IMU where the slide and the turn put it, the
    slide's text in mm."""
    pytest.importorskip("viser", reason='pip install "limbtrack[view]"')
    from limbtrack.view import Replay

    (tmp_path / "e.csv").write_text(
        "time,slide,turn,slide_std,turn_std,flags\n0,0.0,0.0,0.001,0.01,0\n1,0.25,1.0,0.002,0.01,0\n"
    )
    columns, table = read_estimates(tmp_path / "e.csv")
    limb = Limb(SLIDER, imus={"s": "arm_imu"})
    replay = Replay(limb, columns, table, urdf=SLIDER, port=0)
    try:
        replay.slider.value = 1.0
        assert np.allclose(
            replay.imu_nodes[0].position, [0.25 + 0.3 * np.cos(1.0), 0.3 * np.sin(1.0), 0]
        )
        assert replay.joint_text["slide"].content == "**slide**: +250.0mm ± 2.0mm"
    finally:
        replay.stop()
