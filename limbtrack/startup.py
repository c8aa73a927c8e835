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

import numpy as np
from scipy.optimize import least_squares

from limbtrack.errors import JointNotFound
from limbtrack.measurement import MeasurementModel, SensorNoise

#: Prior std of a joint angle nobody knows, pulling toward the reference pose [rad].
UNKNOWN_ANGLE_STD = 1.0
#: Std given to a joint angle the user stated [rad].
KNOWN_ANGLE_STD = 0.01
#: Ceiling on the filter's initial angle std [rad]: wider priors spread sigma points too far.
MAX_INITIAL_STD = 0.5


def _finite_limits(h: MeasurementModel) -> tuple[np.ndarray, np.ndarray]:
    lo, hi = h.limb.lower.copy(), h.limb.upper.copy()
    lo[~np.isfinite(lo)] = -np.pi
    hi[~np.isfinite(hi)] = np.pi
    return lo, hi


def initial_state(
    h: MeasurementModel,
    z_first: np.ndarray,
    noise: SensorNoise,
    known: Mapping[str, float] | None = None,
    prior: np.ndarray | None = None,
    n_candidates: int = 400,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Joint angles and velocities that explain the first readings.

    Args:
        h: the observation model.
        z_first: the first few measurement vectors, shape (M, 6 n_imu), NaN allowed;
            their mean is matched with zero joint acceleration.
        noise: sensor noise, weighting gyro against accelerometer.
        known: joint name -> angle [rad] known at the start.
        prior: angles [rad] to pull toward instead of the reference pose (a restart uses
            the filter's last prediction, so joints the sensors cannot see keep it).
        n_candidates: starting points of the multi-start search.
        seed: seed of the candidate draw (the result is deterministic).

    Returns:
        (theta [rad], dtheta [rad/s], theta_std [rad]), each shape (nv,).
    """
    limb = h.limb
    nv = limb.nv
    known = dict(known or {})
    for name in known:
        if name not in limb.joint_names:
            raise JointNotFound(name, limb.joint_names)
    z = np.nanmean(np.atleast_2d(z_first), axis=0)
    valid = np.isfinite(z)
    z = np.where(valid, z, 0.0)
    sigma = np.sqrt(noise.variances(len(limb.imus)))
    weight = np.where(valid, 1.0 / sigma, 0.0)
    lo, hi = _finite_limits(h)
    if prior is None:
        prior = np.array([limb.reference_pose.get(n, 0.0) for n in limb.joint_names])
    ref = np.clip(np.asarray(prior, dtype=float), lo, hi)
    fixed = np.array([n in known for n in limb.joint_names])
    theta_known = np.array([known.get(n, 0.0) for n in limb.joint_names])
    ref = np.where(fixed, theta_known, ref)
    free = ~fixed
    zeros = np.zeros(nv)
    gyro_idx = np.concatenate([np.arange(6 * k, 6 * k + 3) for k in range(len(limb.imus))])

    def residual(params: np.ndarray) -> np.ndarray:
        theta = ref.copy()
        theta[free] = params[: free.sum()]
        dtheta = params[free.sum() :]
        r_meas = (h(theta, dtheta, zeros) - z) * weight
        r_prior = (theta[free] - ref[free]) / UNKNOWN_ANGLE_STD
        return np.concatenate([r_meas, r_prior])

    # Gyro readings are linear in the joint rates: solve them for each candidate.
    def rates(theta: np.ndarray) -> np.ndarray:
        J = np.column_stack([h(theta, np.eye(nv)[i], zeros)[gyro_idx] for i in range(nv)])
        J -= h(theta, zeros, zeros)[gyro_idx][:, None]
        w = weight[gyro_idx]
        sol, *_ = np.linalg.lstsq(J * w[:, None], z[gyro_idx] * w, rcond=None)
        return sol

    if free.any():
        rng = np.random.default_rng(seed)
        cands = rng.uniform(lo, hi, size=(n_candidates, nv))
        cands[:, fixed] = theta_known[fixed]
        cands[0] = ref
        cost = np.empty(len(cands))
        for i, c in enumerate(cands):
            r = residual(np.concatenate([c[free], zeros]))
            r[gyro_idx] = 0.0  # rates unknown yet: rank candidates by gravity alone
            cost[i] = r @ r
        best = cands[np.argsort(cost)[:4]]
    else:
        best = ref[None, :]
    results = []
    for c in best:
        x0 = np.concatenate([c[free], rates(c)])
        lower = np.concatenate([lo[free], np.full(nv, -np.inf)])
        upper = np.concatenate([hi[free], np.full(nv, np.inf)])
        x0 = np.clip(x0, lower + 1e-9, upper - 1e-9)
        results.append(least_squares(residual, x0, bounds=(lower, upper), x_scale="jac"))
    res = min(results, key=lambda r: r.cost)
    theta = ref.copy()
    theta[free] = res.x[: free.sum()]
    dtheta = res.x[free.sum() :]
    std = np.full(nv, KNOWN_ANGLE_STD)
    if free.any():
        J = res.jac[:, : free.sum()]
        try:
            cov = np.linalg.inv(J.T @ J)
            std[free] = np.sqrt(np.clip(np.diag(cov), 0, None))
        except np.linalg.LinAlgError:
            std[free] = MAX_INITIAL_STD
        # The fit is to a mean of samples taken while moving: never claim more than a few degrees.
        std[free] = np.clip(std[free], 0.05, MAX_INITIAL_STD)
    return theta, dtheta, std
