"""Real recordings with ground truth, loaded for validation: the OpenAXES UR5 arm.

The OpenAXES Example Robot Dataset (Webering, Fahnemann, Stanislawski 2023,
doi 10.25835/psqqs9w0, as repackaged in the RING supplementary repository) has IMUs on a
UR5 robot arm and link orientations computed from the joint encoders. It lives outside the
project (``../shared/data/openaxes_ur5``, see :func:`default_data_root`); nothing here is
shipped with limbtrack.

What the files are, as established from the data (see ``tests/test_datasets.py``):

* ``groundtruth/robot-<trial>/<segment>.csv``: ``TIME`` [us, 125 Hz] and a unit quaternion
  ``QUATERNION_0..3`` (w, x, y, z) per segment, ``R_world_segment``. The segments are UR5
  links (:data:`SEGMENT_LINKS`): every relative rotation between neighbours is a rotation
  about one fixed axis (off-axis part < 1e-15 rad), and the four frames coincide at the start, so
  the joints are q0 + q1 (humerus), then one hinge each: elbow (humerus -> radius, about the
  segments' x), wrist 1 (radius -> carpus, about x), wrist 2 (carpus -> digitus, about y).
  Wrist 3 is not in the data. All five move in every trial (:func:`load_openaxes`).
* The ground-truth "world" is the robot base turned about the vertical: with the UR5 of
  example-robot-data at its start pose (:data:`START_POSE`, the UR "home" with the arm
  straight up, where every link frame equals the base frame), ``R_world_segment =
  R_WORLD_BASE @ R_base_link(q) @ R_LINK_SEGMENT.T`` reproduces the data to 1e-9 degrees at
  every sample. The pan axis is world z, and the accelerometers (turned into that world by
  the ground truth and the estimated mounting) read "up" along world +z throughout the motion
  and within 1.2-1.7 degrees at rest (both IMUs tilt the same way: a common accelerometer
  misalignment or bias, or a base tilt of that size; one rest pose cannot tell them apart).
  Gravity is taken as (0, 0, -9.81) m/s^2 in the UR5's base frame.
* Orientations alone fix the joint angles only up to a mirror image: negating shoulder
  lift, elbow and wrist 1 about the start pose and turning the base by 180 degrees about
  the vertical gives identical link orientations (the lateral offsets along the parallel
  axes are the only difference, and no recording here can see them). :data:`R_WORLD_BASE`
  picks the branch whose angles stay within (-pi, pi): elbow in [-121, 0] degrees, wrist 1 in
  [-90, 31.5] degrees. The mirror branch is ``2 * START_POSE - q`` for those three joints.
* ``synced_imu/<trial>/<segment>_adx.csv``: the radius and carpus IMUs (``_adx``: the
  ADXL355 accelerometer) resampled onto the ground-truth time base. Their axes are
  turned by about 90 degrees about the link x axis from the link frame; the accelerometers
  read ~4 % low (|f| = 9.39 and 9.49 m/s^2 at rest); vibration of the arm gives
  accelerometer residuals of 0.3-0.7 m/s^2 rms against the encoder kinematics.

Example:
    >>> trial = load_openaxes(default_data_root(), "circle-100")  # doctest: +SKIP
    >>> limb = openaxes_limb(trial.R_link_imu)                     # doctest: +SKIP
"""

from __future__ import annotations

import math
import os
import types
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

from limbtrack.errors import LimbtrackError, RecordingError
from limbtrack.io import Recording
from limbtrack.limb import ImuSite, Limb
from limbtrack.vendors import read_openaxes

