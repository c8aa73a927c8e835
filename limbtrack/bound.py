"""How well can any estimator track the joints? The posterior Cramér–Rao bound.

For the tracker's own state (per joint theta, dtheta, ddtheta, then a gyro bias per IMU
axis), process model (:mod:`limbtrack.process`) and sensor noise, the posterior
Cramér–Rao bound of Tichavský, Muravchik & Nehorai ("Posterior Cramér-Rao bounds for
discrete-time nonlinear filtering", IEEE TSP 46(5), 1998) bounds the mean square error of
every estimator, the UKF included. Their recursion is
``J_{k+1} = D22 - D21 (J_k + D11)^{-1} D12``; with the linear-Gaussian process
``x' = F x + w, w ~ N(0, Q)`` it reduces to

    J_{k+1} = (Q + F J_k^{-1} F^T)^{-1} + Jbar_{k+1},
    Jbar_k  = E[H_k^T R^{-1} H_k],    H_k = d h / d x at the true state x_k,

with h the generated observation model (:class:`~limbtrack.measurement.MeasurementModel`
plus the gyro biases) and E over motions (Monte-Carlo: the mean over simulated trajectories
of the same motion statistics, or one given trajectory).

**Which form.** limbtrack propagates the covariance-form bound ``P_k = J_k^{-1}``, with
the information of a sample written ``Jbar_k = L_k^T L_k`` (L_k = R^{-1/2} H_k, the
whitened Jacobian):

    P- = F P F^T + Q,    S = I + L P- L^T,    P = P- - P- L^T S^{-1} L P-,

the Riccati recursion of a Kalman filter, equal to ``(P-^{-1} + Jbar)^{-1}``. It never
inverts P- or Jbar, and both may be singular or nearly so: Jbar is singular along every
direction the sensors cannot see (a joint no IMU moves, a heading about gravity, the gyro
bias about the vertical), P- nearly so along well-known ones (a known start). S is
symmetric with eigenvalues >= 1, so the update is well conditioned whatever Jbar is, and
the bound along an unobservable direction keeps the growth Q gives it, which is what it
must show. (The information form needs ``J_k^{-1}`` of a singular J; a tiny prior to
make it invertible would hide the growth.)

**Several motions.** Tichavský's expectation averages the information over motions. Where
the unobservable direction depends on the pose (the heading of a hip or shoulder triple),
that average fills in every pose's null space with the others' information and claims an
accuracy no filter reaches; :func:`joint_angle_bound` therefore averages the bounds of the
motions by default (``average="bound"``; ``"information"`` gives the textbook form).

**Unknown heading.** The joint-space process model is not invariant to turning the whole
chain about gravity, which changes no reading; where that heading depends on the pose (a
shoulder or hip triple) the recursion alone would credit the process prior with heading
information. Without a known start, :func:`heading_variance` keeps the heading offset at
its start-up prior instead (see there).

**What it bounds.** The mean square error of any estimator when the motion follows the
tracker's process model (tested: motions drawn from it, RMSE >= bound within Monte-Carlo
error). Smooth human-like motion is gentler than the model's random acceleration, and the
tracker then does a little better than its model and the bound predict (measured,
``benchmarks/bench_bound.py``: RMSE/bound 0.81-1.08 per joint on the elbow, human arm, leg
and UR5); as a prediction of the tracker's accuracy it is within 20 %.

Units: angles [rad] inside, ``_deg`` at the edges; shapes in each docstring.
"""

from __future__ import annotations

from collections.abc import Collection, Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from limbtrack.errors import JointNotFound, LimbtrackError
from limbtrack.limb import Limb
from limbtrack.manifold import REVOLUTE
from limbtrack.measurement import SensorNoise
from limbtrack.process import ProcessModel, StateLayout, process_params, transition
from limbtrack.simulate import Trajectory

__all__ = [
    "Bound",
    "covariance_bound",
    "assemble_factors",
    "joint_angle_bound",
    "measurement_jacobian",
    "whitened_jacobians",
    "start_covariance",
]


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _process_matrices(
    nv: int, n_imu: int, process: ProcessModel, dt: float, gyro_bias: bool
) -> tuple[np.ndarray, np.ndarray]:
    """F and Q of the tracker's process model over dt [s], state
    ``[theta, dtheta, ddtheta (nv each), gyro bias (3 n_imu, if estimated)]``.

    The one place the bound meets the estimator core's process model.
    """
    layout = StateLayout(nv, n_imu, gyro_bias)
    n = layout.size
    kind = np.array([-1] + [REVOLUTE] * nv, dtype=np.int64)
    index = np.array([0, *range(nv)], dtype=np.int64)
    F, Q = np.empty((n, n)), np.empty((n, n))
    transition(
        kind,
        index,
        index,
        layout.compiled(),
        process_params(layout, process),
        np.zeros(layout.mean_size),
        float(dt),
        F,
        Q,
    )
    return F, Q


