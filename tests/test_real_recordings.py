"""Smoke tests on real IMU recordings, without ground truth: plausibility and consistency.

The recordings live outside the repository, in ``../shared/data`` beside the project root
or in ``$LIMBTRACK_SHARED_DATA`` (see ``/work/shared/data/README.md``); every test here
skips when its recording is absent. None of them has a reference joint angle, so each test
checks what the physics fixes anyway: a hinge's angle rate is the difference of the two
segments' gyros projected on the hinge axis, a still sensor reads gravity, a planar motion
puts the gyro energy on one axis, and a filter whose model fits has a small NIS.

Recordings:

- ``opensim_xsens`` (trial 031, Xsens MTw, 100 Hz, 33.7 s): thigh (``00B4227B``) and shank
  (``00B421AF``). The subject stands still for about 7 s, then twice lifts the thigh forward
  and holds it (9.5-15 s: thigh tilted 51 deg, shank 11 deg, held still at 12.8-14.0 s;
  23-29 s: thigh up to about 75 deg, shank up to 30 deg), standing slightly bent in between
  (15-23 s) and straight at the end (29-32.5 s), with a fast movement in the last second.
  Not a clean hinge motion: the shank also turns about its long axis (the dominant shank
  gyro axis is the segment axis), so the knee is tracked with the hip's three joints
  carrying the thigh.
- ``opensim_apdm`` ("Pendulum Test 01", APDM Opal, 128 Hz, 8 s): a planar chain pendulum.
  ``Static`` sits on the fixed frame; ``Upper``, ``Middle``, ``Lower`` hang on three links,
  still until 2.2 s, then swing (nudged from hanging straight down) about one sensor axis
  each (Upper y, Middle z, Lower z: over 99 % of the gyro energy).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from conftest import shared_data_dir

from limbtrack.io import read_estimates_csv, read_recording_csv
from limbtrack.limb import ImuSite, Limb
from limbtrack.measurement import SensorNoise
from limbtrack.tracker import Estimates, FilterSettings, Tracker
from limbtrack.vendors import read_apdm_csv, read_xsens_txt


def shared_file(*parts: str) -> Path:
    """A file of the shared real recordings; skips the test when it is not there."""
    root = shared_data_dir()
    if root is None:
        pytest.skip("real recordings not available (../shared/data or $LIMBTRACK_SHARED_DATA)")
    path = root.joinpath(*parts)
    if not path.exists():
        pytest.skip(f"real recording {path} not available")
    return path


def unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def tilt_deg(up_a: np.ndarray, up_b: np.ndarray) -> float:
    """Angle between two gravity directions [deg]."""
    return float(np.degrees(np.arccos(np.clip(unit(up_a) @ unit(up_b), -1.0, 1.0))))


def rates_corr(angle: np.ndarray, time: np.ndarray, rate: np.ndarray) -> float:
    """Correlation of an angle's time derivative [rad/s] with a reference rate [rad/s]."""
    return float(np.corrcoef(np.gradient(angle, time), rate)[0, 1])


# --- Xsens: thigh + shank, knee with the shipped leg model ---------------------------------

XSENS = "opensim_xsens"
THIGH_FILE = "MT_012005D6_031-000_00B4227B.txt"
SHANK_FILE = "MT_012005D6_031-000_00B421AF.txt"
REST = slice(0, 100)  # 0-1 s: standing still, upright (the zero pose of leg.urdf)
HOLD = slice(1280, 1400)  # 12.8-14.0 s: still, thigh lifted forward
LEG_JOINTS = ["hip_flexion", "hip_adduction", "hip_rotation", "knee_flexion"]
STANDING = dict.fromkeys(LEG_JOINTS, 0.0)  # [rad]: the start is still and upright
# Skin-mounted sensors on a moving person: soft tissue, impacts and a knee that is not an
# ideal hinge. With the defaults (0.01 rad/s, 0.1 m/s^2) the median NIS is about 126 for 12
# channels and the filter restarts 7 times (divergence and gate runs at 11.3, 12.2, 23.9,
# 27.7, 28.0, 30.0 and 33.1 s); with these it is about 7 and it never restarts.
KNEE_SETTINGS = FilterSettings(noise=SensorNoise(gyro=0.05, accel=0.5), joint_limits=False)
# Placements in leg.urdf's thigh_imu / shank_imu (lateral thigh, anterior shank) [m].
THIGH_XYZ = (0.0, -0.075, -0.2144)
SHANK_XYZ = (0.03, 0.0, -0.18)


