"""The RING chain recordings: five IMUs on a free-moving mechanical chain, optical truth.

The experimental data of the RING paper (Bachhuber et al.; repository
``anonymous-sup-material/ring_supplementary_material``, ``data/dataset/trial1``) has one
IMU on each of five segments: seg1 moves freely, seg2 hangs on a ball joint, seg3, seg4
and seg5 on hinges about their x, y and z axes (limbtrack's ``ring_chain`` model). It lives
outside the project (``../shared/data/ring_chain``, see
:func:`limbtrack.datasets.default_data_root`); nothing here is shipped with limbtrack.

* ``imu_rigid.csv`` / ``imu_nonrigid.csv`` (rigid and foam-mounted IMUs): 40 Hz, no time
  column, two ``#`` comment lines, columns ``segK_acc_*`` [m/s^2], ``segK_gyr_*`` [rad/s],
  ``segK_mag_*``.
* ``omc.csv``: 30 Hz optical motion capture, ``segK_quat_{w,x,y,z}``: each segment's
  orientation in the optical world, already in its rigid IMU's axes; NaN rows where markers
  were occluded.

The truth of a hinge is the twist of ``seg(k)^-1 seg(k+1)`` about the hinge axis, the optical
quaternions slerped onto the IMU sample times (:func:`load_ring`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from limbtrack.errors import RecordingError
from limbtrack.io import Recording

#: Hinges of the chain: joint name -> (proximal segment, distal segment, axis).
HINGES = {
    "seg3_rx": ("seg2", "seg3", np.array([1.0, 0.0, 0.0])),
    "seg4_ry": ("seg3", "seg4", np.array([0.0, 1.0, 0.0])),
    "seg5_rz": ("seg4", "seg5", np.array([0.0, 0.0, 1.0])),
}
SEGMENTS = ("seg1", "seg2", "seg3", "seg4", "seg5")
IMU_RATE_HZ = 40.0
OMC_RATE_HZ = 30.0
#: The limbtrack IMU names and frames of the ring_chain model: seg1=imu1, ...
IMUS = {f"seg{k}": f"imu{k}" for k in range(1, 6)}


@dataclass(frozen=True)
class RingTrial:
    """One RING recording and its optical truth on the IMU time base.

    Attributes:
        recording: the five IMUs, named ``seg1`` .. ``seg5``, time = row / 40 Hz [s].
        truth: hinge name -> angle [rad] per IMU sample (NaN where the optics had no view).
    """

    recording: Recording
    truth: dict[str, np.ndarray]


def _read_table(path: Path) -> tuple[list[str], np.ndarray]:
    if not path.is_file():
        raise RecordingError(f"RING data not found: {path}")
    with open(path, encoding="utf-8") as f:
        lines = [line for line in f if not line.startswith("#") and line.strip()]
    header = [c.strip() for c in lines[0].split(",")]
    # empty cells are occlusions: NaN
    table = np.genfromtxt(lines[1:], delimiter=",", filling_values=np.nan, ndmin=2)
    return header, table


def _slerp(t_src: np.ndarray, q_src: np.ndarray, t_dst: np.ndarray) -> np.ndarray:
    """Quaternions (w, x, y, z) at t_dst by slerp between neighbours (NaN stays NaN)."""
    idx = np.clip(np.searchsorted(t_src, t_dst) - 1, 0, len(t_src) - 2)
    u = ((t_dst - t_src[idx]) / (t_src[idx + 1] - t_src[idx]))[:, None]
    q0, q1 = q_src[idx], q_src[idx + 1]
    dot = np.sum(q0 * q1, axis=1, keepdims=True)
    q1 = np.where(dot < 0, -q1, q1)
    dot = np.abs(dot)
    theta = np.arccos(np.clip(dot, -1, 1))
    small = theta < 1e-6
    s = np.where(small, 1.0, np.sin(theta))
    w0 = np.where(small, 1 - u, np.sin((1 - u) * theta) / s)
    w1 = np.where(small, u, np.sin(u * theta) / s)
    q = w0 * q0 + w1 * q1
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def twist_angle(q_rel_wxyz: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Angle [rad] of the twist of relative rotations (N, 4) (w, x, y, z) about an axis."""
    return 2.0 * np.arctan2(q_rel_wxyz[:, 1:] @ axis, q_rel_wxyz[:, 0])


def _relative(qa: np.ndarray, qb: np.ndarray) -> np.ndarray:
    """qa^-1 qb for quaternions (N, 4) (w, x, y, z)."""
    aw, ax, ay, az = qa[:, 0], -qa[:, 1], -qa[:, 2], -qa[:, 3]
    bw, bx, by, bz = qb.T
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=1,
    )


def load_ring(root: Path | str, trial: str = "trial1", mounting: str = "rigid") -> RingTrial:
    """A RING trial: ``mounting`` is ``"rigid"`` or ``"nonrigid"`` (IMUs on foam).

    Args:
        root: the shared data folder (holding ``ring_chain/``).
    """
    if mounting not in ("rigid", "nonrigid"):
        raise ValueError(f"mounting must be 'rigid' or 'nonrigid', got {mounting!r}")
    folder = Path(root) / "ring_chain" / trial
    header, table = _read_table(folder / f"imu_{mounting}.csv")
    col = {name: i for i, name in enumerate(header)}
    n = len(table)
    time = np.arange(n) / IMU_RATE_HZ
    gyro = np.stack([table[:, [col[f"{s}_gyr_{a}"] for a in "xyz"]] for s in SEGMENTS], axis=1)
    accel = np.stack([table[:, [col[f"{s}_acc_{a}"] for a in "xyz"]] for s in SEGMENTS], axis=1)
    recording = Recording(time, list(SEGMENTS), gyro, accel, str(folder / f"imu_{mounting}.csv"))
    o_header, omc = _read_table(folder / "omc.csv")
    o_col = {name: i for i, name in enumerate(o_header)}
    t_omc = np.arange(len(omc)) / OMC_RATE_HZ
    quats = {
        s: _slerp(t_omc, omc[:, [o_col[f"{s}_quat_{a}"] for a in "wxyz"]], time) for s in SEGMENTS
    }
    truth = {
        name: twist_angle(_relative(quats[a], quats[b]), axis)
        for name, (a, b, axis) in HINGES.items()
    }
    return RingTrial(recording, truth)