# ---------------------------------------------------------------------- Jacobians
def imu_jacobians(
    limb: Limb,
    theta: np.ndarray,
    dtheta: np.ndarray,
    ddtheta: np.ndarray,
    data: pin.Data | None = None,
) -> np.ndarray:
    """d h / d [theta, dtheta, ddtheta] of every IMU, from Pinocchio's analytic derivatives.

    Per IMU (LOCAL frame; omega, v: the frame's angular and linear velocity; a: its spatial
    linear acceleration; R = R_world_imu; J_w: angular rows of the frame Jacobian):

        gyro  = omega                         d = d omega
        f_imu = a + omega x v - R^T g         d = da + omega x dv - v x d omega
                                                  - [R^T g]_x J_w dtheta

    (the last term: dR = R [J_w dtheta]_x, so d(R^T g) = [R^T g]_x J_w dtheta).

    Args:
        limb: the limb and its IMUs.
        theta, dtheta, ddtheta: joint state [rad], [rad/s], [rad/s^2], shape (nv,) each.
        data: Pinocchio data to reuse (default: a new one).

    Returns:
        Shape (n_imu, 6, 3 nv): rows gyr_x..z [rad/s], acc_x..z [m/s^2] per IMU.
    """
    model, nv = limb.model, limb.nv
    data = model.createData() if data is None else data
    q = limb.configuration(theta)
    pin.computeForwardKinematicsDerivatives(
        model, data, q, np.asarray(dtheta, float), np.asarray(ddtheta, float)
    )
    out = np.zeros((len(limb.imus), 6, 3 * nv))
    for k, imu in enumerate(limb.imus):
        fid = imu.frame_id
        dv_dq, da_dq, da_dv, da_da = pin.getFrameAccelerationDerivatives(
            model, data, fid, pin.LOCAL
        )
        J = da_da  # d a / d ddtheta is the frame Jacobian (LOCAL)
        vel = pin.getFrameVelocity(model, data, fid, pin.LOCAL)
        w_x, v_x = _skew(vel.angular), _skew(vel.linear)
        R_world_imu = data.oMi[imu.parent_joint].rotation @ imu.T_joint_imu.rotation
        g_x = _skew(R_world_imu.T @ limb.gravity_world)
        out[k, :3, :nv] = dv_dq[3:]
        out[k, :3, nv : 2 * nv] = J[3:]
        out[k, 3:, :nv] = da_dq[:3] + w_x @ dv_dq[:3] - v_x @ dv_dq[3:] - g_x @ J[3:]
        out[k, 3:, nv : 2 * nv] = da_dv[:3] + w_x @ J[:3] - v_x @ J[3:]
        out[k, 3:, 2 * nv :] = J[:3]
    return out


def measurement_jacobian(
    limb: Limb, theta: np.ndarray, dtheta: np.ndarray, ddtheta: np.ndarray
) -> np.ndarray:
    """d h / d [theta, dtheta, ddtheta] of :class:`~limbtrack.measurement.MeasurementModel`,
    analytic (see :func:`imu_jacobians`); shape (6 n_imu, 3 nv), rows in h's order."""
    jac = imu_jacobians(limb, theta, dtheta, ddtheta)
    return jac.reshape(-1, 3 * limb.nv)


