"""Start-up: the filter's first state from the first samples of a recording.

The tracker may start from an unknown pose. Gravity seen by the accelerometers fixes every
joint that tilts an IMU; the gyros fix the joint velocities. :func:`initial_state` searches
joint angles within the URDF limits for the ones whose predicted readings match the first
samples (a seeded multi-start over the joint ranges, then bounded least squares on gyro and
accelerometer together), with a weak pull toward the reference pose so that joints the
sensors cannot see stay put instead of wandering. Joints the user knows (``--initial``) are
held at the given values.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING

import numpy as np
from scipy.optimize import least_squares

from limbtrack.errors import JointNotFound
from limbtrack.measurement import MeasurementModel, SensorNoise

if TYPE_CHECKING:
    from limbtrack.kernel import CompiledModel

#: Prior std of a joint angle nobody knows, pulling toward the reference pose [rad].
UNKNOWN_ANGLE_STD = 1.0
#: Std given to a joint angle the user stated [rad].
KNOWN_ANGLE_STD = 0.01
#: Ceiling on the filter's initial angle std [rad]: wider priors spread sigma points too far.
MAX_INITIAL_STD = 0.5
#: Floor on an estimated initial angle std [rad].
MIN_INITIAL_STD = 0.02
#: Prior std of a joint rate at the start, pulling toward rest [rad/s].
UNKNOWN_RATE_STD = 3.0
#: Floor on the initial rate std [rad/s].
MIN_INITIAL_RATE_STD = 0.2


def _finite_limits(h: MeasurementModel | CompiledModel) -> tuple[np.ndarray, np.ndarray]:
    lo, hi = h.limb.lower.copy(), h.limb.upper.copy()
    lo[~np.isfinite(lo)] = -np.pi
    hi[~np.isfinite(hi)] = np.pi
    return lo, hi


def initial_state(
    h: MeasurementModel | CompiledModel,
    z_first: np.ndarray,
    noise: SensorNoise,
    known: Mapping[str, float] | None = None,
    prior: np.ndarray | None = None,
    times: np.ndarray | None = None,
    gyro_bias_std: float = 0.0,
    accel_std: float = 15.0,
    n_candidates: int = 400,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Joint angles, velocities and accelerations at the first sample from the first readings.

    The motion over the first samples is taken as constant-acceleration,
    ``theta(t_k) = theta + t_k dtheta + t_k^2 / 2 ddtheta``; gravity ranks candidate poses,
    then bounded least squares fits angles, rates and accelerations to every sample, with
    weak priors (angles toward the reference pose, rates and accelerations toward zero) so
    that what the sensors cannot tell stays put.

    Args:
        h: the observation model.
        z_first: the first readings, shape (M, 6 n_imu), NaN allowed.
        noise: sensor noise, weighting gyro against accelerometer.
        known: joint name -> angle [rad] known at the start.
        prior: angles [rad] to pull toward instead of the reference pose (a restart uses
            the filter's last prediction, so joints the sensors cannot see keep it).
        times: time of each row relative to the first [s], shape (M,) (default 0).
        gyro_bias_std: unknown gyro bias [rad/s], added to the gyro noise of the fit.
        accel_std: prior std of the joint accelerations [rad/s^2].
        n_candidates: starting points of the multi-start search.
        seed: seed of the candidate draw (the result is deterministic).

    Returns:
        (theta [rad], dtheta [rad/s], ddtheta [rad/s^2], theta_std [rad], dtheta_std
        [rad/s]), each (nv,).
    """
    limb = h.limb
    nv = limb.nv
    known = dict(known or {})
    for name in known:
        if name not in limb.joint_names:
            raise JointNotFound(name, limb.joint_names)
    Z = np.atleast_2d(np.asarray(z_first, dtype=float))
    t = np.zeros(len(Z)) if times is None else np.asarray(times, dtype=float) - float(times[0])
    valid = np.isfinite(Z)
    Z = np.where(valid, Z, 0.0)
    n_imu = len(limb.imus)
    gyro_idx = np.concatenate([np.arange(6 * k, 6 * k + 3) for k in range(n_imu)])
    variances = noise.variances(n_imu)
    variances[gyro_idx] += gyro_bias_std**2
    weight = np.where(valid, 1.0 / np.sqrt(variances), 0.0)  # (M, m)
    count = valid.sum(axis=0)
    z_mean = np.where(count > 0, Z.sum(axis=0) / np.maximum(count, 1), 0.0)
    mean_weight = np.where(count > 0, 1.0 / np.sqrt(variances), 0.0)
    lo, hi = _finite_limits(h)
    if prior is None:
        prior = np.array([limb.reference_pose.get(n, 0.0) for n in limb.joint_names])
    ref = np.clip(np.asarray(prior, dtype=float), lo, hi)
    fixed = np.array([n in known for n in limb.joint_names])
    theta_known = np.array([known.get(n, 0.0) for n in limb.joint_names])
    ref = np.where(fixed, theta_known, ref)
    free = ~fixed
    n_free = int(free.sum())
    zeros = np.zeros(nv)

    def unpack(params: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        theta = ref.copy()
        theta[free] = params[:n_free]
        return theta, params[n_free : n_free + nv], params[n_free + nv :]

    def residual(params: np.ndarray) -> np.ndarray:
        theta, dtheta, ddtheta = unpack(params)
        r = [
            (
                h(theta + tk * dtheta + 0.5 * tk * tk * ddtheta, dtheta + tk * ddtheta, ddtheta)
                - Z[k]
            )
            * weight[k]
            for k, tk in enumerate(t)
        ]
        r.append((theta[free] - ref[free]) / UNKNOWN_ANGLE_STD)
        r.append(dtheta / UNKNOWN_RATE_STD)
        r.append(ddtheta / accel_std)
        return np.concatenate(r)

    # Gyro readings are linear in the joint rates: solve them for a candidate pose.
    def rates(theta: np.ndarray) -> np.ndarray:
        J = np.column_stack([h(theta, np.eye(nv)[i], zeros)[gyro_idx] for i in range(nv)])
        J -= h(theta, zeros, zeros)[gyro_idx][:, None]
        w = mean_weight[gyro_idx]
        A = np.vstack([J * w[:, None], np.eye(nv) / UNKNOWN_RATE_STD])
        b = np.concatenate([z_mean[gyro_idx] * w, zeros])
        sol, *_ = np.linalg.lstsq(A, b, rcond=None)
        return sol

    if free.any():
        rng = np.random.default_rng(seed)
        cands = rng.uniform(lo, hi, size=(n_candidates, nv))
        cands[:, fixed] = theta_known[fixed]
        cands[0] = ref
        accel_w = mean_weight.copy()
        accel_w[gyro_idx] = 0.0  # rates unknown yet: rank candidates by gravity alone
        cost = np.empty(len(cands))
        for i, c in enumerate(cands):
            r = (h(c, zeros, zeros) - z_mean) * accel_w
            p = (c[free] - ref[free]) / UNKNOWN_ANGLE_STD
            cost[i] = r @ r + p @ p
        best = cands[np.argsort(cost)[:4]]
    else:
        best = ref[None, :]
    lower = np.concatenate([lo[free], np.full(2 * nv, -np.inf)])
    upper = np.concatenate([hi[free], np.full(2 * nv, np.inf)])
    results = []
    for c in best:
        x0 = np.clip(np.concatenate([c[free], rates(c), zeros]), lower + 1e-9, upper - 1e-9)
        results.append(least_squares(residual, x0, bounds=(lower, upper), x_scale="jac"))
    res = min(results, key=lambda r: r.cost)
    theta, dtheta, ddtheta = unpack(res.x)
    try:
        cov = np.linalg.inv(res.jac.T @ res.jac)
        var = np.clip(np.diag(cov), 0, None)
    except np.linalg.LinAlgError:
        var = np.concatenate(
            [np.full(n_free, MAX_INITIAL_STD**2), np.full(nv, UNKNOWN_RATE_STD**2)]
        )
    theta_std = np.full(nv, KNOWN_ANGLE_STD)
    # The fit is local and approximate: never claim less than MIN_INITIAL_STD.
    theta_std[free] = np.clip(np.sqrt(var[:n_free]), MIN_INITIAL_STD, MAX_INITIAL_STD)
    dtheta_std = np.clip(np.sqrt(var[n_free : n_free + nv]), MIN_INITIAL_RATE_STD, UNKNOWN_RATE_STD)
    return theta, dtheta, ddtheta, theta_std, dtheta_std


def gravity_rank(h: MeasurementModel, n_poses: int = 8, seed: int = 0) -> int:
    """How many joint-angle directions the accelerometers fix at rest (the largest rank of
    d f_imu / d theta over random poses within the limits).

    Fewer than the number of joints means the starting pose cannot be found from a still
    start alone: several poses explain the same gravity readings.
    """
    limb = h.limb
    lo, hi = _finite_limits(h)
    rng = np.random.default_rng(seed)
    zeros = np.zeros(limb.nv)
    acc = np.concatenate([np.arange(6 * k + 3, 6 * k + 6) for k in range(len(limb.imus))])
    best = 0
    for _ in range(n_poses):
        theta = rng.uniform(lo, hi)
        J = h.jacobian(theta, zeros, zeros)[acc][:, : limb.nv]
        sv = np.linalg.svd(J, compute_uv=False)
        best = max(best, int(np.sum(sv > 1e-6 * max(sv.max(), 1e-12))))
    return best
