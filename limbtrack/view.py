"""A 3-D replay of estimates in the browser, with viser (``pip install "limbtrack[view]"``).

The limb is posed at each row of an estimates CSV by Pinocchio's forward kinematics of the
estimated configuration (:func:`limbtrack.opensim._pinocchio_configuration`, the one place
that turns a row into q). Its geometry comes from the URDF through yourdfpy: the visual
meshes and primitives where the URDF has them; where a link has no visual (limbtrack's
shipped models are kinematics only) a capsule runs from the link's origin to each child
link's origin, so the chain is visible. Every IMU frame is drawn as axes (x red, y green,
z blue). The GUI holds a time slider, a play button, and per joint its angle and the
filter's 1-sigma; with a recording, the readings of each IMU at that time.

Only the loopback interface is served (127.0.0.1). :meth:`Replay.save_html` writes the
whole motion as one self-contained HTML file (viser's scene serializer and static client):
open it in a browser, no server needed. The GUI is not part of that file; the joint
angles and their 1-sigma are shown there as a label in the scene instead.
"""

from __future__ import annotations

import io as _io
import math
import threading
import time as _time
from collections.abc import Sequence
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pinocchio as pin

from limbtrack.errors import LimbtrackError
from limbtrack.opensim import (
    QUAT_SUFFIXES,
    EstimateColumns,
    _pinocchio_configuration,
    check_columns,
    euler_xyz,
)
from limbtrack.writer import write_text

if TYPE_CHECKING:
    from limbtrack.io import Recording
    from limbtrack.limb import Limb

INSTALL_HINT = 'pip install "limbtrack[view]"'
BONE_RADIUS = 0.018  # [m]
BONE_COLOR = (200, 170, 140)
JOINT_COLOR = (90, 110, 200)


class ViewUnavailable(LimbtrackError):
    """The replay's optional dependencies are missing."""

    def __init__(self, missing: str) -> None:
        self.missing = missing
        super().__init__(f"the 3-D replay needs {missing}, which is not installed: {INSTALL_HINT}")


def _require() -> tuple[Any, Any, Any]:
    """viser, yourdfpy and trimesh, or :class:`ViewUnavailable` naming the fix."""
    try:
        import viser
    except ImportError:
        raise ViewUnavailable("viser") from None
    try:
        import trimesh
        import yourdfpy
    except ImportError as e:
        raise ViewUnavailable(getattr(e, "name", None) or "yourdfpy") from None
    return viser, yourdfpy, trimesh


def _wxyz(R: np.ndarray) -> np.ndarray:
    """Quaternion (w, x, y, z) of a rotation matrix (Pinocchio's coeffs are x, y, z, w)."""
    return np.roll(np.asarray(pin.Quaternion(R).normalized().coeffs(), dtype=float), 1)


#: URDF joint types yourdfpy cannot pose (its forward kinematics knows one coordinate per
#: joint): given to it as fixed, since the replay takes every link's pose from Pinocchio
#: and only each link's own geometry from yourdfpy.
_NOT_FOR_YOURDFPY = ("ball", "spherical", "floating", "planar")


def _load_urdf(yourdfpy: Any, limb: Limb, urdf: str | Path | None) -> tuple[Any, dict[str, str]]:
    """The URDF as a yourdfpy object with its visual scene (meshes relative to the file),
    and every joint's type as the URDF writes it.

    Ball, floating and planar joints reach yourdfpy as fixed joints: it builds its scene by
    its own forward kinematics, which fails on them (an IndexError); the replay needs only
    each link's geometry in that link's frame, never yourdfpy's pose of it.
    """
    import xml.etree.ElementTree as ET

    from limbtrack.catalog import find_urdf

    if urdf is not None and isinstance(urdf, str) and "<robot" in urdf:
        text, folder = urdf, None
    else:
        path = find_urdf(urdf) if urdf is not None else limb.urdf_path
        if path is None:
            text, folder = limb.urdf_text, None
        else:
            text, folder = Path(path).read_text(encoding="utf-8"), Path(path).parent
    robot = ET.fromstring(text.encode("utf-8"))
    kinds = {j.get("name", ""): j.get("type", "") for j in robot.findall("joint")}
    for joint in robot.findall("joint"):
        if joint.get("type") in _NOT_FOR_YOURDFPY:
            joint.set("type", "fixed")
            for tag in ("axis", "limit"):
                for child in joint.findall(tag):
                    joint.remove(child)
    handler = partial(yourdfpy.filename_handler_magic, dir=folder) if folder is not None else None
    kwargs = {"filename_handler": handler} if handler is not None else {}
    loaded = yourdfpy.URDF.load(
        _io.StringIO(ET.tostring(robot, encoding="unicode")),
        build_scene_graph=True,
        load_meshes=True,
        **kwargs,
    )
    return loaded, kinds