@pytest.fixture(scope="module")
def xsens():
    files = {"thigh": shared_file(XSENS, THIGH_FILE), "shank": shared_file(XSENS, SHANK_FILE)}
    return read_xsens_txt(files)


def R_link_imu_from_gravity(accel: np.ndarray) -> np.ndarray:
    """Rotation of a leg segment's link frame in its IMU's axes, from gravity alone.

    leg.urdf's thigh and shank links have z proximal (up when standing), y to the left (the
    knee axis) and x anterior. With the subject upright at rest, the accelerometer's
    direction at rest is the link's z. In the held pose both segments have tilted forward
    about the knee axis: the thigh by 51 deg (hip flexion; hip extension stops at 30 deg),
    the shank by 11 deg. A forward tilt by theta is a rotation about the link's -y, under
    which gravity-up in the IMU's axes moves from u0 to u1 with u0 x u1 = theta y, so
    y = unit(u0 x u1) (orthogonal to z by construction) and x = y x z.

    Args:
        accel: one IMU's accelerometer [m/s^2], shape (N, 3).

    Returns:
        R_link_imu, shape (3, 3): its rows are the link's x, y, z in the IMU's axes.
    """
    z = unit(accel[REST].mean(axis=0))
    y = unit(np.cross(z, unit(accel[HOLD].mean(axis=0))))
    return np.vstack([np.cross(y, z), y, z])


def knee_sites(rec, mirror_shank: bool = False) -> dict[str, ImuSite]:
    """IMU sites on the thigh and shank links with the mountings derived from the data.

    Measured on trial 031: thigh z (up) = (0.00, 0.92, -0.38) in its IMU's axes (+y up,
    tilted 22 deg to -z), knee axis y = (-0.88, -0.18, -0.43), rpy (1.964, 0.001, -1.080);
    shank z = (0.30, 0.54, -0.79), y = (-0.79, 0.61, 0.12), rpy (2.540, -0.304, -2.174).
    ``mirror_shank`` turns the shank's axes by 180 deg about z (the other sense of its tilt:
    shank tilted backward, knee about 62 deg in the hold).
    """
    R_t = R_link_imu_from_gravity(rec.accel[:, 0])
    R_s = R_link_imu_from_gravity(rec.accel[:, 1])
    if mirror_shank:
        R_s = np.diag([-1.0, -1.0, 1.0]) @ R_s
    return {
        "thigh": ImuSite("thigh", THIGH_XYZ, tuple(pin.rpy.matrixToRpy(R_t))),
        "shank": ImuSite("shank", SHANK_XYZ, tuple(pin.rpy.matrixToRpy(R_s))),
    }


def knee_axes(sites: dict[str, ImuSite]) -> tuple[np.ndarray, np.ndarray]:
    """The knee axis (link y) in the thigh IMU's and the shank IMU's axes."""
    R_t, R_s = (pin.rpy.rpyToMatrix(*sites[n].rpy) for n in ("thigh", "shank"))
    return R_t[1], R_s[1]


def gyro_knee_rate(rec, sites: dict[str, ImuSite]) -> np.ndarray:
    """Knee flexion rate from the gyros alone [rad/s], shape (N,).

    For a hinge about y, omega_shank = R^T omega_thigh + dtheta y with R a rotation about y,
    so dtheta = y_shank . omega_shank - y_thigh . omega_thigh (biases from the rest).
    """
    y_t, y_s = knee_axes(sites)
    gyro = rec.gyro - rec.gyro[REST].mean(axis=0)
    return gyro[:, 1] @ y_s - gyro[:, 0] @ y_t


