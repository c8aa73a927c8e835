"""Joint configurations on their manifolds: retraction, difference and their Jacobians.

The filter keeps every joint's configuration in its natural form and its uncertainty in
the tangent space, as Pinocchio does (``pin.integrate`` / ``pin.difference``) and as UKF-M
(Brossard, Barrau & Bonnabel) draws its sigma points:

* 1-DoF joints (revolute, continuous, prismatic): one coordinate ``theta`` [rad] or [m];
  ``theta (+) d = theta + d``. A continuous joint keeps its unwrapped angle (Pinocchio
  stores ``(cos, sin)``);
* rotations (a ball joint, the orientation of a ball or floating root): a unit quaternion
  ``quat_xyzw`` (Pinocchio's order, scalar last).

Two operations move a configuration, and for a rotation they differ:

* the motion, :func:`integrate`: a step of the body rate, ``q <- q * exp(D)`` with D in the
  child's own axes (``pin.integrate`` of a spherical joint), as the rates and accelerations
  of the state are body rates;
* the error chart, :func:`retract` / :func:`difference`: the estimate's error as a rotation
  vector ``d`` [rad] in the parent's axes (the world's for a root),
  ``q (+) d = exp(d) * q``. This is the error of the invariant filters (Barrau & Bonnabel):
  turning the whole limb about gravity, which changes no reading, moves a root's error along
  one fixed direction, "up", whatever the estimate, and a filter linearised at any point
  keeps that direction's variance (a child-axes error moves it with the estimate, and a
  linearised filter then learns the heading from nothing: Huang, Mourikis & Roumeliotis).

Per joint ``j`` of a chain, ``kind[j]`` is one of the codes below and ``iq[j]``, ``iv[j]``
are its first index in the configuration and the tangent vector (index 0 is the world and
unused). Everything here is compiled (numba) and also callable from Python with arrays.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

#: Joint kind codes of the compiled chain.
REVOLUTE, PRISMATIC, SPHERICAL, FLOATING = 0, 1, 2, 3
#: Configuration and tangent sizes per kind code (a floating root's tangent here is its
#: orientation; its linear acceleration is a state block of its own, see process.py).
NQ = (1, 1, 4, 4)
NV = (1, 1, 3, 3)


@njit(cache=True)
def quat_to_matrix(q, i, R):  # pragma: no cover - compiled
    """R (3, 3) of the unit quaternion q[i:i+4] in (x, y, z, w) order."""
    x, y, z, w = q[i], q[i + 1], q[i + 2], q[i + 3]
    R[0, 0] = 1.0 - 2.0 * (y * y + z * z)
    R[0, 1] = 2.0 * (x * y - z * w)
    R[0, 2] = 2.0 * (x * z + y * w)
    R[1, 0] = 2.0 * (x * y + z * w)
    R[1, 1] = 1.0 - 2.0 * (x * x + z * z)
    R[1, 2] = 2.0 * (y * z - x * w)
    R[2, 0] = 2.0 * (x * z - y * w)
    R[2, 1] = 2.0 * (y * z + x * w)
    R[2, 2] = 1.0 - 2.0 * (x * x + y * y)


@njit(cache=True)
def rotvec_to_matrix(v, i, R):  # pragma: no cover - compiled
    """R = exp([v]x) (3, 3) of the rotation vector v[i:i+3] [rad] (Rodrigues).

    (An offset rather than a slice: a view passed to a compiled call costs more than this
    whole function.)"""
    angle = math.sqrt(v[i] * v[i] + v[i + 1] * v[i + 1] + v[i + 2] * v[i + 2])
    if angle < 1e-8:
        a_ = 1.0 - angle * angle / 6.0
        b_ = 0.5 - angle * angle / 24.0
    else:
        a_ = math.sin(angle) / angle
        b_ = (1.0 - math.cos(angle)) / (angle * angle)
    kx, ky, kz = v[i], v[i + 1], v[i + 2]
    R[0, 0] = 1.0 - b_ * (ky * ky + kz * kz)
    R[0, 1] = -a_ * kz + b_ * kx * ky
    R[0, 2] = a_ * ky + b_ * kx * kz
    R[1, 0] = a_ * kz + b_ * kx * ky
    R[1, 1] = 1.0 - b_ * (kx * kx + kz * kz)
    R[1, 2] = -a_ * kx + b_ * ky * kz
    R[2, 0] = -a_ * ky + b_ * kx * kz
    R[2, 1] = a_ * kx + b_ * ky * kz
    R[2, 2] = 1.0 - b_ * (kx * kx + ky * ky)


@njit(cache=True)
def right_jacobian(v, J):  # pragma: no cover - compiled
    """Right Jacobian of SO(3) at v: exp(v + d) = exp(v) exp(J d) to first order in d."""
    angle = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    if angle < 1e-6:
        a_ = 0.5 - angle * angle / 24.0
        b_ = 1.0 / 6.0 - angle * angle / 120.0
    else:
        a_ = (1.0 - math.cos(angle)) / (angle * angle)
        b_ = (angle - math.sin(angle)) / (angle * angle * angle)
    kx, ky, kz = v[0], v[1], v[2]
    # J = I - a [v]x + b [v]x^2
    J[0, 0] = 1.0 - b_ * (ky * ky + kz * kz)
    J[0, 1] = a_ * kz + b_ * kx * ky
    J[0, 2] = -a_ * ky + b_ * kx * kz
    J[1, 0] = -a_ * kz + b_ * kx * ky
    J[1, 1] = 1.0 - b_ * (kx * kx + kz * kz)
    J[1, 2] = a_ * kx + b_ * ky * kz
    J[2, 0] = a_ * ky + b_ * kx * kz
    J[2, 1] = -a_ * kx + b_ * ky * kz
    J[2, 2] = 1.0 - b_ * (kx * kx + ky * ky)


@njit(cache=True)
def quat_times_exp(q, i, d, j, out, k):  # pragma: no cover - compiled
    """out[k:k+4] = q[i:i+4] * exp(d[j:j+3]) (quaternions x, y, z, w), normalised."""
    vx, vy, vz = d[j], d[j + 1], d[j + 2]
    angle = math.sqrt(vx * vx + vy * vy + vz * vz)
    if angle < 1e-8:
        s = 0.5 - angle * angle / 48.0
        c = 1.0 - angle * angle / 8.0
    else:
        s = math.sin(0.5 * angle) / angle
        c = math.cos(0.5 * angle)
    bx, by, bz, bw = s * vx, s * vy, s * vz, c
    ax, ay, az, aw = q[i], q[i + 1], q[i + 2], q[i + 3]
    x = aw * bx + ax * bw + ay * bz - az * by
    y = aw * by - ax * bz + ay * bw + az * bx
    z = aw * bz + ax * by - ay * bx + az * bw
    w = aw * bw - ax * bx - ay * by - az * bz
    n = math.sqrt(x * x + y * y + z * z + w * w)
    out[k] = x / n
    out[k + 1] = y / n
    out[k + 2] = z / n
    out[k + 3] = w / n


@njit(cache=True)
def exp_times_quat(d, j, q, i, out, k):  # pragma: no cover - compiled
    """out[k:k+4] = exp(d[j:j+3]) * q[i:i+4] (quaternions x, y, z, w), normalised."""
    vx, vy, vz = d[j], d[j + 1], d[j + 2]
    angle = math.sqrt(vx * vx + vy * vy + vz * vz)
    if angle < 1e-8:
        s = 0.5 - angle * angle / 48.0
        c = 1.0 - angle * angle / 8.0
    else:
        s = math.sin(0.5 * angle) / angle
        c = math.cos(0.5 * angle)
    ax, ay, az, aw = s * vx, s * vy, s * vz, c
    bx, by, bz, bw = q[i], q[i + 1], q[i + 2], q[i + 3]
    x = aw * bx + ax * bw + ay * bz - az * by
    y = aw * by - ax * bz + ay * bw + az * bx
    z = aw * bz + ax * by - ay * bx + az * bw
    w = aw * bw - ax * bx - ay * by - az * bz
    n = math.sqrt(x * x + y * y + z * z + w * w)
    out[k] = x / n
    out[k + 1] = y / n
    out[k + 2] = z / n
    out[k + 3] = w / n


@njit(cache=True, inline="always")
def _log_of_product(ax, ay, az, aw, bx, by, bz, bw, out, j):  # pragma: no cover - compiled
    """out[j:j+3] = log(a * b) for quaternions a, b (x, y, z, w), the shorter rotation."""
    x = aw * bx + ax * bw + ay * bz - az * by
    y = aw * by - ax * bz + ay * bw + az * bx
    z = aw * bz + ax * by - ay * bx + az * bw
    w = aw * bw - ax * bx - ay * by - az * bz
    if w < 0.0:  # the shorter of the two rotations
        x, y, z, w = -x, -y, -z, -w
    s = math.sqrt(x * x + y * y + z * z)
    if s < 1e-12:
        scale = 2.0 / max(w, 1e-300)
    else:
        scale = 2.0 * math.atan2(s, w) / s
    out[j] = scale * x
    out[j + 1] = scale * y
    out[j + 2] = scale * z


@njit(cache=True)
def quat_log_between(q0, i, q1, k, out, j):  # pragma: no cover - compiled
    """out[j:j+3] = log(q0^-1 q1): the rotation vector D with q1 = q0 * exp(D) [rad]
    (a step of the motion, in the child's axes)."""
    _log_of_product(
        -q0[i], -q0[i + 1], -q0[i + 2], q0[i + 3], q1[k], q1[k + 1], q1[k + 2], q1[k + 3], out, j
    )


@njit(cache=True)
def quat_log_left(q0, i, q1, k, out, j):  # pragma: no cover - compiled
    """out[j:j+3] = log(q1 q0^-1): the rotation vector d with q1 = exp(d) * q0 [rad]
    (an error in the parent's axes)."""
    _log_of_product(
        q1[k], q1[k + 1], q1[k + 2], q1[k + 3], -q0[i], -q0[i + 1], -q0[i + 2], q0[i + 3], out, j
    )


@njit(cache=True)
def integrate(kind, iq, iv, q, step, out):  # pragma: no cover - compiled
    """out = the configuration q (nq,) moved by a step of the motion (nv,): angles added,
    rotations ``q * exp(D)`` with D in the child's axes (out may be q)."""
    for jj in range(1, kind.shape[0]):
        a = iq[jj]
        b = iv[jj]
        if kind[jj] == REVOLUTE or kind[jj] == PRISMATIC:
            out[a] = q[a] + step[b]
        else:
            quat_times_exp(q, a, step, b, out, a)


@njit(cache=True)
def displacement(kind, iq, iv, q0, q1, out):  # pragma: no cover - compiled
    """out = the step of the motion (nv,) from q0 to q1: q1 = :func:`integrate` (q0, out)
    (rotations ``log(q0^-1 q1)``, in the child's axes)."""
    for jj in range(1, kind.shape[0]):
        a = iq[jj]
        b = iv[jj]
        if kind[jj] == REVOLUTE or kind[jj] == PRISMATIC:
            out[b] = q1[a] - q0[a]
        else:
            quat_log_between(q0, a, q1, a, out, b)


@njit(cache=True)
def retract(kind, iq, iv, q, d, out):  # pragma: no cover - compiled
    """out = q (+) d, the error chart: angles added, rotations ``exp(d) * q`` with d in the
    parent's axes (out may be q)."""
    for jj in range(1, kind.shape[0]):
        a = iq[jj]
        b = iv[jj]
        if kind[jj] == REVOLUTE or kind[jj] == PRISMATIC:
            out[a] = q[a] + d[b]
        else:
            exp_times_quat(d, b, q, a, out, a)


@njit(cache=True)
def difference(kind, iq, iv, q0, q1, out):  # pragma: no cover - compiled
    """out = q1 (-) q0: the error d (nv,) with q1 = q0 (+) d (:func:`retract`)."""
    for jj in range(1, kind.shape[0]):
        a = iq[jj]
        b = iv[jj]
        if kind[jj] == REVOLUTE or kind[jj] == PRISMATIC:
            out[b] = q1[a] - q0[a]
        else:
            quat_log_left(q0, a, q1, a, out, b)


def neutral(kind: np.ndarray, iq: np.ndarray, nq: int) -> np.ndarray:
    """The zero configuration: angles 0, identity quaternions."""
    q = np.zeros(nq)
    for j in range(1, len(kind)):
        if kind[j] in (SPHERICAL, FLOATING):
            q[iq[j] + 3] = 1.0
    return q


def wrap_angle(angle, center=0.0):
    """The angle a whole number of turns from ``angle`` nearest ``center``, in
    [center - pi, center + pi) [rad] (scalars or arrays)."""
    return center + (angle - center + math.pi) % (2 * math.pi) - math.pi