#: OpenAXES segment -> link of the UR5 (example-robot-data ``ur5_robot.urdf``).
SEGMENT_LINKS: dict[str, str] = {
    "humerus": "upper_arm_link",
    "radius": "forearm_link",
    "carpus": "wrist_1_link",
    "digitus": "wrist_2_link",
}
#: UR5 joints the ground truth determines, in chain order (wrist_3_joint is not recorded).
JOINTS: tuple[str, ...] = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
)
#: (proximal, distal) segment -> the one UR5 joint between them.
JOINT_BETWEEN: dict[tuple[str, str], str] = {
    ("humerus", "radius"): "elbow_joint",
    ("radius", "carpus"): "wrist_1_joint",
    ("carpus", "digitus"): "wrist_2_joint",
}
#: The segments that carry an IMU in ``synced_imu``.
IMU_SEGMENTS: tuple[str, ...] = ("radius", "carpus")
#: UR5 joint angles [rad] at the first sample of every trial: the arm points straight up.
START_POSE: dict[str, float] = {
    "shoulder_pan_joint": 0.0,
    "shoulder_lift_joint": -math.pi / 2,
    "elbow_joint": 0.0,
    "wrist_1_joint": -math.pi / 2,
    "wrist_2_joint": 0.0,
    "wrist_3_joint": 0.0,
}
#: Ground-truth world from the UR5 base frame: a quarter turn about the vertical z.
R_WORLD_BASE: np.ndarray = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
#: Every segment's frame in its UR5 link's frame (the same for all four):
#: segment x = link -y, segment y = link -z, segment z = link x.
R_LINK_SEGMENT: np.ndarray = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
#: IMU origins in their links [m], fitted to the low-passed accelerometers (lever arm of the
#: encoder kinematics, circle-100 and circle-250 agree within ~0.1 m laterally, 0.04 m along
#: the arm); the readings hardly depend on them at these speeds.
IMU_POSITIONS: dict[str, tuple[float, float, float]] = {
    "radius": (0.01, 0.045, 0.33),
    "carpus": (-0.03, -0.07, 0.06),
}
#: Nominal IMU mountings: the estimated ones rounded to the nearest quarter turns.
#: Both IMUs sit turned -90 degrees about the link x axis (IMU y = link -z, IMU z = link y).
NOMINAL_R_LINK_IMU: dict[str, np.ndarray] = {
    "radius": np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]]),
    "carpus": np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]]),
}
#: Joints :func:`openaxes_limb` tracks by default (elbow locked: see there).
TRACKED_JOINTS: tuple[str, ...] = ("shoulder_pan_joint", "shoulder_lift_joint", "wrist_1_joint")
#: Rate of the ground-truth time base [Hz].
RATE_HZ = 125.0
#: Gyro-to-ground-truth delays searched by :func:`estimate_mounting` [s].
MAX_DELAY = 0.05

MOUNTING_METHOD = (
    "R_link_imu per IMU solves Wahba's problem (SVD, Kabsch) between the gyro readings and "
    "the angular velocity of the link in its own axes, omega_link[k] = (log(R_k^T R_k+1) + "
    "log(R_k-1^T R_k)) / (2 dt), with R_k = R_world_link from the ground truth: it minimises "
    "sum_k |omega_link[k] - R_link_imu gyro(t_k + delay)|^2, the gyro linearly interpolated, "
    "for the delay in +-50 ms (1 ms grid) that gives the smallest residual. The "
    "accelerometer is not used (its axes may differ from the gyro's by ~1 degree)."
)


def default_data_root() -> Path:
    """The folder of the shared real recordings.

    ``$LIMBTRACK_SHARED_DATA`` if set; else ``../shared/data`` beside the source checkout
    (the folder holding ``limbtrack/``) or, for an installed package, beside the current
    directory's project (``./../shared/data``). The folder may not exist:
    :func:`load_openaxes` says so.
    """
    env = os.environ.get("LIMBTRACK_SHARED_DATA")
    if env:
        return Path(env)
    candidates = [
        Path(__file__).resolve().parents[1].parent / "shared" / "data",
        Path.cwd().resolve().parent / "shared" / "data",
    ]
    for path in candidates:
        if path.is_dir():
            return path
    return candidates[0]


