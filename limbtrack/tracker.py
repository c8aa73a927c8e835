"""The estimator: an unscented Kalman filter over joint angles, velocities and accelerations.

State (see :class:`~limbtrack.process.StateLayout`): per tracked joint theta [rad], dtheta
[rad/s], ddtheta [rad/s^2], then a gyro bias per IMU axis [rad/s]. Per sample:

1. predict with the paper's linear process model over the actual time step dt
   (``x <- F x``, ``P <- F P F^T + Q``);
2. draw 2n+1 scaled sigma points (Van der Merwe) from (x, P), clamp their angles to the
   joint limits, pass them through the Pinocchio-generated observation model h (gyro +
   bias, accelerometer specific force), and update with the unscented transform;
3. keep P symmetric; reject a sample whose normalised innovation squared (NIS) is beyond
   the chi-square gate; clamp the mean to the joint limits.

Missing channels (NaN) are left out of the update; a sample with none left is predict-only.
Every row gets flags (:class:`Flag`). Two engines compute the same filter:
``"filterpy"``, filterpy's UnscentedKalmanFilter calling Pinocchio per sigma point (the
reference), and ``"fast"``, a compiled kernel (:mod:`limbtrack.kernel`) that the test
suite holds equal to the reference. filterpy objects never leave this module.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from enum import IntFlag

import numpy as np
from scipy.stats import chi2

from limbtrack.errors import FilterDivergence, LimbtrackError
from limbtrack.io import Recording
from limbtrack.limb import Limb
from limbtrack.measurement import MeasurementModel, SensorNoise
from limbtrack.process import ProcessModel, StateLayout, transition
from limbtrack.startup import initial_state

ENGINES = ("fast", "filterpy")
# Engine return codes: finished, restart needed before sample k, covariance failed at k.
DONE, RESTART, FAILED = 0, 1, 2


class Flag(IntFlag):
    """Per-row flags of the estimates (bitwise OR)."""

    OK = 0
    MISSING = 1  #: some channels were NaN and left out of the update
    PREDICT_ONLY = 2  #: no measurement was used: the row is a prediction
    OUTLIER = 4  #: the sample failed the innovation gate and was rejected
    SATURATED = 8  #: a channel was at the sensor's range and was down-weighted
    REINITIALIZED = 16  #: the filter had diverged and was restarted here
    AT_LIMIT = 32  #: the estimate was held at a joint limit


@dataclass(frozen=True)
class FilterSettings:
    """How the tracker filters; frozen, validated, with documented defaults.

    Attributes:
        noise: measurement noise per sample (:class:`~limbtrack.measurement.SensorNoise`).
        process: process model tuning (:class:`~limbtrack.process.ProcessModel`).
        gyro_bias: estimate a gyro bias per IMU axis (random walk).
        joint_limits: respect the URDF joint limits (sigma points and mean).
        limit_margin: relax every limit by this much [rad] (0: the URDF's limits).
        engine: ``"fast"`` (compiled kernel) or ``"filterpy"`` (reference).
        sigma_alpha, sigma_beta, sigma_kappa: Van der Merwe sigma-point parameters.
        gate: probability of the chi-square innovation gate; a sample whose NIS exceeds its
            quantile is rejected as an outlier (None: no gating).
        startup_samples: samples averaged to estimate the starting pose.
        max_gap: a gap between samples longer than this [s] restarts the filter from the
            readings after it (prediction over a long gap is worth less than a fresh start).
        restart_after_rejects: this many consecutive gated samples restart the filter.
        divergence_nis: the filter is restarted when the mean NIS per channel, averaged
            over about 1 s, exceeds this (None: never). A consistent filter averages 1.
        restart_cooldown: no divergence restart within this long [s] of the last one.
    """

    noise: SensorNoise = field(default_factory=SensorNoise)
    process: ProcessModel = field(default_factory=ProcessModel)
    gyro_bias: bool = True
    joint_limits: bool = True
    limit_margin: float = 0.0
    engine: str = "fast"
    sigma_alpha: float = 1.0
    sigma_beta: float = 2.0
    sigma_kappa: float = 0.0
    gate: float | None = 1 - 1e-9
    startup_samples: int = 5
    max_gap: float = 0.25
    restart_after_rejects: int = 25
    divergence_nis: float | None = 25.0
    restart_cooldown: float = 2.0

    def __post_init__(self) -> None:
        if self.engine not in ENGINES:
            raise ValueError(f"engine must be one of {', '.join(ENGINES)}, got {self.engine!r}")
        if not (self.limit_margin >= 0 and math.isfinite(self.limit_margin)):
            raise ValueError(f"limit_margin must be >= 0 [rad], got {self.limit_margin}")
        if not 0 < self.sigma_alpha <= 1:
            raise ValueError(f"sigma_alpha must be in (0, 1], got {self.sigma_alpha}")
        if self.gate is not None and not 0 < self.gate < 1:
            raise ValueError(f"gate must be a probability in (0, 1) or None, got {self.gate}")
        if self.startup_samples < 1:
            raise ValueError(f"startup_samples must be >= 1, got {self.startup_samples}")
        if not self.max_gap > 0:
            raise ValueError(f"max_gap must be positive [s], got {self.max_gap}")
        if self.restart_after_rejects < 1:
            raise ValueError(f"restart_after_rejects must be >= 1, got {self.restart_after_rejects}")
        if self.divergence_nis is not None and not self.divergence_nis > 1:
            raise ValueError(f"divergence_nis must be > 1 or None, got {self.divergence_nis}")


@dataclass
class TrackerState:
    """Everything needed to continue filtering: save it to process a recording in chunks.

    Attributes:
        x: state mean, shape (n,).
        P: state covariance, shape (n, n).
        time: time of the last processed sample [s].
        samples: number of samples processed so far.
        monitor: divergence monitor: consecutive rejected samples, mean NIS per channel
            (about 1 s), seconds since the last restart.
        restart_pending: the next sample must restart the filter.
    """

    x: np.ndarray
    P: np.ndarray
    time: float
    samples: int
    monitor: np.ndarray = field(default_factory=lambda: np.zeros(3))
    restart_pending: bool = False

    def copy(self) -> TrackerState:
        return TrackerState(
            self.x.copy(), self.P.copy(), self.time, self.samples, self.monitor.copy(), self.restart_pending
        )


@dataclass
class Estimates:
    """Per-sample estimates, one row per input row.

    Attributes:
        time: [s], shape (N,).
        joint_names: tracked joints, the column order of the arrays below.
        angle, angle_std: joint position and its 1-sigma [rad], shape (N, nv).
        velocity, velocity_std: [rad/s], shape (N, nv).
        acceleration: [rad/s^2], shape (N, nv).
        gyro_bias: estimated gyro bias [rad/s], shape (N, n_imu, 3), or None.
        flags: :class:`Flag` bits per row, shape (N,).
        nis: normalised innovation squared per row (NaN where no update), shape (N,).
    """

    time: np.ndarray
    joint_names: list[str]
    angle: np.ndarray
    angle_std: np.ndarray
    velocity: np.ndarray
    velocity_std: np.ndarray
    acceleration: np.ndarray
    gyro_bias: np.ndarray | None
    flags: np.ndarray
    nis: np.ndarray

    def __len__(self) -> int:
        return len(self.time)

    @staticmethod
    def concatenate(parts: list[Estimates]) -> Estimates:
        """Join estimates of consecutive chunks."""
        first = parts[0]

        def cat(name: str) -> np.ndarray:
            return np.concatenate([getattr(p, name) for p in parts])

        return Estimates(
            cat("time"),
            list(first.joint_names),
            cat("angle"),
            cat("angle_std"),
            cat("velocity"),
            cat("velocity_std"),
            cat("acceleration"),
            cat("gyro_bias") if first.gyro_bias is not None else None,
            cat("flags"),
            cat("nis"),
        )


class _ReferenceEngine:
    """filterpy's UnscentedKalmanFilter with Pinocchio called once per sigma point."""

    def __init__(self, tracker: Tracker) -> None:
        from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

        s = tracker.settings
        n, m = tracker.layout.size, tracker.h.size
        points = MerweScaledSigmaPoints(n, alpha=s.sigma_alpha, beta=s.sigma_beta, kappa=s.sigma_kappa)
        self._t = tracker
        self._F = np.eye(n)
        self._valid = np.ones(m, dtype=bool)
        self.ukf = UnscentedKalmanFilter(
            dim_x=n, dim_z=m, dt=0.01, hx=self._hx, fx=self._fx, points=points
        )

    def _fx(self, x: np.ndarray, dt: float) -> np.ndarray:
        return self._F @ x

    def _hx(self, x: np.ndarray) -> np.ndarray:
        return self._t.predict_measurement(x)[self._valid]

    def run(
        self,
        x: np.ndarray,
        P: np.ndarray,
        monitor: np.ndarray,
        t_prev: float | None,
        time: np.ndarray,
        Z: np.ndarray,
        out: dict,
        start: int,
        first_flags: int,
    ) -> tuple[int, int]:
        """Filter samples start.. of a chunk; x, P and monitor are updated in place.

        Returns (DONE, len(time)), (RESTART, k): restart before sample k, or (FAILED, k).
        """
        t = self._t
        s = t.settings
        ukf = self.ukf
        ukf.x, ukf.P = x.copy(), P.copy()
        r_diag = t.r_diag

        def finish(code: int, k: int) -> tuple[int, int]:
            x[:], P[:] = ukf.x, ukf.P
            return code, k

        for k in range(start, len(time)):
            flags = first_flags if k == start else 0
            dt = 0.0
            if t_prev is not None:
                dt = float(time[k] - t_prev)
                if dt > s.max_gap:
                    return finish(RESTART, k)
                monitor[2] += dt
                self._F, ukf.Q = transition(t.layout, s.process, dt)
                try:
                    ukf.predict(dt=dt)
                except np.linalg.LinAlgError:
                    return finish(FAILED, k)
            else:  # first sample: filterpy updates with the sigma points of the last predict
                try:
                    ukf.sigmas_f = ukf.points_fn.sigma_points(ukf.x, ukf.P)
                except np.linalg.LinAlgError:
                    return finish(FAILED, k)
            t_prev = float(time[k])
            z = Z[k]
            valid = np.isfinite(z)
            nis = math.nan
            if not valid.all():
                flags |= Flag.MISSING
            if valid.any():
                self._valid = valid
                x_prior, P_prior = ukf.x.copy(), ukf.P.copy()
                try:
                    ukf.update(z[valid], R=np.diag(r_diag[valid]))
                    nis = float(ukf.y @ np.linalg.solve(ukf.S, ukf.y))
                except np.linalg.LinAlgError:
                    return finish(FAILED, k)
                dim = int(valid.sum())
                monitor[1] += (min(1.0, dt / 1.0) if dt > 0 else 0.01) * (nis / dim - monitor[1])
                if t.gate_threshold(dim) < nis:
                    ukf.x, ukf.P = x_prior, P_prior
                    flags |= Flag.OUTLIER | Flag.PREDICT_ONLY
                    monitor[0] += 1
                else:
                    monitor[0] = 0
            else:
                flags |= Flag.PREDICT_ONLY
            ukf.P = 0.5 * (ukf.P + ukf.P.T)
            if t.clamp_mean(ukf.x):
                flags |= Flag.AT_LIMIT
            out["x"][k] = ukf.x
            out["var"][k] = np.diag(ukf.P)
            out["flags"][k] = flags
            out["nis"][k] = nis
            if monitor[0] >= s.restart_after_rejects or (
                monitor[1] > t.divergence_nis and monitor[2] > s.restart_cooldown
            ):
                return finish(RESTART, k + 1)
        return finish(DONE, len(time))


class Tracker:
    """Joint angles of a limb from its IMUs' readings.

    Args:
        limb: the limb, its tracked joints and IMUs.
        settings: filter tuning (:class:`FilterSettings`).
        initial_pose: joint name -> angle [rad] known at the first sample. Joints not named
            are estimated from the first samples.

    Example:
        >>> limb = Limb("elbow_forearm", imus={"wrist": "wrist_imu"})
        >>> estimates = Tracker(limb).track(recording)  # doctest: +SKIP
        >>> estimates.angle  # (N, 2) [rad]  # doctest: +SKIP
    """

    def __init__(
        self,
        limb: Limb,
        settings: FilterSettings | None = None,
        initial_pose: Mapping[str, float] | None = None,
    ) -> None:
        self.limb = limb
        self.settings = settings or FilterSettings()
        self.h = MeasurementModel(limb)
        self.layout = StateLayout(limb.nv, len(limb.imus), self.settings.gyro_bias)
        self.initial_pose = dict(initial_pose or {})
        for name, value in self.initial_pose.items():
            if name not in limb.joint_names:
                from limbtrack.errors import JointNotFound

                raise JointNotFound(name, limb.joint_names)
            if not math.isfinite(value):
                raise LimbtrackError(f"initial angle of {name!r} must be finite [rad], got {value}")
        self.r_diag = self.settings.noise.variances(len(limb.imus))
        margin = self.settings.limit_margin
        self._lower = limb.lower - margin
        self._upper = limb.upper + margin
        self._gyro_idx = np.concatenate([np.arange(6 * k, 6 * k + 3) for k in range(len(limb.imus))])
        self._gates: dict[int, float] = {}
        self.divergence_nis = math.inf if self.settings.divergence_nis is None else self.settings.divergence_nis
        #: (sample index, reason) of every restart since the last reset.
        self.restarts: list[tuple[int, str]] = []
        self.state: TrackerState | None = None
        self.samples_done = 0
        if self.settings.engine == "filterpy":
            self._engine = _ReferenceEngine(self)
        else:
            from limbtrack.kernel import FastEngine

            self._engine = FastEngine(self)

    # ------------------------------------------------------------------ model pieces
    def predict_measurement(self, x: np.ndarray) -> np.ndarray:
        """h(x): predicted readings of the state x (angles clamped to the limits)."""
        L = self.layout
        theta = x[L.theta]
        if self.settings.joint_limits:
            theta = np.clip(theta, self._lower, self._upper)
        z = self.h(theta, x[L.dtheta], x[L.ddtheta])
        if L.gyro_bias:
            z[self._gyro_idx] += x[L.bias]
        return z

    def gate_threshold(self, dim: int) -> float:
        """NIS beyond which a sample of ``dim`` channels is rejected (inf: no gate)."""
        if self.settings.gate is None:
            return math.inf
        if dim not in self._gates:
            self._gates[dim] = float(chi2.ppf(self.settings.gate, dim))
        return self._gates[dim]

    def clamp_mean(self, x: np.ndarray) -> bool:
        """Clamp the state's angles to the joint limits in place; True if any was clamped."""
        if not self.settings.joint_limits:
            return False
        th = x[self.layout.theta]
        clipped = np.clip(th, self._lower, self._upper)
        if np.array_equal(clipped, th):
            return False
        x[self.layout.theta] = clipped
        return True

    # ------------------------------------------------------------------ start-up
    def _start_state(self, Z_head: np.ndarray, source: str, previous: np.ndarray | None = None,
                     P_previous: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """State and covariance explaining the readings Z_head (first rows of a (re)start).

        At the first start the user's ``initial_pose`` is held; at a restart the previous
        prediction is the prior (joints the sensors cannot see keep it) and the gyro-bias
        estimate is kept.
        """
        s, L = self.settings, self.layout
        head = Z_head[: s.startup_samples]
        if not np.isfinite(head).any():
            raise LimbtrackError(
                f"{source}: the first {len(head)} samples have no finite reading; "
                "the tracker cannot start"
            )
        bias = previous[L.bias] if (previous is not None and L.gyro_bias) else None
        if bias is not None:
            head = head.copy()
            head[:, self._gyro_idx] -= bias
        theta, dtheta, theta_std = initial_state(
            self.h, head, s.noise,
            known=self.initial_pose if previous is None else None,
            prior=None if previous is None else previous[L.theta],
        )
        x = np.zeros(L.size)
        x[L.theta], x[L.dtheta] = theta, dtheta
        var = np.zeros(L.size)
        var[L.theta] = theta_std**2
        var[L.dtheta] = 0.1**2
        var[L.ddtheta] = s.process.accel_std**2
        P = np.diag(var)
        if L.gyro_bias:
            if bias is not None and P_previous is not None:
                x[L.bias] = bias
                P[L.bias, L.bias] = P_previous[L.bias, L.bias] + np.eye(3 * len(self.limb.imus)) * 1e-6
            else:
                P[L.bias, L.bias] = np.eye(3 * len(self.limb.imus)) * s.process.gyro_bias_std**2
        return x, P

    def initial(self, recording: Recording) -> TrackerState:
        """The state at the first sample, from its first readings (and ``initial_pose``)."""
        x, P = self._start_state(recording.measurements(self.limb.imu_names), recording.source)
        return TrackerState(x, P, math.nan, 0)

    # ------------------------------------------------------------------ running
    def reset(self) -> None:
        """Forget the state: the next :meth:`process` starts afresh."""
        self.state = None
        self.samples_done = 0
        self.restarts = []

    def process(self, recording: Recording) -> Estimates:
        """Filter the next chunk of a recording (stateful: chunks continue each other).

        Restarts (after a long gap, a run of rejected samples, or divergence) are flagged
        :attr:`Flag.REINITIALIZED` and listed in :attr:`restarts`.
        """
        n = len(recording)
        if n == 0:
            raise LimbtrackError(f"{recording.source}: no samples to track")
        Z = np.ascontiguousarray(recording.measurements(self.limb.imu_names), dtype=float)
        time = np.ascontiguousarray(recording.time, dtype=float)
        out = {
            "x": np.empty((n, self.layout.size)),
            "var": np.empty((n, self.layout.size)),
            "flags": np.zeros(n, dtype=np.int64),
            "nis": np.empty(n),
        }
        first_flags = 0
        if self.state is None:
            x, P = self._start_state(Z, recording.source)
            monitor, t_prev = np.zeros(3), None
        else:
            st = self.state
            x, P, monitor, t_prev = st.x.copy(), st.P.copy(), st.monitor.copy(), st.time
            if st.restart_pending:
                x, P = self._start_state(Z, recording.source, st.x, st.P)
                monitor[:], t_prev, first_flags = 0.0, None, int(Flag.REINITIALIZED)
                self.restarts.append((self.samples_done, "pending from the previous chunk"))
        k, last_restart, pending = 0, -1, False
        while True:
            code, k = self._engine.run(x, P, monitor, t_prev, time, Z, out, k, first_flags)
            if code == DONE:
                break
            reason = self._restart_reason(code, monitor, k, time, t_prev)
            if k == last_restart or (code == FAILED and k == 0 and t_prev is None):
                raise FilterDivergence(self.samples_done + k, reason)
            self.restarts.append((self.samples_done + k, reason))
            if k >= n:
                pending = True
                break
            x, P = self._start_state(Z[k:], recording.source, x, P)
            monitor[:], t_prev, first_flags, last_restart = 0.0, None, int(Flag.REINITIALIZED), k
        self.samples_done += n
        self.state = TrackerState(x, P, float(time[-1]), self.samples_done, monitor, pending)
        return self._estimates(recording.time, out)

    def _restart_reason(self, code: int, monitor: np.ndarray, k: int, time: np.ndarray,
                        t_prev: float | None) -> str:
        if code == FAILED:
            return "covariance lost positive definiteness (check noise settings and units)"
        if monitor[0] >= self.settings.restart_after_rejects:
            return f"{int(monitor[0])} consecutive samples rejected by the innovation gate"
        if monitor[1] > self.divergence_nis:
            return f"mean NIS per channel {monitor[1]:.1f} > {self.divergence_nis:g} (diverging)"
        return f"time gap before t = {time[k]:.3f} s longer than max_gap = {self.settings.max_gap} s"

    def track(self, recording: Recording) -> Estimates:
        """Filter a whole recording from its first sample."""
        self.reset()
        return self.process(recording)

    def _estimates(self, time: np.ndarray, out: dict) -> Estimates:
        L = self.layout
        X, V = out["x"], out["var"]
        std = np.sqrt(np.clip(V, 0, None))
        bias = X[:, L.bias].reshape(len(time), -1, 3) if L.gyro_bias else None
        return Estimates(
            np.asarray(time, float).copy(),
            list(self.limb.joint_names),
            X[:, L.theta].copy(),
            std[:, L.theta].copy(),
            X[:, L.dtheta].copy(),
            std[:, L.dtheta].copy(),
            X[:, L.ddtheta].copy(),
            bias,
            out["flags"],
            out["nis"],
        )

    def with_settings(self, **changes: object) -> Tracker:
        """A new tracker for the same limb with some settings changed."""
        return Tracker(self.limb, replace(self.settings, **changes), self.initial_pose)  # type: ignore[arg-type]
