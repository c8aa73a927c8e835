"""Offline smoothing: the Rauch-Tung-Striebel pass over the filter's estimates.

For recordings analysed after the fact, every estimate can use the samples after it too.
With the filter's posterior (x_k, P_k) and prediction (x^-_{k+1}, P^-_{k+1}) of every
sample, and the tangent transition F_{k+1} of the step from x_k (:mod:`limbtrack.process`),
the backward pass is, on the state manifold ((+) and (-) the retraction and its inverse)::

    C_k   = P_k F_{k+1}^T (P^-_{k+1})^{-1}
    x^s_k = x_k (+) C_k (x^s_{k+1} (-) x^-_{k+1})
    P^s_k = P_k + C_k (P^s_{k+1} - P^-_{k+1}) C_k^T

(Rauch, Tung & Striebel 1965; Sarkka, "Bayesian Filtering and Smoothing", 2013, ch. 8).
The pass restarts where the filter restarted (no prediction links the two sides), and the
smoothed angles are held to the joint limits as the filter's are. Memory: the filter must
keep two n x n covariances per sample, so :mod:`limbtrack.pipeline` smooths chunk by chunk
(each chunk's last sample keeps its filtered value).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from scipy.linalg import cho_factor, cho_solve

from limbtrack import ukf
from limbtrack.process import transition

if TYPE_CHECKING:
    from limbtrack.tracker import Tracker

REINITIALIZED = 16  # limbtrack.tracker.Flag.REINITIALIZED


def rts_smooth(tracker: Tracker, time: np.ndarray, out: dict) -> tuple[np.ndarray, np.ndarray]:
    """Smoothed means (N, nx) and tangent covariances (N, n, n) of a filtered chunk.

    Args:
        tracker: the tracker that filtered it (its chain, layout and process model).
        time: sample times [s], shape (N,).
        out: the filter's record: ``x``, ``P`` (posterior), ``xp``, ``Pp`` (predicted),
            ``flags`` (a restart cuts the pass).
    """
    x, P, x_pred, P_pred, flags = out["x"], out["P"], out["xp"], out["Pp"], out["flags"]
    chain, lay, pp = tracker.model.chain, tracker._layout_c, tracker._pp
    n = lay.n
    F = np.empty((n, n))
    Q = np.empty((n, n))
    d = np.empty(n)
    xs = x.copy()
    Ps = P.copy()
    for k in range(len(time) - 2, -1, -1):
        if flags[k + 1] & REINITIALIZED:
            continue  # the next sample was not predicted from this one
        transition(
            chain.kind, chain.iq, chain.iv, lay, pp, x[k], float(time[k + 1] - time[k]), F, Q
        )
        try:
            factor = cho_factor(P_pred[k + 1], lower=True, check_finite=False)
        except np.linalg.LinAlgError:
            continue
        C = cho_solve(factor, F @ P[k], check_finite=False).T
        ukf.mean_difference(chain, lay, x_pred[k + 1], xs[k + 1], d)
        ukf.apply_step(chain, lay, x[k], C @ d, xs[k])
        Ps[k] = P[k] + C @ (Ps[k + 1] - P_pred[k + 1]) @ C.T
        Ps[k] = 0.5 * (Ps[k] + Ps[k].T)
    tracker.clamp_many(xs)
    return xs, Ps