@pytest.fixture(scope="module")
def knee(xsens) -> tuple[dict[str, ImuSite], Tracker, Estimates]:
    sites = knee_sites(xsens)
    tracker = Tracker(Limb("leg", imus=sites, joints=LEG_JOINTS), KNEE_SETTINGS, STANDING)
    return sites, tracker, tracker.track(xsens, smooth=True)


def test_xsens_mounting_assumptions_hold(xsens):
    """What the mounting is derived from: a still, upright start and a still held pose."""
    assert xsens.imu_names == ["thigh", "shank"] and len(xsens) == 3369
    for k in range(2):
        assert np.linalg.norm(xsens.gyro[REST, k], axis=1).max() < 0.1  # [rad/s]; 0.08 measured
        assert np.linalg.norm(xsens.accel[REST, k], axis=1).mean() == pytest.approx(9.81, abs=0.1)
        assert np.linalg.norm(xsens.gyro[HOLD, k], axis=1).mean() < 0.1  # 0.05 measured
    np.testing.assert_allclose(unit(xsens.accel[REST, 0].mean(0)), [0.0, 0.92, -0.38], atol=0.02)
    thigh_tilt = tilt_deg(xsens.accel[REST, 0].mean(0), xsens.accel[HOLD, 0].mean(0))
    shank_tilt = tilt_deg(xsens.accel[REST, 1].mean(0), xsens.accel[HOLD, 1].mean(0))
    assert 30 < thigh_tilt < 70  # 51 deg: more than hip extension allows, so a flexion
    assert 3 < shank_tilt < 20  # 11 deg: tilt small but its axis well defined
    y_t, y_s = knee_axes(knee_sites(xsens))
    np.testing.assert_allclose(y_t, [-0.88, -0.18, -0.43], atol=0.02)
    np.testing.assert_allclose(y_s, [-0.79, 0.61, 0.12], atol=0.02)


def test_xsens_knee_tracks_plausibly(xsens, knee):
    """Hip (3) + knee from thigh and shank IMUs: no restart, plausible angles, consistent rate.

    Measured: the mounting calibration not kept, no restart, knee -14.7..53.6 deg (the
    minimum at an impact at 11.1 s), range 68 deg, 37.9 deg in the hold (planar estimate
    from the tilts: 51 - 11 = 40 deg), rate correlation 0.924.
    """
    sites, tracker, est = knee
    assert tracker.restarts == []
    # the default fits the mounting on the first half and judges it on the rest; on the
    # skin a fit soaks up soft tissue: whatever it keeps lies within the mountings' prior
    # (a few degrees and centimetres), and the std carries its uncertainty
    m = tracker.mounting
    print(m.reason)
    assert (np.linalg.norm(m.value[:, :3], axis=1) < np.radians(15.0)).all(), m.reason
    assert est.mounting_std is not None
    assert np.all(np.isfinite(est.angle)) and np.all(np.isfinite(est.angle_std))
    knee_deg = np.degrees(est.angle[:, est.joint_names.index("knee_flexion")])
    assert np.mean((knee_deg > -15) & (knee_deg < 150)) >= 0.99  # joint limits are off
    assert np.ptp(knee_deg) > 20
    hold = knee_deg[HOLD].mean()
    planar = tilt_deg(xsens.accel[REST, 0].mean(0), xsens.accel[HOLD, 0].mean(0)) - tilt_deg(
        xsens.accel[REST, 1].mean(0), xsens.accel[HOLD, 1].mean(0)
    )
    assert abs(hold - planar) < 10
    theta = est.angle[:, est.joint_names.index("knee_flexion")]
    assert rates_corr(theta, est.time, gyro_knee_rate(xsens, sites)) > 0.9