@dataclass(frozen=True)
class OpenAxesTrial:
    """One OpenAXES UR5 trial: IMU readings and the encoder ground truth on one time base.

    Attributes:
        name: trial name, e.g. ``"circle-100"``.
        recording: raw IMU readings, IMUs ``"radius"`` and ``"carpus"``, each in its own axes
            (gyro [rad/s], accel [m/s^2], as :func:`limbtrack.vendors.read_openaxes` gives).
        time: sample times [s] from the first ground-truth sample, shape (N,).
        quat_wxyz: segment -> ``R_world_segment`` as unit quaternions (w, x, y, z), shape
            (N, 4), in the ground-truth world (:data:`R_WORLD_BASE`).
        joint_angles: UR5 joint -> angle [rad], shape (N,), in the URDF's convention
            (:data:`JOINTS`; ``shoulder_pan_joint`` counts from the start heading).
        R_link_imu: IMU -> rotation of its axes in its link's frame, shape (3, 3), from
            :func:`estimate_mounting`.
        mounting_residual: IMU -> rms misfit [rad/s] of the rotated gyro against the ground
            truth angular velocity at the best delay.
        gyro_delay: IMU -> delay [s] of the gyro behind the ground truth that fits best
            (negative: the gyro leads).
        accel_gain: IMU -> mean accelerometer magnitude at rest / 9.81 (~0.96).
        mounting_method: how ``R_link_imu`` was obtained.
    """

    name: str
    recording: Recording
    time: np.ndarray
    quat_wxyz: Mapping[str, np.ndarray]
    joint_angles: Mapping[str, np.ndarray]
    R_link_imu: Mapping[str, np.ndarray]
    mounting_residual: Mapping[str, float]
    gyro_delay: Mapping[str, float]
    accel_gain: Mapping[str, float]
    mounting_method: str = field(default=MOUNTING_METHOD, repr=False)

    def __len__(self) -> int:
        return len(self.time)

    def R_world_link(self, segment: str) -> np.ndarray:
        """Ground-truth ``R_world_link`` of a segment's UR5 link, shape (N, 3, 3)."""
        if segment not in self.quat_wxyz:
            raise LimbtrackError(
                f"no segment {segment!r}; segments: {', '.join(sorted(self.quat_wxyz))}"
            )
        return quat_wxyz_to_matrix(self.quat_wxyz[segment]) @ R_LINK_SEGMENT.T

    def scaled_recording(self) -> Recording:
        """The recording with each accelerometer divided by its :attr:`accel_gain`."""
        gain = np.array([self.accel_gain[n] for n in self.recording.imu_names])
        rec = self.recording
        return Recording(
            rec.time.copy(),
            list(rec.imu_names),
            rec.gyro.copy(),
            rec.accel / gain[None, :, None],
            rec.source,
        )

    def truth_for(self, limb: Limb) -> np.ndarray:
        """Ground truth of ``limb``'s tracked joints [rad], shape (N, nv), in its order.

        Shoulder lift and elbow have parallel axes and the forearm's orientation depends on
        their sum only: when one of them is locked (at its reference pose) and the other is
        tracked, the tracked one's truth is the sum minus the locked value, which keeps the
        link orientations the IMUs see exact.
        """
        ref = {**START_POSE, **limb.reference_pose}
        pair = {"shoulder_lift_joint": "elbow_joint", "elbow_joint": "shoulder_lift_joint"}
        out = np.empty((len(self), limb.nv))
        for i, name in enumerate(limb.joint_names):
            if name not in self.joint_angles:
                raise LimbtrackError(
                    f"joint {name!r} has no ground truth; joints: {', '.join(JOINTS)}"
                )
            value = self.joint_angles[name].copy()
            other = pair.get(name)
            if other is not None and other not in limb.joint_names:
                value += self.joint_angles[other] - ref[other]
            out[:, i] = value
        return out


