"""The estimator: an unscented Kalman filter over the limb's configuration, velocities and
accelerations (El-Gohary & McNames), on the configuration manifold.

State (see :class:`~limbtrack.process.StateLayout`): the configuration q (1-DoF angles,
quaternions for ball joints and a moving root), the tangent velocities [rad/s] and
accelerations [rad/s^2], a floating root's linear acceleration [m/s^2], then the sensor
states (gyro bias per IMU axis [rad/s] by default). The covariance lives in the tangent
space. The filter itself runs compiled in :mod:`limbtrack.ukf` (one implementation, every
joint kind); this module gives it a Python face: settings, start-up from the first readings,
restarts, chunks, zero-velocity detection, and the :class:`Estimates`.
"""

from __future__ import annotations

import math
from collections.abc import Collection, Mapping
from dataclasses import dataclass, field, replace
from enum import IntFlag

import numpy as np
from scipy.special import gammaincinv

from limbtrack import ukf
from limbtrack.calibration import MountingCalibration, calibrate_mounting, unknown_turn_std
from limbtrack.errors import FilterDivergence, JointNotFound, LimbtrackError
from limbtrack.io import Recording
from limbtrack.kinematics import CompiledModel, scratch
from limbtrack.limb import Limb
from limbtrack.manifold import wrap_angle
from limbtrack.measurement import (
    MAX_REST_TRUST,
    MeasurementModel,
    SensorNoise,
    accel_noise_source,
    quiet_rows,
    still_gyro_noise,
)
from limbtrack.modelcheck import (
    CHECK_RESTART_BUDGET,
    SMOOTH_CHECK_EXCESS,
    SMOOTH_CHECK_TIME,
    ModelCheck,
    check_noise,
)
from limbtrack.process import (
    ProcessModel,
    StateLayout,
    predict_mean,
    process_params,
    transition,
)
from limbtrack.spherical import Charts
from limbtrack.startup import KNOWN_ANGLE_STD, StartState, gravity_rank, initial_state