def test_xsens_shank_sense_is_the_one_that_fits(xsens, knee):
    """The shank tilting forward with the thigh explains the readings better than backward.

    The sense of the shank's 11 deg tilt cannot be told from gravity alone; the mirrored
    mounting tracks without restart too, but with a larger median NIS (measured 7.0 against
    11.3 without the Huber weighting; 6.2 against 8.9 with it).
    """
    _, _, est = knee
    mirrored = Tracker(
        Limb("leg", imus=knee_sites(xsens, mirror_shank=True), joints=LEG_JOINTS),
        KNEE_SETTINGS,
        STANDING,
    ).track(xsens)
    right, wrong = np.nanmedian(est.nis), np.nanmedian(mirrored.nis)
    print("median NIS: forward", right, "mirrored", wrong)
    assert right < 0.85 * wrong


def test_xsens_knee_through_the_cli(xsens, knee, tmp_path):
    """``limbtrack convert xsens`` then ``limbtrack track --imu NAME=LINK@xyz,rpy``: one row
    per input row, the same angles as the Python API."""
    sites, _, est = knee
    folder = shared_file(XSENS)
    recording, out = tmp_path / "knee.csv", tmp_path / "estimates.csv"

    def cli(*args: object) -> subprocess.CompletedProcess:
        return subprocess.run(
            [sys.executable, "-m", "limbtrack", *map(str, args)],
            capture_output=True,
            text=True,
            timeout=300,
        )

    res = cli(
        "convert",
        "xsens",
        folder / THIGH_FILE,
        folder / SHANK_FILE,
        "--names",
        "thigh,shank",
        "--out",
        recording,
    )
    assert res.returncode == 0, res.stderr
    assert len(read_recording_csv(recording, ["thigh", "shank"])) == len(xsens)
    imu_args = []
    for name, site in sites.items():
        placement = ",".join(repr(v) for v in site.xyz + site.rpy)  # full precision
        imu_args += ["--imu", f"{name}={site.parent}@{placement}"]
    noise = KNEE_SETTINGS.noise
    res = cli(
        "track",
        recording,
        "--urdf",
        "leg",
        *imu_args,
        "--joints",
        ",".join(LEG_JOINTS),
        "--initial",
        ",".join(f"{j}={v}" for j, v in STANDING.items()),
        "--gyro-noise",
        noise.gyro,
        "--accel-noise",
        noise.accel,
        "--no-joint-limits",
        "--smooth",
        "--out",
        out,
    )
    assert res.returncode == 0, res.stderr
    table = read_estimates_csv(out)
    assert len(table["time"]) == len(xsens)
    np.testing.assert_allclose(table["time"], xsens.time, atol=1e-6)
    for j, name in enumerate(est.joint_names):
        np.testing.assert_allclose(table[name], est.angle[:, j], atol=1e-6)


# --- APDM: a planar pendulum, the hinge between the upper and the middle link --------------

APDM = ("opensim_apdm", "imuData01.csv")
SWING_START = 2.0  # [s]: every sensor is still before
# A 2-link pendulum hanging from the frame, z up, the hinges about y. Geometry fitted from
# the recording by linear least squares of the accelerometers on the gyro-integrated planar
# kinematics (residual 0.3-0.4 m/s^2): hinge 2 is 0.53 m below hinge 1, the Upper sensor
# 0.25 m below hinge 1 and 0.04 m in front of the link, the Middle sensor 0.25 m below
# hinge 2.
PENDULUM_URDF = """<robot name="pendulum">
  <link name="frame"/>
  <joint name="upper_hinge" type="continuous">
    <parent link="frame"/><child link="upper"/><origin xyz="0 0 0"/><axis xyz="0 1 0"/>
  </joint>
  <link name="upper"/>
  <joint name="middle_hinge" type="continuous">
    <parent link="upper"/><child link="middle"/><origin xyz="0 0 -0.53"/><axis xyz="0 1 0"/>
  </joint>
  <link name="middle"/>
</robot>"""
# Sensor axes in the link (columns x, y, z): both read gravity on -x when hanging, so x
# points down the link; Upper swings about its +y, Middle about its +z, the same direction
# as Upper's +y (the other sense leaves 1.6 m/s^2 of the accelerometers unexplained
# instead of 0.4).
R_UPPER_LINK_IMU = np.column_stack([[0.0, 0, -1], [0.0, 1, 0], [1.0, 0, 0]])
R_MIDDLE_LINK_IMU = np.column_stack([[0.0, 0, -1], [-1.0, 0, 0], [0.0, 1, 0]])
PENDULUM_SITES = {
    "upper": ImuSite("upper", (0.04, 0.0, -0.25), tuple(pin.rpy.matrixToRpy(R_UPPER_LINK_IMU))),
    "middle": ImuSite("middle", (0.0, 0.0, -0.25), tuple(pin.rpy.matrixToRpy(R_MIDDLE_LINK_IMU))),
}
PENDULUM_NOISE = SensorNoise(gyro=0.02, accel=0.3)  # defaults give a median NIS of 30 for 12


