"""The model check: how much the angles depend on trusting the gyroscope or the accelerometer.

The filter weighs each reading by its white-noise std. Real readings also carry errors that
are slow, not white: an accelerometer a degree off its gyroscope's axes, a lever arm a few
centimetres off, a base that is not level, soft tissue. The filter cannot see them in its
innovations (a slow error looks like motion), so it counts hundreds of readings a second
as independent evidence and its std shrinks far below the error: on the real UR5 of
OpenAXES, with an accelerometer noise of 0.3 m/s^2, the shoulder lift was 1.4 deg off at a
std of 0.16 deg, and on the RING chain half the errors lay beyond 2 std.

The check runs a second filter beside the first, over the same readings, weighing gyro and
accelerometer the other way (:func:`check_noise`): where the tracker leans on the
accelerometer, the check leans on the gyro, and the reverse. It does not restart on a high NIS
(:data:`CHECK_RESTART_BUDGET`). Where the model holds, both are estimators of the same
angles and, as in Hausman's specification test, their difference ``d`` has the variance
``|P_check - P|`` (the efficient one's error is uncorrelated with the difference). Where
``d^2`` averaged over :data:`CHECK_TIME` exceeds :data:`CHECK_EXCESS` times that, the
excess is error the noise model does not explain, and it is added to the reported
variance::

    added = max(0, <d^2> - CHECK_EXCESS <|P_check - P|>)      (per tangent coordinate)
    std   = sqrt(std_filter^2 + added)

The estimates are the first filter's; only their std changes. Measured (with the
defaults; ``benchmarks/bench_model_check.py``, ``tests/test_consistency.py``): on 50
simulated elbows, where the model holds, the NEES of the angles stays in its chi-square
band (filtered 2.01 -> 1.97, smoothed 2.00 -> 1.86); on the real recordings the share of
errors within 2 std goes from 89 / 100 % to 97 / 100 % (OpenAXES circle-100, lift and
wrist 1, the fixed root's accelerometer noise of 2.0 m/s^2), 85 / 95 % to 95 / 100 %
(circle-250), and on the RING hinges (floating, 0.3) from 35-61 % to 46-99 %.
What both filters share (a constant accelerometer misalignment on a single IMU) the check
cannot see.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from limbtrack.manifold import REVOLUTE, difference
from limbtrack.measurement import SensorNoise

#: The check filter's gyro noise is the tracker's times this, its accelerometer noise times
#: :data:`ACCEL_FACTOR` (0.03 / 0.3 becomes 0.015 / 3.0): a weighting that leans on the
#: gyros, which slow accelerometer errors (misalignment, lever arms, tilt) do not reach.
#: Measured on the real recordings (benchmarks/bench_model_check.py), share within 2 std
#: with x2/3, x10/3 against x1/2, x10 (3 s averaging): OpenAXES lift and wrist 1 61/76 and
#: 78/68 % against 83/87 and 79/72 %, RING rigid 59/86/46 against 64/91/46 %.
GYRO_FACTOR = 0.5
ACCEL_FACTOR = 10.0
#: A tracker whose accelerometer noise is this or more [m/s^2] already leans on the gyro
#: (the fixed root's default of 2.0, :data:`~limbtrack.measurement.ACCEL_NOISE_FIXED`):
#: its check leans on the accelerometer instead, gyro noise times :data:`LEAN_GYRO_FACTOR`
#: and accelerometer noise times :data:`LEAN_ACCEL_FACTOR` (0.03 / 2.0 becomes 0.06 / 0.2).
#: A check leaning further on the gyro would share the gyro-led error: on a simulated
#: elbow whose IMU turns 6 deg on the skin (the gyro reads the turn), a check at x1/2,
#: x10 left the forearm's errors 25 / 2 % within 2 std (seeds 0, 1); this one 72 / 89 %.
#: On OpenAXES (lift, circle-100 / 250): 97 / 95 %, mean std 0.80 / 0.63 deg at an error
#: of 0.51 / 0.39; a check at x1, x0.15 gave 91 / 92 % and 64 / 59 % on the skin.
LEAN_ACCEL_NOISE = 1.0
LEAN_GYRO_FACTOR = 2.0
LEAN_ACCEL_FACTOR = 0.1
#: The check filter does not restart when its NIS runs high (it trusts one sensor more than
#: the readings may warrant: on the foam-mounted RING IMUs it restarted 19 times, each a new
#: start-up); it stops, and says so, after this many restarts of other kinds (gaps, a lost
#: covariance).
CHECK_RESTART_BUDGET = 10
#: Averaging time [s] of the squared difference and of its expected size (causal, so that
#: chunks and live use agree).
CHECK_TIME = 5.0
#: Only a squared difference beyond this many times its expected size is counted: below
#: it, two consistent filters' difference fluctuates. Measured on the NEES test's 50
#: simulated elbows, share of samples outside the per-sample band (5 % expected, 10 %
#: allowed): 3 s and 3x 11.5 % (smoothed), 3 s and 6x 9.6 % (filtered), 5 s and 6x 8.3 /
#: 7.9 %; the real recordings' coverage moves by a few points between them.
CHECK_EXCESS = 6.0
#: The smoothed estimates are checked the same way against the filter's own (the filter
#: is the less efficient of the two): where the process model fails for a moment (a joint
#: stopping dead at its limit, an impact), the smoother pulls the rows around it by more
#: than ``P_filtered - P_smoothed`` allows, and the excess is added to the smoothed
#: variance, after the model check (which compares the two filters' own). Its averaging
#: time [s] is short and its threshold lower, since such a failure is brief. Measured on
#: 50 simulated elbows moving into hard stops at their limits (``tests/test_consistency.py``,
#: NEES of the reported stds): smoothed 4.8 overall and 12.6 within 5 deg of a limit
#: without it, 1.63 and 2.26 with it (filtered 2.17 and 2.34); where the model holds,
#: 1.93 -> 1.90. Tried: 0.5 s and x6 (the model check's): 1.98 and 2.78.
SMOOTH_CHECK_TIME = 0.2
SMOOTH_CHECK_EXCESS = 4.0


def check_noise(noise: SensorNoise) -> SensorNoise:
    """The check filter's sensor noise, weighing the sensors the other way from ``noise``
    (the tracker's, its accelerometer default filled in): the gyro trusted more and the
    accelerometer less, or, from an accelerometer noise of :data:`LEAN_ACCEL_NOISE` up,
    the reverse."""
    gyro, accel = (
        (LEAN_GYRO_FACTOR, LEAN_ACCEL_FACTOR)
        if noise.accel >= LEAN_ACCEL_NOISE
        else (GYRO_FACTOR, ACCEL_FACTOR)
    )
    return SensorNoise(gyro=noise.gyro * gyro, accel=noise.accel * accel, gyro_rest=noise.gyro_rest)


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


class ModelCheck:
    """The running comparison of a tracker's estimates with its check filter's, chunk by
    chunk (see the module docstring).

    Args:
        kind, iq, iv: the compiled chain's joint kinds and configuration / tangent starts
            (:attr:`limbtrack.kinematics.CompiledModel.chain`).
        nv: tangent size of the configuration.
        time_constant: averaging time of the running means [s] (:data:`CHECK_TIME`; the
            smoother's own check, :data:`SMOOTH_CHECK_TIME`).
    """

    def __init__(
        self,
        kind: np.ndarray,
        iq: np.ndarray,
        iv: np.ndarray,
        nv: int,
        time_constant: float = CHECK_TIME,
        excess: float = CHECK_EXCESS,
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
        q_check: np.ndarray,
        q_check_var: np.ndarray,
    ) -> np.ndarray:
        """Variance to add to the tracker's angles [rad^2], (N, nv), for the next chunk.

        Args:
            time: [s], (N,).
            q, q_var: the tracker's configurations (N, nq) and tangent variances (N, nv).
            q_check, q_check_var: the check filter's, over the same rows.
        """
        n = len(time)
        d = np.empty((n, self.nv))
        q0, q1 = np.ascontiguousarray(q), np.ascontiguousarray(q_check)
        _tangent_differences(*self._chain, q0, q1, d)
        added = np.empty((n, self.nv))
        _excess(
            np.ascontiguousarray(time, dtype=float),
            d,
            np.ascontiguousarray(q_var),
            np.ascontiguousarray(q_check_var),
            self.means,
            self.time_constant,
            self.excess,
            added,
        )
        return added
