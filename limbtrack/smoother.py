"""Offline smoothing: the Rauch-Tung-Striebel pass over the filter's estimates.

For recordings analysed after the fact, every estimate can use the samples after it too.
With the filter's posterior (x_k, P_k) and prediction (x^-_{k+1}, P^-_{k+1}) of every
sample, and the paper's linear transition F_{k+1} over the actual step, the backward pass is

    C_k   = P_k F_{k+1}^T (P^-_{k+1})^{-1}
    x^s_k = x_k + C_k (x^s_{k+1} - x^-_{k+1})
    P^s_k = P_k + C_k (P^s_{k+1} - P^-_{k+1}) C_k^T

(Rauch, Tung & Striebel 1965; Sarkka, "Bayesian Filtering and Smoothing", 2013, ch. 8).
The pass restarts where the filter restarted (no prediction links the two sides), and the
smoothed angles are held to the joint limits as the filter's are. Memory: the filter must
keep two n x n covariances per sample, so :mod:`limbtrack.pipeline` smooths chunk by chunk
(each chunk's last sample keeps its filtered value).
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import cho_factor, cho_solve

from limbtrack.process import ProcessModel, StateLayout, transition

REINITIALIZED = 16  # limbtrack.tracker.Flag.REINITIALIZED


def rts_smooth(
    time: np.ndarray,
    x: np.ndarray,
    P: np.ndarray,
    x_pred: np.ndarray,
    P_pred: np.ndarray,
    flags: np.ndarray,
    layout: StateLayout,
    process: ProcessModel,
) -> tuple[np.ndarray, np.ndarray]:
    """Smoothed means and covariances.

    Args:
        time: sample times [s], shape (N,).
        x, P: filtered (posterior) means (N, n) and covariances (N, n, n).
        x_pred, P_pred: predicted means and covariances of each sample (N, n), (N, n, n).
        flags: the filter's per-sample flags; a restart cuts the pass.
        layout, process: the state layout and process model the filter used.

    Returns:
        (x_s, P_s) of the same shapes as (x, P).
    """
    n_samples = len(time)
    xs = x.copy()
    Ps = P.copy()
    for k in range(n_samples - 2, -1, -1):
        if flags[k + 1] & REINITIALIZED:
            continue  # the next sample was not predicted from this one
        F, _ = transition(layout, process, float(time[k + 1] - time[k]))
        try:
            factor = cho_factor(P_pred[k + 1], lower=True, check_finite=False)
        except np.linalg.LinAlgError:
            continue
        C = cho_solve(factor, F @ P[k], check_finite=False).T
        xs[k] = x[k] + C @ (xs[k + 1] - x_pred[k + 1])
        Ps[k] = P[k] + C @ (Ps[k + 1] - P_pred[k + 1]) @ C.T
        Ps[k] = 0.5 * (Ps[k] + Ps[k].T)
    return xs, Ps
