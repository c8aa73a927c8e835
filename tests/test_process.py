"""The process model's floating-root translation (limbtrack.process.base_transition) against
the continuous-time model it discretises, and the root's (v, a) carried into turned axes."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm
from scipy.spatial.transform import Rotation

from limbtrack.bound import state_layout
from limbtrack.limb import ImuSite, Limb
from limbtrack.process import ProcessModel, base_transition, predict_mean, process_params

#: (std [m/s^2], tau_a [s], tau_v [s]): the default (underdamped), critically damped
#: (tau_v = 4 tau_a) and overdamped.
CASES = [(5.0, 0.3, 0.05), (2.0, 0.1, 0.4), (1.0, 0.1, 1.0)]
STEPS = [1e-4, 0.0035, 0.025, 0.5, 5.0]


def continuous(std: float, tau_a: float, tau_v: float) -> tuple[np.ndarray, np.ndarray]:
    """A and the noise intensity b b^T q of ``d/dt (v, a) = A (v, a) + (0, w)``."""
    A = np.array([[0.0, 1.0], [-1.0 / (tau_a * tau_v), -1.0 / tau_a]])
    return A, np.array([[0.0, 0.0], [0.0, 2.0 * std**2 / tau_a]])


def discrete(std: float, tau_a: float, tau_v: float, dt: float) -> tuple[np.ndarray, ...]:
    F, Q = np.empty((2, 2)), np.empty((2, 2))
    base_transition(dt, std, tau_a, tau_v, F, Q)
    return F, Q


@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("dt", STEPS)
def test_base_transition_is_the_exact_discretisation(case, dt):
    """F = expm(A dt); Q from Van Loan's matrix exponential (within 1e-6 relative) or, over
    long steps (where Van Loan's exp(-A dt) overflows), ``P - F P F^T`` with the stationary
    covariance ``P = diag(std^2 tau_a tau_v, std^2)`` (the Lyapunov equation's solution)."""
    std, tau_a, tau_v = case
    A, W = continuous(*case)
    F, Q = discrete(*case, dt)
    assert np.allclose(F, expm(A * dt), rtol=1e-9, atol=1e-12)
    if dt <= 0.5:
        M = expm(np.block([[-A, W], [np.zeros((2, 2)), A.T]]) * dt)
        Q_ref = M[2:, 2:].T @ M[:2, 2:]
    else:
        P = np.diag([std**2 * tau_a * tau_v, std**2])
        Q_ref = P - expm(A * dt) @ P @ expm(A * dt).T
    assert np.allclose(Q, Q_ref, rtol=1e-6, atol=1e-9 * np.abs(Q_ref).max())
    assert np.allclose(Q, Q.T) and np.all(np.linalg.eigvalsh(Q) > 0), Q  # positive definite


@pytest.mark.parametrize("case", CASES)
def test_base_transition_matches_a_fine_step_simulation(case):
    """10 000 Euler steps of the continuous model over 0.1 s: the mean map and the noise
    accumulated step by step (``P <- G P G^T + W h``) agree with one step of 0.1 s within
    1e-3 relative (the Euler steps' own error)."""
    A, W = continuous(*case)
    dt, n = 0.1, 10_000
    h = dt / n
    G = np.eye(2) + A * h
    F_fine, Q_fine = np.eye(2), np.zeros((2, 2))
    for _ in range(n):
        F_fine = G @ F_fine
        Q_fine = G @ Q_fine @ G.T + W * h
    F, Q = discrete(*case, dt)
    assert np.allclose(F, F_fine, rtol=1e-3, atol=1e-6)
    assert np.allclose(Q, Q_fine, rtol=2e-3, atol=1e-6 * np.abs(Q).max())


@pytest.mark.parametrize("case", CASES)
def test_velocity_integrates_the_acceleration_and_reverts_to_zero(case):
    std, tau_a, tau_v = case
    dt = 1e-3
    F, Q = discrete(*case, dt)
    # over a short step v gains dt a and keeps itself; a keeps itself but for its reversion
    assert np.isclose(F[0, 1], dt, rtol=1e-2) and np.isclose(F[0, 0], 1.0, atol=1e-4)
    assert np.isclose(F[1, 1], 1.0 - dt / tau_a, atol=1e-4)
    # the noise enters the acceleration: Q ~ q (dt^3/3, dt^2/2; dt^2/2, dt)
    q = 2 * std**2 / tau_a
    assert np.allclose(Q, q * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]]), rtol=2e-2)
    # stationary: P = F P F^T + Q with P = diag(std^2 tau_a tau_v, std^2)
    P = np.diag([std**2 * tau_a * tau_v, std**2])
    assert np.allclose(F @ P @ F.T + Q, P)
    assert np.isclose(np.sqrt(P[0, 0]), ProcessModel(
        base_accel_std=std, base_accel_time_constant=tau_a, base_velocity_time_constant=tau_v
    ).base_velocity_std)  # fmt: skip
    # mean reversion: a velocity of 1 m/s and an acceleration of 10 m/s^2 are gone in 10 s
    F10, _ = discrete(*case, 10.0)
    assert np.abs(F10 @ [1.0, 10.0]).max() < 1e-3
    if case == CASES[0]:  # the default
        assert ProcessModel().base_velocity_std == pytest.approx(np.sqrt(P[0, 0]))


def test_the_roots_velocity_and_acceleration_turn_with_its_axes():
    """The state holds the world-frame (v, a) in the root's axes: over a step in which the
    root turns by D, ``y' = exp(D)^T F2 y``."""
    limb = Limb("ring_chain", joints=["seg1_free"], imus={"imu1": ImuSite("seg1")})
    layout = state_layout(limb, 1, False)
    process = ProcessModel()
    lay, pp = layout.compiled(), process_params(layout, process)
    rng = np.random.default_rng(0)
    x = np.zeros(layout.mean_size)
    x[:4] = Rotation.random(random_state=1).as_quat()  # (x, y, z, w)
    x[4:7] = [0.3, -2.0, 5.0]  # the root's rate [rad/s]
    x[7:10] = [1.0, 0.5, -3.0]  # and its angular acceleration [rad/s^2]
    vel, acc = layout.mean(layout.block("base_velocity")), layout.mean(layout.block("base_accel"))
    x[vel], x[acc] = rng.normal(0, 1, 3), rng.normal(0, 5, 3)
    dt = 0.02
    out = np.empty_like(x)
    predict_mean(limb.kind_codes, limb.iq, limb.iv, lay, pp, x, dt, out)
    F2, _ = discrete(
        process.base_accel_std,
        process.base_accel_time_constant,
        process.base_velocity_time_constant,
        dt,
    )
    R = Rotation.from_rotvec(dt * x[4:7] + 0.5 * dt * dt * x[7:10]).as_matrix()
    assert np.allclose(out[vel], R.T @ (F2[0, 0] * x[vel] + F2[0, 1] * x[acc]))
    assert np.allclose(out[acc], R.T @ (F2[1, 0] * x[vel] + F2[1, 1] * x[acc]))
    # and the root's orientation turned by the same D
    assert np.allclose(
        Rotation.from_quat(out[:4]).as_matrix(), Rotation.from_quat(x[:4]).as_matrix() @ R
    )
