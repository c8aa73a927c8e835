"""A textbook error-state UKF, slow and plain, as the oracle of the compiled filter.

The update is filterpy's ``UnscentedKalmanFilter`` in error-state form: its state is the
tangent error ``d`` at the current mean (zero before each update), its measurement function
``h(x (+) d)`` calls Pinocchio (:class:`~limbtrack.measurement.MeasurementModel`) once per
sigma point, with the 1-DoF angles clamped to the limits; the mean is then retracted by the
update's ``d``. The prediction carries the mean along the process model and the covariance by
``F P F^T + Q`` with F taken by central finite differences of that mean prediction in the
tangent (so the compiled filter's analytic F is checked too). No gate, Huber, rest
detection or restarts: the engine runs with those off when compared.
"""

from __future__ import annotations

import numpy as np
from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

from limbtrack.measurement import MeasurementModel
from limbtrack.process import predict_mean, transition
from limbtrack.tracker import Tracker


class ReferenceFilter:
    def __init__(self, tracker: Tracker) -> None:
        self.t = tracker
        self.limb = tracker.limb
        self.L = tracker.layout
        self.h = MeasurementModel(self.limb)
        s = tracker.settings
        n = self.L.size
        self.points = MerweScaledSigmaPoints(
            n, alpha=s.sigma_alpha, beta=s.sigma_beta, kappa=s.sigma_kappa
        )

    # ---------------------------------------------------------------- pieces
    def retract(self, x: np.ndarray, d: np.ndarray) -> np.ndarray:
        L = self.L
        out = x.copy()
        out[L.q] = self.limb.retract(x[L.q], d[L.dq])
        out[L.nq :] = x[L.nq :] + d[L.nv :]
        return out

    def minus(self, x1: np.ndarray, x0: np.ndarray) -> np.ndarray:
        L = self.L
        return np.concatenate([self.limb.difference(x0[L.q], x1[L.q]), x1[L.nq :] - x0[L.nq :]])

    def clamp(self, x: np.ndarray) -> np.ndarray:
        x = x.copy()
        if self.t.settings.joint_limits:
            for j in self.limb.joints:
                if not j.is_rotation:
                    x[j.idx_q] = np.clip(x[j.idx_q], j.lower, j.upper)
        return x

    def readings(self, x: np.ndarray) -> np.ndarray:
        """h(x) by Pinocchio, biases and mounting included."""
        L, limb = self.L, self.limb
        x = self.clamp(x)
        v, a = x[L.mean(L.v)], x[L.mean(L.a)]
        base = x[L.mean(L.block("base_accel"))] if L.base_accel else None
        placements = None
        if L.mounting:
            import pinocchio as pin

            rot = x[L.mean(L.block("mount_rotation"))].reshape(-1, 3)
            off = x[L.mean(L.block("mount_offset"))].reshape(-1, 3)
            placements = [
                pin.SE3(imu.T_joint_imu.rotation @ pin.exp3(r), imu.T_joint_imu.translation + o)
                for imu, r, o in zip(limb.imus, rot, off)
            ]
        z = self.h(x[L.q], v, a, base, placements).reshape(-1, 6)
        if L.gyro_bias:
            z[:, :3] += x[L.mean(L.bias)].reshape(-1, 3)
        if L.accel_bias:
            z[:, 3:] += x[L.mean(L.block("accel_bias"))].reshape(-1, 3)
        return z.reshape(-1)

    def predict(self, x: np.ndarray, P: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        t, L = self.t, self.L
        chain, lay, pp = t.model.chain, t._layout_c, t._pp

        def f(xx: np.ndarray) -> np.ndarray:
            out = np.empty_like(xx)
            predict_mean(chain.kind, chain.iq, chain.iv, lay, pp, xx, dt, out)
            return out

        x_pred = f(x)
        n, eps = L.size, 1e-6
        F = np.empty((n, n))
        for i in range(n):
            d = np.zeros(n)
            d[i] = eps
            F[:, i] = (
                self.minus(f(self.retract(x, d)), x_pred)
                - self.minus(f(self.retract(x, -d)), x_pred)
            ) / (2 * eps)
        F_unused, Q = np.empty((n, n)), np.empty((n, n))
        transition(chain.kind, chain.iq, chain.iv, lay, pp, x, dt, F_unused, Q)
        return x_pred, F @ P @ F.T + Q

    def update(self, x: np.ndarray, P: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        n = self.L.size
        r = self.t.r_diag
        ukf = UnscentedKalmanFilter(
            dim_x=n,
            dim_z=len(z),
            dt=1.0,
            hx=lambda d: self.readings(self.retract(x, d)),
            fx=lambda d, dt: d,
            points=self.points,
        )
        ukf.x = np.zeros(n)
        ukf.P = P.copy()
        ukf.sigmas_f = self.points.sigma_points(ukf.x, ukf.P)
        ukf.update(z, R=np.diag(r))
        x_new = self.clamp(self.retract(x, ukf.x))
        P_new = 0.5 * (ukf.P + ukf.P.T)
        return x_new, P_new

    def run(self, x: np.ndarray, P: np.ndarray, time: np.ndarray, Z: np.ndarray):
        """Filter every sample from (x, P) at the first sample (update only there)."""
        xs, Ps = [], []
        for k in range(len(time)):
            if k > 0:
                x, P = self.predict(x, P, float(time[k] - time[k - 1]))
            x, P = self.update(x, P, Z[k])
            xs.append(x)
            Ps.append(P)
        return np.array(xs), np.array(Ps)
