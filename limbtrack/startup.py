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

import itertools
import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np
from scipy.optimize import least_squares

from limbtrack.errors import JointNotFound, LimbtrackError
from limbtrack.manifold import wrap_angle
from limbtrack.measurement import MeasurementModel, SensorNoise

if TYPE_CHECKING:
    from limbtrack.kinematics import CompiledModel

#: Prior std of a joint angle nobody knows, pulling toward the reference pose [rad].
UNKNOWN_ANGLE_STD = 1.0
#: Std given to a joint angle the user stated [rad].
KNOWN_ANGLE_STD = 0.01
#: A restart searches (draws candidates for) the joints whose prior std exceeds this [rad];
#: the others start from the prior.
SEARCH_STD = 0.3
#: Ceiling on the filter's initial angle std [rad]: wider priors spread sigma points too far.
MAX_INITIAL_STD = 0.5
#: Floor on an estimated initial angle std [rad].
MIN_INITIAL_STD = 0.02
#: Prior std of a joint rate at the start, pulling toward rest [rad/s].
UNKNOWN_RATE_STD = 3.0
#: Floor on the initial rate std [rad/s].
MIN_INITIAL_RATE_STD = 0.2
#: A rate direction is blind to the gyros when 1 rad/s along it moves the mean gyro reading
#: of the start-up samples by less than 3 of its stds (noise and bias prior): parallel
#: hinges, whose rates only show as a sum, or two wrist axes nearly in line.
#: At most this many of them are searched (the blindest).
MAX_BLIND_DIRECTIONS = 2
#: Starting rates tried along one blind direction, about the gyros' solution [rad/s];
#: for two, every combination of the grid's steps.
BLIND_RATE_STEPS = (-4.0, -2.0, 2.0, 4.0)
BLIND_RATE_GRID = (-3.0, 0.0, 3.0)
#: Another start-up solution within this much of the best sum of squared, whitened
#: residuals (chi-square(1) at 99 %) is as plausible: the std is widened to cover it.
AMBIGUOUS_COST = 6.63
#: ... or within this factor of the best cost (the start-up's model is approximate).
AMBIGUOUS_COST_RATIO = 2.0
#: Local solutions whose poses differ by more than this in some coordinate [rad] are
#: alternatives (:attr:`StartState.alternatives`); at most this many are kept.
DISTINCT_POSE = 0.1
MAX_ALTERNATIVES = 3
#: Gravity-ranked candidates fitted (each from a basin of its own: poses at least
#: DISTINCT_CANDIDATE [rad] apart in some coordinate).
START_FITS = 4
DISTINCT_CANDIDATE = 0.5


@dataclass(frozen=True)
class StartState:
    """The start-up fit: configuration, rates, accelerations and their uncertainty.

    Attributes:
        q: configuration (nq,); v, a: tangent rates [rad/s] and accelerations [rad/s^2].
        base_accel: a floating root's linear acceleration in its own axes [m/s^2] (3,),
            zeros otherwise.
        q_std, v_std: 1-sigma of the configuration (tangent, [rad]) and of the rates.
        cost: the fit's sum of squared, whitened residuals.
        q_cov: the configuration's covariance (nv, nv) [rad^2], its diagonal ``q_std**2``:
            the fit's correlations kept (a ball joint's heading is a mix of its tangent
            axes that gravity does not tell; its diagonal alone would claim it known).
        alternatives: other local solutions of the fit, best first, whose pose differs
            from this one by more than :data:`DISTINCT_POSE` (at most
            :data:`MAX_ALTERNATIVES`): the readings of a few samples may not tell them
            apart, the motion after them can (:meth:`limbtrack.tracker.Tracker.process`).
    """

    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    base_accel: np.ndarray
    q_std: np.ndarray
    v_std: np.ndarray
    cost: float = 0.0
    alternatives: tuple[StartState, ...] = ()
    q_cov: np.ndarray | None = None