def whitened_jacobians(
    limb: Limb, motion: Trajectory, noise: SensorNoise, gyro_bias: bool = True
) -> np.ndarray:
    """``R^{-1/2} H`` of every IMU at every sample of a motion.

    Columns: ``[theta, dtheta, ddtheta (nv each), the IMU's own gyro bias (3, if estimated)]``;
    rows: the IMU's six readings divided by their noise std (R = diag(gyro^2 x3, accel^2 x3)).

    Returns:
        Shape (N, n_imu, 6, m), m = 3 nv + 3 (3 nv without gyro bias); dimensionless per
        unit of the state.
    """
    n, nv, n_imu = len(motion.time), limb.nv, len(limb.imus)
    m = 3 * nv + (3 if gyro_bias else 0)
    scale = 1.0 / np.sqrt(noise.variances(1))[:, None]  # (6, 1)
    data = limb.model.createData()
    out = np.zeros((n, n_imu, 6, m))
    for k in range(n):
        out[k, :, :, : 3 * nv] = imu_jacobians(
            limb, motion.theta[k], motion.dtheta[k], motion.ddtheta[k], data
        )
    if gyro_bias:
        out[:, :, :3, 3 * nv :] = np.eye(3)
    return out * scale


def assemble_factors(whitened: np.ndarray, imus: Sequence[int], nv: int) -> np.ndarray:
    """The whitened Jacobian of a set of IMUs in the state ``[joints (3 nv), their biases]``.

    Args:
        whitened: from :func:`whitened_jacobians`, shape (..., N, n_imu, 6, m).
        imus: indices of the IMUs in the set; their gyro biases follow in this order.
        nv: number of joints.

    Returns:
        Shape (..., N, 6 len(imus), n), n = 3 nv + 3 len(imus) (3 nv without biases); the
        information of sample k is ``L_k^T L_k``.
    """
    imus = list(imus)
    *lead, _, _, m = whitened.shape
    nj = 3 * nv
    bias = m > nj
    n = nj + (3 * len(imus) if bias else 0)
    out = np.zeros((*lead, 6 * len(imus), n))
    for slot, i in enumerate(imus):
        rows = slice(6 * slot, 6 * slot + 6)
        out[..., rows, :nj] = whitened[..., i, :, :nj]
        if bias:
            out[..., rows, nj + 3 * slot : nj + 3 * slot + 3] = whitened[..., i, :, nj:]
    return out


def information_factors(information: np.ndarray) -> np.ndarray:
    """A factor L with ``L^T L = information`` per sample (symmetric eigen-decomposition,
    negative rounding clipped), shape (..., n, n) -> (..., n, n)."""
    lam, V = np.linalg.eigh(0.5 * (information + np.swapaxes(information, -1, -2)))
    return np.swapaxes(V * np.sqrt(np.clip(lam, 0.0, None))[..., None, :], -1, -2)


# ---------------------------------------------------------------------- heading
#: Relative residual below which the chain can turn rigidly about gravity at a pose.
HEADING_RESIDUAL = 1e-6