# ---------------------------------------------------------------------------- rotations
def quat_wxyz_to_matrix(quat_wxyz: np.ndarray) -> np.ndarray:
    """Rotation matrices of quaternions (w, x, y, z), shape (N, 4) -> (N, 3, 3); normalised."""
    q = np.asarray(quat_wxyz, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def _log3(R: np.ndarray) -> np.ndarray:
    """Rotation vectors of rotation matrices, shape (N, 3, 3) -> (N, 3) [rad]."""
    return np.array([pin.log3(np.ascontiguousarray(r)) for r in R])


def body_rate(R_world_link: np.ndarray, time: np.ndarray) -> np.ndarray:
    """Angular velocity in the link's own axes [rad/s] by central differences, shape (N, 3).

    ``omega[k] = (log(R_k-1^T R_k) / dt_k-1 + log(R_k^T R_k+1) / dt_k) / 2`` (one-sided at
    the ends); ``R_world_link`` shape (N, 3, 3), ``time`` [s] shape (N,).
    """
    R = np.asarray(R_world_link, dtype=float)
    dt = np.diff(np.asarray(time, dtype=float))
    step = _log3(np.einsum("nji,njk->nik", R[:-1], R[1:])) / dt[:, None]
    omega = np.empty((len(R), 3))
    omega[1:-1] = 0.5 * (step[:-1] + step[1:])
    omega[0], omega[-1] = step[0], step[-1]
    return omega


def wahba(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The rotation R minimising ``sum_k |a_k - R b_k|^2`` (Kabsch / SVD), shape (3, 3)."""
    H = np.asarray(b, float).T @ np.asarray(a, float)
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(Vt.T @ U.T))
    return Vt.T @ np.diag([1.0, 1.0, d]) @ U.T


def estimate_mounting(
    R_world_link: np.ndarray,
    gyro_imu: np.ndarray,
    time: np.ndarray,
    max_delay: float = MAX_DELAY,
) -> tuple[np.ndarray, float, float]:
    """Rotation of an IMU on its link from its gyro and the link's true orientation.

    Solves Wahba's problem between ``omega_link`` (:func:`body_rate`) and the gyro readings
    shifted by a delay tau: ``min_R sum_k |omega_link(t_k) - R gyro(t_k + tau)|^2``, for tau
    on a 1 ms grid in [-max_delay, max_delay]. The rotation is observable when the link
    turns about at least two independent axes of its own (here pan and the lift/elbow/wrist
    hinges). The accelerometer is not used.

    Args:
        R_world_link: ground-truth orientations, shape (N, 3, 3).
        gyro_imu: gyro readings in the IMU's axes [rad/s], shape (N, 3); NaN rows skipped.
        time: [s], shape (N,).
        max_delay: largest delay searched [s] (0: no search).

    Returns:
        (R_link_imu shape (3, 3), rms residual [rad/s], delay tau [s]; positive when the gyro
        lags the ground truth).
    """
    time = np.asarray(time, float)
    omega = body_rate(R_world_link, time)
    gyro = np.asarray(gyro_imu, float)
    ok = np.all(np.isfinite(gyro), axis=1)
    if ok.sum() < 10:
        raise RecordingError("estimate_mounting needs at least 10 finite gyro samples")
    n_steps = int(round(max_delay / 1e-3))
    best: tuple[float, np.ndarray, float] | None = None
    inner = (time >= time[0] + max_delay) & (time <= time[-1] - max_delay)
    for tau in np.arange(-n_steps, n_steps + 1) * 1e-3:
        shifted = np.column_stack([np.interp(time + tau, time[ok], gyro[ok, i]) for i in range(3)])
        use = inner & ok
        R = wahba(omega[use], shifted[use])
        resid = float(np.sqrt(np.mean(np.sum((omega[use] - shifted[use] @ R.T) ** 2, axis=1))))
        if best is None or resid < best[0] - 1e-12:
            best = (resid, R, float(tau))
    assert best is not None
    return best[1], best[0], best[2]


# ---------------------------------------------------------------------------- joint angles
def _ry_angle(M: np.ndarray) -> np.ndarray:
    return np.arctan2(M[:, 0, 2], M[:, 0, 0])


def ur5_joint_angles(R_world_link: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """UR5 joint angles [rad] from link orientations in the ground-truth world.

    With ``R_b = R_WORLD_BASE^T R_world_link`` per link, the URDF gives
    ``R_b(upper_arm) = Rz(pan) Ry(pi/2 + lift)``, ``R(upper_arm)^T R(forearm) = Ry(elbow)``,
    ``R(forearm)^T R(wrist_1) = Ry(pi/2 + wrist_1)``, ``R(wrist_1)^T R(wrist_2) = Rz(wrist_2)``;
    each angle is read off with atan2 and unwrapped over time from the start pose.

    Args:
        R_world_link: segment name (:data:`SEGMENT_LINKS`) -> shape (N, 3, 3).

    Returns:
        joint name (:data:`JOINTS`) -> shape (N,).
    """
    Rb = {s: np.einsum("ji,njk->nik", R_WORLD_BASE, R_world_link[s]) for s in SEGMENT_LINKS}

    def rel(a: str, b: str) -> np.ndarray:
        return np.einsum("nji,njk->nik", Rb[a], Rb[b])

    M = Rb["humerus"]
    angles = {
        "shoulder_pan_joint": np.arctan2(-M[:, 0, 1], M[:, 1, 1]),
        "shoulder_lift_joint": np.arctan2(-M[:, 2, 0], M[:, 2, 2]) - math.pi / 2,
        "elbow_joint": _ry_angle(rel("humerus", "radius")),
        "wrist_1_joint": _ry_angle(rel("radius", "carpus")) - math.pi / 2,
    }
    M = rel("carpus", "digitus")
    angles["wrist_2_joint"] = np.arctan2(M[:, 1, 0], M[:, 0, 0])
    out = {}
    for name in JOINTS:
        a = np.unwrap(angles[name])
        out[name] = a - 2 * math.pi * round((a[0] - START_POSE[name]) / (2 * math.pi))
    return out


# ---------------------------------------------------------------------------- loading
def _trials(root: Path) -> list[str]:
    folder = root / "openaxes_ur5" / "synced_imu"
    return sorted(p.name for p in folder.iterdir() if p.is_dir()) if folder.is_dir() else []


def _read_truth(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """TIME [us] shape (N,) and quaternions (w, x, y, z) shape (N, 4) of a ground-truth CSV."""
    try:
        header = path.read_text().splitlines()[0].split(",")
    except (OSError, IndexError) as e:
        raise RecordingError(f"cannot read ground truth {path}: {e}") from None
    wanted = ["TIME"] + [f"QUATERNION_{i}" for i in range(4)]
    names = [h.strip() for h in header]
    missing = [w for w in wanted if w not in names]
    if missing:
        raise RecordingError(f"{path}: missing column(s) {', '.join(missing)}; has {names}")
    table = np.loadtxt(
        path, delimiter=",", skiprows=1, usecols=[names.index(w) for w in wanted], ndmin=2
    )
    if not np.all(np.isfinite(table)):
        raise RecordingError(f"{path}: non-finite values in the ground truth")
    return table[:, 0], table[:, 1:]


def load_openaxes(root: Path | str | None = None, trial: str = "circle-100") -> OpenAxesTrial:
    """Load an OpenAXES UR5 trial with its ground truth, joint angles and IMU mountings.

    Args:
        root: the shared data folder holding ``openaxes_ur5/`` (default
            :func:`default_data_root`).
        trial: ``"circle-100"`` or ``"circle-250"`` (any folder of ``synced_imu/``).

    Returns:
        The trial (see :class:`OpenAxesTrial`).

    Raises:
        RecordingError: missing folder, trial or file; ground truth and IMU files of
            different lengths or time bases.
    """
    root = default_data_root() if root is None else Path(root)
    base = root / "openaxes_ur5"
    if not base.is_dir():
        raise RecordingError(
            f"no OpenAXES data at {base}; set LIMBTRACK_SHARED_DATA to the folder that "
            "holds openaxes_ur5/"
        )
    available = _trials(root)
    if trial not in available:
        raise RecordingError(
            f"no OpenAXES trial {trial!r} in {base}; trials: {', '.join(available) or '(none)'}"
        )
    imu_dir = base / "synced_imu" / trial
    truth_dir = base / "groundtruth" / f"robot-{trial}"
    rec = read_openaxes({s: imu_dir / f"{s}_adx.csv" for s in IMU_SEGMENTS}, RATE_HZ)
    quats: dict[str, np.ndarray] = {}
    time_us: np.ndarray | None = None
    for seg in SEGMENT_LINKS:
        t_us, q = _read_truth(truth_dir / f"{seg}.csv")
        if time_us is None:
            time_us = t_us
        elif len(t_us) != len(time_us) or np.any(t_us != time_us):
            raise RecordingError(f"{truth_dir}: {seg}.csv has another time base than humerus.csv")
        quats[seg] = q / np.linalg.norm(q, axis=1, keepdims=True)
    assert time_us is not None
    time = (time_us - time_us[0]) * 1e-6
    if len(rec) != len(time) or not np.allclose(rec.time, time, atol=1e-6):
        raise RecordingError(
            f"{imu_dir}: {len(rec)} IMU rows on index/{RATE_HZ:g} Hz, but the ground truth "
            f"has {len(time)} rows at its own time stamps; they must match"
        )
    R_wl = {s: quat_wxyz_to_matrix(q) @ R_LINK_SEGMENT.T for s, q in quats.items()}
    joints = ur5_joint_angles(R_wl)
    mount, resid, delay, gain = {}, {}, {}, {}
    for k, seg in enumerate(rec.imu_names):
        R, r, tau = estimate_mounting(R_wl[seg], rec.gyro[:, k], time)
        mount[seg], resid[seg], delay[seg] = R, r, tau
        rest = np.linalg.norm(rec.gyro[:, k], axis=1) < 0.01  # [rad/s]
        norms = np.linalg.norm(rec.accel[rest, k], axis=1)
        gain[seg] = float(np.mean(norms) / 9.81) if norms.size else 1.0
    for arr in (time, *quats.values(), *joints.values(), *mount.values()):
        arr.flags.writeable = False
    ro = types.MappingProxyType
    return OpenAxesTrial(
        trial,
        rec,
        time,
        ro(quats),
        ro(joints),
        ro(mount),
        ro(resid),
        ro(delay),
        ro(gain),
    )


# ---------------------------------------------------------------------------- the limb
def openaxes_limb(
    mounting: Mapping[str, np.ndarray] | str = "nominal",
    joints: Sequence[str] = TRACKED_JOINTS,
    positions: Mapping[str, Sequence[float]] | None = None,
    gravity: Sequence[float] = (0.0, 0.0, -9.81),
) -> Limb:
    """The UR5 of example-robot-data with the OpenAXES radius and carpus IMUs on it.

    The radius IMU is on ``forearm_link``, the carpus IMU on ``wrist_1_link``, so wrist 1 is
    the joint between them; the forearm itself moves with pan, lift and elbow (a moving
    base). Its orientation depends on pan and on lift + elbow only (parallel axes), so the
    default tracks pan, lift and wrist 1 with the elbow locked at 0: the tracked lift then
    stands for lift + elbow (:meth:`OpenAxesTrial.truth_for` gives the matching truth),
    orientations are exact and only the IMU lever arms are approximate. The pan is the
    heading (vertical axis): only its rate is observed. Untracked joints are locked at
    :data:`START_POSE` (elbow at 0).

    Args:
        mounting: IMU -> ``R_link_imu`` (3, 3) (e.g. ``trial.R_link_imu``), or
            ``"nominal"`` (:data:`NOMINAL_R_LINK_IMU`) or ``"identity"``.
        joints: joints to track (UR5 joint names).
        positions: IMU -> position in its link [m] (default :data:`IMU_POSITIONS`).
        gravity: in the UR5 base frame [m/s^2]; the data show the base level (z up).

    Returns:
        The limb, IMUs named ``"radius"`` and ``"carpus"``.

    Raises:
        LimbtrackError: unknown mounting keyword, a matrix that is not a rotation, or a limb
            error (joint names, ...).
    """
    if isinstance(mounting, str):
        if mounting == "nominal":
            mounting = NOMINAL_R_LINK_IMU
        elif mounting == "identity":
            mounting = {s: np.eye(3) for s in IMU_SEGMENTS}
        else:
            raise LimbtrackError(
                f"unknown mounting {mounting!r}; give 'nominal', 'identity' or IMU -> R_link_imu"
            )
    positions = IMU_POSITIONS if positions is None else positions
    imus: dict[str, ImuSite] = {}
    for seg in IMU_SEGMENTS:
        if seg not in mounting:
            raise LimbtrackError(f"mounting has no rotation for IMU {seg!r}")
        R = np.asarray(mounting[seg], dtype=float)
        if (
            R.shape != (3, 3)
            or not np.allclose(R @ R.T, np.eye(3), atol=1e-6)
            or np.linalg.det(R) < 0
        ):
            raise LimbtrackError(f"R_link_imu of {seg!r} is not a rotation matrix: {R.tolist()}")
        rpy = tuple(float(v) for v in pin.rpy.matrixToRpy(R))
        xyz = tuple(float(v) for v in positions[seg])
        imus[seg] = ImuSite(SEGMENT_LINKS[seg], xyz, rpy)  # type: ignore[arg-type]
    return Limb("ur5", imus=imus, joints=list(joints), reference_pose=START_POSE, gravity=gravity)