def initial_state(
    h: CompiledModel,
    z_first: np.ndarray,
    noise: SensorNoise,
    known: Mapping[str, float] | None = None,
    known_std: Mapping[str, float] | None = None,
    prior: np.ndarray | None = None,
    prior_std: np.ndarray | None = None,
    times: np.ndarray | None = None,
    gyro_bias_std: float = 0.0,
    accel_std: float = 15.0,
    base_accel_std: float = 1.0,
    n_candidates: int = 400,
    seed: int = 0,
) -> StartState:
    """Configuration, rates and accelerations at the first sample from the first readings.

    The motion over the first samples is taken as constant-acceleration,
    ``q(t_k) = q (+) (t_k v + t_k^2 / 2 a)``; gravity ranks candidate poses (the reference
    and uniform draws within the limits, uniform rotations for ball joints and roots),
    then bounded least squares fits the tangent step from the best candidates, the rates
    and accelerations (and a floating root's linear acceleration) to every sample, with
    weak priors (configuration toward the reference pose, rates and accelerations toward
    zero) so that what the sensors cannot tell stays put.

    Args:
        h: the compiled observation model.
        z_first: the first readings, shape (M, 6 n_imu), NaN allowed.
        noise: sensor noise, weighting gyro against accelerometer.
        known: joint name -> its configuration known at the start: an angle [rad] for a
            1-DoF joint, a unit quaternion (x, y, z, w) for a ball joint.
        known_std: joint name -> the std [rad] a known value is stated to (default
            :data:`KNOWN_ANGLE_STD`; a ball joint's: its three coordinates).
        prior: configuration (nq,) to pull toward instead of the reference pose (a
            restart uses the filter's last prediction, so joints the sensors cannot see
            keep it).
        prior_std: std of that prior per tangent coordinate (nv,) [rad] (default
            :data:`UNKNOWN_ANGLE_STD`): a restart after a dropout passes the filter's
            prediction, so what the other sensors kept seeing stays as it was and only
            the coordinates the prediction lost (std above :data:`SEARCH_STD`) are
            searched for.
        times: time of each row relative to the first [s], shape (M,) (default 0).
        gyro_bias_std: unknown gyro bias [rad/s], added to the gyro noise of the fit.
        accel_std: prior std of the joint accelerations [rad/s^2].
        base_accel_std: prior std of a floating root's linear acceleration [m/s^2].
        n_candidates: starting points of the multi-start search.
        seed: seed of the candidate draw (the result is deterministic).
    """
    limb = h.limb
    nv = limb.nv
    known = dict(known or {})
    scalar_joint = {j.name: j for j in limb.joints if not j.is_rotation}
    for name, value in known.items():
        if name not in limb.joint_names:
            raise JointNotFound(name, limb.joint_names)
        if name not in scalar_joint and np.size(value) != 4:
            kind = limb.joints[limb.joint_names.index(name)].kind
            raise LimbtrackError(
                f"initial value given for {name!r}, a {kind} joint: it needs a unit "
                "quaternion (x, y, z, w), an angle is for a 1-DoF joint"
            )
    Z = np.atleast_2d(np.asarray(z_first, dtype=float))
    t = np.zeros(len(Z)) if times is None else np.asarray(times, dtype=float) - float(times[0])
    valid = np.isfinite(Z)
    Z = np.where(valid, Z, 0.0)
    n_imu = len(limb.imus)
    gyro_idx = np.concatenate([np.arange(6 * k, 6 * k + 3) for k in range(n_imu)])
    variances = noise.variances(n_imu)
    variances[gyro_idx] += gyro_bias_std**2
    gyro_std = math.sqrt(noise.gyro**2 + gyro_bias_std**2)  # [rad/s]
    weight = np.where(valid, 1.0 / np.sqrt(variances), 0.0)  # (M, m)
    count = valid.sum(axis=0)
    z_mean = np.where(count > 0, Z.sum(axis=0) / np.maximum(count, 1), 0.0)
    mean_weight = np.where(count > 0, 1.0 / np.sqrt(variances), 0.0)
    lo, hi = _finite_limits(limb)
    ref = limb.reference() if prior is None else np.asarray(prior, dtype=float).copy()
    fixed = np.zeros(nv, dtype=bool)
    rotation_joint = {j.name: j for j in limb.joints if j.is_rotation}
    known_sd = np.full(nv, KNOWN_ANGLE_STD)
    for name, value in known.items():
        std = float((known_std or {}).get(name, KNOWN_ANGLE_STD))
        if name in scalar_joint:
            j = scalar_joint[name]
            ref[j.idx_q] = float(value)
            fixed[j.idx_v] = True
            known_sd[j.idx_v] = std
        else:
            j = rotation_joint[name]
            quat = np.asarray(value, dtype=float)
            ref[j.idx_q : j.idx_q + 4] = quat / np.linalg.norm(quat)
            fixed[j.idx_v : j.idx_v + 3] = True
            known_sd[j.idx_v : j.idx_v + 3] = std
    scalar_q = np.array([j.idx_q for j in limb.joints if not j.is_rotation], dtype=int)
    scalar_v = np.array([j.idx_v for j in limb.joints if not j.is_rotation], dtype=int)
    ref[scalar_q] = np.clip(ref[scalar_q], lo[scalar_v], hi[scalar_v])
    free = ~fixed
    n_free = int(free.sum())
    sd = np.full(nv, UNKNOWN_ANGLE_STD)
    if prior_std is not None:
        sd = np.clip(np.asarray(prior_std, dtype=float), MIN_INITIAL_STD, UNKNOWN_ANGLE_STD)
    # candidates keep the prior of every joint whose prior is narrow
    held = [
        j
        for j in limb.joints
        if (sd[j.idx_v : j.idx_v + j.nv] < SEARCH_STD).all()
        or (j.is_rotation and fixed[j.idx_v : j.idx_v + 3].all())
    ]
    nb = 3 if limb.floating else 0
    zeros = np.zeros(nv)

    def unpack(c: np.ndarray, params: np.ndarray):
        d = np.zeros(nv)
        d[free] = params[:n_free]
        q = limb.retract(c, d)
        v = params[n_free : n_free + nv]
        a = params[n_free + nv : n_free + 2 * nv]
        base = params[n_free + 2 * nv :] if nb else None
        return q, v, a, base

    def residual(c: np.ndarray, params: np.ndarray) -> np.ndarray:
        q, v, a, base = unpack(c, params)
        r = [
            (h(limb.integrate(q, tk * v + 0.5 * tk * tk * a), v + tk * a, a, base) - Z[k])
            * weight[k]
            for k, tk in enumerate(t)
        ]
        r.append(limb.difference(ref, q)[free] / sd[free])
        r.append(v / UNKNOWN_RATE_STD)
        r.append(a / accel_std)
        if nb:
            r.append(base / base_accel_std)
        return np.concatenate(r)

    # Gyro readings are linear in the rates: solve them for a candidate pose.
    def rates_and_blind(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The rates the mean gyro reading gives, and the rate directions (unit rows)
        no gyro sees (parallel hinges: only their sum shows)."""
        J = np.column_stack([h(q, np.eye(nv)[i], zeros)[gyro_idx] for i in range(nv)])
        J -= h(q, zeros, zeros)[gyro_idx][:, None]
        w = mean_weight[gyro_idx]
        A = np.vstack([J * w[:, None], np.eye(nv) / UNKNOWN_RATE_STD])
        b = np.concatenate([z_mean[gyro_idx] * w, zeros])
        sol, *_ = np.linalg.lstsq(A, b, rcond=None)
        _, sv, Vt = np.linalg.svd(J, full_matrices=True)
        sv = np.concatenate([sv, np.zeros(nv - len(sv))])
        # a rate of 1 rad/s along it moves the mean gyro reading less than 3 of its stds
        blind = np.flatnonzero(sv < 3.0 * gyro_std / math.sqrt(max(len(Z), 1)))
        return sol, Vt[blind[::-1][:MAX_BLIND_DIRECTIONS]]  # the blindest first

    if free.any():
        rng = np.random.default_rng(seed)
        cands = [ref]
        for _ in range(n_candidates - 1):
            c = limb.random_configuration(rng)
            c[scalar_q[fixed[scalar_v]]] = ref[scalar_q[fixed[scalar_v]]]
            for j in held:
                c[j.idx_q : j.idx_q + j.nq] = ref[j.idx_q : j.idx_q + j.nq]
            cands.append(c)
        accel_w = mean_weight.copy()
        accel_w[gyro_idx] = 0.0  # rates unknown yet: rank candidates by gravity alone
        cost = np.empty(len(cands))
        for i, c in enumerate(cands):
            r = (h(c, zeros, zeros) - z_mean) * accel_w
            p = limb.difference(ref, c)[free] / sd[free]
            cost[i] = r @ r + p @ p
        # the best few, each from another basin: a second pose that fits gravity about as
        # well is worth a fit of its own (an alternative), a near copy of the best is not
        best = []
        for i in np.argsort(cost):
            if len(best) == START_FITS:
                break
            if all(_pose_distance(limb, b, cands[i]) > DISTINCT_CANDIDATE for b in best):
                best.append(cands[i])
    else:
        best = [ref]
    results = []
    for c in best:
        # 1-DoF steps keep the angle within its limits; rotations are unbounded
        lower = np.full(n_free, -np.inf)
        upper = np.full(n_free, np.inf)
        free_idx = np.flatnonzero(free)
        for k, i in enumerate(free_idx):
            if limb.scalar_mask[i]:
                qi = c[limb.joints[_joint_of(limb, i)].idx_q]
                lower[k], upper[k] = lo[i] - qi, hi[i] - qi
        lower = np.concatenate([lower, np.full(2 * nv + nb, -np.inf)])
        upper = np.concatenate([upper, np.full(2 * nv + nb, np.inf)])
        v0, blind = rates_and_blind(c)
        x0 = np.concatenate([np.zeros(n_free), v0, zeros, np.zeros(nb)])
        x0 = np.clip(x0, np.minimum(lower + 1e-9, 0), np.maximum(upper - 1e-9, 0))
        fit = least_squares(lambda p, c=c: residual(c, p), x0, bounds=(lower, upper), x_scale="jac")
        results.append((fit, c, lower, upper, v0, blind))
    res, c, lower, upper, v0, blind = min(results, key=lambda rc: rc[0].cost)
    # Rates along directions no gyro sees are fixed only through the accelerometers'
    # centripetal and tangential terms, which are quadratic in them: try the other side.
    fits = [res]
    steps = BLIND_RATE_STEPS if len(blind) == 1 else BLIND_RATE_GRID
    for combo in itertools.product(steps, repeat=len(blind)):
        if not any(combo):
            continue
        x0 = res.x.copy()
        x0[n_free : n_free + nv] = v0 + np.asarray(combo) @ blind
        x0 = np.clip(x0, np.minimum(lower + 1e-9, 0), np.maximum(upper - 1e-9, 0))
        fits.append(
            least_squares(lambda p, c=c: residual(c, p), x0, bounds=(lower, upper), x_scale="jac")
        )
    res = min(fits, key=lambda f: f.cost)
    others = [f for f in fits if f is not res]
    # every local solution, for the alternatives: the other candidates' and the other
    # sides of the blind rates
    solutions = [(f, cc) for f, cc, *_ in results] + [(f, c) for f in fits[1:]]

    def nearest_turn(state: StartState) -> StartState:
        """Of the angles a turn apart (a joint whose range spans more than a turn: the
        readings cannot tell them apart), the one nearest the prior, within the limits."""
        q = state.q.copy()
        for j in limb.joints:
            if j.kind != "revolute" or not (j.upper - j.lower > 2 * math.pi):
                continue
            near = wrap_angle(q[j.idx_q], ref[j.idx_q])
            while near > j.upper:
                near -= 2 * math.pi
            while near < j.lower:
                near += 2 * math.pi
            q[j.idx_q] = near
        return replace(state, q=q)

    best = nearest_turn(_state(res, c, others, unpack, n_free, nv, nb, free, known_sd))
    alternatives: list[StartState] = []
    for f, cc in sorted(solutions, key=lambda fc: fc[0].cost):
        if f is res or len(alternatives) >= MAX_ALTERNATIVES:
            continue
        alt = nearest_turn(_state(f, cc, [], unpack, n_free, nv, nb, free, known_sd))
        if all(_pose_distance(limb, o.q, alt.q) > DISTINCT_POSE for o in [best, *alternatives]):
            alternatives.append(alt)
    return replace(best, alternatives=tuple(alternatives))


def _state(
    res, c, others, unpack, n_free: int, nv: int, nb: int, free, known_sd: np.ndarray
) -> StartState:
    """The StartState of one least-squares solution ``res`` from candidate ``c``; what
    ``others`` fit about as well and differ by widens its std; the coordinates not fitted
    (stated) have ``known_sd``."""
    q, v, a, base = unpack(c, res.x)
    # what fits about as well and differs: the std covers it. A few samples, a constant
    # acceleration and gyros whose bias is unknown tell the sides of a blind direction
    # apart less surely than the costs say (UR5: the near-true side cost 86 against 68,
    # and the filter, started confidently on the other, stayed 3 deg off at 13 std).
    spread = np.zeros(len(res.x))
    margin = max(0.5 * AMBIGUOUS_COST, (AMBIGUOUS_COST_RATIO - 1.0) * res.cost)
    for f in others:
        if f.cost - res.cost < margin and np.abs(f.x - res.x).max() > 1e-3:
            spread = np.maximum(spread, (f.x - res.x) ** 2)
    try:
        cov = np.linalg.inv(res.jac.T @ res.jac)
    except np.linalg.LinAlgError:
        cov = np.diag(
            np.concatenate(
                [np.full(n_free, MAX_INITIAL_STD**2), np.full(nv + nv + nb, UNKNOWN_RATE_STD**2)]
            )
        )
    var = np.clip(np.diag(cov), 0, None) + spread
    q_std = np.asarray(known_sd, dtype=float).copy()
    # The fit is local and approximate: never claim less than MIN_INITIAL_STD.
    q_std[free] = np.clip(np.sqrt(var[:n_free]), MIN_INITIAL_STD, MAX_INITIAL_STD)
    v_std = np.clip(np.sqrt(var[n_free : n_free + nv]), MIN_INITIAL_RATE_STD, UNKNOWN_RATE_STD)
    base = np.zeros(3) if base is None else base
    # the fitted coordinates' correlations, at the stds above; the stated ones apart
    C = cov[:n_free, :n_free]
    d = np.sqrt(np.clip(np.diag(C), 1e-300, None))
    q_cov = np.diag(q_std**2)
    idx = np.flatnonzero(free)
    q_cov[np.ix_(idx, idx)] = (C / np.outer(d, d)) * np.outer(q_std[idx], q_std[idx])
    return StartState(q, v, a, base, q_std, v_std, float(res.cost), q_cov=q_cov)


def _pose_distance(limb, q0: np.ndarray, q1: np.ndarray) -> float:
    """Largest tangent difference between two configurations [rad], revolute angles taken
    modulo a turn (a UR5 joint at 0 and at 2 pi is one pose)."""
    d = limb.difference(q0, q1)
    turn = np.array(
        [j.kind in ("revolute", "continuous") for j in limb.joints for _ in range(j.nv)]
    )
    d[turn] = wrap_angle(d[turn])
    return float(np.abs(d).max()) if d.size else 0.0


def _joint_of(limb, i: int) -> int:
    """Index in limb.joints of the joint owning tangent coordinate i."""
    for k, j in enumerate(limb.joints):
        if j.idx_v <= i < j.idx_v + j.nv:
            return k
    raise IndexError(i)


def _finite_limits(limb) -> tuple[np.ndarray, np.ndarray]:
    """Per tangent coordinate limits, [-pi, pi] where none."""
    lo, hi = limb.lower.copy(), limb.upper.copy()
    lo[~np.isfinite(lo)] = -np.pi
    hi[~np.isfinite(hi)] = np.pi
    return lo, hi


def gravity_rank(h: MeasurementModel | CompiledModel, n_poses: int = 8, seed: int = 0) -> int:
    """How many configuration directions the accelerometers fix at rest (the largest rank
    of d f_imu / d q over random poses within the limits).

    Fewer than the number of degrees of freedom means the starting pose cannot be found
    from a still start alone: several poses explain the same gravity readings.
    """
    limb = h.limb
    rng = np.random.default_rng(seed)
    zeros = np.zeros(limb.nv)
    acc = np.concatenate([np.arange(6 * k + 3, 6 * k + 6) for k in range(len(limb.imus))])
    best = 0
    for _ in range(n_poses):
        q = limb.random_configuration(rng)
        J = h.jacobian(q, zeros, zeros)[acc][:, : limb.nv]
        sv = np.linalg.svd(J, compute_uv=False)
        best = max(best, int(np.sum(sv > 1e-6 * max(sv.max(), 1e-12))))
    return best
