"""The unscented Kalman filter on the limb's state manifold, compiled (the only filter loop).

Per sample, over the actual time step dt (:mod:`limbtrack.process`):

1. predict: the mean along the process model (``q <- q (+) (dt v + dt^2/2 a)``, ...) and
   ``P <- F P F^T + Q`` in the tangent space (F is sparse: a few entries per row);
2. sigma points in the tangent: ``x_s = x (+) (+-) L_i``, ``L L^T = (n + lambda) P``
   (Van der Merwe's scaled points, :func:`sigma_weights`), 1-DoF angles clamped to the
   joint limits, passed through the compiled observation model
   (:func:`limbtrack.kinematics.readings`). The state is ordered so that the biases, which
   add to the readings, come last: a column of the lower Cholesky factor L past the
   nonlinear coordinates moves biases only, so its sigma points reuse the mean's readings
   (no kinematics);
3. the unscented update ``S = sum w_c dz dz^T + R``, ``P_xz = sum w_c dx dz^T``,
   ``K = P_xz S^-1``, ``x <- x (+) K (z - z_hat)``, ``P <- P - K S K^T`` (error-state form,
   as UKF-M); missing channels (NaN) are left out;
4. the normalised innovation squared (NIS) gates outliers (chi-square quantile, widened by
   the recent mean NIS per channel), single channels beyond ``robust_c`` predicted stds are
   down-weighted (Huber), and the noise can adapt (covariance matching);
5. zero-velocity pseudo-measurements while the limb is at rest, P symmetrised, the mean's
   1-DoF angles clamped to the joint limits.

A run of rejected samples, a long gap, a diverging NIS or a covariance that is no longer
positive definite returns to the caller (:class:`limbtrack.tracker.Tracker`), which restarts
the filter from the readings. The arguments are a few named tuples: the chain
(:data:`~limbtrack.kinematics.ChainTable`), the layout (:data:`~limbtrack.process.Layout`),
the process parameters (:data:`~limbtrack.process.ProcessParams`), the update parameters
(:data:`UpdateParams`) and the outputs (:data:`Outputs`).
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
from numba import njit

from limbtrack.kinematics import Scratch, orientations, rates
from limbtrack.manifold import PRISMATIC, REVOLUTE, difference, retract, rotvec_to_matrix
from limbtrack.process import predict_mean, transition

# Flag bits (as limbtrack.tracker.Flag) and return codes (as limbtrack.tracker).
MISSING, PREDICT_ONLY, OUTLIER, AT_LIMIT, REST = 1, 2, 4, 32, 64
DONE, RESTART, FAILED = 0, 1, 2
#: Per-channel NIS above this counts as this much in the running mean (one outlier moves it
#: little).
NIS_CAP = 1000.0
#: Largest factor the adaptive noise may put on R (a std 100 times the nominal).
SCALE_MAX = 1e4
#: Covariance and mean entries below this are set to zero: cross-covariances that decay
#: geometrically (a Gauss-Markov state coupled to nothing) would otherwise become subnormal
#: numbers, which the processor computes with a hundred times more slowly.
TINY = 1e-150

#: Update parameters: r_diag (m,) noise variances in motion; r_rest (m,) at rest (the
#: sensor's own noise, no motion artefact: the gyro then reads its bias); zupt_var (4,)
#: variances of the zero-velocity pseudo-measurements (rate, acceleration, root
#: velocity, root acceleration); limits_on;
#: lower, upper (nv,) limits per tangent coordinate; clamp_q (nv,) the configuration index
#: of a 1-DoF coordinate (-1 for rotations); gates (m+1,) chi-square threshold per number of
#: channels; max_rejects: consecutive samples the gate may reject before it lets the next
#: one in (Huber-weighted); lam, wm0, wc0, wi sigma-point scaling and weights; max_gap [s];
#: restart_rejects; divergence_nis; cooldown [s]; adapt_time [s] (0: off); robust_c (0: off).
UpdateParams = namedtuple(
    "UpdateParams",
    "r_diag r_rest zupt_var limits_on lower upper clamp_q gates max_rejects lam wm0 wc0 wi max_gap "
    "restart_rejects divergence_nis cooldown adapt_time robust_c",
)

#: Outputs: x (N, nx) posterior mean; var (N, n) its tangent variances, the considered
#: parameters' share included (``diag(P + Sc Sc^T)``); cvar (N, nv) that share of the
#: configuration's (``diag(Sc Sc^T)``); flags (N,); nis (N,); nll (N,) the
#: negative log-likelihood of the sample's readings given the ones before,
#: ``(y^T S^-1 y + log det S + m log 2 pi) / 2`` (0 without a reading); nis_mean (N,) the
#: running mean NIS per channel (about 1 s); innovation_sums (m, INNOVATION_SUMS) sums over
#: the samples of each reading channel's innovation (added to, not reset: see
#: :data:`INNOVATION_SUMS`); record (bool) and, when true, P (N, n, n) the filter's own
#: posterior covariance and Sc (N, n, p) its sensitivity to the considered parameters (for
#: the smoother); rot (N, n_rot, 2, 3, 3) per rotation (ball joint, moving root, in chain
#: order) the covariance blocks of its error and of its rate, the parameters' share included.
Outputs = namedtuple("Outputs", "x var cvar flags nis nll nis_mean innovation_sums record P Sc rot")
#: Considered parameters (:mod:`limbtrack.mounting`): each IMU's mounting, held at the
#: value the filter uses, whose uncertainty the filter carries in its std without
#: estimating it. G (n_imu, 6, p): per IMU the map from p whitened parameters xi ~ N(0, I)
#: to its mounting error [turn of its axes (3) [rad], offset (3) [m]]; the filter
#: propagates its error's sensitivity ``Sc = d error / d xi`` (n, p) and adds ``Sc Sc^T``
#: to the covariance it reports (p = 0: none).
Consider = namedtuple("Consider", "G")
#: Columns of ``Outputs.innovation_sums``, per reading channel a with innovation
#: ``y_a = z_a - z_hat_a`` and predicted variance ``S_aa`` (sensor noise included): samples
#: updated with it, sum of ``min(y_a^2 / S_aa, NIS_CAP)`` (its mean is 1 for a consistent
#: filter), samples with ``|y_a| > 3 sqrt(S_aa)`` (0.27 % for Gaussian innovations), and
#: sum of ``y_a^2`` (its mean's root is the RMS innovation in the reading's units). Taken
#: before the gate and the Huber weights; sums, so that chunks and restarts add up.
INNOVATION_SUMS = 4


def sigma_weights(n: int, alpha: float, beta: float, kappa: float) -> tuple[float, ...]:
    """Van der Merwe's scaled sigma points for n dimensions: (lambda, w_m0, w_c0, w_i).

    ``lambda = alpha^2 (n + kappa) - n``, ``w_m0 = lambda / (n + lambda)``, ``w_c0 = w_m0 +
    1 - alpha^2 + beta``, ``w_i = 1 / (2 (n + lambda))`` for the 2n points ``x (+) +-L_i``,
    ``L L^T = (n + lambda) P`` (Van der Merwe 2004; filterpy's ``MerweScaledSigmaPoints``,
    which the tests hold these to).
    """
    lam = alpha**2 * (n + kappa) - n
    wm0 = lam / (n + lam)
    return float(lam), float(wm0), float(wm0 + 1.0 - alpha**2 + beta), float(0.5 / (n + lam))


@njit(cache=True)
def cholesky_lower(A, L, n):  # pragma: no cover - compiled
    """L L^T = A[:n, :n]; False if A is not positive definite."""
    for i in range(n):
        for j in range(i + 1):
            s = A[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            if i == j:
                if not s > 0.0:
                    return False
                L[i, i] = math.sqrt(s)
            else:
                L[i, j] = s / L[j, j]
        for j in range(i + 1, n):
            L[i, j] = 0.0
    return True


@njit(cache=True, inline="always")
def r_of(par, channel, at_rest, lam_g, lam_a):  # pragma: no cover - compiled
    """Noise variance of one channel: the sensor's own at rest, else the motion noise
    times its adaptive factor (gyro or accelerometer)."""
    if at_rest:
        return par.r_rest[channel]
    return par.r_diag[channel] * (lam_g if channel % 6 < 3 else lam_a)


@njit(cache=True)
def _factor(P, L, n, scale):  # pragma: no cover - compiled
    """L = scale * chol(P) (lower); False if P is not positive definite. LAPACK for larger
    matrices, the loop of :func:`cholesky_lower` for small ones (no call overhead)."""
    if n >= 24:
        try:
            C = np.linalg.cholesky(P)
        except Exception:  # numpy's LinAlgError: not positive definite
            return False
        for r in range(n):
            for c in range(r + 1):
                L[r, c] = scale * C[r, c]
            for c in range(r + 1, n):
                L[r, c] = 0.0
        return True
    if not cholesky_lower(P, L, n):
        return False
    for r in range(n):
        for c in range(r + 1):
            L[r, c] *= scale
    return True


@njit(cache=True, inline="always")
def _cho_solve(L, b, out, n):  # pragma: no cover - compiled
    """out[:n] = (L L^T)^-1 b[:n] (out may not alias b)."""
    for a in range(n):
        acc = b[a]
        for c in range(a):
            acc -= L[a, c] * out[c]
        out[a] = acc / L[a, a]
    for a in range(n - 1, -1, -1):
        acc = out[a]
        for c in range(a + 1, n):
            acc -= L[c, a] * out[c]
        out[a] = acc / L[a, a]


#: Products with more multiply-adds than this go to BLAS; smaller ones are plain loops
#: (no call overhead).
BLAS_FLOPS = 1024


@njit(cache=True)
def _dot(A, B):  # pragma: no cover - compiled
    """A @ B for whole (contiguous) arrays."""
    n, k = A.shape
    m = B.shape[1]
    if n * k * m > BLAS_FLOPS:
        return np.dot(A, B)
    out = np.zeros((n, m))
    for i in range(n):
        for t in range(k):
            a = A[i, t]
            for j in range(m):
                out[i, j] += a * B[t, j]
    return out


@njit(cache=True)
def _gram(A, B):  # pragma: no cover - compiled
    """A^T @ B for whole arrays of the same number of rows."""
    k, n = A.shape
    m = B.shape[1]
    if n * k * m > BLAS_FLOPS:
        return np.dot(A.T, B)
    out = np.zeros((n, m))
    for t in range(k):
        for i in range(n):
            a = A[t, i]
            for j in range(m):
                out[i, j] += a * B[t, j]
    return out


@njit(cache=True)
def _dot_lower_t(A, Li, k):  # pragma: no cover - compiled
    """A[:, :k] @ Li[:k, :k]^T for a lower-triangular Li."""
    n = A.shape[0]
    if n * k * k > 2 * BLAS_FLOPS:
        if k == A.shape[1] and k == Li.shape[0]:
            return np.dot(A, Li.T)
        return np.dot(np.ascontiguousarray(A[:, :k]), np.ascontiguousarray(Li[:k, :k].T))
    out = np.zeros((n, k))
    for i in range(n):
        for a in range(k):
            acc = 0.0
            for b in range(a + 1):
                acc += A[i, b] * Li[a, b]
            out[i, a] = acc
    return out


@njit(cache=True)
def _outer_self(W):  # pragma: no cover - compiled
    """W @ W^T."""
    n, k = W.shape
    if n * n * k > BLAS_FLOPS:
        return np.dot(W, W.T)
    out = np.empty((n, n))
    for i in range(n):
        for j in range(i + 1):
            acc = 0.0
            for t in range(k):
                acc += W[i, t] * W[j, t]
            out[i, j] = acc
            out[j, i] = acc
    return out


@njit(cache=True)
def _tail_product(H, L, start):  # pragma: no cover - compiled
    """H @ L[start:, start:] for a lower-triangular L (the linear tail's sigma points)."""
    m, k = H.shape
    if m * k * k > 2 * BLAS_FLOPS:
        return np.dot(H, np.ascontiguousarray(L[start:, start:]))
    out = np.zeros((m, k))
    for r in range(m):
        for c in range(k):
            acc = 0.0
            for t in range(c, k):
                acc += H[r, t] * L[start + t, start + c]
            out[r, c] = acc
    return out


@njit(cache=True)
def _lower_inverse(Ls, Li, n):  # pragma: no cover - compiled
    """Li = Ls^-1 for a lower-triangular Ls[:n, :n] (forward substitution per column)."""
    for c in range(n):
        for r in range(n):
            Li[r, c] = 0.0
        Li[c, c] = 1.0 / Ls[c, c]
        for r in range(c + 1, n):
            acc = 0.0
            for t in range(c, r):
                acc -= Ls[r, t] * Li[t, c]
            Li[r, c] = acc / Ls[r, r]


@njit(cache=True)
def apply_step(chain, lay, x, d, out):  # pragma: no cover - compiled
    """out = x (+) d: the configuration retracted, every other state added (out may be x)."""
    retract(chain.kind, chain.iq, chain.iv, x, d, out)
    for i in range(lay.nv, lay.n):
        out[i + lay.off] = x[i + lay.off] + d[i]


@njit(cache=True)
def clamp(par, x):  # pragma: no cover - compiled
    """Clamp the 1-DoF angles of a mean to the joint limits; True if any was clamped."""
    hit = False
    clamp_q, lower, upper = par.clamp_q, par.lower, par.upper
    for i in range(clamp_q.shape[0]):
        c = clamp_q[i]
        if c >= 0:
            if x[c] < lower[i]:
                x[c] = lower[i]
                hit = True
            elif x[c] > upper[i]:
                x[c] = upper[i]
                hit = True
    return hit


@njit(cache=True)
def mounting(chain, lay, xs, R_ji, t_ji, dR):  # pragma: no cover - compiled
    """The IMUs' placements in their joints for mean xs: nominal, or with its mounting."""
    off = lay.off
    R0, t0 = chain.R_joint_imu, chain.t_joint_imu
    for k in range(lay.n_imu):
        for a in range(3):
            t_ji[k, a] = t0[k, a]
            for b in range(3):
                R_ji[k, a, b] = R0[k, a, b]
        if lay.mrot >= 0:
            rotvec_to_matrix(xs, lay.mrot + off + 3 * k, dR)
            for a in range(3):
                for b in range(3):
                    R_ji[k, a, b] = (
                        R0[k, a, 0] * dR[0, b] + R0[k, a, 1] * dR[1, b] + R0[k, a, 2] * dR[2, b]
                    )
        if lay.moff >= 0:
            for a in range(3):
                t_ji[k, a] += xs[lay.moff + off + 3 * k + a]


@njit(cache=True, inline="always")
def add_biases(lay, xs, z):  # pragma: no cover - compiled
    """Add the mean's gyro and accelerometer biases to the readings z."""
    off = lay.off
    for k in range(lay.n_imu):
        for a in range(3):
            if lay.gbias >= 0:
                z[6 * k + a] += xs[lay.gbias + off + 3 * k + a]
            if lay.abias >= 0:
                z[6 * k + 3 + a] += xs[lay.abias + off + 3 * k + a]


@njit(cache=True)
def predict_readings(chain, lay, par, xs, R_ji, t_ji, dR, scr, z):  # pragma: no cover
    """h(xs) into z (m,): the readings of mean xs, angles clamped, with its mounting (into
    R_ji, t_ji) and biases. ``xs`` is modified (clamped); the scratch keeps its
    orientations. (The filter's sigma points run the same steps inline.)"""
    if par.limits_on:
        clamp(par, xs)
    mounting(chain, lay, xs, R_ji, t_ji, dR)
    orientations(chain, xs, scr)
    nq, nv = lay.nq, lay.nv
    bo = lay.base + lay.off if lay.base >= 0 else 0
    rates(chain, xs, nq, xs, nq + nv, xs, bo, R_ji, t_ji, scr, True, z)
    add_biases(lay, xs, z)


@njit(cache=True)
def mounting_jacobians(chain, lay, xs, R_ji, t_ji, scr, z, J):  # pragma: no cover - compiled
    """Per IMU k the derivative (6, 6) of its readings [gyro, accelerometer] in its
    mounting [turn of its axes, offset in its joint's frame] at the mean xs, whose
    kinematics are in the scratch and readings in z: with R = R_joint_imu,
    ``d/dturn = [z]_x`` (the axes turned by ``R exp(turn)``) for both sensors, and
    ``d f / d offset = R^T ([dw]_x + [w]_x [w]_x)`` (w, dw the joint's rate and angular
    acceleration in its frame); the gyro does not see the offset. Biases add to the
    readings and drop out."""
    for k in range(lay.n_imu):
        j = chain.imu_joint[k]
        for a in range(6):
            for b in range(6):
                J[k, a, b] = 0.0
        # the kinematic part of the readings (the biases add in the sensor's own axes and
        # do not turn with it): gyro and specific force in the IMU's axes
        gx, gy, gz = z[6 * k], z[6 * k + 1], z[6 * k + 2]
        fx, fy, fz = z[6 * k + 3], z[6 * k + 4], z[6 * k + 5]
        if lay.gbias >= 0:
            o = lay.gbias + lay.off + 3 * k
            gx -= xs[o]
            gy -= xs[o + 1]
            gz -= xs[o + 2]
        if lay.abias >= 0:
            o = lay.abias + lay.off + 3 * k
            fx -= xs[o]
            fy -= xs[o + 1]
            fz -= xs[o + 2]
        # [v]_x
        J[k, 0, 1], J[k, 0, 2], J[k, 1, 0] = -gz, gy, gz
        J[k, 1, 2], J[k, 2, 0], J[k, 2, 1] = -gx, -gy, gx
        J[k, 3, 1], J[k, 3, 2], J[k, 4, 0] = -fz, fy, fz
        J[k, 4, 2], J[k, 5, 0], J[k, 5, 1] = -fx, -fy, fx
        wx, wy, wz = scr.w[j, 0], scr.w[j, 1], scr.w[j, 2]
        ax, ay, az = scr.dw[j, 0], scr.dw[j, 1], scr.dw[j, 2]
        # A = [dw]_x + [w]_x [w]_x = [dw]_x + w w^T - |w|^2 I (joint frame)
        w2 = wx * wx + wy * wy + wz * wz
        A00, A01, A02 = wx * wx - w2, -az + wx * wy, ay + wx * wz
        A10, A11, A12 = az + wy * wx, wy * wy - w2, -ax + wy * wz
        A20, A21, A22 = -ay + wz * wx, ax + wz * wy, wz * wz - w2
        for r in range(3):  # rows of R^T A
            R0, R1, R2 = R_ji[k, 0, r], R_ji[k, 1, r], R_ji[k, 2, r]
            J[k, 3 + r, 3] = R0 * A00 + R1 * A10 + R2 * A20
            J[k, 3 + r, 4] = R0 * A01 + R1 * A11 + R2 * A21
            J[k, 3 + r, 5] = R0 * A02 + R1 * A12 + R2 * A22


@njit(cache=True)
def _consider_innovation(Sc, L, D, J_th, G, idx, mv, n, n_c, Y, M):  # pragma: no cover
    """M (mv, p) = H Sc + H_theta G for the mv channels idx of an update: H = D^T L^-1 / 2
    (D the sigma points' reading differences, L the scaled factor of P), H_theta G per IMU
    (J_th (n_imu, 6, 6), G (n_imu, 6, p)). Y (n, p) is scratch."""
    for c in range(n_c):  # Y = L^-1 Sc (forward substitution)
        for r in range(n):
            acc = Sc[r, c]
            for t in range(r):
                acc -= L[r, t] * Y[t, c]
            Y[r, c] = acc / L[r, r]
    for a in range(mv):
        ch = idx[a]
        imu, row = ch // 6, ch % 6
        for c in range(n_c):
            acc = 0.0
            for r in range(n):
                acc += D[r, a] * Y[r, c]
            acc *= 0.5
            for b in range(6):
                acc += J_th[imu, row, b] * G[imu, b, c]
            M[a, c] = acc


@njit(cache=True)
def _consider_update(Sc, W, Li, M, mv, n, n_c, N):  # pragma: no cover - compiled
    """The sensitivity of the state's error to the considered parameters after an update
    with the filter's own gain K = W Li: ``Sc -= K M`` (N = Li M is scratch). The filter's
    own P loses W W^T as always; the total covariance is P + Sc Sc^T."""
    for a in range(mv):
        for c in range(n_c):
            acc = 0.0
            for b in range(a + 1):
                acc += Li[a, b] * M[b, c]
            N[a, c] = acc
    for r in range(n):
        for c in range(n_c):
            acc = 0.0
            for a in range(mv):
                acc += W[r, a] * N[a, c]
            Sc[r, c] -= acc


@njit(cache=True, inline="always")
def _returning(isums, out, code, k):  # pragma: no cover - compiled
    """Add the run's innovation sums to the outputs' and return (code, k)."""
    total = out.innovation_sums
    for r in range(isums.shape[0]):
        for c in range(isums.shape[1]):
            total[r, c] += isums[r, c]
    return code, k


@njit(cache=True)
def run(
    x,
    P,
    Sc,
    monitor,
    have_prev,
    t_prev,
    time,
    Z,
    rest,
    start,
    first_flags,
    chain,
    lay,
    pp,
    par,
    cons,
    scr,
    out,
):  # pragma: no cover - compiled
    """Filter samples ``start..`` of a chunk; x (nx,), P (n, n), Sc (n, p) and monitor
    (6 + n_imu,) in place.

    Sc is the sensitivity of the state's error to the considered parameters (:data:`Consider`),
    a consider analysis: ``Sc <- F Sc`` at the prediction; at an update the gain K is the
    filter's own (the parameters taken at their values), and with ``M = H Sc + H_theta G``
    (H the readings' statistical linearisation ``D^T L^-1 / 2`` from the sigma points,
    H_theta the derivative of an IMU's readings in its mounting at the mean) ``Sc <- Sc - K
    M``; a zero-velocity update likewise (``M = Sc[i]``). The parameters are never updated;
    the covariance reported is ``P + Sc Sc^T``, the state's error from the noises and the
    start (P) and from the parameters' own uncertainty (Sc Sc^T), independent of each other.

    monitor: consecutive rejects, mean NIS per channel (about 1 s), seconds since the last
    (re)start, (unused here), gyro and accelerometer noise scales, then per IMU the seconds
    since its last reading (6 + n_imu values).

    Returns (DONE, N), (RESTART, k): restart before sample k (a time gap, or an IMU read
    again after more than ``max_gap`` seconds without a gyro reading), or (FAILED, k).
    """
    n, nx, m = lay.n, lay.nx, lay.m
    if monitor.shape[0] != 6 + lay.n_imu:  # compiled code does not check its indices
        raise ValueError("monitor must hold 6 + n_imu values (see Tracker's TrackerState)")
    nv, off, n_nl = lay.nv, lay.off, lay.n_nl
    n_sig = 2 * n + 1
    F = np.empty((n, n))
    Q = np.empty((n, n))
    FP = np.empty((n, n))
    nz_col = np.empty((n, n), dtype=np.int64)
    nz_cnt = np.empty(n, dtype=np.int64)
    L = np.empty((n, n))
    Ls = np.empty((m, m))
    Li = np.empty((m, m))
    S = np.empty((m, m))
    zs = np.empty((n_sig, m))
    z0 = np.empty(m)
    zfull = np.empty(m)
    zp = np.empty(m)
    y = np.empty(m)
    sol = np.empty(m)
    idx = np.empty(m, dtype=np.int64)
    xs = np.empty(nx)
    delta = np.empty(n)
    dtot = np.empty(n)
    prow = np.empty(n)
    gain = np.empty(n)
    R_ji = np.empty((lay.n_imu, 3, 3))
    t_ji = np.empty((lay.n_imu, 3))
    dR = np.empty((3, 3))
    Rm = np.empty((lay.n_imu, 3, 3))
    tm = np.empty((lay.n_imu, 3))
    n_lin = n - n_nl
    Hlin = np.empty((m, max(n_lin, 1)))
    nq = lay.nq
    bo = lay.base + off if lay.base >= 0 else 0
    mounted = lay.mrot >= 0 or lay.moff >= 0
    limits_on = par.limits_on
    R0, t0 = chain.R_joint_imu, chain.t_joint_imu
    zero_v = np.zeros(nv)
    unit_a = np.zeros(nv)
    unit_b = np.zeros(3)
    col_buf = np.empty(m)
    isums = np.zeros((m, INNOVATION_SUMS))  # local (no aliasing: faster), added on return
    n_c = Sc.shape[1]
    Sc_tmp = np.empty((n, n_c))
    Y_c = np.empty((n, n_c))
    M_c = np.empty((m, n_c))
    N_c = np.empty((m, n_c))
    J_th = np.empty((lay.n_imu, 6, 6))  # per IMU d readings / d [turn, offset] at the mean
    log2pi = math.log(2.0 * math.pi)
    sqrt_scale = math.sqrt(n + par.lam)
    last_dt = -1.0
    rotations = False
    for jj in range(1, chain.kind.shape[0]):
        if chain.kind[jj] != REVOLUTE and chain.kind[jj] != PRISMATIC:
            rotations = True
    scr_sig = Scratch(
        np.empty_like(scr.Rw),
        np.empty_like(scr.Rrel),
        np.empty_like(scr.t),
        np.empty_like(scr.u),
        np.empty_like(scr.w),
        np.empty_like(scr.dw),
        np.empty_like(scr.acc),
        np.empty_like(scr.m33),
        np.empty_like(scr.m3),
    )
    for k in range(start, time.shape[0]):
        flags = first_flags if k == start else 0
        dt = 0.0
        # ------------------------------------------------------------------ predict
        if have_prev:
            dt = time[k] - t_prev
            if dt > par.max_gap:
                return _returning(isums, out, RESTART, k)
            monitor[2] += dt
            # F and Q depend on dt alone for 1-DoF joints (and on the mean for rotations):
            # an unchanged step reuses them
            if rotations or abs(dt - last_dt) > 1e-9 * dt:
                transition(chain.kind, chain.iq, chain.iv, lay, pp, x, dt, F, Q)
                last_dt = dt
                for r in range(n):  # the nonzeros of each row of F
                    c_ = 0
                    for c in range(n):
                        if F[r, c] != 0.0:
                            nz_col[r, c_] = c
                            c_ += 1
                    nz_cnt[r] = c_
            predict_mean(chain.kind, chain.iq, chain.iv, lay, pp, x, dt, x)
            for r in range(n):  # FP = F P
                for c in range(n):
                    FP[r, c] = 0.0
                for t in range(nz_cnt[r]):
                    c = nz_col[r, t]
                    f = F[r, c]
                    for cc in range(n):
                        FP[r, cc] += f * P[c, cc]
            for r in range(n):  # P = FP F^T + Q, lower triangle mirrored (symmetric)
                for c in range(r + 1):
                    s = Q[r, c]
                    for t in range(nz_cnt[c]):
                        cc = nz_col[c, t]
                        s += FP[r, cc] * F[c, cc]
                    P[r, c] = s
                    P[c, r] = s
            if n_c > 0:  # Sc = F Sc
                for r in range(n):
                    for c in range(n_c):
                        Sc_tmp[r, c] = 0.0
                    for t in range(nz_cnt[r]):
                        cc = nz_col[r, t]
                        f = F[r, cc]
                        for c in range(n_c):
                            Sc_tmp[r, c] += f * Sc[cc, c]
                for r in range(n):
                    for c in range(n_c):
                        Sc[r, c] = Sc_tmp[r, c]
        have_prev = True
        t_prev = time[k]
        # ------------------------------------------------------------------ update
        mv = 0
        for i in range(m):
            if math.isfinite(Z[k, i]):
                idx[mv] = i
                mv += 1
        if mv < m:
            flags |= MISSING
        # An IMU's gyro back after a dropout longer than a gap: restart from these
        # readings, as after a gap (the prediction across it is worth less than a fresh
        # start, and an update from a covariance that wide collapses faster than the
        # error). The clock runs while the gyro is missing, whether or not the
        # accelerometer reads: an accelerometer alone does not see a turn about gravity,
        # and the joints only it saw came back up to 80 deg off at 11-16 std.
        back = False
        for j in range(lay.n_imu):
            seen = False
            for c in range(3):
                if math.isfinite(Z[k, 6 * j + c]):
                    seen = True
            if not seen:
                monitor[6 + j] += dt
            elif monitor[6 + j] > par.max_gap:
                back = True
        if back:
            return _returning(isums, out, RESTART, k)
        for j in range(lay.n_imu):
            for c in range(3):
                if math.isfinite(Z[k, 6 * j + c]):
                    monitor[6 + j] = 0.0
        nis = math.nan
        nll = 0.0
        if mv > 0:
            # L L^T = (n + lambda) P: the factor of P, scaled
            if not _factor(P, L, n, sqrt_scale):
                return _returning(isums, out, FAILED, k)
            # the mean's readings and orientations; the linear tail's derivative there
            for i in range(nx):
                xs[i] = x[i]
            predict_readings(chain, lay, par, xs, Rm, tm, dR, scr, z0)
            if n_c > 0:
                mounting_jacobians(chain, lay, xs, Rm, tm, scr, z0, J_th)
            if n_lin > 0:
                # the readings' derivative in the linear tail (accelerations, the root's
                # acceleration, biases) at the mean's orientations; the root's velocity
                # enters no reading (its columns stay zero)
                for c in range(n_lin):
                    i = n_nl + c
                    for r in range(m):
                        Hlin[r, c] = 0.0
                    if 2 * nv <= i < 3 * nv or (lay.base >= 0 and lay.base <= i < lay.base + 3):
                        for r in range(nv):
                            unit_a[r] = 0.0
                        for r in range(3):
                            unit_b[r] = 0.0
                        if i < 3 * nv:
                            unit_a[i - 2 * nv] = 1.0
                        else:
                            unit_b[i - lay.base] = 1.0
                        rates(
                            chain,
                            zero_v,
                            0,
                            unit_a,
                            0,
                            unit_b,
                            0,
                            Rm,
                            tm,
                            scr,
                            False,
                            col_buf,
                        )
                        for r in range(m):
                            Hlin[r, c] = col_buf[r]
                    elif lay.gbias >= 0 and lay.gbias <= i < lay.gbias + 3 * lay.n_imu:
                        kk = i - lay.gbias
                        Hlin[6 * (kk // 3) + kk % 3, c] = 1.0
                    elif lay.abias >= 0 and lay.abias <= i < lay.abias + 3 * lay.n_imu:
                        kk = i - lay.abias
                        Hlin[6 * (kk // 3) + 3 + kk % 3, c] = 1.0
            for i in range(mv):
                zs[0, i] = z0[idx[i]]
            for col in range(n_nl):  # the columns that move nonlinear coordinates
                for sgn in range(2):
                    s_ = 1 + col + sgn * n
                    sign = 1.0 if sgn == 0 else -1.0
                    if not rotations:  # every coordinate adds (1-DoF joints: nq == nv)
                        for i in range(nx):
                            xs[i] = x[i] + (sign * L[i, col] if i >= col else 0.0)
                    elif col < nv:  # the configuration moves: retract it
                        for i in range(n):
                            delta[i] = sign * L[i, col]
                        apply_step(chain, lay, x, delta, xs)
                    else:  # only the rates onward move (L is lower triangular)
                        for i in range(nq):
                            xs[i] = x[i]
                        for i in range(nv, n):
                            xs[i + off] = x[i + off] + (sign * L[i, col] if i >= col else 0.0)
                    if mounted:
                        mounting(chain, lay, xs, R_ji, t_ji, dR)
                        R_use, t_use = R_ji, t_ji
                    else:
                        R_use, t_use = R0, t0
                    if col < nv:  # the configuration moves: new orientations
                        if limits_on:
                            clamp(par, xs)
                        orientations(chain, xs, scr_sig)
                        rates(
                            chain, xs, nq, xs, nq + nv, xs, bo, R_use, t_use, scr_sig, True, zfull
                        )
                    else:  # the mean's orientations, other rates
                        rates(chain, xs, nq, xs, nq + nv, xs, bo, R_use, t_use, scr, True, zfull)
                    add_biases(lay, xs, zfull)
                    for i in range(mv):
                        zs[s_, i] = zfull[idx[i]]
            if n_lin > 0:
                # sigma points along the linear tail: z = z_mean +- H L_col, H L in one product
                Hsel = np.empty((mv, n_lin))
                for r in range(mv):
                    for c in range(n_lin):
                        Hsel[r, c] = Hlin[idx[r], c]
                HL = _tail_product(Hsel, L, n_nl)
                for c in range(n_lin):
                    for r in range(mv):
                        zs[1 + n_nl + c, r] = z0[idx[r]] + HL[r, c]
                        zs[1 + n + n_nl + c, r] = z0[idx[r]] - HL[r, c]
            for i in range(mv):
                acc_ = par.wm0 * zs[0, i]
                for s_ in range(1, n_sig):
                    acc_ += par.wi * zs[s_, i]
                zp[i] = acc_
            Hd = np.empty((n_sig, mv))
            HdW = np.empty((n_sig, mv))
            for s_ in range(n_sig):
                wc = par.wc0 if s_ == 0 else par.wi
                for a in range(mv):
                    da = zs[s_, a] - zp[a]
                    Hd[s_, a] = da
                    HdW[s_, a] = wc * da
            S_mv = _gram(HdW, Hd)
            # P_xz = sum_s w_c dx_s dz_s^T = w_i L (dz_+ - dz_-)
            D = np.empty((n, mv))
            for col in range(n):
                for a in range(mv):
                    D[col, a] = Hd[1 + col, a] - Hd[1 + n + col, a]
            Pxz = _dot(L, D)
            for r in range(n):
                for a in range(mv):
                    Pxz[r, a] *= par.wi
            lam_g, lam_a = monitor[4], monitor[5]
            for a in range(mv):
                for b in range(mv):
                    S[a, b] = S_mv[a, b]
                S[a, a] += r_of(par, idx[a], rest[k], lam_g, lam_a)
                y[a] = Z[k, idx[a]] - zp[a]
            for a in range(mv):  # each channel's innovation statistics (INNOVATION_SUMS)
                y2 = y[a] * y[a]
                nu2 = y2 / S[a, a]
                ch = idx[a]
                isums[ch, 0] += 1.0
                isums[ch, 1] += min(nu2, NIS_CAP)
                isums[ch, 2] += 1.0 if nu2 > 9.0 else 0.0
                isums[ch, 3] += y2
            if not cholesky_lower(S, Ls, mv):
                return _returning(isums, out, FAILED, k)
            # whitened innovation u = Ls^-1 y: NIS = |u|^2
            _lower_inverse(Ls, Li, mv)
            nis = 0.0
            logdet = 0.0
            for a in range(mv):
                acc_ = 0.0
                for b in range(a + 1):
                    acc_ += Li[a, b] * y[b]
                sol[a] = acc_
                nis += acc_ * acc_
                logdet += 2.0 * math.log(Ls[a, a])
            nll = 0.5 * (nis + logdet + mv * log2pi)
            w_ema = min(1.0, dt / 1.0) if dt > 0.0 else 0.01
            monitor[1] += w_ema * (min(nis / mv, NIS_CAP) - monitor[1])
            if par.adapt_time > 0.0:
                e_g = 0.0
                e_a = 0.0
                n_g = 0
                for a in range(mv):
                    e = y[a] * y[a] / S[a, a]
                    if idx[a] % 6 < 3:
                        e_g += e
                        n_g += 1
                    else:
                        e_a += e
                w_l = min(1.0, dt / par.adapt_time) if dt > 0.0 else 0.005
                if n_g > 0:
                    monitor[4] = min(
                        SCALE_MAX, max(1.0, monitor[4] * (1.0 + w_l * (min(e_g / n_g, 10.0) - 1.0)))
                    )
                if mv > n_g:
                    monitor[5] = min(
                        SCALE_MAX,
                        max(1.0, monitor[5] * (1.0 + w_l * (min(e_a / (mv - n_g), 10.0) - 1.0))),
                    )
            if monitor[0] < par.max_rejects and nis > par.gates[mv] * max(1.0, monitor[1]):
                flags |= OUTLIER | PREDICT_ONLY
                monitor[0] += 1.0
            else:
                monitor[0] = 0.0
                if par.robust_c > 0.0:
                    changed = False
                    for a in range(mv):
                        nu = abs(y[a]) / math.sqrt(S[a, a])
                        if nu > par.robust_c:
                            r_a = r_of(par, idx[a], rest[k], lam_g, lam_a)
                            S[a, a] += r_a * (nu / par.robust_c - 1.0)
                            changed = True
                    if changed:
                        if not cholesky_lower(S, Ls, mv):
                            return _returning(isums, out, FAILED, k)
                        _lower_inverse(Ls, Li, mv)
                        for a in range(mv):
                            acc_ = 0.0
                            for b in range(a + 1):
                                acc_ += Li[a, b] * y[b]
                            sol[a] = acc_
                # K = P_xz S^-1 = W Ls^-1 with W = P_xz Ls^-T: x += W u, P -= W W^T
                W = _dot_lower_t(Pxz, Li, mv)
                for r in range(n):
                    acc_ = 0.0
                    for a in range(mv):
                        acc_ += W[r, a] * sol[a]
                    delta[r] = acc_
                WW = _outer_self(W)
                for r in range(n):
                    for c in range(n):
                        P[r, c] -= WW[r, c]
                if n_c > 0:
                    # consider analysis: the gain is the filter's own; the error the
                    # parameters leave moves as Sc -= K M, M = H Sc + H_theta G
                    _consider_innovation(Sc, L, D, J_th, cons.G, idx, mv, n, n_c, Y_c, M_c)
                    _consider_update(Sc, W, Li, M_c, mv, n, n_c, N_c)
                apply_step(chain, lay, x, delta, x)
        else:
            flags |= PREDICT_ONLY
        if rest[k]:
            # zero-velocity update: v = 0, a = 0 (and the root's velocity and acceleration,
            # contiguous), one scalar at a time (exact for this linear H), the step
            # retracted once at the end
            flags |= REST
            for i in range(n):
                dtot[i] = 0.0
            n_z = 3 * nv if lay.base < 0 else 3 * nv + 6
            for ii in range(nv, n_z):
                i = ii if ii < 3 * nv else lay.bvel + ii - 3 * nv
                if ii < 2 * nv:
                    rv = par.zupt_var[0]
                elif ii < 3 * nv:
                    rv = par.zupt_var[1]
                elif ii < 3 * nv + 3:
                    rv = par.zupt_var[2]
                else:
                    rv = par.zupt_var[3]
                xi = x[i + off] + dtot[i]
                sv = P[i, i] + rv
                for r in range(n):
                    gain[r] = P[r, i] / sv
                    prow[r] = P[i, r]
                for r in range(n):
                    dtot[r] -= gain[r] * xi
                for r in range(n):
                    for c in range(n):
                        P[r, c] -= gain[r] * prow[c]
                # consider analysis, as the readings' update: M = Sc[i]
                for c in range(n_c):
                    m_c = Sc[i, c]
                    for r in range(n):
                        Sc[r, c] -= gain[r] * m_c
            apply_step(chain, lay, x, dtot, x)
        for r in range(n):
            for c in range(r + 1, n):
                v = 0.5 * (P[r, c] + P[c, r])
                if abs(v) < TINY:
                    v = 0.0
                P[r, c] = v
                P[c, r] = v
        for i in range(nx):
            if abs(x[i]) < TINY:
                x[i] = 0.0
        if par.limits_on and clamp(par, x):
            flags |= AT_LIMIT
        for i in range(nx):
            out.x[k, i] = x[i]
        for i in range(n):
            c_ = 0.0
            for c in range(n_c):
                c_ += Sc[i, c] * Sc[i, c]
            out.var[k, i] = P[i, i] + c_
            if i < nv:
                out.cvar[k, i] = c_
        r_ = 0
        for jj in range(1, chain.kind.shape[0]):
            if chain.kind[jj] != REVOLUTE and chain.kind[jj] != PRISMATIC:
                b = chain.iv[jj]
                for blk in range(2):
                    o = b + blk * nv
                    for r in range(3):
                        for c in range(3):
                            v_ = P[o + r, o + c]
                            for t in range(n_c):
                                v_ += Sc[o + r, t] * Sc[o + c, t]
                            out.rot[k, r_, blk, r, c] = v_
                r_ += 1
        if out.record:
            for r in range(n):
                for c in range(n):
                    out.P[k, r, c] = P[r, c]
                for c in range(n_c):
                    out.Sc[k, r, c] = Sc[r, c]
        out.flags[k] = flags
        out.nis[k] = nis
        out.nll[k] = nll
        out.nis_mean[k] = monitor[1]
        if monitor[0] >= par.restart_rejects or (
            monitor[1] > par.divergence_nis and monitor[2] > par.cooldown
        ):
            return _returning(isums, out, RESTART, k + 1)
    return _returning(isums, out, DONE, time.shape[0])


@njit(cache=True)
def mean_difference(chain, lay, x0, x1, out):  # pragma: no cover - compiled
    """out = x1 (-) x0 (n,): the tangent step with x1 = x0 (+) out."""
    difference(chain.kind, chain.iq, chain.iv, x0, x1, out)
    for i in range(lay.nv, lay.n):
        out[i] = x1[i + lay.off] - x0[i + lay.off]
