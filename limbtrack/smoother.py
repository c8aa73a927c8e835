"""Offline smoothing: the Rauch-Tung-Striebel pass over the filter's estimates.

For recordings analysed after the fact, every estimate can use the samples after it too.
With the filter's posterior (x_k, P_k) of every sample, its prediction (x^-_{k+1},
P^-_{k+1}) made again from it, and the tangent transition F_{k+1} of the step from x_k
(:mod:`limbtrack.process`), the backward pass is, on the state manifold ((+) and (-) the
retraction and its inverse)::

    C_k   = P_k F_{k+1}^T (P^-_{k+1})^{-1}
    x^s_k = x_k (+) C_k (x^s_{k+1} (-) x^-_{k+1})
    P^s_k = P_k + C_k (P^s_{k+1} - P^-_{k+1}) C_k^T

(Rauch, Tung & Striebel 1965; Sarkka, "Bayesian Filtering and Smoothing", 2013, ch. 8).
The pass restarts where the filter restarted (no prediction links the two sides), and the
smoothed angles are held to the joint limits as the filter's are. Memory: the filter must
keep its n x n covariance (and its n x p sensitivity to the considered parameters, carried
back as the error is) per sample, so :mod:`limbtrack.pipeline` smooths chunk by chunk (each
chunk's last sample keeps its filtered value).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numba import njit

from limbtrack import ukf
from limbtrack.process import predict_mean, transition

if TYPE_CHECKING:
    from limbtrack.tracker import Tracker

REINITIALIZED = 16  # limbtrack.tracker.Flag.REINITIALIZED


def rts_smooth(
    tracker: Tracker, time: np.ndarray, out: dict
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Smoothed means (N, nx), tangent covariances (N, n, n) and parameter sensitivities
    (N, n, p) of a filtered chunk.

    Args:
        tracker: the tracker that filtered it (its chain, layout and process model).
        time: sample times [s], shape (N,).
        out: the filter's record: ``x``, ``P`` (posterior), ``Sc`` (its sensitivity to the
            considered parameters, :mod:`limbtrack.ukf`), ``flags`` (a restart cuts the
            pass). The predictions are recomputed from the posteriors, as the filter made
            them.
    """
    x = np.ascontiguousarray(out["x"], dtype=float)
    P = np.ascontiguousarray(out["P"], dtype=float)
    Sc = np.ascontiguousarray(out["Sc"], dtype=float)
    xs, Ps, Scs = x.copy(), P.copy(), Sc.copy()
    _backward_pass(
        tracker.model.chain,
        tracker._layout_c,
        tracker._pp,
        np.ascontiguousarray(time, dtype=float),
        np.ascontiguousarray(out["flags"], dtype=np.int64),
        x,
        P,
        Sc,
        xs,
        Ps,
        Scs,
    )
    tracker.clamp_many(xs)
    return xs, Ps, Scs


@njit(cache=True)
def _cholesky_solve(A, B, L, out):  # pragma: no cover - compiled
    """out = A^-1 B for a symmetric positive definite A (L: its Cholesky factor, scratch);
    False if A is not positive definite. Scalar loops: no temporaries per row."""
    n, m = A.shape[0], B.shape[1]
    if not ukf.cholesky_lower(A, L, n):
        return False
    for i in range(n):  # L Y = B
        for c in range(m):
            s = B[i, c]
            for k in range(i):
                s -= L[i, k] * out[k, c]
            out[i, c] = s / L[i, i]
    for i in range(n - 1, -1, -1):  # L^T Z = Y
        for c in range(m):
            s = out[i, c]
            for k in range(i + 1, n):
                s -= L[k, i] * out[k, c]
            out[i, c] = s / L[i, i]
    return True


@njit(cache=True)
def _backward_pass(chain, lay, pp, time, flags, x, P, Sc, xs, Ps, Scs):  # pragma: no cover
    """The RTS recursion of the module docstring, in place on ``xs``, ``Ps`` and ``Scs``
    (which start as the filter's posterior): the prediction ``x^-_{k+1} = f(x_k)``,
    ``P^-_{k+1} = F P_k F^T + Q`` recomputed, and the sensitivity carried as the error is,
    ``Sc^s_k = Sc_k + C_k (Sc^s_{k+1} - F Sc_k)``."""
    n = lay.n
    F = np.empty((n, n))
    Q = np.empty((n, n))
    L = np.zeros((n, n))
    G = np.empty((n, n))
    d = np.empty(n)
    x_pred = np.empty(x.shape[1])
    for k in range(len(time) - 2, -1, -1):
        if flags[k + 1] & REINITIALIZED:
            continue  # the next sample was not predicted from this one
        dt = time[k + 1] - time[k]
        transition(chain.kind, chain.iq, chain.iv, lay, pp, x[k], dt, F, Q)
        predict_mean(chain.kind, chain.iq, chain.iv, lay, pp, x[k], dt, x_pred)
        FP = F @ P[k]
        P_pred = FP @ F.T + Q
        P_pred = 0.5 * (P_pred + P_pred.T)
        if not _cholesky_solve(P_pred, FP, L, G):
            continue
        C = G.T.copy()  # P_k F^T (P^-_{k+1})^-1
        ukf.mean_difference(chain, lay, x_pred, xs[k + 1], d)
        ukf.apply_step(chain, lay, x[k], C @ d, xs[k])
        S = P[k] + C @ (Ps[k + 1] - P_pred) @ C.T
        Ps[k] = 0.5 * (S + S.T)
        if Sc.shape[2] > 0:
            Scs[k] = Sc[k] + C @ (Scs[k + 1] - F @ Sc[k])