@pytest.fixture(scope="module")
def pendulum():
    return read_apdm_csv(shared_file(*APDM))


def test_apdm_static_is_still_and_the_swing_is_planar(pendulum):
    rec = pendulum
    assert rec.imu_names == ["Static", "Upper", "Middle", "Lower"]
    # The frame does not turn, but shakes with the swing (|accel| within 0.35 m/s^2 of g).
    assert np.abs(rec.gyro[:, 0]).max() < 0.05  # [rad/s]
    static = np.linalg.norm(rec.accel[:, 0], axis=1)
    assert np.median(static) == pytest.approx(9.8, abs=0.05)
    assert np.abs(static - np.median(static)).max() < 0.5
    before = rec.time < SWING_START
    assert np.linalg.norm(rec.gyro[before], axis=2).max() < 0.1
    swing = rec.time > SWING_START + 0.5
    for k, axis in ((1, 1), (2, 2), (3, 2)):  # Upper y, Middle z, Lower z
        gyro = rec.gyro[swing, k] - rec.gyro[before, k].mean(axis=0)
        energy = (gyro**2).sum(axis=0)
        assert energy[axis] / energy.sum() > 0.99
        assert np.abs(gyro[:, axis]).max() > 1.0  # it does swing: 3.2, 4.0, 8.8 rad/s


def test_apdm_pendulum_hinge_tracks_the_gyros(pendulum):
    """The middle hinge's angle equals the integrated gyro difference; the model fits.

    Over 8 s the integral of a planar hinge's gyro difference is nearly exact (bias drift
    well under 1 deg), so it serves as reference here. Measured: no restart, hinge
    -17.8..38.2 deg, RMS 0.6 deg from the integral, rate correlation 0.9995, median NIS 6.0
    for 12 channels (25 with the hinge 0.30 m and the sensors 0.10 m down).
    """
    rec = read_apdm_csv(shared_file(*APDM), sensors={"Upper": "upper", "Middle": "middle"})
    limb = Limb(PENDULUM_URDF, imus=PENDULUM_SITES)
    tracker = Tracker(
        limb, FilterSettings(noise=PENDULUM_NOISE), {"upper_hinge": 0.0, "middle_hinge": 0.0}
    )  # hanging still at the start
    est = tracker.track(rec)
    assert tracker.restarts == []
    assert np.all(np.isfinite(est.angle))
    before = rec.time < SWING_START
    gyro = rec.gyro - rec.gyro[before].mean(axis=0)
    rate = gyro[:, 1, 2] - gyro[:, 0, 1]  # Middle about +z minus Upper about +y [rad/s]
    integral = np.concatenate([[0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1]) * np.diff(rec.time))])
    hinge = est.angle[:, limb.joint_names.index("middle_hinge")]
    assert np.degrees(np.ptp(hinge)) > 20
    assert np.degrees(np.sqrt(np.mean((hinge - integral) ** 2))) < 2.0
    assert rates_corr(hinge, rec.time, rate) > 0.99
    assert np.nanmedian(est.nis) < 12
