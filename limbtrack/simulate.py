"""Synthetic joint trajectories and the IMU readings they produce.

Trajectories are smooth and random, within the URDF's joint limits: per coordinate a sum of
sinusoids u(t) (random frequencies up to ``max_frequency``, random phases) is squashed into
the joint's range, theta = mid + half_range * tanh(u), so angle, velocity and acceleration
are exact analytic derivatives. A ball joint or a moving root turns through three such
angles as z-y-x rotations, its body rate and acceleration taken exactly from Pinocchio; a
floating root also accelerates (a smooth random world-frame acceleration, a sum of
sinusoids whose velocity stays bounded, as the filter's model says; seen in its own axes).
The readings are the generated observation model
(:class:`~limbtrack.measurement.MeasurementModel`) plus white Gaussian noise and, if asked,
constant gyro biases.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from limbtrack.io import Recording
from limbtrack.limb import Limb
from limbtrack.measurement import MeasurementModel, SensorNoise


@dataclass
class Trajectory:
    """Joint motion sampled at ``time`` [s], shape (N,).

    Attributes:
        q: configurations (N, nq) (see :class:`~limbtrack.limb.Limb`).
        v, a: tangent rates [rad/s] and accelerations [rad/s^2], (N, nv).
        base_accel: a floating root's linear acceleration in its own axes [m/s^2], (N, 3),
            or None.
        base_velocity: its linear velocity in its own axes [m/s], (N, 3), or None.
    """

    time: np.ndarray
    joint_names: list[str]
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    base_accel: np.ndarray | None = None
    base_velocity: np.ndarray | None = None

    @property
    def theta(self) -> np.ndarray:
        """The configurations: joint angles [rad] for a chain of 1-DoF joints."""
        return self.q

    @property
    def dtheta(self) -> np.ndarray:
        return self.v

    @property
    def ddtheta(self) -> np.ndarray:
        return self.a


def random_trajectory(
    limb: Limb,
    duration: float,
    rate_hz: float = 100.0,
    seed: int = 0,
    max_frequency: float = 0.8,
    n_components: int = 6,
    range_fraction: float = 0.85,
    start: Mapping[str, float] | None = None,
    start_blend: float = 2.0,
    max_amplitude: float = 1.3,
    t0: float = 0.0,
    base_accel_amplitude: float = 2.0,
    ranges: Mapping[str, tuple[float, float]] | None = None,
) -> Trajectory:
    """Smooth random motion of every tracked joint within its limits.

    Args:
        limb: the limb; joints without limits move within +-pi.
        duration: length [s].
        rate_hz: sampling rate [Hz].
        seed: random seed.
        max_frequency: highest frequency component [Hz].
        n_components: sinusoids per joint.
        range_fraction: fraction of each joint's range the motion may use (0..1].
        start: optional joint name -> angle [rad] the motion starts from (within range).
        start_blend: time constant [s] over which the motion leaves the start pose.
        max_amplitude: largest half-range of the motion about the middle of the limits
            [rad]: robot joints with +-2 pi limits still move like a human limb.
        t0: time of the first sample [s]. The same seed gives the same motion at the same
            times, so a long recording can be generated piece by piece.
        base_accel_amplitude: amplitude of a floating root's linear acceleration in each
            world axis [m/s^2].
        ranges: coordinate name -> (low, high) [rad] to move within instead of the
            limits (range_fraction and max_amplitude do not apply there).

    Returns:
        The sampled :class:`Trajectory`.
    """
    if not (duration > 0 and rate_hz > 0 and 0 < range_fraction <= 1):
        raise ValueError("duration and rate_hz must be positive, range_fraction in (0, 1]")
    rng = np.random.default_rng(seed)
    n = int(round(duration * rate_hz)) + 1
    t = t0 + np.arange(n) / rate_hz
    lower = np.where(np.isfinite(limb.lower), limb.lower, -np.pi)
    upper = np.where(np.isfinite(limb.upper), limb.upper, np.pi)
    mid = (upper + lower) / 2
    half = np.minimum(range_fraction * (upper - lower) / 2, max_amplitude)
    nv = limb.nv
    theta, dtheta, ddtheta = (np.empty((n, nv)) for _ in range(3))
    names = limb.tangent_names
    for name, (lo, hi) in (ranges or {}).items():
        if name not in names:
            raise ValueError(f"no coordinate {name!r} to give a range; coordinates: {names}")
        j = names.index(name)
        mid[j], half[j] = 0.5 * (lo + hi), 0.5 * (hi - lo)
    for j in range(nv):
        freq = rng.uniform(0.05, max_frequency, n_components)
        phase = rng.uniform(0, 2 * np.pi, n_components)
        amp = rng.uniform(0.3, 1.0, n_components) / (1 + freq)  # slower components larger
        amp *= 1.4 / amp.sum()
        w = 2 * np.pi * freq
        arg = np.outer(t, w) + phase
        u = np.sin(arg) @ amp
        du = np.cos(arg) @ (amp * w)
        ddu = -np.sin(arg) @ (amp * w * w)
        if start is not None and names[j] in start:
            # Blend from the start pose into the free motion over start_blend seconds:
            # u += c exp(-t / T), with its exact derivatives.
            target = (start[names[j]] - mid[j]) / half[j]
            if not -1 < target < 1:
                raise ValueError(
                    f"start angle {start[names[j]]} of {names[j]} is outside "
                    f"the motion range [{mid[j] - half[j]:.3f}, {mid[j] + half[j]:.3f}] rad"
                )
            c, T = np.arctanh(target) - u[0], start_blend
            decay = np.exp(-(t - t0) / T)
            u += c * decay
            du += -c / T * decay
            ddu += c / T**2 * decay
        s = np.tanh(u)
        sech2 = 1 - s * s
        theta[:, j] = mid[j] + half[j] * s
        dtheta[:, j] = half[j] * sech2 * du
        ddtheta[:, j] = half[j] * (sech2 * ddu - 2 * s * sech2 * du * du)
    q = np.repeat(limb.neutral()[None, :], n, axis=0)
    v, a = dtheta.copy(), ddtheta.copy()
    for joint in limb.joints:
        b = slice(joint.idx_v, joint.idx_v + joint.nv)
        if joint.is_rotation:
            q[:, joint.idx_q : joint.idx_q + 4], v[:, b], a[:, b] = _euler_motion(
                theta[:, b], dtheta[:, b], ddtheta[:, b]
            )
        else:
            q[:, joint.idx_q] = theta[:, joint.idx_v]
    base = velocity = None
    if limb.floating:
        w = 2 * np.pi * rng.uniform(0.1, max_frequency + 0.5, (3, n_components))
        phase = rng.uniform(0, 2 * np.pi, (3, n_components))
        amp = base_accel_amplitude / n_components * 1.5
        arg = t[:, None, None] * w[None] + phase[None]
        accel_world = amp * np.sin(arg).sum(axis=2)
        velocity_world = (-amp / w[None] * np.cos(arg)).sum(axis=2)
        R = _rotations(q[:, limb.joints[0].idx_q : limb.joints[0].idx_q + 4])
        base = np.einsum("nji,nj->ni", R, accel_world)
        velocity = np.einsum("nji,nj->ni", R, velocity_world)
    return Trajectory(t, list(limb.joint_names), q, v, a, base, velocity)


def _rotations(quat_xyzw: np.ndarray) -> np.ndarray:
    """Rotation matrices (N, 3, 3) of quaternions (N, 4) in (x, y, z, w) order."""
    return np.stack([pin.Quaternion(np.asarray(c)).toRotationMatrix() for c in quat_xyzw])


def _euler_motion(angles: np.ndarray, rates: np.ndarray, accels: np.ndarray):
    """Quaternion (x, y, z, w), body rate and body acceleration of z-y-x rotations by three
    smooth angles, exactly: Pinocchio's LOCAL velocity and acceleration of the last frame of
    three revolute joints about z, y and x."""
    model = pin.Model()
    parent = 0
    for k, joint in enumerate((pin.JointModelRZ(), pin.JointModelRY(), pin.JointModelRX())):
        parent = model.addJoint(parent, joint, pin.SE3.Identity(), f"e{k}")
    data = model.createData()
    quats, omega, domega = (np.empty((len(angles), n)) for n in (4, 3, 3))
    for i in range(len(angles)):
        pin.forwardKinematics(model, data, angles[i], rates[i], accels[i])
        quats[i] = pin.Quaternion(data.oMi[3].rotation).coeffs()
        omega[i] = data.v[3].angular
        domega[i] = data.a[3].angular
    return quats, omega, domega


def imu_readings(
    limb: Limb,
    trajectory: Trajectory,
    noise: SensorNoise | None = None,
    seed: int = 1,
    gyro_bias: np.ndarray | None = None,
    gyro_range: float | None = None,
    accel_range: float | None = None,
    hold: tuple[int, int] = (1, 1),
) -> Recording:
    """The IMU readings the trajectory produces.

    Args:
        limb: the limb and its IMUs.
        trajectory: joint motion.
        noise: white noise per sample (None: noise-free; an accelerometer noise of None is
            the limb's default, :meth:`~limbtrack.measurement.SensorNoise.for_limb`).
        seed: random seed of the noise.
        gyro_bias: constant gyro bias per IMU axis [rad/s], shape (n_imu, 3).
        gyro_range, accel_range: the sensors' full scale [rad/s], [m/s^2]: a reading is
            clipped there before the noise is added (a noisy plateau, as real sensors
            give); None: no range.
        hold: rows each gyro and accelerometer sample is held over (a logger clocked
            faster than the sensor: the readings repeat exactly), e.g. (2, 3).

    Returns:
        A :class:`~limbtrack.io.Recording` with one row per trajectory sample.
    """
    h = MeasurementModel(limb)
    base = trajectory.base_accel
    z = np.stack(
        [
            h(trajectory.q[k], trajectory.v[k], trajectory.a[k], None if base is None else base[k])
            for k in range(len(trajectory.time))
        ]
    )
    n, n_imu = len(trajectory.time), len(limb.imus)
    z = z.reshape(n, n_imu, 6)
    if gyro_bias is not None:
        z[:, :, :3] += np.asarray(gyro_bias, dtype=float).reshape(n_imu, 3)
    for block, full_scale in ((slice(0, 3), gyro_range), (slice(3, 6), accel_range)):
        if full_scale is not None:
            z[:, :, block] = np.clip(z[:, :, block], -full_scale, full_scale)
    if noise is not None:
        noise = noise.for_limb(limb)
        rng = np.random.default_rng(seed)
        z[:, :, :3] += rng.normal(0.0, noise.gyro, (n, n_imu, 3))
        z[:, :, 3:] += rng.normal(0.0, noise.accel, (n, n_imu, 3))
    for block, rows in ((slice(0, 3), hold[0]), (slice(3, 6), hold[1])):
        if int(rows) > 1:  # each sample read again until the next one is taken
            taken = (np.arange(n) // int(rows)) * int(rows)
            z[:, :, block] = z[taken][:, :, block]
    return Recording(
        trajectory.time.copy(), limb.imu_names, z[:, :, :3], z[:, :, 3:], "<simulated>"
    )