def heading_directions(limb: Limb, theta: np.ndarray, n_fit: int = 24) -> np.ndarray | None:
    """Joint-angle change per radian of heading (the whole chain turned about gravity).

    The joint rates d that turn every IMU rigidly about one vertical line at 1 rad/s:
    ``J_w,k d = up`` and ``J_v,k d = up x p_k + v0`` for every IMU k (world-aligned frame
    Jacobians, p_k the IMU origin, v0 = -up x c for a line through c, fitted once to
    ``n_fit`` poses of the motion), minimum norm. No reading changes along d.

    Args:
        limb: the limb and its IMUs.
        theta: joint angles [rad], shape (N, nv).

    Returns:
        d [rad per rad], shape (N, nv), or None when the chain has no heading (some pose
        cannot turn about gravity, e.g. a horizontal first axis).
    """
    model, data = limb.model, limb.model.createData()
    up = -limb.gravity_world / np.linalg.norm(limb.gravity_world)
    n_imu = len(limb.imus)
    offset = np.tile(np.vstack([np.eye(3), np.zeros((3, 3))]), (n_imu, 1))  # v0 enters v

    def system(th: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        pin.computeJointJacobians(model, data, limb.configuration(th))
        pin.updateFramePlacements(model, data)
        J = np.vstack(
            [
                pin.getFrameJacobian(model, data, i.frame_id, pin.LOCAL_WORLD_ALIGNED)
                for i in limb.imus
            ]
        )
        b = np.concatenate(
            [
                np.concatenate([np.cross(up, data.oMf[i.frame_id].translation), up])
                for i in limb.imus
            ]
        )
        return J, b

    theta = np.atleast_2d(theta)
    rows, rhs = [], []
    for th in theta[np.linspace(0, len(theta) - 1, min(n_fit, len(theta))).astype(int)]:
        J, b = system(th)
        residual_map = np.eye(len(b)) - J @ np.linalg.pinv(J, rcond=1e-10)
        rows.append(residual_map @ offset)
        rhs.append(residual_map @ b)
    v0, *_ = np.linalg.lstsq(np.vstack(rows), -np.concatenate(rhs), rcond=None)
    out = np.empty(theta.shape)
    for k, th in enumerate(theta):
        J, b = system(th)
        target = b + offset @ v0
        d = np.linalg.pinv(J, rcond=1e-10) @ target
        if np.linalg.norm(J @ d - target) > HEADING_RESIDUAL * np.linalg.norm(b):
            return None
        out[k] = d
    return out


def heading_variance(
    limb: Limb, motion: Trajectory, known: np.ndarray, prior_std: float | None = None
) -> np.ndarray | None:
    """What an unknown heading adds to the angle variances along a motion [rad^2], (N, nv).

    The joint-space process model is not invariant to turning the chain about gravity, so
    the recursion alone credits the prior with heading information that no reading gives
    (measured: shipped arm, three IMUs, unknown start: shoulder bound 0.8 deg, the tracker's
    RMSE 30 deg). The heading offset psi is therefore kept apart: theta = theta~ + d psi with
    psi at its start-up prior for ever (no reading and no dynamics involve it), which adds
    ``prior_std^2 d d^T`` to the bound (conservative: theta~ keeps the prior too). None when
    the chain has no heading or every joint it involves starts known.
    """
    from limbtrack import startup

    d = heading_directions(limb, motion.theta)
    if d is None:
        return None
    involved = np.abs(d).max(axis=0) > 1e-6 * np.abs(d).max()
    if np.all(known[involved]):
        return None
    std = startup.UNKNOWN_ANGLE_STD if prior_std is None else prior_std
    return std**2 * d**2


# ---------------------------------------------------------------------- recursion
def covariance_bound(
    P0: np.ndarray,
    factors: np.ndarray,
    F: np.ndarray,
    Q: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """The bound recursion in covariance form, for one motion or a batch of them.

    With the information of sample k written ``Jbar_k = L_k^T L_k`` (L_k: the whitened
    measurement Jacobian, r rows), ``P_0`` is P0 updated with sample 0; for k >= 1

        P- = F P F^T + Q,   S = I_r + L_k P- L_k^T,   P_k = P- - P- L_k^T S^{-1} L_k P-,

    which equals ``(P-^{-1} + Jbar_k)^{-1}`` without inverting P- or Jbar_k: S >= I is
    symmetric positive definite however singular Jbar_k is, so the update is well
    conditioned, and directions Jbar never sees keep the growth Q gives them.

    Args:
        P0: prior covariance before the first sample (the tracker's start), shape (n, n).
        factors: L_k, shape (B, N, r, n) or (N, r, n) (one motion).
        F, Q: transition and process noise, shape (n, n) for every step, or one per step,
            (N - 1, n, n): the step from sample k - 1 to k.

    Returns:
        (variances, P_last): the diagonal of P_k, shape (B, N, n) (or (N, n)), and P at the
        last sample, shape (B, n, n) (or (n, n)).
    """
    single = factors.ndim == 3
    L_all = factors[None] if single else factors
    B, N, r, n = L_all.shape
    if P0.shape != (n, n):
        raise ValueError(f"P0 has shape {P0.shape}, expected ({n}, {n})")
    constant = F.ndim == 2
    P = np.broadcast_to(np.asarray(P0, float), (B, n, n)).copy()
    eye = np.eye(r)
    variances = np.empty((B, N, n))
    for k in range(N):
        if k:
            Fk = F if constant else F[k - 1]
            Qk = Q if constant else Q[k - 1]
            P = Fk @ P @ Fk.T + Qk
        L = L_all[:, k]
        LP = L @ P  # (B, r, n)
        S = eye + LP @ np.swapaxes(L, 1, 2)
        P = P - np.swapaxes(LP, 1, 2) @ np.linalg.solve(S, LP)
        P = 0.5 * (P + np.swapaxes(P, 1, 2))
        variances[:, k] = np.diagonal(P, axis1=1, axis2=2)
    return (variances[0], P[0]) if single else (variances, P)


def start_covariance(
    nv: int,
    n_imu: int,
    process: ProcessModel,
    gyro_bias: bool = True,
    known: np.ndarray | None = None,
) -> np.ndarray:
    """The tracker's prior at the first sample (its start-up), shape (n, n).

    Angles the user gives (``initial_pose``): the start-up's ``KNOWN_ANGLE_STD``; the others
    its prior ``UNKNOWN_ANGLE_STD`` toward the reference pose (the start-up then fits them to
    the first readings, which the bound counts as measurements). Rates: ``UNKNOWN_RATE_STD``;
    accelerations: ``process.accel_std``; gyro biases: ``process.gyro_bias_std``.

    Args:
        known: boolean per joint, shape (nv,): is its starting angle given (default: none).
    """
    from limbtrack import startup

    known = np.zeros(nv, bool) if known is None else np.asarray(known, bool)
    var = np.concatenate(
        [
            np.where(known, startup.KNOWN_ANGLE_STD, startup.UNKNOWN_ANGLE_STD) ** 2,
            np.full(nv, startup.UNKNOWN_RATE_STD**2),
            np.full(nv, process.accel_std**2),
            np.full(3 * n_imu if gyro_bias else 0, process.gyro_bias_std**2),
        ]
    )
    return np.diag(var)


def _steps(time: np.ndarray) -> np.ndarray:
    dt = np.diff(np.asarray(time, dtype=float))
    if len(dt) and not np.all(dt > 0):
        raise LimbtrackError("the motion's time stamps must be strictly increasing")
    return dt


def transitions(
    time: np.ndarray, nv: int, n_imu: int, process: ProcessModel, gyro_bias: bool
) -> tuple[np.ndarray, np.ndarray]:
    """F and Q for every step of ``time`` [s]: shapes (N - 1, n, n); a constant step gives
    (n, n) each."""
    dt = _steps(time)
    if len(dt) == 0 or np.ptp(dt) <= 1e-9 * dt.mean():
        return _process_matrices(
            nv, n_imu, process, float(dt.mean() if len(dt) else 0.01), gyro_bias
        )
    cache: dict[float, tuple[np.ndarray, np.ndarray]] = {}
    Fs, Qs = [], []
    for step in dt:
        key = round(float(step), 9)
        if key not in cache:
            cache[key] = _process_matrices(nv, n_imu, process, key, gyro_bias)
        Fs.append(cache[key][0])
        Qs.append(cache[key][1])
    return np.stack(Fs), np.stack(Qs)


@dataclass(frozen=True)
class Bound:
    """The posterior Cramér–Rao bound along a motion.

    Attributes:
        time: sample times [s], shape (N,).
        joint_names: tracked joints, state order.
        imu_names: the IMUs whose readings count.
        variances: bound on the variance of every state per sample, shape (N, n): theta
            [rad^2], dtheta, ddtheta, then gyro biases [rad^2/s^2].
    """

    time: np.ndarray
    joint_names: list[str]
    imu_names: list[str]
    variances: np.ndarray

    @property
    def angle_std(self) -> np.ndarray:
        """Lower bound on each joint angle's RMS error per sample [rad], shape (N, nv)."""
        return np.sqrt(self.variances[:, : len(self.joint_names)])

    @property
    def angle_std_deg(self) -> np.ndarray:
        """:attr:`angle_std` in degrees, shape (N, nv)."""
        return np.degrees(self.angle_std)

    def rms_deg(self, skip_s: float = 1.0) -> np.ndarray:
        """Steady-state bound per joint: RMS over the samples after ``skip_s`` [deg], (nv,).

        Comparable with a filter's RMSE over the same samples (sqrt of the mean variance).
        """
        keep = self.time >= self.time[0] + skip_s
        if not keep.any():
            keep[:] = True
        return np.degrees(np.sqrt(self.variances[keep, : len(self.joint_names)].mean(axis=0)))


def known_mask(limb: Limb, known_start: bool | Collection[str] | None) -> np.ndarray:
    if known_start is None or known_start is False:
        return np.zeros(limb.nv, bool)
    if known_start is True:
        return np.ones(limb.nv, bool)
    for name in known_start:
        if name not in limb.joint_names:
            raise JointNotFound(name, limb.joint_names)
    return np.array([n in known_start for n in limb.joint_names])


AVERAGES = ("bound", "information")


def joint_angle_bound(
    limb: Limb,
    motions: Trajectory | Sequence[Trajectory],
    noise: SensorNoise | None = None,
    process: ProcessModel | None = None,
    gyro_bias: bool = True,
    known_start: bool | Collection[str] | None = None,
    average: str = "bound",
    initial_covariance: np.ndarray | None = None,
) -> Bound:
    """The posterior Cramér–Rao bound of the tracker's state along a motion.

    Args:
        limb: the limb and its IMUs.
        motions: one trajectory (the bound along it) or several with the same time stamps
            (Monte-Carlo over motions of the same statistics).
        noise: sensor noise (default: :class:`SensorNoise` defaults, as the tracker's).
        process: the process model (default: :class:`ProcessModel` defaults, as the tracker's).
        gyro_bias: the state includes a gyro bias per IMU axis (the tracker's default).
        known_start: which starting angles are given to the tracker: None or False (the
            tracker's default, start-up from the readings), True (all) or joint names.
        average: how several motions are combined.
            ``"bound"`` (default): the recursion along each motion, then the mean of the
            variances, ``E[P_k]``. ``"information"``: Tichavský's recursion with the
            averaged information ``E[H^T R^-1 H]``. The second is the textbook Bayesian
            bound, but where the unobservable direction depends on the pose (the heading
            of a hip or shoulder triple) the average over poses fills in each pose's null
            space, and the bound claims what no filter can do (measured, leg with three
            IMUs, known start: hip adduction 0.02 deg averaged information, 0.44 deg the
            per-motion bound, 0.40 deg the UKF's RMSE). ``E[P_k] >= (E[J_k])^{-1}``
            (Jensen), so the default is never the lower of the two. With one motion both
            are the same.
        initial_covariance: the prior before the first sample, shape (n, n), instead of
            the tracker's start (:func:`start_covariance`); ``known_start`` then only
            decides whether the heading keeps its start-up prior.

    Returns:
        A :class:`Bound`.

    Example:
        >>> limb = Limb("elbow_forearm", imus={"wrist": "wrist_imu"})
        >>> from limbtrack.simulate import random_trajectory
        >>> b = joint_angle_bound(limb, random_trajectory(limb, 5.0, seed=0))
        >>> b.rms_deg().shape
        (2,)
    """
    rotations = [jt.name for jt in limb.joints if jt.is_rotation]
    if rotations:
        raise LimbtrackError(
            f"the bound covers chains of 1-DoF joints; {', '.join(rotations)} "
            "(a ball joint or moving root) is not supported yet: lock it (joints=) or fix the "
            "root (base='fixed')"
        )
    if average not in AVERAGES:
        raise LimbtrackError(f"average must be one of {', '.join(AVERAGES)}; got {average!r}")
    noise = noise or SensorNoise()
    process = process or ProcessModel()
    motions = _check_motions(motions)
    n_imu = len(limb.imus)
    white = np.stack([whitened_jacobians(limb, m, noise, gyro_bias) for m in motions])
    factors = assemble_factors(white, range(n_imu), limb.nv)  # (M, N, 6 n_imu, n)
    if average == "information":
        info = np.einsum("mkri,mkrj->kij", factors, factors) / len(motions)
        factors = information_factors(info)
    F, Q = transitions(motions[0].time, limb.nv, n_imu, process, gyro_bias)
    P0 = start_covariance(limb.nv, n_imu, process, gyro_bias, known_mask(limb, known_start))
    if initial_covariance is not None:
        if np.shape(initial_covariance) != P0.shape:
            raise LimbtrackError(
                f"initial_covariance has shape {np.shape(initial_covariance)}, expected {P0.shape}"
            )
        P0 = np.array(initial_covariance, dtype=float)
    variances, _ = covariance_bound(P0, factors, F, Q)
    if variances.ndim == 2:
        variances = variances[None]
    if average == "information":
        variances = np.broadcast_to(variances, (len(motions), *variances.shape[1:])).copy()
    known = known_mask(limb, known_start)
    for i, motion in enumerate(motions):
        extra = heading_variance(limb, motion, known)
        if extra is not None:
            variances[i, :, : limb.nv] += extra
    variances = variances.mean(axis=0)
    return Bound(motions[0].time.copy(), list(limb.joint_names), list(limb.imu_names), variances)


def _check_motions(motions: Trajectory | Sequence[Trajectory]) -> list[Trajectory]:
    out = [motions] if isinstance(motions, Trajectory) else list(motions)
    if not out:
        raise LimbtrackError("no motion to evaluate the bound on")
    for m in out[1:]:
        if m.time.shape != out[0].time.shape or not np.allclose(m.time, out[0].time):
            raise LimbtrackError("Monte-Carlo motions must share their time stamps")
    return out