# Engine return codes: finished, restart needed before sample k, covariance failed at k.
DONE, RESTART, FAILED = ukf.DONE, ukf.RESTART, ukf.FAILED
#: Std of the zero-velocity pseudo-measurements at rest: rate [rad/s], acceleration
#: [rad/s^2], a floating root's linear velocity [m/s] and acceleration [m/s^2].
ZUPT_RATE_STD = 0.005
ZUPT_ACCEL_STD = 0.05
ZUPT_BASE_VELOCITY_STD = 0.02
ZUPT_BASE_STD = 0.05
#: Least reported std [rad] of a heading that no reading fixes and no starting pose states
#: (a uniformly unknown angle has a std of pi / sqrt(3) = 1.8 rad; one radian already says
#: "unknown" without swamping plots).
UNKNOWN_HEADING_STD = 1.0
#: A joint whose std the held turns of IMUs widen by less than this [rad] is not named.
HELD_TURN_NOTED = 1e-4
#: A restart (after a gap, a dropout or divergence) whose joints of the heading about
#: gravity come out with a std above this [rad] has lost the heading (the stated starting
#: pose no longer fixes it): from there on it is treated as unknown, as without a stated
#: pose. (A linear update shrinks a std along a direction no reading sees: measured on
#: the 7-joint arm after a 0.3 s gap, 17 deg at the restart and 0.5 deg later, 85 deg off.)
HEADING_LOST_STD = 0.1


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
        mounting: where each IMU sits on its segment (:mod:`limbtrack.calibration`).
            ``"auto"``: with a starting pose stated (``initial_pose``), calibrate each
            IMU's mounting rotation and offset from the first
            :data:`~limbtrack.calibration.CALIBRATION_WINDOW` seconds, keep it when it
            holds (significant, fitting the readings better, plausible) and track the
            recording with it fixed; without a stated pose, the sites as given. A turn of
            an IMU about its own hinge reads as that joint's angle, so a hinge whose angle
            is not stated, a ball joint and a moving root hold it at the site, and the std
            carries it (``ProcessModel.mount_std``, ``Estimates.mounting_std``). ``True``:
            estimate the mounting throughout, as near constant states with the priors of
            :class:`~limbtrack.process.ProcessModel` (about 2.5 times the time).
            ``False``: the sites as given and vouched for: exact (a simulation, a
            machined rig), so their turns add nothing to the std.
        zupt: zero-velocity updates while the limb is at rest (every IMU's gyro, less its
            bias estimate, below ``rest_gyro`` [rad/s] and accelerometer magnitude within
            ``rest_accel`` [m/s^2] of g, for ``rest_duration`` [s]).
        joint_limits: respect the URDF joint limits (sigma points and mean).
        limit_margin: relax every limit by this much [rad] (0: the URDF's limits).
        sigma_alpha, sigma_beta, sigma_kappa: Van der Merwe sigma-point parameters.
        gate: probability of the chi-square innovation gate; a sample whose NIS exceeds its
            quantile is rejected as an outlier (None: no gating).
        startup_samples: samples averaged to estimate the starting pose.
        start_window: without a stated starting pose, the start-up fit's distinct local
            solutions (:attr:`~limbtrack.startup.StartState.alternatives`: a few samples
            may not tell them apart) are each tracked over the first ``start_window``
            seconds, and the recording is tracked from the one the readings fit best
            (least summed NIS, no restart) (None: the start-up fit's best alone).
        max_gap: a gap between samples, or a run of rows without any reading (a dropout),
            longer than this [s] restarts the filter from the readings after it (prediction
            over a long gap is worth less than a fresh start).
        max_consecutive_rejects: the gate rejects at most this many samples in a row; the
            next is let in with its outlying channels down-weighted (Huber). A glitch is
            brief; innovations that stay large mean the model is behind (fast motion), and
            rejecting them would lock the filter out while its prediction drifts away.
        honest_std: widen the reported 1-sigma by the square root of the recent mean NIS per
            channel when it exceeds 1: when the readings depart from the model more than the
            noise says, the filter's own covariance is too small, and the std says so
            (``Estimates.misfit``). The estimates themselves do not change.
        restart_after_rejects: this many consecutive gated samples restart the filter
            (only reachable with ``max_consecutive_rejects`` at least as large).
        divergence_nis: the filter is restarted when the mean NIS per channel, averaged
            over about 1 s, exceeds this (None: never). A consistent filter averages 1.
        restart_cooldown: no divergence restart within this long [s] of the last one.
        adaptive_noise: scale the gyro and accelerometer noise up when the innovations show
            more noise than ``noise`` says (covariance matching, never below ``noise``):
            skin-mounted sensors on a moving limb read far noisier than a datasheet.
        noise_adapt_time: time constant of that adaptation [s].
        model_check: run a second filter beside this one with the gyro trusted more and the
            accelerometer less (:mod:`limbtrack.modelcheck`) and add to the reported std the
            part of their disagreement the sensor noise does not explain: slow errors the
            innovations cannot show (misalignment, lever arms, soft tissue) then widen the
            std instead of hiding behind it (``Estimates.model_std``). Costs a second
            filter's time; the estimates themselves do not change.
        robust_threshold: Huber threshold c: a channel whose innovation exceeds c of its
            predicted standard deviations is weighted down (its noise variance scaled by
            |nu| / c), so an impact on one sensor bends the estimate less (None: off).
    """

    noise: SensorNoise = field(default_factory=SensorNoise)
    process: ProcessModel = field(default_factory=ProcessModel)
    gyro_bias: bool = True
    accel_bias: bool = False
    mounting: bool | str = "auto"
    zupt: bool = True
    rest_gyro: float = 0.05
    rest_accel: float = 0.4
    rest_duration: float = 0.3
    joint_limits: bool = True
    limit_margin: float = 0.0
    sigma_alpha: float = 1.0
    sigma_beta: float = 2.0
    sigma_kappa: float = 0.0
    gate: float | None = 1 - 1e-9
    startup_samples: int = 5
    start_window: float | None = 5.0
    max_gap: float = 0.25
    max_consecutive_rejects: int = 1
    honest_std: bool = True
    restart_after_rejects: int = 25
    divergence_nis: float | None = 200.0
    restart_cooldown: float = 2.0
    adaptive_noise: bool = False
    robust_threshold: float | None = 3.0
    noise_adapt_time: float = 2.0
    model_check: bool = True

    def __post_init__(self) -> None:
        if self.mounting not in (True, False, "auto"):
            raise ValueError(f"mounting must be 'auto', True or False, got {self.mounting!r}")
        if not (self.limit_margin >= 0 and math.isfinite(self.limit_margin)):
            raise ValueError(f"limit_margin must be >= 0 [rad], got {self.limit_margin}")
        if not 0 < self.sigma_alpha <= 1:
            raise ValueError(f"sigma_alpha must be in (0, 1], got {self.sigma_alpha}")
        if self.gate is not None and not 0 < self.gate < 1:
            raise ValueError(f"gate must be a probability in (0, 1) or None, got {self.gate}")
        if self.start_window is not None and not self.start_window > 0:
            raise ValueError(f"start_window must be positive [s] or None, got {self.start_window}")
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


def _new_monitor(n_imu: int) -> np.ndarray:
    """[rejects, mean NIS, seconds since restart, quiet seconds, gyro scale, accel scale,
    then per IMU the seconds since its last reading]."""
    return np.array([0.0, 0.0, 0.0, 0.0, 1.0, 1.0] + [0.0] * n_imu)


@dataclass
class TrackerState:
    """Everything needed to continue filtering: save it to process a recording in chunks.

    Attributes:
        x: state mean, shape (n,).
        P: state covariance, shape (n, n).
        time: time of the last processed sample [s].
        samples: number of samples processed so far.
        monitor: consecutive rejected samples, mean NIS per channel (about 1 s), seconds
            since the last restart, seconds the limb has been quiet (rest detection), the
            adaptive factors on the gyro and accelerometer noise variances, then per IMU
            the seconds since its last reading.
        restart_pending: the next sample must restart the filter.
        check: the model check's filter's own state at the same sample, and
            ``check_means`` its comparison's running means (None without the check).
    """

    x: np.ndarray
    P: np.ndarray
    time: float
    samples: int
    monitor: np.ndarray
    restart_pending: bool = False
    check: TrackerState | None = None
    check_means: np.ndarray | None = None

    def copy(self) -> TrackerState:
        return TrackerState(
            self.x.copy(),
            self.P.copy(),
            self.time,
            self.samples,
            self.monitor.copy(),
            self.restart_pending,
            None if self.check is None else self.check.copy(),
            None if self.check_means is None else self.check_means.copy(),
        )


def quat_xyzw_to_wxyz(q: np.ndarray) -> np.ndarray:
    """Quaternions (..., 4) from Pinocchio's (x, y, z, w) order to (w, x, y, z)."""
    return np.concatenate([q[..., 3:4], q[..., :3]], axis=-1)


@dataclass
class Estimates:
    """Per-sample estimates, one row per input row.

    Attributes:
        time: [s], shape (N,).
        joints: the tracked joints (:class:`~limbtrack.limb.JointInfo`), in state order.
        q: configuration, shape (N, nq): 1-DoF angles [rad] (or [m]) and, per ball joint or
            moving root, its unit quaternion in (x, y, z, w) order (child in parent axes;
            the root segment in the world).
        q_std: 1-sigma of the configuration in the tangent, shape (N, nv) [rad]: per
            rotation, the rotation vector of its error in the parent's axes (the world's
            for a root; :meth:`~limbtrack.limb.Limb.retract`).
        velocity, velocity_std: tangent rates [rad/s], shape (N, nv).
        acceleration: [rad/s^2], shape (N, nv).
        flags: :class:`Flag` bits per row, shape (N,).
        nis: normalised innovation squared per row (NaN where no update), shape (N,).
        sensors: estimated state blocks per row by name (``gyro_bias`` [rad/s],
            ``accel_bias`` [m/s^2], ``mount_rotation`` [rad], ``mount_offset`` [m], each
            (N, n_imu, 3); a floating root's ``base_velocity`` [m/s] and ``base_accel``
            [m/s^2] in its own axes, (N, 1, 3)); only those estimated.
        misfit: per row, the factor (>= 1) the stds carry for readings that fit the model
            worse than the sensor noise says: the square root of the recent mean NIS per
            channel (1 where they fit; see ``FilterSettings.honest_std``).
        model_std: per row and tangent coordinate, the std [rad] the model check added
            to ``q_std`` in quadrature (:mod:`limbtrack.modelcheck`; 0 where the check
            filter agrees within the noise), or None without the check.
        mounting_std: per row and tangent coordinate, the std [rad] added to ``q_std`` in
            quadrature for the turns of the IMUs that no reading tells from a joint's angle
            and that are held at their sites (a hinge whose starting angle is not stated,
            a ball joint, a moving root: :func:`limbtrack.calibration.unknown_turn_std`),
            or None where none is held or the sites are vouched for (``mounting=False``).
        rotation_cov: the estimator's own, per rotation of its model (a ball joint, a moving
            root, a spherical triple: :mod:`limbtrack.spherical`) the covariance of its
            error and of its rate, shape (N, n_rot, 2, 3, 3) [rad^2], [(rad/s)^2]; None in
            the estimates of the URDF's joints that :meth:`Tracker.process` returns.
        innovation_sums: per reading channel (6 n_imu: gyro x, y, z then accelerometer x, y,
            z per IMU), sums over the rows of its innovation, shape (6 n_imu, 4): rows
            updated with it, sum of its normalised innovation squared, rows beyond 3 sigma,
            sum of its squared innovation [(rad/s)^2 or (m/s^2)^2]
            (:data:`limbtrack.ukf.INNOVATION_SUMS`; :class:`limbtrack.fit.FitAccumulator`
            turns them into per-IMU statistics).
    """

    time: np.ndarray
    joints: list
    q: np.ndarray
    q_std: np.ndarray
    velocity: np.ndarray
    velocity_std: np.ndarray
    acceleration: np.ndarray
    flags: np.ndarray
    nis: np.ndarray
    sensors: dict[str, np.ndarray] = field(default_factory=dict)
    misfit: np.ndarray | None = None
    innovation_sums: np.ndarray | None = None
    model_std: np.ndarray | None = None
    mounting_std: np.ndarray | None = None
    rotation_cov: np.ndarray | None = field(default=None, repr=False)

    def __len__(self) -> int:
        return len(self.time)

    @property
    def joint_names(self) -> list[str]:
        return [j.name for j in self.joints]

    @property
    def gyro_bias(self) -> np.ndarray | None:
        """Estimated gyro bias [rad/s], (N, n_imu, 3), or None."""
        return self.sensors.get("gyro_bias")

    def _scalar_only(self) -> None:
        rot = [j.name for j in self.joints if j.is_rotation]
        if rot:
            raise LimbtrackError(
                f"joints {', '.join(rot)} are rotations (ball or root), not angles: use "
                "Estimates.q / q_std, or Estimates.joint(name) per joint"
            )

    @property
    def angle(self) -> np.ndarray:
        """Joint angles [rad], (N, nv), for chains of 1-DoF joints (else use :attr:`q`)."""
        self._scalar_only()
        return self.q

    @property
    def angle_std(self) -> np.ndarray:
        """1-sigma of :attr:`angle` [rad], (N, nv)."""
        self._scalar_only()
        return self.q_std

    def joint(self, name: str) -> np.ndarray:
        """One joint over time: (N,) angle [rad] or (N, 4) quaternion (w, x, y, z)."""
        for j in self.joints:
            if j.name == name:
                values = self.q[:, j.idx_q : j.idx_q + j.nq]
                return quat_xyzw_to_wxyz(values) if j.is_rotation else values[:, 0]
        raise JointNotFound(name, self.joint_names)

    @staticmethod
    def column_names(joints: list) -> list[str]:
        """The estimates CSV's value columns (between ``time`` and ``flags``)."""
        values: list[str] = []
        stds: list[str] = []
        for j in joints:
            if j.is_rotation:
                values += [f"{j.name}_q{a}" for a in "wxyz"]
                stds += [f"{j.name}_std_{a}" for a in "xyz"]
            else:
                values.append(j.name)
                stds.append(f"{j.name}_std")
        return values + stds

    def table(self) -> np.ndarray:
        """The value columns of :meth:`column_names`, shape (N, n_columns)."""
        values, stds = [], []
        for j in self.joints:
            v = self.q[:, j.idx_q : j.idx_q + j.nq]
            values.append(quat_xyzw_to_wxyz(v) if j.is_rotation else v)
            stds.append(self.q_std[:, j.idx_v : j.idx_v + j.nv])
        return np.column_stack(values + stds)

    @staticmethod
    def concatenate(parts: list[Estimates]) -> Estimates:
        """Join estimates of consecutive chunks."""
        first = parts[0]
        sums = [p.innovation_sums for p in parts if p.innovation_sums is not None]

        def cat(name: str) -> np.ndarray:
            return np.concatenate([getattr(p, name) for p in parts])

        return Estimates(
            cat("time"),
            list(first.joints),
            cat("q"),
            cat("q_std"),
            cat("velocity"),
            cat("velocity_std"),
            cat("acceleration"),
            cat("flags"),
            cat("nis"),
            {k: np.concatenate([p.sensors[k] for p in parts]) for k in first.sensors},
            None if first.misfit is None else cat("misfit"),
            np.sum(sums, axis=0) if len(sums) == len(parts) else None,
            None if first.model_std is None else cat("model_std"),
            None if first.mounting_std is None else cat("mounting_std"),
        )


class Tracker:
    """Joint angles of a limb from its IMUs' readings.

    The estimator tracks the limb's model (:meth:`Limb.estimation`): a spherical triple
    of hinges is one rotation there (:mod:`limbtrack.spherical`); the estimates are the
    URDF's joints (:attr:`user_limb`) again.

    Args:
        limb: the limb, its tracked joints and IMUs.
        settings: filter tuning (:class:`FilterSettings`).
        initial_pose: joint name -> its value known at the first sample: an angle [rad]
            for a 1-DoF joint (a spherical triple's three angles all or none), a unit
            quaternion (x, y, z, w) for a ball joint. Joints not named are estimated from
            the first samples.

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
        #: The limb as given (the URDF's joints: what the estimates hold).
        self.user_limb = limb
        #: Between the URDF's joints and the estimator's model of them.
        self.charts = Charts(limb)
        #: The estimator's model of the limb (spherical triples as rotations).
        self.limb = limb = self.charts.est
        s = settings or FilterSettings()
        from limbtrack.observability import analyze_observability

        #: What the IMUs cannot see (:class:`~limbtrack.observability.ObservabilityReport`,
        #: of the URDF's joints).
        self.observability = analyze_observability(self.user_limb)
        lever_arms = bool(self.observability.lever_arm_only)
        #: Where the accelerometer noise came from: ``"given"``, or the limb's default,
        #: ``"fixed root"``, ``"floating root"`` or ``"lever arms"``
        #: (:func:`~limbtrack.measurement.accel_noise_source`).
        self.accel_noise_source = (
            "given" if s.noise.accel is not None else accel_noise_source(limb, lever_arms)
        )
        #: The settings used: as given, with the noise's limb-dependent defaults filled in.
        self.settings = s = replace(s, noise=s.noise.for_limb(limb, lever_arms))
        self.h = MeasurementModel(limb)
        #: Whether the mounting is estimated throughout (``settings.mounting`` True).
        self.calibrates_mounting = s.mounting is True
        #: Report the std: widened by the turns of the IMUs held at their sites
        #: (``Estimates.mounting_std``) and, smoothed, by the smoother's own check; off for
        #: the filters that serve this one (the model check, the calibration), whose stds
        #: are compared, not reported.
        self.reports_std = True
        self._held_turn_sums = np.zeros(1 + limb.nv)  # rows, sums of squares
        #: The sites as given; :attr:`limb` is remounted when a calibration is kept.
        self.given_limb = limb
        #: The mounting calibrated at the start of the recording (``mounting="auto"`` with
        #: a stated pose; :mod:`limbtrack.calibration`), or None.
        self.mounting_calibration: MountingCalibration | None = None
        self.layout = L = StateLayout(
            limb.nv,
            len(limb.imus),
            s.gyro_bias,
            s.accel_bias,
            self.calibrates_mounting,
            nq=limb.nq,
            base_accel=limb.floating,
        )
        #: Record what the smoother needs (predicted and posterior covariances).
        self.record = False
        self.last_out: dict | None = None
        #: The starting pose as given (the URDF's joints), and as the estimator holds it.
        self.user_initial_pose = dict(initial_pose or {})
        self.initial_pose = self._estimator_pose(self.user_initial_pose)
        self.r_diag = s.noise.variances(len(limb.imus))
        #: Each IMU's gyro noise at rest [rad/s] and the still samples it was measured
        #: from (0: given, or no still period), set when a recording starts.
        self.rest_gyro_noise: np.ndarray | None = None
        self.rest_gyro_samples = 0
        self._gyro_idx = np.concatenate(
            [np.arange(6 * k, 6 * k + 3) for k in range(len(limb.imus))]
        )
        self._gates: dict[int, float] = {}
        self.divergence_nis = math.inf if s.divergence_nis is None else s.divergence_nis
        #: (sample index, reason) of every restart since the last reset.
        self.restarts: list[tuple[int, str]] = []
        #: Configuration directions the accelerometers fix at rest: fewer than nv means the
        #: starting pose is ambiguous without ``initial_pose``.
        self.model = CompiledModel(limb)
        c = self.model.chain
        #: the smoothed estimates against the filtered ones (see :meth:`process`)
        self._smooth_check = ModelCheck(
            c.kind, c.iq, c.iv, limb.nv, SMOOTH_CHECK_TIME, SMOOTH_CHECK_EXCESS
        )
        self.gravity_rank = gravity_rank(self.model)
        #: Tangent coordinates of a heading no reading fixes and no starting pose states:
        #: their reported std is at least :data:`UNKNOWN_HEADING_STD` (see _estimates).
        heading = self._estimator_joints(self.observability.heading_joints)
        unstated = heading and not heading <= set(self.initial_pose)
        self.unknown_heading = np.array(
            [bool(unstated) and name in heading for name in limb.tangent_joint], dtype=bool
        )
        # The joints of a heading no reading fixes hold the truth only up to a turn about
        # gravity, which the start-up picks: their limits would cut that turned copy of the
        # motion off, and the error would leak into the joints that are seen (measured, the
        # 7-joint arm from an unknown start: elbow 36 deg off with limits, 0.1 deg without).
        # (_set_heading_limits, once the update parameters exist.)
        self._heading = np.array([name in heading for name in limb.tangent_joint], dtype=bool)
        #: The row from which a restart lost a heading the starting pose had fixed (the
        #: heading joints' std is then at least UNKNOWN_HEADING_STD), or None.
        self.heading_lost_at: int | None = None
        self.state: TrackerState | None = None
        self.samples_done = 0
        #: The start-up solution the first start takes (0: the fit's best, i: its i-th
        #: alternative), the number of alternatives it had, and each one's summed NIS over
        #: the start window (see FilterSettings.start_window; empty: not compared).
        self._start_choice = 0
        self._first_fit: tuple[tuple, StartState] | None = None  # (first rows, their fit)
        self.start_alternatives = 0
        self.start_scores: list[float] = []
        #: The model check's second filter and its running comparison (from the first
        #: chunk; see FilterSettings.model_check), and why it stopped if it failed.
        self._check: Tracker | None = None
        #: Restarts after which :meth:`process` gives up with a LimbtrackError (None: no
        #: limit); the model check's filter has :data:`CHECK_RESTART_BUDGET`, so that a
        #: check that cannot follow the readings stops instead of restarting all along.
        self.restart_budget: int | None = None
        self._model_check: ModelCheck | None = None
        self.model_check_failed: str | None = None
        n = L.size
        lam, wm0, wc0, wi = ukf.sigma_weights(n, s.sigma_alpha, s.sigma_beta, s.sigma_kappa)
        clamp_q = np.full(limb.nv, -1, dtype=np.int64)
        for j in limb.joints:
            if not j.is_rotation:
                clamp_q[j.idx_v] = j.idx_q
        self._layout_c = L.compiled()
        self._pp = process_params(L, s.process)
        self._params = ukf.UpdateParams(
            r_diag=self.r_diag,
            r_rest=self.r_diag.copy(),
            zupt_var=np.array(
                [ZUPT_RATE_STD**2, ZUPT_ACCEL_STD**2, ZUPT_BASE_VELOCITY_STD**2, ZUPT_BASE_STD**2]
            ),
            limits_on=bool(s.joint_limits),
            lower=np.empty(limb.nv),  # set by _set_heading_limits below
            upper=np.empty(limb.nv),
            clamp_q=clamp_q,
            gates=np.array(
                [self.gate_threshold(d) if d else np.inf for d in range(6 * len(limb.imus) + 1)]
            ),
            max_rejects=float(s.max_consecutive_rejects),
            lam=float(lam),
            wm0=wm0,
            wc0=wc0,
            wi=wi,
            max_gap=float(s.max_gap),
            restart_rejects=float(s.restart_after_rejects),
            divergence_nis=float(self.divergence_nis),
            cooldown=float(s.restart_cooldown),
            adapt_time=float(s.noise_adapt_time) if s.adaptive_noise else 0.0,
            robust_c=float(s.robust_threshold) if s.robust_threshold is not None else 0.0,
        )
        self._set_heading_limits(self.unknown_heading)
        self._scratch = scratch(self.model.chain)

    # ------------------------------------------------------------------ model pieces
    def predict_measurement(self, x: np.ndarray) -> np.ndarray:
        """h(x): predicted readings (6 n_imu,) of the mean x (angles clamped to the limits),
        with its mounting and biases, by the compiled model the filter uses."""
        z = np.empty(6 * len(self.limb.imus))
        xs = np.array(x, dtype=float)
        c = self.model.chain
        ukf.predict_readings(
            c,
            self._layout_c,
            self._params,
            xs,
            np.empty_like(c.R_joint_imu),
            np.empty_like(c.t_joint_imu),
            np.empty((3, 3)),
            self._scratch,
            z,
        )
        return z

    def retract(self, x: np.ndarray, d: np.ndarray) -> np.ndarray:
        """x (+) d: a mean moved by a tangent step (configuration retracted, rest added)."""
        out = np.array(x, dtype=float)
        ukf.apply_step(self.model.chain, self._layout_c, out, np.asarray(d, float), out)
        return out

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

    # ------------------------------------------------------------------ start-up
    def _start_state(
        self,
        Z_head: np.ndarray,
        source: str,
        previous: np.ndarray | None = None,
        P_previous: np.ndarray | None = None,
        head_times: np.ndarray | None = None,
        informed: bool = False,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Mean and covariance explaining the readings Z_head (first rows of a (re)start).

        At the first start the user's ``initial_pose`` is held; at a restart the previous
        prediction is the prior (joints the sensors cannot see keep it) and the sensor
        estimates (biases, mounting) are kept. ``informed``: the prediction's covariance is
        the prior's too (a restart after a gap or a dropout, when the filter was tracking
        well: the joints other IMUs kept seeing stay where they were).
        """
        s, L = self.settings, self.layout
        head = Z_head[: s.startup_samples]
        if not np.isfinite(head).any():
            raise LimbtrackError(
                f"{source}: the first {len(head)} samples have no finite reading; "
                "the tracker cannot start"
            )
        off = L.offset
        bias = previous[L.mean(L.bias)] if (previous is not None and L.gyro_bias) else None
        # (the accelerometer bias and mounting are small next to the start-up fit's tolerance)
        if bias is not None:
            head = head.copy()
            head[:, self._gyro_idx] -= bias
        if previous is None:  # the first start: which local solution (see _choose_start)
            times = None if head_times is None else head_times[: len(head)].tobytes()
            key = (head.tobytes(), times)
            if self._first_fit is not None and self._first_fit[0] == key:
                fit = self._first_fit[1]  # the same first rows: the fit a probe made
            else:
                fit = self._fit_start(head, head_times, None, None, False, None)
            self._first_fit = (key, fit)
            self.start_alternatives = len(fit.alternatives)
            if 0 < self._start_choice <= len(fit.alternatives):
                fit = fit.alternatives[self._start_choice - 1]
        else:
            fit = self._fit_start(head, head_times, previous, P_previous, informed, bias)
        x = np.zeros(L.mean_size)
        x[L.q] = fit.q
        x[L.mean(L.v)], x[L.mean(L.a)] = fit.v, fit.a
        var = np.zeros(L.size)
        var[L.dq] = fit.q_std**2
        var[L.v] = fit.v_std**2
        var[L.a] = s.process.accel_std**2
        b = L.block("base_accel")
        if L.base_accel:  # the root's velocity starts at zero, within its stationary std
            var[L.block("base_velocity")] = s.process.base_velocity_std**2
            x[L.mean(b)] = fit.base_accel
            var[b] = s.process.base_accel_std**2
        P = np.diag(var)
        if previous is None:  # a spherical triple's stated angles: their covariance, turned
            for i, (group, joint, _) in enumerate(self.charts.groups):
                if joint.name in self.initial_pose:
                    angles = [self.user_initial_pose[n] for n in group.names]
                    b = slice(joint.idx_v, joint.idx_v + 3)
                    P[b, b] = self.charts.angle_covariance(
                        i, angles, np.eye(3) * KNOWN_ANGLE_STD**2
                    )
        sensors = slice(b.stop if b.stop > b.start else 3 * L.nv, L.size)
        if previous is not None and P_previous is not None:
            # A restart keeps what was learnt about the sensors: biases and mounting.
            x[sensors.start + off :] = previous[sensors.start + off :]
            P[sensors, sensors] = P_previous[sensors, sensors]
        else:
            pm = s.process
            for name, std in (
                ("gyro_bias", pm.gyro_bias_std),
                ("accel_bias", pm.accel_bias_std),
                ("mount_rotation", pm.mount_std),
                ("mount_offset", pm.mount_offset_std),
            ):
                blk = L.block(name)
                P[blk, blk] = np.eye(blk.stop - blk.start) * std**2
            if L.mounting:
                blk = L.block("mount_rotation")
                for k, cov in enumerate(self.mount_rotation_prior()):
                    i = blk.start + 3 * k
                    P[i : i + 3, i : i + 3] = cov
            if L.gyro_bias:
                self._bias_from_static_start(head, x, P)
        return x, P

    def _fit_start(
        self,
        head: np.ndarray,
        head_times: np.ndarray | None,
        previous: np.ndarray | None,
        P_previous: np.ndarray | None,
        informed: bool,
        bias: np.ndarray | None,
    ) -> StartState:
        """The start-up fit to the first rows ``head`` (see :meth:`_start_state`)."""
        s, L = self.settings, self.layout
        return initial_state(
            self.model,
            head,
            s.noise,
            known=self.initial_pose if previous is None else None,
            prior=None if previous is None else previous[L.q],
            prior_std=(
                np.sqrt(np.clip(np.diag(P_previous)[L.dq], 0, None))
                if informed and previous is not None and P_previous is not None
                else None
            ),
            times=None if head_times is None else head_times[: len(head)],
            gyro_bias_std=s.process.gyro_bias_std if (L.gyro_bias and bias is None) else 0.0,
            accel_std=s.process.accel_std,
            base_accel_std=s.process.base_accel_std,
        )

    def mount_rotation_prior(self) -> list[np.ndarray]:
        """Prior covariance (3, 3) of each IMU's mounting rotation [rad^2], in its axes.

        A turn of the IMU about its segment's own hinge axis reads exactly as an offset of
        that joint's angle, and any turn of an IMU on a ball joint or a moving root as a
        turn of that joint: no reading tells them apart, so the mounting is not allowed to
        move along those directions (it would soak up the angle). What is left is the tilt
        of the IMU off the hinge axis, which the readings do see. A hinge whose starting
        angle is stated (``initial_pose``) is the exception: the stated angle tells the two
        apart, and the whole mounting is calibrated from it and the motion. What the
        directions held here may leave in the angles is carried in their std
        (:func:`~limbtrack.calibration.unknown_turn_std`).
        """
        std = self.settings.process.mount_std
        fixed = (1e-4 * std) ** 2
        out = []
        for imu in self.limb.imus:
            joint = self.limb.joints[imu.parent_joint - 1]
            axis = self.model.chain.axis[imu.parent_joint]
            if joint.is_rotation and joint.name not in self.initial_pose:
                out.append(np.eye(3) * fixed)
            elif joint.kind in ("revolute", "continuous") and joint.name not in self.initial_pose:
                a = imu.T_joint_imu.rotation.T @ axis  # the hinge axis in the IMU's axes
                aa = np.outer(a, a)
                out.append(std**2 * (np.eye(3) - aa) + fixed * aa)
            else:
                out.append(np.eye(3) * std**2)
        return out

    def _bias_from_static_start(self, head: np.ndarray, x: np.ndarray, P: np.ndarray) -> None:
        """A still start (every IMU quiet over the start-up samples) reads its gyro bias."""
        s, L = self.settings, self.layout
        n_imu = len(self.limb.imus)
        R = head.reshape(len(head), n_imu, 6)
        if len(head) < 2 or not np.isfinite(R).all():
            return
        gyro = R[:, :, :3].mean(axis=0)
        g = float(np.linalg.norm(self.limb.gravity_world))
        if not quiet_rows(R[:, :, :3], R[:, :, 3:], g, s.rest_gyro, s.rest_accel).all():
            return
        b = L.bias
        x[L.mean(b)] = gyro.reshape(-1)
        x[L.mean(L.v)] = 0.0
        var = max(s.noise.gyro**2 / len(head), (0.1 * s.process.gyro_bias_std) ** 2)
        P[b, b] = np.eye(3 * n_imu) * var

    def initial(self, recording: Recording) -> TrackerState:
        """The state at the first sample, from its first readings (and ``initial_pose``)."""
        x, P = self._start_state(
            recording.measurements(self.limb.imu_names), recording.source, head_times=recording.time
        )
        return TrackerState(x, P, math.nan, 0, _new_monitor(len(self.limb.imus)))

    # ------------------------------------------------------------------ running
    def reset(self) -> None:
        """Forget the state and any calibrated mounting: the next :meth:`process` starts
        afresh."""
        self.state = None
        self.samples_done = 0
        self.restarts = []
        self.charts.reset()
        self._held_turn_sums[:] = 0.0
        self._smooth_check.means[:] = 0.0
        if self.heading_lost_at is not None:
            self.heading_lost_at = None
            self._set_heading_limits(self.unknown_heading)
        if self.limb is not self.given_limb:
            self._use_limb(self.given_limb)
        self.mounting_calibration = None
        self._check = self._model_check = self.model_check_failed = None

    def _use_limb(self, limb: Limb) -> None:
        """Track ``limb`` (the same joints and IMUs, placed anew) from now on."""
        self.limb = limb
        self.h = MeasurementModel(limb)
        self.model = CompiledModel(limb)
        self._scratch = scratch(self.model.chain)

    @property
    def held_turn_std(self) -> dict[str, float]:
        """Per joint whose std carries the turns of IMUs held at their sites, the std
        added, RMS over the rows tracked since :meth:`reset` [rad] (``Estimates.mounting_std``;
        a ball joint or a moving root: over its three coordinates)."""
        rows, sums = self._held_turn_sums[0], self._held_turn_sums[1:]
        if rows == 0:
            return {}
        out = {}
        for j in self.limb.joints:
            if j.kind == "prismatic":
                continue
            ms = float(sums[j.idx_v : j.idx_v + j.nv].mean() / rows)
            if ms > HELD_TURN_NOTED**2:
                out[j.name] = math.sqrt(ms)
        return out

    @property
    def calibrates_at_start(self) -> bool:
        """The mounting is calibrated from the start of a recording before it is tracked
        (``mounting="auto"`` with a stated starting pose)."""
        return self.settings.mounting == "auto" and bool(self.initial_pose)

    def process(self, recording: Recording, smooth: bool = False) -> Estimates:
        """Filter the next chunk of a recording (stateful: chunks continue each other).

        Returns the estimates of the URDF's joints (:attr:`user_limb`); see
        :meth:`_process_chunk` for the rest.
        """
        return self._to_user(self._process_chunk(recording, smooth))

    def _process_chunk(self, recording: Recording, smooth: bool = False) -> Estimates:
        """Filter the next chunk of a recording, estimates of the estimator's model.

        Restarts (after a long gap, a run of rejected samples, or divergence) are flagged
        :attr:`Flag.REINITIALIZED` and listed in :attr:`restarts`. The first chunk after a
        :meth:`reset` first calibrates the mounting when :attr:`calibrates_at_start`
        (:attr:`mounting_calibration`).

        Args:
            recording: the next samples.
            smooth: return Rauch-Tung-Striebel smoothed estimates of this chunk (each uses
                the chunk's later samples too; the filter itself continues unchanged).
                Memory grows as rows x states^2 for the chunk.
        """
        if self.samples_done == 0 and self.state is None and not self.initial_pose:
            self._choose_start(recording)
        if self.samples_done == 0 and self.state is None and self.calibrates_at_start:
            cal = calibrate_mounting(self, recording)
            self.mounting_calibration = cal
            if cal.kept:
                self._use_limb(self.given_limb.remounted(cal.placements(self.given_limb)))
        record_before, state_before = self.record, self.state
        self.record = record_before or smooth
        try:
            estimates = self._process(recording)
        finally:
            self.record = record_before
        if smooth:
            from limbtrack.smoother import rts_smooth

            out = self.last_out
            if out is None:  # pragma: no cover - record was set above
                raise RuntimeError("the filter did not record its covariances")
            xs, Ps = rts_smooth(self, recording.time, out)
            smoothed = {
                **out,
                "x": xs,
                "var": np.diagonal(Ps, axis1=1, axis2=2),
                "rot": self._rotation_blocks(Ps),
            }
            filtered, estimates = estimates, self._estimates(recording.time, smoothed)
            # the smoother against the filter: a difference beyond what their covariances
            # allow is a moment the process model failed (modelcheck.SMOOTH_CHECK_TIME)
            if self.reports_std:
                smoother_added = self._smooth_check.added_variance(
                    recording.time, estimates.q, estimates.q_std**2, filtered.q, filtered.q_std**2
                )
            if not record_before:
                self.last_out = None
        if self.settings.model_check and self.model_check_failed is None:
            self._cross_check(recording, estimates, smooth, state_before)
        if smooth and self.reports_std:  # after the model check, which compares own stds
            estimates.q_std = np.sqrt(estimates.q_std**2 + smoother_added)
        if self.settings.mounting is not False and self.reports_std:
            turn = unknown_turn_std(self, estimates)
            if turn is not None:
                estimates.q_std = np.sqrt(estimates.q_std**2 + turn**2)
                estimates.mounting_std = turn
                ok = np.isfinite(turn).all(axis=1)
                self._held_turn_sums += np.array([ok.sum(), *np.sum(turn[ok] ** 2, axis=0)])
        return estimates

    def _cross_check(
        self,
        recording: Recording,
        estimates: Estimates,
        smooth: bool,
        state_before: TrackerState | None,
    ) -> None:
        """The model check (:mod:`limbtrack.modelcheck`): track the chunk with the check
        filter and widen ``estimates.q_std`` by the disagreement the noise does not explain.

        The check filter starts from the same start-up solution and holds the same
        calibrated mounting as this one; its own restarts are its own.
        """
        if self._check is None:
            mounting = self.settings.mounting is True
            check = self.with_settings(
                noise=check_noise(self.settings.noise),
                model_check=False,
                start_window=None,
                mounting=mounting,
                divergence_nis=None,
            )
            check._start_choice, check._first_fit = self._start_choice, self._first_fit
            check.reports_std = False
            check.restart_budget = CHECK_RESTART_BUDGET
            if self.limb is not self.given_limb:
                check._use_limb(self.limb)
            c = self.model.chain
            self._check, self._model_check = check, ModelCheck(c.kind, c.iq, c.iv, self.limb.nv)
        check, means = self._check, self._model_check
        if state_before is not None and state_before.check is not None:  # a state restored
            if state_before.check is not check.state:
                check.state = state_before.check.copy()
                check.samples_done = check.state.samples
                means.means[:] = state_before.check_means
        try:
            other = check._process_chunk(recording, smooth=smooth)
        except LimbtrackError as e:  # the check alone failed: the run goes on without it
            start = self.samples_done - len(recording) + 1
            self.model_check_failed = (
                f"the check filter stopped in rows {start}-{self.samples_done}: {e}"
            )
            return
        added = means.added_variance(
            recording.time, estimates.q, estimates.q_std**2, other.q, other.q_std**2
        )
        estimates.q_std = np.sqrt(estimates.q_std**2 + added)
        estimates.model_std = np.sqrt(added)
        if self.state is not None:
            self.state.check, self.state.check_means = check.state, means.means.copy()

    def clamp_many(self, X: np.ndarray) -> None:
        """Clamp the 1-DoF angles of many means (N, nx) to the joint limits in place."""
        if self.settings.joint_limits:
            for x in X:
                ukf.clamp(self._params, x)

    def _process(self, recording: Recording) -> Estimates:
        n = len(recording)
        if n == 0:
            raise LimbtrackError(f"{recording.source}: no samples to track")
        L = self.layout
        Z = np.ascontiguousarray(recording.measurements(self.limb.imu_names), dtype=float)
        time = np.ascontiguousarray(recording.time, dtype=float)
        out = {
            "x": np.empty((n, L.mean_size)),
            "var": np.empty((n, L.size)),
            "flags": np.zeros(n, dtype=np.int64),
            "nis": np.empty(n),
            "nis_mean": np.empty(n),
            "innovation_sums": np.zeros((Z.shape[1], ukf.INNOVATION_SUMS)),
            "rot": np.empty((n, sum(j.is_rotation for j in self.limb.joints), 2, 3, 3)),
        }
        m = L.size
        if self.record:
            out.update(P=np.empty((n, m, m)), xp=np.empty((n, L.mean_size)), Pp=np.empty((n, m, m)))
        outputs = ukf.Outputs(
            out["x"],
            out["var"],
            out["flags"],
            out["nis"],
            out["nis_mean"],
            out["innovation_sums"],
            self.record,
            out.get("P", np.empty((1, 1, 1))),
            out.get("xp", np.empty((1, 1))),
            out.get("Pp", np.empty((1, 1, 1))),
            out["rot"],
        )
        first_flags = 0
        if self.state is None:
            self._learn_rest_noise(Z, time)
            x, P = self._start_state(Z, recording.source, head_times=time)
            monitor, t_prev = _new_monitor(len(self.limb.imus)), None
        else:
            st = self.state
            x, P, monitor, t_prev = st.x.copy(), st.P.copy(), st.monitor.copy(), st.time
            if st.restart_pending:
                x, P = self._start_state(Z, recording.source, st.x, st.P, time)
                monitor[:3], monitor[6:] = 0.0, 0.0
                t_prev, first_flags = None, int(Flag.REINITIALIZED)
                self.restarts.append((self.samples_done, "pending from the previous chunk"))
                self._check_heading(P, self.samples_done)
        rest = self._rest_mask(Z, time, x, monitor, t_prev)
        k, last_restart, pending = 0, -1, False
        while True:
            code, k = ukf.run(
                x,
                P,
                monitor,
                t_prev is not None,
                0.0 if t_prev is None else float(t_prev),
                time,
                Z,
                rest,
                k,
                first_flags,
                self.model.chain,
                self._layout_c,
                self._pp,
                self._params,
                self._scratch,
                outputs,
            )
            code, k = int(code), int(k)
            if code == DONE:
                break
            reason, lost = self._restart_reason(code, monitor, k, time, t_prev)
            if k == last_restart or (code == FAILED and k == 0 and t_prev is None):
                raise FilterDivergence(self.samples_done + k, reason)
            self.restarts.append((self.samples_done + k, reason))
            if self.restart_budget is not None and len(self.restarts) > self.restart_budget:
                raise LimbtrackError(
                    f"{len(self.restarts)} restarts by row {self.samples_done + k + 1}, more "
                    f"than its budget of {self.restart_budget}: it cannot follow these readings"
                )
            if k >= n:
                pending = True
                break
            if lost == "gap":  # the prediction across the gap: what was known, widened
                t_last = time[k - 1] if k > 0 else t_prev
                x, P = self._predicted(x, P, float(time[k] - t_last))
            x, P = self._start_state(Z[k:], recording.source, x, P, time[k:], lost is not None)
            self._check_heading(P, self.samples_done + k)
            monitor[:3], monitor[6:] = 0.0, 0.0
            t_prev, first_flags, last_restart = None, int(Flag.REINITIALIZED), k
        self.samples_done += n
        self.last_out = out if self.record else None
        self.state = TrackerState(x, P, float(time[-1]), self.samples_done, monitor, pending)
        return self._estimates(recording.time, out)

    def _learn_rest_noise(self, Z: np.ndarray, time: np.ndarray) -> None:
        """The gyro noise at rest: given, or measured from the still periods of the first
        chunk (:func:`~limbtrack.measurement.still_gyro_noise`), between
        ``noise.gyro / MAX_REST_TRUST`` and ``noise.gyro``; the motion noise without any."""
        s, n_imu = self.settings, len(self.limb.imus)
        used = 0
        if s.noise.gyro_rest is not None:
            per = np.full(n_imu, float(s.noise.gyro_rest))
        else:
            R = Z.reshape(len(Z), n_imu, 6)
            g = float(np.linalg.norm(self.limb.gravity_world))
            found, used = still_gyro_noise(
                R[:, :, :3], R[:, :, 3:], time, g, s.rest_gyro, s.rest_accel, s.rest_duration
            )
            per = np.full(n_imu, s.noise.gyro) if found is None else found
            per = np.clip(per, s.noise.gyro / MAX_REST_TRUST, s.noise.gyro)
            used = 0 if found is None else used
        r_rest = self.r_diag.copy()
        for k in range(n_imu):
            r_rest[6 * k : 6 * k + 3] = per[k] ** 2
        self._params = self._params._replace(r_rest=r_rest)
        self.rest_gyro_noise, self.rest_gyro_samples = per, used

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
        s, L = self.settings, self.layout
        n = len(time)
        if not s.zupt:
            return np.zeros(n, dtype=np.bool_)
        n_imu = len(self.limb.imus)
        R = Z.reshape(n, n_imu, 6)
        gyro = R[:, :, :3]
        if L.gyro_bias:
            gyro = gyro - x[L.mean(L.bias)].reshape(1, n_imu, 3)
        g = float(np.linalg.norm(self.limb.gravity_world))
        quiet = quiet_rows(gyro, R[:, :, 3:], g, s.rest_gyro, s.rest_accel)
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
    ) -> tuple[str, str | None]:
        """Why the engine asked for a restart, and what was lost: ``"gap"`` (time),
        ``"dropout"`` (an IMU's readings) or None (the filter itself went wrong)."""
        if code == FAILED:
            return "covariance lost positive definiteness (check noise settings and units)", None
        if monitor[0] >= self.settings.restart_after_rejects:
            return f"{int(monitor[0])} consecutive samples rejected by the innovation gate", None
        if monitor[1] > self.divergence_nis:
            why = f"mean NIS per channel {monitor[1]:.1f} > {self.divergence_nis:g} (diverging)"
            return why, None
        gap = self.settings.max_gap
        back = [f"IMU {name!r}" for name, off in zip(self.limb.imu_names, monitor[6:]) if off > gap]
        if back:
            gone = float(monitor[6:].max())
            why = (
                f"{', '.join(back)} read again after {gone:.3f} s without a gyro reading (t = "
                f"{time[k]:.3f} s), longer than max_gap = {gap} s"
            )
            return why, "dropout"
        return f"time gap before t = {time[k]:.3f} s longer than max_gap = {gap} s", "gap"

    @property
    def start_choice(self) -> int:
        """The start-up solution the first start took: 0 the fit's best, i its i-th
        alternative (see :attr:`FilterSettings.start_window`)."""
        return self._start_choice

    def _choose_start(self, recording: Recording) -> None:
        """Without a stated pose: track each distinct start-up solution over the first
        ``start_window`` seconds and start from the one the readings fit best.

        A few samples of gravity may fit several poses about as well (the 7-joint arm
        started with its forearm 64 deg off at a std of 1.3 deg, and stayed 27 deg off at
        21 std); the motion after them tells them apart.
        """
        window_s = self.settings.start_window
        if window_s is None or len(recording) == 0:
            return  # (a probe of another tracker's _choose_start: its choice is set)
        self._start_choice, self.start_scores = 0, []
        rows = int(np.searchsorted(recording.time, recording.time[0] + window_s))
        window = recording.slice(0, max(rows, self.settings.startup_samples))
        scores: list[float] = []
        choice = 0
        while choice == 0 or choice <= self.start_alternatives:
            probe = self.with_settings(mounting=False, start_window=None, model_check=False)
            probe._start_choice, probe._first_fit = choice, self._first_fit
            try:
                est = probe._process_chunk(window)  # a new tracker: from the window's start
            except LimbtrackError:
                if choice == 0:
                    return  # the run itself will say why
                scores.append(math.inf)
            else:
                if choice == 0:
                    self._first_fit = probe._first_fit  # the fit, made once for all
                    self.start_alternatives = probe.start_alternatives
                    if not probe.start_alternatives:
                        return
                scores.append(float(np.nansum(est.nis)) if not probe.restarts else math.inf)
            choice += 1
        self.start_scores = scores
        self._start_choice = int(np.argmin(scores)) if np.isfinite(scores).any() else 0

    def _check_heading(self, P: np.ndarray, row: int) -> None:
        """After a restart at ``row``: has the heading about gravity been lost?"""
        lost = self._heading & ~self.unknown_heading
        if self.heading_lost_at is not None or not lost.any():
            return
        std = np.sqrt(np.clip(np.diag(P)[self.layout.dq][lost], 0, None))
        if std.max() <= HEADING_LOST_STD:
            return
        self.heading_lost_at = row
        self._set_heading_limits(self.unknown_heading | self._heading)
        k, why = self.restarts[-1]
        self.restarts[-1] = (
            k,
            f"{why}; the heading about gravity was lost (std {math.degrees(std.max()):.0f} "
            f"deg at the restart, no reading fixes it): its joints carry a std of at least "
            f"{math.degrees(UNKNOWN_HEADING_STD):.0f} deg from here",
        )

    def _set_heading_limits(self, unbounded: np.ndarray) -> None:
        """The filter's joint limits: the URDF's, relaxed by ``limit_margin``, and none on
        the ``unbounded`` tangent coordinates (a heading no reading fixes: see __init__)."""
        margin = float(self.settings.limit_margin)
        lower, upper = self.limb.lower - margin, self.limb.upper + margin
        lower[unbounded], upper[unbounded] = -np.inf, np.inf
        self._params = self._params._replace(
            lower=np.where(np.isfinite(lower), lower, -1e300),
            upper=np.where(np.isfinite(upper), upper, 1e300),
        )

    def _predicted(self, x: np.ndarray, P: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """The process model's prediction dt [s] ahead of (x, P): mean, ``F P F^T + Q``."""
        n = self.layout.size
        F, Q = np.empty((n, n)), np.empty((n, n))
        chain = self.model.chain
        transition(chain.kind, chain.iq, chain.iv, self._layout_c, self._pp, x, dt, F, Q)
        x_next = np.empty_like(x)
        predict_mean(chain.kind, chain.iq, chain.iv, self._layout_c, self._pp, x, dt, x_next)
        return x_next, F @ P @ F.T + Q

    def track(self, recording: Recording, smooth: bool = False) -> Estimates:
        """Filter (or, with ``smooth``, filter and smooth) a whole recording from its start."""
        self.reset()
        return self.process(recording, smooth=smooth)

    def _estimates(self, time: np.ndarray, out: dict) -> Estimates:
        L = self.layout
        X, V = out["x"], out["var"]
        N = len(time)
        # The readings' misfit: the running mean NIS per channel, which a consistent filter
        # keeps near 1. Above 1 the sensors depart from the model more than the noise says
        # (soft tissue, mounting, a joint that is not a hinge), and the 1-sigma is widened
        # by its square root (the variance factor of least squares), so that it covers the
        # error it does not see.
        misfit = np.ones(N)
        if self.settings.honest_std:
            misfit = np.sqrt(np.clip(np.nan_to_num(out["nis_mean"], nan=1.0), 1.0, None))
        std = np.sqrt(np.clip(V, 0, None)) * misfit[:, None]
        # A heading that nothing fixes (no reading, no stated starting pose) is unknown in
        # absolute terms whatever the covariance, which a linear update shrinks: say so.
        head = np.flatnonzero(self.unknown_heading)
        if head.size:
            std[:, L.dq][:, head] = np.maximum(std[:, L.dq][:, head], UNKNOWN_HEADING_STD)
        q = X[:, L.q].copy()
        unbounded = [(self.unknown_heading, 0)]
        if self.heading_lost_at is not None:  # ... or that a restart lost
            first = max(0, self.heading_lost_at - (self.samples_done - N))
            cols = L.dq.start + np.flatnonzero(self._heading)
            std[first:, cols] = np.maximum(std[first:, cols], UNKNOWN_HEADING_STD)
            unbounded.append((self._heading, first))
        # Their angles, free of the limits, may wind past a turn: report each hinge's
        # angle as the turn-equivalent one nearest the middle of its URDF range.
        for mask, first in unbounded:
            for j in self.limb.joints:
                if j.kind == "revolute" and mask[j.idx_v] and math.isfinite(j.upper - j.lower):
                    mid = 0.5 * (j.lower + j.upper)
                    q[first:, j.idx_q] = wrap_angle(q[first:, j.idx_q], mid)
        sensors = {}
        for name in (
            "base_velocity",
            "base_accel",
            "gyro_bias",
            "accel_bias",
            "mount_rotation",
            "mount_offset",
        ):
            b = L.block(name)
            if b.stop > b.start:
                sensors[name] = X[:, L.mean(b)].reshape(N, -1, 3).copy()
        return Estimates(
            np.asarray(time, float).copy(),
            list(self.limb.joints),
            q,
            std[:, L.dq].copy(),
            X[:, L.mean(L.v)].copy(),
            std[:, L.v].copy(),
            X[:, L.mean(L.a)].copy(),
            out["flags"],
            out["nis"],
            sensors,
            misfit,
            out["innovation_sums"].copy() if "innovation_sums" in out else None,
            rotation_cov=out.get("rot"),
        )

    def _rotation_blocks(self, P: np.ndarray) -> np.ndarray:
        """The covariance blocks (N, n_rot, 2, 3, 3) of every rotation's error and rate in
        covariances P (N, n, n) (as the filter's ``rot`` output)."""
        nv = self.limb.nv
        blocks = []
        for j in self.limb.joints:
            if j.is_rotation:
                e = slice(j.idx_v, j.idx_v + 3)
                w = slice(nv + j.idx_v, nv + j.idx_v + 3)
                blocks.append(np.stack([P[:, e, e], P[:, w, w]], axis=1))
        return np.stack(blocks, axis=1) if blocks else np.empty((len(P), 0, 2, 3, 3))

    def _to_user(self, est: Estimates) -> Estimates:
        """Estimates of the estimator's model as the URDF's joints (:class:`Charts`): a
        spherical triple's rotation as its three angles, their std from the rotation's
        covariance (scaled by what was added to its diagonal: misfit, model check)."""
        if self.charts.identity:
            est.rotation_cov = None
            return est
        n = len(est)
        rot_index = [i for i, j in enumerate(self.limb.joints) if j.is_rotation]
        cov_q = np.zeros((n, len(self.charts.groups), 3, 3))
        cov_v = np.zeros_like(cov_q)
        for g, (_, joint, _) in enumerate(self.charts.groups):
            r = rot_index.index(self.limb.joints.index(joint))
            b = slice(joint.idx_v, joint.idx_v + 3)
            for dst, src, std in ((cov_q, 0, est.q_std), (cov_v, 1, est.velocity_std)):
                C = est.rotation_cov[:, r, src]  # (N, 3, 3)
                own = np.diagonal(C, axis1=1, axis2=2)
                f = np.sqrt(np.where(own > 0, std[:, b] ** 2 / np.where(own > 0, own, 1), 1.0))
                dst[:, g] = C * f[:, :, None] * f[:, None, :]
        last = [None if a is None else a.copy() for a in self.charts.last_angles]
        q, v, a, var_q, var_v = self.charts.to_user(
            est.q, est.velocity, est.acceleration, est.q_std**2, est.velocity_std**2, cov_q, cov_v
        )

        def diagonal(std: np.ndarray | None) -> np.ndarray | None:
            if std is None:
                return None
            self.charts.last_angles = [None if x is None else x.copy() for x in last]
            return np.sqrt(self.charts.to_user(est.q, est.velocity, est.acceleration, std**2,
                                               std**2)[3])

        end = self.charts.last_angles
        model_std, mounting_std = diagonal(est.model_std), diagonal(est.mounting_std)
        self.charts.last_angles = end
        return Estimates(
            est.time,
            list(self.user_limb.joints),
            q,
            np.sqrt(var_q),
            v,
            np.sqrt(var_v),
            a,
            est.flags,
            est.nis,
            est.sensors,
            est.misfit,
            est.innovation_sums,
            model_std,
            mounting_std,
        )

    def with_settings(self, **changes: object) -> Tracker:
        """A new tracker for the same limb with some settings changed."""
        tracker = Tracker(
            self.user_limb,
            replace(self.settings, **changes),  # type: ignore[arg-type]
            self.user_initial_pose,
        )
        if self.given_limb is not self.charts.est:  # sites given anew (a remounted limb)
            tracker.given_limb = self.given_limb
            tracker._use_limb(self.given_limb)
        return tracker

    def _estimator_joints(self, names: Collection[str]) -> set[str]:
        """The estimator's joints of some of the URDF's: a spherical triple's rotation for
        any of its three."""
        out = set()
        for name in names:
            group = next((g for g, _, trio in self.charts.groups if name in g.names), None)
            out.add(group.name if group is not None else name)
        return out

    def _estimator_pose(self, pose: Mapping[str, object]) -> dict[str, object]:
        """A starting pose of the URDF's joints as the estimator holds it (a spherical
        triple's three angles its rotation), validated."""
        names = self.user_limb.joint_names
        kinds = {j.name: j for j in self.user_limb.joints}
        out: dict[str, object] = {}
        for name, value in pose.items():
            if name not in names:
                raise JointNotFound(name, names)
            if kinds[name].is_rotation:
                quat = np.asarray(value, dtype=float).reshape(-1)
                if quat.shape != (4,) or not np.all(np.isfinite(quat)) or not quat.any():
                    raise LimbtrackError(
                        f"initial pose of {name!r}, a {kinds[name].kind} joint, must be a "
                        f"unit quaternion (x, y, z, w), got {value!r}"
                    )
                out[name] = quat / np.linalg.norm(quat)
            elif not isinstance(value, (int, float)) or not math.isfinite(value):
                raise LimbtrackError(f"initial angle of {name!r} must be finite [rad], got {value}")
            else:
                out[name] = float(value)
        for group, joint, trio in self.charts.groups:
            stated = [n for n in group.names if n in pose]
            if not stated:
                continue
            if len(stated) < 3:
                missing = [n for n in group.names if n not in pose]
                raise LimbtrackError(
                    f"the starting angles of {', '.join(group.names)} are one rotation (their "
                    f"axes meet), so give all three or none; missing: {', '.join(missing)}"
                )
            angles = [float(pose[n]) for n in group.names]
            import pinocchio as pin

            out[joint.name] = pin.Quaternion(group.rotation(angles)).coeffs().copy()
            for n in group.names:
                del out[n]
        return out
