"""The estimator: an unscented Kalman filter over joint angles, velocities and accelerations.

State (see :class:`~limbtrack.process.StateLayout`): per tracked joint theta [rad], dtheta
[rad/s], ddtheta [rad/s^2], then a gyro bias per IMU axis [rad/s]. Per sample:

1. predict with the paper's linear process model over the actual time step dt
   (``x <- F x``, ``P <- F P F^T + Q``);
2. draw 2n+1 scaled sigma points (Van der Merwe) from (x, P), clamp their angles to the
   joint limits, pass them through the Pinocchio-generated observation model h (gyro +
   bias, accelerometer specific force), and update with the unscented transform;
3. keep P symmetric; reject a sample whose normalised innovation squared (NIS) is beyond
   the chi-square gate, scaled up by the recent mean NIS per channel when that exceeds 1
   (fast motion or model error widens the gate instead of locking the filter out); clamp
   the mean to the joint limits.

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
import pinocchio as pin
from scipy.special import gammaincinv

from limbtrack.errors import FilterDivergence, LimbtrackError
from limbtrack.io import Recording
from limbtrack.kernel import (
    HEADING_DAMPING,
    HEADING_MAX_RATE,
    HEADING_RESIDUAL,
    CompiledModel,
    FastEngine,
)
from limbtrack.limb import Limb
from limbtrack.measurement import MeasurementModel, SensorNoise
from limbtrack.process import ProcessModel, StateLayout, random_walk_variances, transition
from limbtrack.startup import gravity_rank, initial_state

ENGINES = ("fast", "filterpy")
# Engine return codes: finished, restart needed before sample k, covariance failed at k.
DONE, RESTART, FAILED = 0, 1, 2
# Per-channel NIS above this counts as this much in the running mean (one outlier moves it little).
NIS_CAP = 1000.0
#: Largest factor the adaptive noise may put on R (a std 100 times the nominal).
SCALE_MAX = 1e4
#: Std of the zero-velocity pseudo-measurements at rest: rate [rad/s], acceleration [rad/s^2].
ZUPT_RATE_STD = 0.005
ZUPT_ACCEL_STD = 0.05


class Flag(IntFlag):
    """Per-row flags of the estimates (bitwise OR)."""

    OK = 0
    MISSING = 1  #: some channels were NaN and left out of the update
    PREDICT_ONLY = 2  #: no measurement was used: the row is a prediction
    OUTLIER = 4  #: the sample failed the innovation gate and was rejected
    SATURATED = 8  #: a channel was at the sensor's range and was down-weighted
    REINITIALIZED = 16  #: the filter had diverged and was restarted here
    AT_LIMIT = 32  #: the estimate was held at a joint limit
    REST = 64  #: the limb was at rest: zero-velocity update


@dataclass(frozen=True)
class FilterSettings:
    """How the tracker filters; frozen, validated, with documented defaults.

    Attributes:
        noise: measurement noise per sample (:class:`~limbtrack.measurement.SensorNoise`).
        process: process model tuning (:class:`~limbtrack.process.ProcessModel`).
        gyro_bias: estimate a gyro bias per IMU axis (random walk).
        accel_bias: estimate an accelerometer bias per IMU axis (random walk).
        mounting: estimate each IMU's mounting rotation and offset on its segment (near
            constant states with the priors of :class:`~limbtrack.process.ProcessModel`).
        zupt: zero-velocity updates while the limb is at rest (every IMU's gyro, less its
            bias estimate, below ``rest_gyro`` [rad/s] and accelerometer magnitude within
            ``rest_accel`` [m/s^2] of g, for ``rest_duration`` [s]).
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
        adaptive_noise: scale the gyro and accelerometer noise up when the innovations show
            more noise than ``noise`` says (covariance matching, never below ``noise``):
            skin-mounted sensors on a moving limb read far noisier than a datasheet.
        noise_adapt_time: time constant of that adaptation [s].
        robust_threshold: Huber threshold c: a channel whose innovation exceeds c of its
            predicted standard deviations is weighted down (its noise variance scaled by
            |nu| / c), so an impact on one sensor bends the estimate less (None: off).
        heading_lock: where the chain's rotation about gravity (heading) is unobservable and
            pose-dependent, keep measurement updates from moving it: it then follows the
            gyros alone (see :meth:`Tracker.undo_heading_change`). Off by default: with the
            process noise integrated over the step it no longer helps (hip triple, 60 s,
            6 seeds: median worst-joint RMSE 0.88 deg with it, 0.52 deg without).
    """

    noise: SensorNoise = field(default_factory=SensorNoise)
    process: ProcessModel = field(default_factory=ProcessModel)
    gyro_bias: bool = True
    accel_bias: bool = False
    mounting: bool = False
    zupt: bool = True
    rest_gyro: float = 0.05
    rest_accel: float = 0.4
    rest_duration: float = 0.3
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
    divergence_nis: float | None = 200.0
    restart_cooldown: float = 2.0
    adaptive_noise: bool = False
    robust_threshold: float | None = 3.0
    noise_adapt_time: float = 2.0
    heading_lock: bool = False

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
            raise ValueError(
                f"restart_after_rejects must be >= 1, got {self.restart_after_rejects}"
            )
        if self.divergence_nis is not None and not self.divergence_nis > 1:
            raise ValueError(f"divergence_nis must be > 1 or None, got {self.divergence_nis}")


def _new_monitor() -> np.ndarray:
    """[rejects, mean NIS, seconds since restart, quiet seconds, gyro scale, accel scale]."""
    return np.array([0.0, 0.0, 0.0, 0.0, 1.0, 1.0])


@dataclass
class TrackerState:
    """Everything needed to continue filtering: save it to process a recording in chunks.

    Attributes:
        x: state mean, shape (n,).
        P: state covariance, shape (n, n).
        time: time of the last processed sample [s].
        samples: number of samples processed so far.
        monitor: consecutive rejected samples, mean NIS per channel (about 1 s), seconds
            since the last restart, seconds the limb has been quiet (rest detection), and
            the adaptive factors on the gyro and accelerometer noise variances.
        restart_pending: the next sample must restart the filter.
    """

    x: np.ndarray
    P: np.ndarray
    time: float
    samples: int
    monitor: np.ndarray = field(default_factory=lambda: _new_monitor())
    restart_pending: bool = False

    def copy(self) -> TrackerState:
        return TrackerState(
            self.x.copy(),
            self.P.copy(),
            self.time,
            self.samples,
            self.monitor.copy(),
            self.restart_pending,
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
        sensors: estimated sensor states per row, by block name (``gyro_bias`` [rad/s],
            ``accel_bias`` [m/s^2], ``mount_rotation`` [rad, rotation vector of the true
            IMU axes in the nominal ones], ``mount_offset`` [m, in the parent joint frame]),
            each shape (N, n_imu, 3); only the blocks that were estimated.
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
    sensors: dict[str, np.ndarray] = field(default_factory=dict)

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
            {k: np.concatenate([p.sensors[k] for p in parts]) for k in first.sensors},
        )


class _ReferenceEngine:
    """filterpy's UnscentedKalmanFilter with Pinocchio called once per sigma point."""

    def __init__(self, tracker: Tracker) -> None:
        from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

        s = tracker.settings
        n, m = tracker.layout.size, tracker.h.size
        points = MerweScaledSigmaPoints(
            n, alpha=s.sigma_alpha, beta=s.sigma_beta, kappa=s.sigma_kappa
        )
        self._t = tracker
        self._F = np.eye(n)
        self._valid = np.ones(m, dtype=bool)
        self._is_gyro = np.arange(m) % 6 < 3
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
        rest: np.ndarray,
    ) -> tuple[int, int]:
        """Filter samples start.. of a chunk; x, P and monitor are updated in place.

        ``rest[k]`` marks samples at rest (zero-velocity update). With ``out["P"]`` present,
        the predicted mean and covariance and the posterior covariance are recorded too.

        Returns (DONE, len(time)), (RESTART, k): restart before sample k, or (FAILED, k).
        """
        record = "P" in out
        nv = self._t.layout.nv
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
            if record:
                out["xp"][k], out["Pp"][k] = ukf.x, ukf.P
            t_prev = float(time[k])
            z = Z[k]
            valid = np.isfinite(z)
            nis = math.nan
            if not valid.all():
                flags |= Flag.MISSING
            if valid.any():
                self._valid = valid
                x_prior, P_prior = ukf.x.copy(), ukf.P.copy()
                scale = np.where(self._is_gyro, monitor[4], monitor[5])[valid]
                try:
                    ukf.update(z[valid], R=np.diag(r_diag[valid] * scale))
                    nis = float(ukf.y @ np.linalg.solve(ukf.S, ukf.y))
                except np.linalg.LinAlgError:
                    return finish(FAILED, k)
                dim = int(valid.sum())
                w_ema = min(1.0, dt / 1.0) if dt > 0 else 0.01
                monitor[1] += w_ema * (min(nis / dim, NIS_CAP) - monitor[1])
                if s.adaptive_noise:
                    t.adapt_noise(monitor, ukf.y, np.diag(ukf.S), self._is_gyro[valid], dt)
                if t.gate_threshold(dim) * max(1.0, monitor[1]) < nis:
                    ukf.x, ukf.P = x_prior, P_prior
                    flags |= Flag.OUTLIER | Flag.PREDICT_ONLY
                    monitor[0] += 1
                else:
                    monitor[0] = 0
                    c = s.robust_threshold
                    if c is not None:
                        # Huber: channels beyond c normalised innovations count with their
                        # noise variance scaled by |nu| / c; redo the update with that R
                        nu = np.abs(ukf.y) / np.sqrt(np.diag(ukf.S))
                        if np.any(nu > c):
                            r_eff = r_diag[valid] * scale
                            r_eff = r_eff + np.where(nu > c, r_eff * (nu / c - 1.0), 0.0)
                            ukf.x, ukf.P = x_prior.copy(), P_prior.copy()
                            try:
                                ukf.update(z[valid], R=np.diag(r_eff))
                            except np.linalg.LinAlgError:
                                return finish(FAILED, k)
                    if t.heading_lock:
                        t.undo_heading_change(x_prior, ukf.x, 0.5 * dt)
            else:
                flags |= Flag.PREDICT_ONLY
            if rest[k]:  # zero-velocity update, one scalar at a time (exact for a linear H)
                flags |= Flag.REST
                xs, Ps = ukf.x.copy(), ukf.P.copy()
                for i in range(nv, 3 * nv):
                    rv = t.zupt_var[0] if i < 2 * nv else t.zupt_var[1]
                    gain = Ps[:, i] / (Ps[i, i] + rv)
                    xs = xs - gain * xs[i]
                    Ps = Ps - np.outer(gain, Ps[i, :])
                ukf.x, ukf.P = xs, Ps
            ukf.P = 0.5 * (ukf.P + ukf.P.T)
            if t.clamp_mean(ukf.x):
                flags |= Flag.AT_LIMIT
            out["x"][k] = ukf.x
            out["var"][k] = np.diag(ukf.P)
            if record:
                out["P"][k] = ukf.P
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
        s = self.settings
        self.layout = StateLayout(limb.nv, len(limb.imus), s.gyro_bias, s.accel_bias, s.mounting)
        #: Random-walk variance rate of every state [unit^2/s].
        self.walk_var = random_walk_variances(self.layout, s.process)
        #: Variances of the zero-velocity pseudo-measurements: rate [rad^2/s^2], accel.
        self.zupt_var = np.array([ZUPT_RATE_STD**2, ZUPT_ACCEL_STD**2])
        #: Record what the smoother needs (predicted and posterior covariances).
        self.record = False
        self.last_out: dict | None = None
        self._rest_run = 0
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
        self._gyro_idx = np.concatenate(
            [np.arange(6 * k, 6 * k + 3) for k in range(len(limb.imus))]
        )
        self._gates: dict[int, float] = {}
        self.divergence_nis = (
            math.inf if self.settings.divergence_nis is None else self.settings.divergence_nis
        )
        #: (sample index, reason) of every restart since the last reset.
        self.restarts: list[tuple[int, str]] = []
        from limbtrack.observability import analyze_observability

        #: What the IMUs cannot see (:class:`~limbtrack.observability.ObservabilityReport`).
        self.observability = analyze_observability(limb)
        #: Joint-angle directions the accelerometers fix at rest: fewer than nv means the
        #: starting pose is ambiguous without ``initial_pose``.
        self.gravity_rank = gravity_rank(self.h)
        #: Heading unobservable and locked against measurement updates (see settings).
        # Only a pose-dependent heading has curved level sets in joint space; a heading that
        # is one joint about a vertical axis (a robot's base) is linear there and needs none.
        self.heading_lock = bool(
            self.settings.heading_lock
            and any(
                d.about_gravity and d.pose_dependent
                for d in self.observability.absolute_unobservable
            )
        )
        self._heading_data = limb.model.createData()
        self.state: TrackerState | None = None
        self.samples_done = 0
        # The start-up fit calls the model thousands of times: use the compiled one for both
        # engines (same numbers to rounding), Pinocchio's where the kernel cannot (prismatic).
        self._startup_model: MeasurementModel | CompiledModel = self.h
        try:
            self._startup_model = CompiledModel(limb)
        except NotImplementedError:
            pass
        #: The engine actually running: "fast" falls back to "filterpy" for chains the
        #: compiled kernel does not support (prismatic joints).
        self.engine = self.settings.engine
        self._engine: _ReferenceEngine | FastEngine
        if self.engine == "fast" and isinstance(self._startup_model, CompiledModel):
            self._engine = FastEngine(self)
        else:
            self.engine = "filterpy"
            self._engine = _ReferenceEngine(self)

    # ------------------------------------------------------------------ model pieces
    def predict_measurement(self, x: np.ndarray) -> np.ndarray:
        """h(x): predicted readings of the state x (angles clamped to the limits)."""
        L = self.layout
        theta = x[L.theta]
        if self.settings.joint_limits:
            theta = np.clip(theta, self._lower, self._upper)
        mr, mp = x[L.block("mount_rotation")], x[L.block("mount_offset")]
        if mr.size or mp.size:
            placements = []
            for k, imu in enumerate(self.limb.imus):
                R = imu.T_joint_imu.rotation
                t = imu.T_joint_imu.translation
                if mr.size:
                    R = R @ pin.exp3(mr[3 * k : 3 * k + 3])
                if mp.size:
                    t = t + mp[3 * k : 3 * k + 3]
                placements.append(pin.SE3(R, t))
            z = self.h.with_placements(theta, x[L.dtheta], x[L.ddtheta], placements)
        else:
            z = self.h(theta, x[L.dtheta], x[L.ddtheta])
        if L.gyro_bias:
            z[self._gyro_idx] += x[L.bias]
        if L.accel_bias:
            z[self._gyro_idx + 3] += x[L.block("accel_bias")]
        return z

    def undo_heading_change(
        self, x_prior: np.ndarray, x_post: np.ndarray, half_dt: float = 0.0
    ) -> None:
        """Remove, in place, the rotation about gravity that an update gave the chain.

        No reading depends on the heading (rotation of the whole chain about gravity), so an
        update has no information to move it beyond what its correction of the joint rates
        implies over the step (``half_dt * up . (J_0 dvel)``: the rate error grew over the
        step). A linear update in joint space still moves it, because the heading's level sets
        are curved there, and that error would accumulate. The first IMU's excess change of
        orientation about "up" is undone along the joint direction that turns every IMU
        rigidly about "up" (damped least squares, so bounded near a gimbal lock).
        """
        import pinocchio as pin

        L, model, data = self.layout, self.limb.model, self._heading_data
        up = -self.limb.gravity_world / np.linalg.norm(self.limb.gravity_world)
        th_prior, th_post = x_prior[L.theta], x_post[L.theta]
        fid = self.limb.imus[0].frame_id
        pin.framesForwardKinematics(model, data, self.limb.configuration(th_prior))
        R0 = data.oMf[fid].rotation.copy()
        q_post = self.limb.configuration(th_post)
        pin.framesForwardKinematics(model, data, q_post)
        R1 = data.oMf[fid].rotation
        dpsi = float(up @ pin.log3(R1 @ R0.T))
        pin.computeJointJacobians(model, data, q_post)
        J = np.vstack(
            [
                pin.getFrameJacobian(model, data, imu.frame_id, pin.LOCAL_WORLD_ALIGNED)[3:]
                for imu in self.limb.imus
            ]
        )
        target = np.tile(up, len(self.limb.imus))
        d = np.linalg.solve(J.T @ J + HEADING_DAMPING**2 * np.eye(L.nv), J.T @ target)
        if np.linalg.norm(J @ d - target) > HEADING_RESIDUAL * math.sqrt(len(self.limb.imus)):
            return
        if np.abs(d).max() > HEADING_MAX_RATE:
            return
        dvel = x_post[L.dtheta] - x_prior[L.dtheta]
        dpsi -= half_dt * float(up @ (J[:3] @ dvel))
        x_post[L.theta] -= dpsi * d

    def adapt_noise(
        self, monitor: np.ndarray, y: np.ndarray, s_diag: np.ndarray, is_gyro: np.ndarray, dt: float
    ) -> None:
        """Covariance matching: scale the gyro and accelerometer noise (monitor[4], [5]) by
        the mean normalised innovation of their channels, ``lambda <- lambda (1 + w (e - 1))``
        with ``w = dt / noise_adapt_time``, e capped at 10 per sample, lambda in [1, 1e4]."""
        e = y * y / s_diag
        w = min(1.0, dt / self.settings.noise_adapt_time) if dt > 0 else 0.005
        for slot, mask in ((4, is_gyro), (5, ~is_gyro)):
            if mask.any():
                ratio = min(float(e[mask].sum()) / int(mask.sum()), 10.0)
                monitor[slot] = min(SCALE_MAX, max(1.0, monitor[slot] * (1.0 + w * (ratio - 1.0))))

    @property
    def noise_scale(self) -> tuple[float, float]:
        """Current factors on the gyro and accelerometer noise variances (adaptive noise)."""
        m = self.state.monitor if self.state is not None else np.ones(6)
        return float(m[4]), float(m[5])

    def gate_threshold(self, dim: int) -> float:
        """NIS beyond which a sample of ``dim`` channels is rejected (inf: no gate)."""
        if self.settings.gate is None:
            return math.inf
        if dim not in self._gates:
            # the chi-square quantile, chi2.ppf(gate, dim) (scipy.stats costs 0.6 s to import)
            self._gates[dim] = float(2.0 * gammaincinv(0.5 * dim, self.settings.gate))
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
    def _start_state(
        self,
        Z_head: np.ndarray,
        source: str,
        previous: np.ndarray | None = None,
        P_previous: np.ndarray | None = None,
        head_times: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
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
        # (the accelerometer bias and mounting are small next to the start-up fit's tolerance)
        if bias is not None:
            head = head.copy()
            head[:, self._gyro_idx] -= bias
        theta, dtheta, ddtheta, theta_std, dtheta_std = initial_state(
            self._startup_model,
            head,
            s.noise,
            known=self.initial_pose if previous is None else None,
            prior=None if previous is None else previous[L.theta],
            times=None if head_times is None else head_times[: len(head)],
            gyro_bias_std=s.process.gyro_bias_std if (L.gyro_bias and bias is None) else 0.0,
            accel_std=s.process.accel_std,
        )
        x = np.zeros(L.size)
        x[L.theta], x[L.dtheta], x[L.ddtheta] = theta, dtheta, ddtheta
        if previous is not None and self.heading_lock:
            for _ in range(3):  # the readings cannot tell the heading: keep the previous one
                self.undo_heading_change(previous, x)
        var = np.zeros(L.size)
        var[L.theta] = theta_std**2
        var[L.dtheta] = dtheta_std**2
        var[L.ddtheta] = s.process.accel_std**2
        P = np.diag(var)
        extra = slice(3 * L.nv, L.size)
        if previous is not None and P_previous is not None:
            # A restart keeps what was learnt about the sensors: biases and mounting.
            x[extra] = previous[extra]
            P[extra, extra] = P_previous[extra, extra]
        else:
            pm = s.process
            for name, std in (
                ("gyro_bias", pm.gyro_bias_std),
                ("accel_bias", pm.accel_bias_std),
                ("mount_rotation", pm.mount_std),
                ("mount_offset", pm.mount_offset_std),
            ):
                b = L.block(name)
                P[b, b] = np.eye(b.stop - b.start) * std**2
            if L.gyro_bias:
                self._bias_from_static_start(head, x, P)
        return x, P

    def _bias_from_static_start(self, head: np.ndarray, x: np.ndarray, P: np.ndarray) -> None:
        """A still start (every IMU quiet over the start-up samples) reads its gyro bias."""
        s, L = self.settings, self.layout
        n_imu = len(self.limb.imus)
        R = head.reshape(len(head), n_imu, 6)
        if len(head) < 2 or not np.isfinite(R).all():
            return
        gyro = R[:, :, :3].mean(axis=0)
        g = float(np.linalg.norm(self.limb.gravity_world))
        quiet = (np.linalg.norm(R[:, :, :3], axis=2) < s.rest_gyro).all()
        quiet &= (np.abs(np.linalg.norm(R[:, :, 3:], axis=2) - g) < s.rest_accel).all()
        if not quiet:
            return
        b = L.bias
        x[b] = gyro.reshape(-1)
        x[L.dtheta] = 0.0
        var = max(s.noise.gyro**2 / len(head), (0.1 * s.process.gyro_bias_std) ** 2)
        P[b, b] = np.eye(3 * n_imu) * var

    def initial(self, recording: Recording) -> TrackerState:
        """The state at the first sample, from its first readings (and ``initial_pose``)."""
        x, P = self._start_state(
            recording.measurements(self.limb.imu_names), recording.source, head_times=recording.time
        )
        return TrackerState(x, P, math.nan, 0, _new_monitor())

    # ------------------------------------------------------------------ running
    def reset(self) -> None:
        """Forget the state: the next :meth:`process` starts afresh."""
        self.state = None
        self.samples_done = 0
        self.restarts = []

    def process(self, recording: Recording, smooth: bool = False) -> Estimates:
        """Filter the next chunk of a recording (stateful: chunks continue each other).

        Restarts (after a long gap, a run of rejected samples, or divergence) are flagged
        :attr:`Flag.REINITIALIZED` and listed in :attr:`restarts`.

        Args:
            recording: the next samples.
            smooth: return Rauch-Tung-Striebel smoothed estimates of this chunk (each uses
                the chunk's later samples too; the filter itself continues unchanged).
                Memory grows as rows x states^2 for the chunk.
        """
        record_before = self.record
        self.record = record_before or smooth
        try:
            estimates = self._process(recording)
        finally:
            self.record = record_before
        if smooth:
            from limbtrack.smoother import rts_smooth

            out = self.last_out
            assert out is not None
            xs, Ps = rts_smooth(
                recording.time,
                out["x"],
                out["P"],
                out["xp"],
                out["Pp"],
                out["flags"],
                self.layout,
                self.settings.process,
            )
            self.clamp_many(xs)
            smoothed = {**out, "x": xs, "var": np.diagonal(Ps, axis1=1, axis2=2)}
            estimates = self._estimates(recording.time, smoothed)
            if not record_before:
                self.last_out = None
        return estimates

    def clamp_many(self, X: np.ndarray) -> None:
        """Clamp the angles of many states (N, n) to the joint limits in place."""
        if self.settings.joint_limits:
            L = self.layout
            X[:, L.theta] = np.clip(X[:, L.theta], self._lower, self._upper)

    def _process(self, recording: Recording) -> Estimates:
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
        if self.record:
            m = self.layout.size
            out.update(P=np.empty((n, m, m)), xp=np.empty((n, m)), Pp=np.empty((n, m, m)))
        first_flags = 0
        if self.state is None:
            x, P = self._start_state(Z, recording.source, head_times=time)
            monitor, t_prev = _new_monitor(), None
        else:
            st = self.state
            x, P, monitor, t_prev = st.x.copy(), st.P.copy(), st.monitor.copy(), st.time
            if st.restart_pending:
                x, P = self._start_state(Z, recording.source, st.x, st.P, time)
                monitor[:3], t_prev, first_flags = 0.0, None, int(Flag.REINITIALIZED)
                self.restarts.append((self.samples_done, "pending from the previous chunk"))
        rest = self._rest_mask(Z, time, x, monitor, t_prev)
        k, last_restart, pending = 0, -1, False
        while True:
            code, k = self._engine.run(x, P, monitor, t_prev, time, Z, out, k, first_flags, rest)
            if code == DONE:
                break
            reason = self._restart_reason(code, monitor, k, time, t_prev)
            if k == last_restart or (code == FAILED and k == 0 and t_prev is None):
                raise FilterDivergence(self.samples_done + k, reason)
            self.restarts.append((self.samples_done + k, reason))
            if k >= n:
                pending = True
                break
            x, P = self._start_state(Z[k:], recording.source, x, P, time[k:])
            monitor[:3], t_prev, first_flags, last_restart = 0.0, None, int(Flag.REINITIALIZED), k
        self.samples_done += n
        self.last_out = out if self.record else None
        self.state = TrackerState(x, P, float(time[-1]), self.samples_done, monitor, pending)
        return self._estimates(recording.time, out)

    def _rest_mask(
        self,
        Z: np.ndarray,
        time: np.ndarray,
        x: np.ndarray,
        monitor: np.ndarray,
        t_prev: float | None,
    ) -> np.ndarray:
        """Samples at rest: every IMU quiet (gyro less bias, |accel| - g) for rest_duration.

        The quiet time carries over chunks in ``monitor[3]`` [s].
        """
        s = self.settings
        n = len(time)
        if not s.zupt:
            return np.zeros(n, dtype=np.bool_)
        n_imu = len(self.limb.imus)
        R = Z.reshape(n, n_imu, 6)
        gyro = R[:, :, :3]
        if self.layout.gyro_bias:
            gyro = gyro - x[self.layout.bias].reshape(1, n_imu, 3)
        g = float(np.linalg.norm(self.limb.gravity_world))
        with np.errstate(invalid="ignore"):
            quiet = (np.linalg.norm(gyro, axis=2) < s.rest_gyro).all(axis=1)
            quiet &= (np.abs(np.linalg.norm(R[:, :, 3:], axis=2) - g) < s.rest_accel).all(axis=1)
        dt = np.diff(time, prepend=time[0] if t_prev is None else t_prev)
        rest = np.zeros(n, dtype=np.bool_)
        run = float(monitor[3])
        for k in range(n):
            run = run + dt[k] if quiet[k] else 0.0
            rest[k] = run >= s.rest_duration
        monitor[3] = run
        return rest

    def _restart_reason(
        self, code: int, monitor: np.ndarray, k: int, time: np.ndarray, t_prev: float | None
    ) -> str:
        if code == FAILED:
            return "covariance lost positive definiteness (check noise settings and units)"
        if monitor[0] >= self.settings.restart_after_rejects:
            return f"{int(monitor[0])} consecutive samples rejected by the innovation gate"
        if monitor[1] > self.divergence_nis:
            return f"mean NIS per channel {monitor[1]:.1f} > {self.divergence_nis:g} (diverging)"
        return (
            f"time gap before t = {time[k]:.3f} s longer than max_gap = {self.settings.max_gap} s"
        )

    def track(self, recording: Recording, smooth: bool = False) -> Estimates:
        """Filter (or, with ``smooth``, filter and smooth) a whole recording from its start."""
        self.reset()
        return self.process(recording, smooth=smooth)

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
            {
                name: X[:, L.block(name)].reshape(len(time), -1, 3).copy()
                for name in ("gyro_bias", "accel_bias", "mount_rotation", "mount_offset")
                if L.block(name).stop > L.block(name).start
            },
        )

    def with_settings(self, **changes: object) -> Tracker:
        """A new tracker for the same limb with some settings changed."""
        return Tracker(self.limb, replace(self.settings, **changes), self.initial_pose)  # type: ignore[arg-type]
