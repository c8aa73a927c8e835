"""The RING chain: a free-moving five-segment chain with an IMU on every segment, optical
truth (../shared/data/ring_chain, skipped without it).

limbtrack tracks it as a user would, through ``limbtrack track`` with the defaults and the
command of the README (floating root, ball joint, three hinges). Beside it, the approach a
user would otherwise take: each IMU's 6D orientation from VQF (Laidig & Seel), the relative
orientation of neighbours, and its twist about the hinge axis. RMSE after the first 5 s,
against the twist of the optical ``seg(k)^-1 seg(k+1)`` slerped onto the IMU times.

Measured here (deg, seg3_rx / seg4_ry / seg5_rz; smoothed, the command line's default):
  rigid IMUs:  limbtrack 2.7 / 1.6 / 2.0,  VQF 6D 7.5 / 3.7 / 9.3   (filtered 3.3 / 1.7 / 2.0)
  foam IMUs:   limbtrack 5.0 / 3.3 / 5.7,  VQF 6D 6.6 / 7.1 / 11.2  (filtered 6.0 / 4.2 / 6.7)
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from limbtrack.io import read_estimates_csv
from limbtrack.ring import HINGES, IMU_RATE_HZ, SEGMENTS, _relative, load_ring, twist_angle

SKIP_S = 5.0
#: What limbtrack must reach (deg) on each hinge, and it must beat VQF on every one.
BOUND_DEG = {
    "rigid": {"seg3_rx": 4.0, "seg4_ry": 2.5, "seg5_rz": 3.0},
    "nonrigid": {"seg3_rx": 6.5, "seg4_ry": 5.0, "seg5_rz": 7.5},
}


def rmse_deg(angle: np.ndarray, truth: np.ndarray, time: np.ndarray) -> float:
    err = np.angle(np.exp(1j * (angle - truth)))  # hinge angles wrap
    ok = (time >= SKIP_S) & np.isfinite(err)
    return float(np.degrees(np.sqrt(np.mean(err[ok] ** 2))))


def vqf_hinges(trial) -> dict[str, np.ndarray]:
    """Hinge angles from VQF's 6D orientation of every IMU (the usual alternative)."""
    from vqf import VQF

    rec = trial.recording
    quat = {}
    for k, segment in enumerate(SEGMENTS):
        out = VQF(1.0 / IMU_RATE_HZ).updateBatch(
            np.ascontiguousarray(rec.gyro[:, k]), np.ascontiguousarray(rec.accel[:, k])
        )
        quat[segment] = out["quat6D"]
    return {
        name: twist_angle(_relative(quat[a], quat[b]), axis)
        for name, (a, b, axis) in HINGES.items()
    }


@pytest.mark.slow
@pytest.mark.parametrize("mounting", ["rigid", "nonrigid"])
def test_ring_hinges_beat_vqf_with_the_defaults(mounting, shared_data, tmp_path):
    pytest.importorskip("vqf")
    source = shared_data / "ring_chain" / "trial1" / f"imu_{mounting}.csv"
    out = tmp_path / "est.csv"
    imus = [arg for k in range(1, 6) for arg in ("--imu", f"seg{k}=imu{k}")]
    res = subprocess.run(
        [sys.executable, "-m", "limbtrack", "track", str(source), "--urdf", "ring_chain",
         "--rate", "40", *imus, "--out", str(out)],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert "Traceback" not in res.stderr
    trial = load_ring(shared_data, mounting=mounting)
    est = read_estimates_csv(out)
    assert len(est["time"]) == len(trial.recording)
    baseline = vqf_hinges(trial)
    t = trial.recording.time
    for name, truth in trial.truth.items():
        ours = rmse_deg(est[name], truth, t)
        theirs = rmse_deg(baseline[name], truth, t)
        print(f"{mounting} {name}: limbtrack {ours:.2f} deg, VQF 6D {theirs:.2f} deg")
        assert ours < theirs, f"{name}: limbtrack {ours:.2f} deg, VQF {theirs:.2f} deg"
        assert ours < BOUND_DEG[mounting][name]
    # the ball joint and the root come out as quaternions with a rotation-vector std
    for col in ("seg1_free_qw", "seg2_ball_qz", "seg2_ball_std_x", "seg3_rx_std"):
        assert np.all(np.isfinite(est[col]))
    q = np.column_stack([est[f"seg2_ball_q{a}"] for a in "wxyz"])
    assert np.allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-6)


def test_ring_model_matches_the_data_at_rest(shared_data):
    """The last second is still: every accelerometer reads gravity's magnitude and the
    ring_chain model's IMU frames are the data's (gyros near zero)."""
    trial = load_ring(shared_data)
    rest = trial.recording.time > trial.recording.time[-1] - 0.5
    g = np.linalg.norm(trial.recording.accel[rest], axis=2).mean(axis=0)
    assert np.allclose(g, 9.81, atol=0.25)
    assert np.abs(trial.recording.gyro[rest]).max() < 0.1
