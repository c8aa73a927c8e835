"""The smoother against the filter: where the process model failed for a moment.

The smoothed and the filtered angles are two estimators of the same angles, the filter
the less efficient; where the model holds, their difference ``d`` has the variance
``P_filtered - P_smoothed`` (as in Hausman's specification test, the efficient one's error
is uncorrelated with the difference). Where the process model fails for a moment (a joint
stopping dead at its limit, an impact), the smoother pulls the rows around it by more than
that allows; where ``d^2`` averaged over :data:`SMOOTH_CHECK_TIME` exceeds
:data:`SMOOTH_CHECK_EXCESS` times its expected size, the excess is added to the smoothed
variance::

    added = max(0, <d^2> - SMOOTH_CHECK_EXCESS <|P_filtered - P_smoothed|>)
    std   = sqrt(std_smoothed^2 + added)

It costs no filter: one pass over rows the smoother made. (A second, differently weighted
filter beside the first, the "model check", was removed: on the real recordings of
``../shared/data`` it changed no error's coverage by more than a point, at a second
filter's time.)
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from limbtrack.manifold import REVOLUTE, difference

#: Averaging time [s] of the squared difference and of its expected size (a failure of the
#: process model is brief), and the factor beyond which it counts. Measured on 50 simulated
#: elbows moving into hard stops at their limits (``tests/test_consistency.py``, smoothed
#: NEES of the reported stds, 2 expected): 4.8 overall and 12.6 within 5 deg of a limit
#: without the check; 2.35 and 3.11 with a factor of 4; 2.02 and 2.46 with 2 (0.5 s and 2:
#: 2.30 and 3.01).
SMOOTH_CHECK_TIME = 0.2
SMOOTH_CHECK_EXCESS = 2.0


@njit(cache=True)
def _tangent_differences(kind, iq, iv, q0, q1, out):  # pragma: no cover - compiled
    """out[k] = q1[k] (-) q0[k] per row, revolute angles wrapped to [-pi, pi)."""
    for k in range(q0.shape[0]):
        difference(kind, iq, iv, q0[k], q1[k], out[k])
        for j in range(1, kind.shape[0]):
            if kind[j] == REVOLUTE:
                d = out[k, iv[j]]
                out[k, iv[j]] = d - 2.0 * math.pi * math.floor((d + math.pi) / (2.0 * math.pi))


@njit(cache=True)
def _excess(time, d, v0, v1, state, tau, factor, added):  # pragma: no cover - compiled
    """Running means of d^2 and |v1 - v0| (state: [t_prev, seen, d2 (nv), dv (nv)]) and the
    variance beyond ``factor`` times the expected one, per row; rows with a non-finite
    value leave the means as they were."""
    nv = d.shape[1]
    for k in range(d.shape[0]):
        finite = True
        for i in range(nv):
            if not (math.isfinite(d[k, i]) and math.isfinite(v0[k, i]) and math.isfinite(v1[k, i])):
                finite = False
        if finite:
            if state[1] == 0.0:
                w = 1.0
            else:
                dt = time[k] - state[0]
                w = min(1.0, max(dt, 0.0) / tau)
            for i in range(nv):
                state[2 + i] += w * (d[k, i] * d[k, i] - state[2 + i])
                state[2 + nv + i] += w * (abs(v1[k, i] - v0[k, i]) - state[2 + nv + i])
            state[0] = time[k]
            state[1] = 1.0
        for i in range(nv):
            added[k, i] = max(0.0, state[2 + i] - factor * state[2 + nv + i]) if state[1] else 0.0


class SmootherCheck:
    """The running comparison of a tracker's smoothed estimates with its filtered ones,
    chunk by chunk (see the module docstring).

    Args:
        kind, iq, iv: the compiled chain's joint kinds and configuration / tangent starts
            (:attr:`limbtrack.kinematics.CompiledModel.chain`).
        nv: tangent size of the configuration.
        time_constant: averaging time of the running means [s].
        excess: the factor beyond which a squared difference counts.
    """

    def __init__(
        self,
        kind: np.ndarray,
        iq: np.ndarray,
        iv: np.ndarray,
        nv: int,
        time_constant: float = SMOOTH_CHECK_TIME,
        excess: float = SMOOTH_CHECK_EXCESS,
    ) -> None:
        self._chain = (kind, iq, iv)
        self.nv = nv
        #: the averaging time of the running means [s], and the factor beyond which a
        #: squared difference counts
        self.time_constant, self.excess = time_constant, excess
        #: the running means: [time of the last row, any row yet, <d^2> (nv), <|dP|> (nv)]
        self.means = np.zeros(2 + 2 * nv)

    def added_variance(
        self,
        time: np.ndarray,
        q: np.ndarray,
        q_var: np.ndarray,
        q_other: np.ndarray,
        q_other_var: np.ndarray,
    ) -> np.ndarray:
        """Variance to add to the tracker's angles [rad^2], (N, nv), for the next chunk.

        Args:
            time: [s], (N,).
            q, q_var: the tracker's configurations (N, nq) and tangent variances (N, nv).
            q_other, q_other_var: the filtered ones, over the same rows.
        """
        n = len(time)
        d = np.empty((n, self.nv))
        q0, q1 = np.ascontiguousarray(q), np.ascontiguousarray(q_other)
        _tangent_differences(*self._chain, q0, q1, d)
        added = np.empty((n, self.nv))
        _excess(
            np.ascontiguousarray(time, dtype=float),
            d,
            np.ascontiguousarray(q_var),
            np.ascontiguousarray(q_other_var),
            self.means,
            self.time_constant,
            self.excess,
            added,
        )
        return added