@dataclass
class _Link:
    """A URDF link drawn in the scene: its Pinocchio frame and its scene node."""

    name: str
    frame_id: int
    node: Any


class Replay:
    """The estimated motion of a limb, served as a web page with viser.

    Args:
        limb: the limb the estimates are of (its model is posed; its IMUs are drawn).
        columns, table: the estimates (:func:`limbtrack.opensim.read_estimates`).
        urdf: the URDF for the geometry (default: ``limb.urdf_path``).
        recording: the IMU readings, shown beside the pose at the nearest sample (optional).
        port: the TCP port on 127.0.0.1 (0: any free port; see :attr:`port`).

    Attributes:
        server: the ``viser.ViserServer``.
        slider: the time slider [s]; setting its ``value`` poses the limb.
        joint_text: joint name -> the GUI markdown with its angle and 1-sigma.
    """

    def __init__(
        self,
        limb: Limb,
        columns: EstimateColumns,
        table: np.ndarray,
        urdf: str | Path | None = None,
        recording: Recording | None = None,
        port: int = 8080,
    ) -> None:
        viser, yourdfpy, trimesh = _require()
        check_columns(limb, columns)
        self.limb, self.columns, self.table = limb, columns, np.asarray(table, dtype=float)
        self._index = {c: i for i, c in enumerate(columns.header)}
        self.time = self.table[:, self._index["time"]]
        self.recording = recording
        self.data = limb.model.createData()
        self.server = viser.ViserServer(host="127.0.0.1", port=port, verbose=False)
        self.port: int = int(self.server.get_port())
        self.current = 0
        self._playing = threading.Event()
        self._stop = threading.Event()
        self._lock = threading.Lock()

        robot, self._urdf_kinds = _load_urdf(yourdfpy, limb, urdf)
        self._build_scene(robot, trimesh)
        self._build_gui()
        self.show(0)
        self._place_camera()
        self._player = threading.Thread(target=self._play_loop, daemon=True)
        self._player.start()

    # ------------------------------------------------------------------ scene
    def _build_scene(self, robot: Any, trimesh: Any) -> None:
        model, scene = self.limb.model, self.server.scene
        g = self.limb.gravity_world
        up = -g / np.linalg.norm(g)
        scene.set_up_direction(tuple(float(v) for v in up))
        self.groups = [scene.add_frame(g, show_axes=False) for g in ("/limb", "/imu")]
        links = [link.name for link in robot.robot.links if model.existFrame(link.name)]
        with_visual: set[str] = set()
        self.links: dict[str, _Link] = {}
        #: link -> names of the scene nodes drawn for it (URDF visuals, or bones)
        self.drawn: dict[str, list[str]] = {}
        for name in links:
            node = scene.add_frame(f"/limb/{name}", show_axes=False)
            self.links[name] = _Link(name, model.getFrameId(name), node)
        geometry = robot.scene.geometry if robot.scene is not None else {}
        for k, (geom_name, mesh) in enumerate(geometry.items()):
            link = robot.scene.graph.transforms.parents[geom_name]
            if link not in self.links:
                continue
            mesh = mesh.copy()
            mesh.apply_transform(robot.get_transform(geom_name, link))
            scene.add_mesh_trimesh(f"/limb/{link}/visual_{k}", mesh)
            self.drawn.setdefault(link, []).append(f"visual_{k}")
            with_visual.add(link)
        imu_links = {imu.frame for imu in self.limb.imus}

        def offset(joint: Any) -> np.ndarray:
            return (np.eye(4) if joint.origin is None else np.asarray(joint.origin))[:3, 3]

        # A link's bone to an IMU link is thin (a strap) unless it is the link's only bone.
        segment_bones = {
            j.parent
            for j in robot.robot.joints
            if j.child not in imu_links and np.linalg.norm(offset(j)) > 1e-6
        }
        for joint in robot.robot.joints:
            parent, child = joint.parent, joint.child
            if parent not in self.links or parent in with_visual:
                continue
            strap = child in imu_links and parent in segment_bones
            if self._add_bone(trimesh, f"/limb/{parent}/bone_{child}", offset(joint), strap):
                self.drawn.setdefault(parent, []).append(f"bone_{child}")
            if self._urdf_kinds.get(joint.name, joint.type) != "fixed":
                scene.add_icosphere(
                    f"/limb/{parent}/joint_{joint.name}",
                    radius=1.4 * BONE_RADIUS,
                    color=JOINT_COLOR,
                    position=tuple(offset(joint)),
                )
        self.imu_nodes = []
        for imu in self.limb.imus:
            self.imu_nodes.append(
                scene.add_frame(
                    f"/imu/{imu.name}", axes_length=0.08, axes_radius=0.006, origin_radius=0.012
                )
            )
            scene.add_label(f"/imu/{imu.name}/label", imu.name, position=(0.0, 0.0, 0.09))
        # The saved HTML has no GUI: there the angles and 1-sigma are this label.
        self.sigma_label = scene.add_label("/joints", "", visible=False)

    def _add_bone(self, trimesh: Any, name: str, offset: np.ndarray, to_imu: bool) -> bool:
        """A capsule from the parent link's origin to ``offset`` [m]; False if too short."""
        length = float(np.linalg.norm(offset))
        if length < 1e-6:
            return False
        radius = BONE_RADIUS * (0.4 if to_imu else 1.0)
        capsule = trimesh.creation.capsule(height=length, radius=radius)  # centred, along z
        capsule.apply_translation((0.0, 0.0, length / 2))  # from the link origin to the child
        z = offset / length
        helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        x = np.cross(helper, z)
        x /= np.linalg.norm(x)
        T = np.eye(4)
        T[:3, :3] = np.column_stack([x, np.cross(z, x), z])
        capsule.apply_transform(T)
        self.server.scene.add_mesh_simple(
            name,
            np.asarray(capsule.vertices, dtype=np.float32),
            np.asarray(capsule.faces, dtype=np.uint32),
            color=(150, 150, 150) if to_imu else BONE_COLOR,
        )
        return True

    def _place_camera(self) -> None:
        """Look at the limb's middle at the first row, from the side, seeing all of it."""
        g = self.limb.gravity_world
        up = -g / np.linalg.norm(g)
        points = np.array([self.link_pose(name)[0] for name in self.links] or [np.zeros(3)])
        centre = points.mean(axis=0)
        extent = max(0.6, 2.0 * float(np.max(np.linalg.norm(points - centre, axis=1))))
        helper = np.array([1.0, 0.0, 0.0]) if abs(up[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        side = helper - helper.dot(up) * up
        side /= np.linalg.norm(side)
        other = np.cross(up, side)
        position = centre + 0.85 * extent * (side - 0.8 * other + 0.35 * up)
        camera = self.server.initial_camera
        camera.position = tuple(float(v) for v in position)
        camera.look_at = tuple(float(v) for v in centre)
        camera.up = tuple(float(v) for v in up)
        self.sigma_label.position = tuple(float(v) for v in centre + 0.5 * extent * up)

    def set_limb_visible(self, visible: bool) -> None:
        """Show or hide the limb and the IMU frames (the GUI stays)."""
        for group in self.groups:
            group.visible = visible

    # ------------------------------------------------------------------ GUI
    def _build_gui(self) -> None:
        gui = self.server.gui
        t0, t1 = float(self.time[0]), float(self.time[-1])
        step = float(np.median(np.diff(self.time))) if len(self.time) > 1 else 1.0
        with gui.add_folder("Replay"):
            self.slider = gui.add_slider(
                "time [s]", min=t0, max=max(t1, t0 + step), step=step, initial_value=t0
            )
            self.play_button = gui.add_button("Play / pause")
            self.speed = gui.add_number("speed [x]", 1.0, min=0.05, max=20.0, step=0.05)
            self.row_text = gui.add_markdown("")
        with gui.add_folder("Joints (angle, 1-sigma)"):
            self.joint_text = {j: gui.add_markdown("") for j in self.columns.joints}
        self.reading_text = {}
        if self.recording is not None:
            with gui.add_folder("IMU readings"):
                self.reading_text = {n: gui.add_markdown("") for n in self.recording.imu_names}
        self.slider.on_update(lambda _: self.show(self.row_at(float(self.slider.value))))
        self.play_button.on_click(lambda _: self.toggle_play())

    def row_at(self, t: float) -> int:
        """The last row at or before time t [s]."""
        return int(
            np.clip(np.searchsorted(self.time, t + 1e-9, side="right") - 1, 0, len(self.time) - 1)
        )

    def joint_lines(self, i: int) -> dict[str, str]:
        """Per joint, its angle and 1-sigma at row i, in degrees (mm for prismatic)."""
        row, idx, out = self.table[i], self._index, {}
        model = self.limb.model
        for j in self.columns.scalar:
            jid = model.getJointId(j) if model.existJointName(j) else 0
            prismatic = jid > 0 and model.joints[jid].shortname().startswith("JointModelP")
            scale, unit = (1000.0, "mm") if prismatic else (180 / math.pi, "°")
            value, std = row[idx[j]] * scale, row[idx[f"{j}_std"]] * scale
            out[j] = f"**{j}**: {value:+.1f}{unit} ± {std:.1f}{unit}"
        for j in self.columns.quaternion:
            angles = np.degrees(euler_xyz(row[[idx[j + s] for s in QUAT_SUFFIXES]]))[0]
            stds = [row[idx[f"{j}_std_{a}"]] if f"{j}_std_{a}" in idx else math.nan for a in "xyz"]
            out[j] = f"**{j}** (XYZ): " + ", ".join(
                f"{a:+.1f}° ± {math.degrees(s):.1f}°" for a, s in zip(angles, stds)
            )
        return out

    # ------------------------------------------------------------------ posing
    def link_pose(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """World position [m] and orientation (w, x, y, z) of a link at the current row."""
        T = self.data.oMf[self.links[name].frame_id]
        return np.array(T.translation), _wxyz(T.rotation)

    def show(self, i: int) -> None:
        """Pose the limb at row i and update the text beside it."""
        with self._lock:
            i = int(np.clip(i, 0, len(self.time) - 1))
            self.current = i
            row = dict(zip(self.columns.header, self.table[i]))
            q = _pinocchio_configuration(self.limb, row)
            pin.framesForwardKinematics(self.limb.model, self.data, q)
            with self.server.atomic():
                for name, link in self.links.items():
                    position, wxyz = self.link_pose(name)
                    link.node.position, link.node.wxyz = position, wxyz
                for imu, node in zip(self.limb.imus, self.imu_nodes):
                    T = self.data.oMf[imu.frame_id]
                    node.position, node.wxyz = np.array(T.translation), _wxyz(T.rotation)
                lines = self.joint_lines(i)
                for j, text in lines.items():
                    self.joint_text[j].content = text
                self.sigma_label.text = "\n".join(t.replace("**", "") for t in lines.values())
                flags = int(row.get("flags", 0))
                self.row_text.content = (
                    f"row {i + 1} of {len(self.time)}, t = {self.time[i]:.3f} s, flags {flags}"
                )
                self._show_readings(float(self.time[i]))

    def _show_readings(self, t: float) -> None:
        rec = self.recording
        if rec is None or not self.reading_text:
            return
        k = int(np.clip(np.searchsorted(rec.time, t), 0, len(rec) - 1))
        for n, handle in self.reading_text.items():
            m = rec.imu_names.index(n)
            gyro, accel = rec.gyro[k, m], rec.accel[k, m]
            handle.content = (
                f"**{n}** gyro [rad/s] {gyro[0]:+.2f} {gyro[1]:+.2f} {gyro[2]:+.2f}; "
                f"acc [m/s²] {accel[0]:+.2f} {accel[1]:+.2f} {accel[2]:+.2f}"
            )

    # ------------------------------------------------------------------ playing
    def toggle_play(self) -> None:
        if self._playing.is_set():
            self._playing.clear()
        else:
            self._playing.set()

    def _play_loop(self) -> None:
        last = _time.perf_counter()
        while not self._stop.is_set():
            _time.sleep(1 / 30)
            now = _time.perf_counter()
            if self._playing.is_set():
                t = float(self.slider.value) + (now - last) * float(self.speed.value)
                if t > self.time[-1]:
                    t = float(self.time[0])  # loop
                self.slider.value = t
            last = now

    # ------------------------------------------------------------------ output
    def save_html(self, path: str | Path, fps: float = 30.0) -> Path:
        """The whole motion as one self-contained HTML file, at most ``fps`` poses per second."""
        self.sigma_label.visible = True
        serializer = self.server.get_scene_serializer()
        stride = max(1, int(round(1.0 / (fps * max(float(np.median(np.diff(self.time))), 1e-9)))))
        rows = list(range(0, len(self.time), stride)) if len(self.time) > 1 else [0]
        for a, b in zip(rows, rows[1:] + [rows[-1]]):
            self.show(a)
            serializer.insert_sleep(max(0.0, float(self.time[b] - self.time[a])))
        path = write_text(path, serializer.as_html(), what="replay")
        self.sigma_label.visible = False
        self.show(0)
        return path

    def serve_forever(self) -> None:
        """Block until Ctrl-C."""
        try:
            while True:
                _time.sleep(3600)
        finally:
            self.stop()

    def stop(self) -> None:
        self._stop.set()
        self.server.stop()


def default_imus(urdf: str | Path, joints: Sequence[str], base: str = "urdf") -> dict[str, str]:
    """IMUs to draw when none are named: the frames named ``...imu`` that ``joints`` move.

    With none, a frame on the child link of the last joint (a Limb needs one IMU); it is
    drawn like an IMU and named after its link. ``base`` is the limb's root, as for
    :class:`~limbtrack.limb.Limb`.
    """
    from limbtrack.errors import JointNotFound
    from limbtrack.limb import _load_full_model

    model, _ = _load_full_model(urdf, base)
    for j in joints:
        if not model.existJointName(j):
            raise JointNotFound(j, [model.names[k] for k in range(1, model.njoints)])
    tracked = {model.getJointId(j) for j in joints}

    def moved(joint: int) -> bool:
        while joint > 0:
            if joint in tracked:
                return True
            joint = model.parents[joint]
        return False

    bodies = [f for f in model.frames if f.type == pin.FrameType.BODY and moved(f.parentJoint)]
    found = {f.name: f.name for f in bodies if f.name.lower().endswith("imu")}
    if found:
        return found
    last = max(tracked, default=0)
    on_last = [f.name for f in bodies if f.parentJoint == last]
    if not on_last:
        raise LimbtrackError("no frame to draw an IMU on: name one with --imu NAME=FRAME")
    return {on_last[-1]: on_last[-1]}


def root_for(urdf: str | Path, columns: EstimateColumns) -> str:
    """The root to replay estimates on (``Limb(base=...)``): floating when they hold a
    ``root_joint`` the URDF has not (``track --base floating`` or ``ball`` names the root it
    adds so), else as the URDF says."""
    from limbtrack.limb import _load_full_model

    model, _ = _load_full_model(urdf, "urdf")
    added = "root_joint" in columns.quaternion and not model.existJointName("root_joint")
    return "floating" if added else "urdf"


def match_joints(urdf: str | Path, columns: EstimateColumns, base: str = "urdf") -> list[str]:
    """Check that estimates are of this URDF; return its movable joints they leave out
    (locked: drawn at 0).

    Raises:
        LimbtrackError: the estimates have joints the URDF has not (made with another URDF),
            or a joint in another form (one angle for a ball joint, a quaternion for a
            hinge), naming them.
    """
    from limbtrack.limb import _kind, _load_full_model

    model, _ = _load_full_model(urdf, base)
    kinds: dict[str, str | None] = {}
    for j in range(1, model.njoints):
        try:
            kinds[model.names[j]] = _kind(model, j)
        except LimbtrackError:  # a kind limbtrack does not track: no estimates hold it
            kinds[model.names[j]] = None
    unknown = [j for j in columns.joints if j not in kinds]
    if unknown:
        raise LimbtrackError(
            f"the estimates have joint(s) {', '.join(unknown)} that {urdf} has not (made with "
            f"another URDF?); its movable joints: {', '.join(kinds) or '(none)'}"
        )
    rotation = ("ball", "floating")
    wrong = [j for j in columns.scalar if kinds[j] in rotation]
    wrong += [j for j in columns.quaternion if kinds[j] not in rotation]
    if wrong:
        raise LimbtrackError(
            f"the estimates hold joint(s) {', '.join(wrong)} in another form than {urdf} "
            "has them (one angle for a ball joint, or a quaternion for a hinge): made with "
            "another URDF or --base?"
        )
    return [j for j in kinds if j not in columns.joints]


def quiet_server_messages() -> None:
    """Silence viser's own lines ("(viser) Server stopped"), which it prints through rich's
    global console from its server thread: for the command line, whose output is
    limbtrack's alone (a program using the API keeps them)."""
    import rich

    rich.reconfigure(quiet=True)
