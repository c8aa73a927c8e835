"""The estimator: an unscented Kalman filter over the limb's configuration, velocities and
accelerations (El-Gohary & McNames), on the configuration manifold.

State (see :class:`~limbtrack.process.StateLayout`): the configuration q (1-DoF angles,
quaternions for ball joints and a moving root), the tangent velocities [rad/s] and
accelerations [rad/s^2], a floating root's linear acceleration [m/s^2], then the sensor
states (gyro bias per IMU axis [rad/s] by default). The covariance lives in the tangent
space. The filter itself runs compiled in :mod:`limbtrack.ukf` (one implementation, every
joint kind); this module gives it a Python face: settings, start-up from the first readings,
restarts, chunks, zero-velocity detection, and the :class:`Estimates`.

The reported std is the model's own, with no term added afterwards: the filter's
covariance (and the smoother's), in which a direction no reading observes keeps its prior
and grows as the process model says (a heading about gravity: its start's prior, from the
stated pose's accuracy or, unstated, a turn's; :mod:`limbtrack.manifold`), plus the share
of each IMU's mounting, a constant parameter whose covariance the filter carries
(:mod:`limbtrack.mounting`).
"""

from __future__ import annotations

import math
from collections.abc import Collection, Mapping
from dataclasses import dataclass, field, replace
from enum import IntFlag

import numpy as np
from scipy.special import gammaincinv

from limbtrack import ukf
from limbtrack.errors import FilterDivergence, JointNotFound, LimbtrackError
from limbtrack.io import Recording
from limbtrack.kinematics import CompiledModel, scratch
from limbtrack.limb import Limb
from limbtrack.manifold import wrap_angle
from limbtrack.measurement import (
    MAX_REST_TRUST,
    SensorNoise,
    accel_noise_source,
    quiet_rows,
    still_gyro_noise,
)
from limbtrack.mounting import (
    MountingEstimate,
    as_given,
    calibrate,
    start_sensitivity,
    structural_directions,
)
from limbtrack.process import (
    ProcessModel,
    StateLayout,
    predict_mean,
    process_params,
    transition,
)
from limbtrack.smoothcheck import SmootherCheck
from limbtrack.spherical import Charts
from limbtrack.startup import StartState, gravity_rank, initial_state

# Engine return codes: finished, restart needed before sample k, covariance failed at k.
DONE, RESTART, FAILED = ukf.DONE, ukf.RESTART, ukf.FAILED
#: Std of the zero-velocity pseudo-measurements at rest: rate [rad/s], acceleration
#: [rad/s^2], a floating root's linear velocity [m/s] and acceleration [m/s^2].
ZUPT_RATE_STD = 0.005
ZUPT_ACCEL_STD = 0.05
ZUPT_BASE_VELOCITY_STD = 0.02
ZUPT_BASE_STD = 0.05
#: Std [rad] of a starting angle the user states without saying how well it is known
#: (``initial_pose={"elbow": 1.2}``, ``--initial elbow=1.2``): a posture a person is put
#: in is known to a few degrees. State it with its accuracy (``(1.2, 0.002)``,
#: ``--initial elbow=1.2+-0.002``) when it is known better (encoders, a jig).
STATED_ANGLE_STD = math.radians(5.0)
#: Std [rad] of a heading about gravity that no reading and no stated pose fixes: an angle
#: uniform over a turn (pi / sqrt(3); a hinge with a range: its range / sqrt(12)).
UNKNOWN_HEADING_STD = math.pi / math.sqrt(3.0)
#: After a restart (a time gap: no reading across it), a heading about gravity whose std is
#: above this [rad] is reported lost (:attr:`Tracker.heading_lost_at`); it keeps that
#: std from there on, since no reading fixes it.
HEADING_LOST_STD = 0.1
#: A joint whose std the mounting's uncertainty widens by less than this [rad] is not named.
MOUNTING_STD_NOTED = 1e-4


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
        mounting: where each IMU sits on its segment, constant parameters of the recording
            (:mod:`limbtrack.mounting`). ``"auto"``: fitted at the start of the recording
            (priors ``ProcessModel.mount_std``, ``mount_offset_std``), kept only when they
            predict the readings of the span after it better than the sites as given, and
            carried in the std either way (what the readings do not tell keeps its prior:
            ``Estimates.mounting_std``). ``True``: fitted and kept, not judged. ``False``:
            the sites as given and vouched for, exact (a simulation, a machined rig):
            nothing fitted or carried. ``"states"``: the mountings as constant states of
            the filter, estimated as it goes (what the fit runs).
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
    sigma_alpha: float = 0.3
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

    def __post_init__(self) -> None:
        if self.mounting not in (True, False, "auto", "states"):
            raise ValueError(
                f"mounting must be 'auto', True, False or 'states', got {self.mounting!r}"
            )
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
        Sc: the error's sensitivity to the considered mounting, shape (n, p)
            (:data:`limbtrack.ukf.Consider`).
    """

    x: np.ndarray
    P: np.ndarray
    time: float
    samples: int
    monitor: np.ndarray
    restart_pending: bool = False
    Sc: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))

    def copy(self) -> TrackerState:
        return TrackerState(
            self.x.copy(),
            self.P.copy(),
            self.time,
            self.samples,
            self.monitor.copy(),
            self.restart_pending,
            self.Sc.copy(),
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
        nll: negative log-likelihood of each row's readings given the rows before, the
            filter's (0 where no update), shape (N,).
        sensors: estimated state blocks per row by name (``gyro_bias`` [rad/s],
            ``accel_bias`` [m/s^2], ``mount_rotation`` [rad], ``mount_offset`` [m], each
            (N, n_imu, 3); a floating root's ``base_velocity`` [m/s] and ``base_accel``
            [m/s^2] in its own axes, (N, 1, 3)); only those estimated.
        misfit: per row, the factor (>= 1) the stds carry for readings that fit the model
            worse than the sensor noise says: the square root of the recent mean NIS per
            channel (1 where they fit; see ``FilterSettings.honest_std``).
        mounting_std: per row and tangent coordinate, the share [rad] of ``q_std`` (in
            quadrature) that the mountings' uncertainty carries (:mod:`limbtrack.mounting`:
            a turn of an IMU about its own hinge, which no reading tells from the joint's
            angle, at its prior without a stated pose), or None where the sites are
            vouched for (``mounting=False``).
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
    mounting_std: np.ndarray | None = None
    rotation_cov: np.ndarray | None = field(default=None, repr=False)
    nll: np.ndarray | None = field(default=None, repr=False)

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
            None if first.mounting_std is None else cat("mounting_std"),
            nll=None if first.nll is None else cat("nll"),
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
            for a 1-DoF joint, known to :data:`STATED_ANGLE_STD`, or ``(angle, std)`` [rad]
            to say how well (a spherical triple's three angles all or none); a unit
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
        initial_pose: Mapping[str, object] | None = None,
        observability: object | None = None,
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
        #: of the URDF's joints; shared by the trackers :meth:`with_settings` makes).
        self.observability = observability or analyze_observability(self.user_limb)
        lever_arms = bool(self.observability.lever_arm_only)
        #: Where the accelerometer noise came from: ``"given"``, or the limb's default,
        #: ``"fixed root"``, ``"floating root"`` or ``"lever arms"``
        #: (:func:`~limbtrack.measurement.accel_noise_source`).
        self.accel_noise_source = (
            "given" if s.noise.accel is not None else accel_noise_source(limb, lever_arms)
        )
        #: The settings used: as given, with the noise's limb-dependent defaults filled in.
        self.settings = s = replace(s, noise=s.noise.for_limb(limb, lever_arms))
        #: Report the std with the smoother's own check; off for the filters that serve
        #: this one (the mounting's fit), whose stds are compared, not
        #: reported.
        self.reports_std = True
        #: The sites as given; :attr:`limb` is remounted when a fitted mounting is kept.
        self.given_limb = limb
        #: The mountings the recording is tracked with and whose covariance the std
        #: carries (:mod:`limbtrack.mounting`), set when a recording starts; None with the
        #: sites vouched for (``mounting=False``) or as states (``"states"``).
        self.mounting: MountingEstimate | None = None
        #: With ``mounting="states"``: the mountings' prior covariance (6 n_imu, 6 n_imu),
        #: per IMU [turn, offset] (default: the ProcessModel's stds, independent).
        self.mount_prior: np.ndarray | None = None
        self.layout = L = StateLayout(
            limb.nv,
            len(limb.imus),
            s.gyro_bias,
            s.accel_bias,
            s.mounting == "states",
            nq=limb.nq,
            base_accel=limb.floating,
        )
        #: Record what the smoother needs (the posterior covariances and sensitivities).
        self.record = False
        self.last_out: dict | None = None
        #: The starting pose as given (the URDF's joints), as the estimator holds it, and
        #: the std of each stated value (:data:`STATED_ANGLE_STD` unless given).
        self.user_initial_pose, self.initial_std = _split_pose(initial_pose or {})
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
        #: The row of the restart after which the heading about gravity, which the start
        #: had fixed, was unknown (None: it was not lost).
        self.heading_lost_at: int | None = None
        self.model = CompiledModel(limb)
        c = self.model.chain
        #: the smoothed estimates against the filtered ones (see :meth:`process`)
        self._smooth_check = SmootherCheck(c.kind, c.iq, c.iv, limb.nv)
        #: Configuration directions the accelerometers fix at rest: fewer than nv means the
        #: starting pose is ambiguous without ``initial_pose``.
        self.gravity_rank = gravity_rank(self.model)
        # The heading about gravity, which no reading tells: its tangent direction in the
        # estimator's chart (a rotation root's turn about the vertical, or a constant mix of
        # 1-DoF angles such as a vertical first hinge), and whether the stated pose fixes
        # it. Unstated, it starts with the std of a turn (UNKNOWN_HEADING_STD) and its
        # joints have no limits: they hold the truth only up to a turn about gravity, which
        # the start-up picks, and limits would cut that turned copy of the motion off (the
        # error would leak into the joints that are seen: the 7-joint arm from an unknown
        # start, elbow 36 deg off with limits, 0.1 deg without).
        heading = self._estimator_joints(self.observability.heading_joints)
        self._heading_direction = self._heading_tangent()
        if limb.joints[0].is_rotation and self._heading_direction is not None:
            heading = heading | {limb.joints[0].name}
        unstated = bool(heading) and not heading <= set(self.initial_pose)
        #: Tangent coordinates of a heading no reading fixes and no starting pose states.
        self.unknown_heading = np.array(
            [unstated and name in heading for name in limb.tangent_joint], dtype=bool
        )
        self.state: TrackerState | None = None
        self.samples_done = 0
        #: The start-up solution the first start takes (0: the fit's best, i: its i-th
        #: alternative), the number of alternatives it had, and each one's summed NIS over
        #: the start window (see FilterSettings.start_window; empty: not compared).
        self._start_choice = 0
        self._first_fit: tuple[tuple, StartState] | None = None  # (first rows, their fit)
        self.start_alternatives = 0
        self.start_scores: list[float] = []
        #: Restarts after which :meth:`process` gives up with a LimbtrackError (None: no
        #: limit).
        self.restart_budget: int | None = None
        self._mounting_sums = np.zeros(1 + limb.nv)  # rows, sums of the mounting's variance
        n = L.size
        lam, wm0, wc0, wi = ukf.sigma_weights(n, s.sigma_alpha, s.sigma_beta, s.sigma_kappa)
        clamp_q = np.full(limb.nv, -1, dtype=np.int64)
        for j in limb.joints:
            if not j.is_rotation:
                clamp_q[j.idx_v] = j.idx_q
        self._layout_c = L.compiled()
        self._pp = process_params(L, s.process)
        if L.mounting:  # constant parameters: no random walk
            walk = self._pp.walk_var.copy()
            walk[L.block("mount_rotation")] = 0.0
            walk[L.block("mount_offset")] = 0.0
            self._pp = self._pp._replace(walk_var=walk)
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
        self._consider = ukf.Consider(np.zeros((len(limb.imus), 6, 0)))
        if s.mounting in ("auto", True):  # until a recording says more: the prior
            self._set_mounting(self._mounting_prior())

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

        At the first start the user's ``initial_pose`` is held, to its stated std, and a
        heading about gravity it does not state starts with the std of a turn
        (:data:`UNKNOWN_HEADING_STD`); at a restart the previous prediction is the prior
        (joints the sensors cannot see keep it) and the sensor estimates (biases) are
        kept. ``informed``: the prediction's covariance is the prior's too (a restart
        after a gap or a dropout, when the filter was tracking well: the joints other IMUs
        kept seeing stay where they were, and the heading keeps what it had).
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
        # (the accelerometer bias is small next to the start-up fit's tolerance)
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
        base = L.block("base_accel")
        if L.base_accel:  # the root's velocity starts at zero, within its stationary std
            var[L.block("base_velocity")] = s.process.base_velocity_std**2
            x[L.mean(base)] = fit.base_accel
            var[base] = s.process.base_accel_std**2
        P = np.diag(var)
        if fit.q_cov is not None:
            P[L.dq, L.dq] = fit.q_cov
        if previous is None:
            # a spherical triple's stated angles: their covariance, turned (M C M^T)
            for i, (group, joint, _) in enumerate(self.charts.groups):
                if joint.name in self.initial_pose:
                    angles = [self.user_initial_pose[n] for n in group.names]
                    std = [self.initial_std[n] for n in group.names]
                    blk = slice(joint.idx_v, joint.idx_v + 3)
                    P[blk, blk] = self.charts.angle_covariance(i, angles, np.diag(np.square(std)))
            self._unknown_heading_prior(P)
        sensors = slice(base.stop if base.stop > base.start else 3 * L.nv, L.size)
        if previous is not None and P_previous is not None:
            # A restart keeps what was learnt about the sensors: biases (and mounting states).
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
            if L.mounting and self.mount_prior is not None:  # [turn, offset] per IMU
                rot, moff = L.block("mount_rotation"), L.block("mount_offset")
                idx = np.concatenate(
                    [
                        np.r_[rot.start + 3 * k : rot.start + 3 * k + 3,
                              moff.start + 3 * k : moff.start + 3 * k + 3]
                        for k in range(len(self.limb.imus))
                    ]
                )  # fmt: skip
                P[np.ix_(idx, idx)] = self.mount_prior
            if L.gyro_bias:
                self._bias_from_static_start(head, x, P)
        return x, P

    def _heading_tangent(self) -> np.ndarray | None:
        """The heading about gravity as a unit tangent direction (nv,) of the estimator's
        chart, when it is one fixed direction: a rotation root's turn about the vertical
        (``M^T up``, its error being in the parent's axes), or a constant mix of 1-DoF
        angles (a vertical first hinge). None when the chain has no heading or it turns
        with the pose."""
        limb = self.limb
        up = -limb.gravity_world / np.linalg.norm(limb.gravity_world)
        d = np.zeros(limb.nv)
        if limb.joints[0].is_rotation:  # turning it about the vertical turns the whole limb
            d[:3] = limb.model.jointPlacements[1].rotation.T @ up
            return d
        for direction in self.observability.absolute_unobservable:
            if direction.about_gravity and not direction.pose_dependent:
                names = self.user_limb.tangent_names
                w = np.array([direction.weights.get(n, 0.0) for n in names])
                if np.linalg.norm(w) == 0:
                    return None
                return w / np.linalg.norm(w)  # the same tangent: no triple at the root
        return None

    def _unknown_heading_prior(self, P: np.ndarray) -> None:
        """A heading about gravity no stated pose fixes: the std of a turn along it (a
        hinge with a range: the range's uniform std), whatever the start-up fit claimed
        (no reading at rest tells it)."""
        d = self._heading_direction
        if d is None or not self.unknown_heading.any():
            return
        std = UNKNOWN_HEADING_STD
        coords = np.flatnonzero(np.abs(d) > 1e-9)
        if len(coords) == 1 and self.limb.scalar_mask[coords[0]]:
            j = self.limb.joints[[jt.idx_v for jt in self.limb.joints].index(coords[0])]
            if math.isfinite(j.upper - j.lower):
                std = min(std, (j.upper - j.lower) / math.sqrt(12.0))
        nv = self.limb.nv
        # replace the variance along d: P <- P - (d^T P d) d d^T / ... (d unit) + std^2 d d^T
        B = P[:nv, :nv]
        Pd = B @ d
        along = float(d @ Pd)
        if along > 0:
            B -= np.outer(Pd, Pd) / along
        B += std**2 * np.outer(d, d)
        P[:nv, :nv] = B
        for r in range(nv, P.shape[0]):  # the rest loses its correlation with the heading
            c = P[r, :nv] @ d
            P[r, :nv] -= c * d
            P[:nv, r] -= c * d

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
            known_std=self._estimator_std() if previous is None else None,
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

    def _estimator_std(self) -> dict[str, float]:
        """The stated std of each joint of the estimator's starting pose [rad] (a ball
        joint's, about each axis: as stated, by default :data:`STATED_ANGLE_STD`)."""
        return {name: self.initial_std.get(name, STATED_ANGLE_STD) for name in self.initial_pose}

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
        Sc = np.zeros((self.layout.size, self._consider.G.shape[2]))
        return TrackerState(x, P, math.nan, 0, _new_monitor(len(self.limb.imus)), Sc=Sc)

    # ------------------------------------------------------------------ running
    def reset(self) -> None:
        """Forget the state and any fitted mounting: the next :meth:`process` starts
        afresh."""
        self.state = None
        self.samples_done = 0
        self.restarts = []
        self.heading_lost_at = None
        self.charts.reset()
        self._mounting_sums[:] = 0.0
        self._smooth_check.means[:] = 0.0
        if self.limb is not self.given_limb:
            self._use_limb(self.given_limb)
        if self.settings.mounting in ("auto", True):
            self._set_mounting(self._mounting_prior())

    def _use_limb(self, limb: Limb) -> None:
        """Track ``limb`` (the same joints and IMUs, placed anew) from now on."""
        self.limb = limb
        self.model = CompiledModel(limb)
        self._scratch = scratch(self.model.chain)

    def _mounting_prior(self) -> MountingEstimate:
        """The sites as given, with their prior (before a recording says more)."""
        stated = set(self.initial_pose)
        held = structural_directions(self.given_limb, stated)
        return as_given(
            list(self.limb.imu_names), self.settings.process, "no recording yet", held, stated
        )

    def _set_mounting(self, estimate: MountingEstimate) -> None:
        """Track with ``estimate``'s mountings held and their covariance carried."""
        self.mounting = estimate
        if estimate.kept:
            self._use_limb(self.given_limb.remounted(estimate.placements(self.given_limb)))
        elif self.limb is not self.given_limb:
            self._use_limb(self.given_limb)
        self._consider = ukf.Consider(estimate.consider_map(self.limb))

    @property
    def mounting_std_added(self) -> dict[str, float]:
        """Per joint whose std carries the mountings' uncertainty, the std it adds, RMS over
        the rows tracked since :meth:`reset` [rad] (``Estimates.mounting_std``, of the
        estimator's joints; a rotation: over its three coordinates)."""
        rows, sums = self._mounting_sums[0], self._mounting_sums[1:]
        if rows == 0:
            return {}
        out = {}
        for j in self.limb.joints:
            if j.kind == "prismatic":
                continue
            ms = float(sums[j.idx_v : j.idx_v + j.nv].mean() / rows)
            if ms > MOUNTING_STD_NOTED**2:
                out[j.name] = math.sqrt(ms)
        return out

    def process(self, recording: Recording, smooth: bool = False) -> Estimates:
        """Filter the next chunk of a recording (stateful: chunks continue each other).

        Restarts (after a long gap, a run of rejected samples, or divergence) are flagged
        :attr:`Flag.REINITIALIZED` and listed in :attr:`restarts`. The first chunk after a
        :meth:`reset` first fits the mountings (:attr:`mounting`, unless
        ``mounting=False``).

        Args:
            recording: the next samples.
            smooth: return Rauch-Tung-Striebel smoothed estimates of this chunk (each uses
                the chunk's later samples too; the filter itself continues unchanged).
                Memory grows as rows x states^2 for the chunk.

        Returns:
            The estimates of the URDF's joints (:attr:`user_limb`).
        """
        return self._to_user(self._process_chunk(recording, smooth))

    def _process_chunk(self, recording: Recording, smooth: bool = False) -> Estimates:
        """Filter the next chunk of a recording, estimates of the estimator's model."""
        first = self.samples_done == 0 and self.state is None
        if first and not self.initial_pose:
            self._choose_start(recording)
        if first and self.settings.mounting in ("auto", True):
            self._set_mounting(calibrate(self, recording))
        record_before = self.record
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
            xs, Ps, Scs = rts_smooth(self, recording.time, out)
            smoothed = {
                **out,
                "x": xs,
                "var": np.diagonal(Ps, axis1=1, axis2=2) + np.sum(Scs**2, axis=2),
                "cvar": np.sum(Scs[:, : self.layout.nv] ** 2, axis=2),
                "rot": self._rotation_blocks(Ps, Scs),
            }
            filtered, estimates = estimates, self._estimates(recording.time, smoothed)
            # the smoother against the filter: a difference beyond what their covariances
            # allow is a moment the process model failed (limbtrack.smoothcheck)
            if self.reports_std:
                smoother_added = self._smooth_check.added_variance(
                    recording.time, estimates.q, estimates.q_std**2, filtered.q, filtered.q_std**2
                )
            if not record_before:
                self.last_out = None
        if smooth and self.reports_std:
            estimates.q_std = np.sqrt(estimates.q_std**2 + smoother_added)
        if estimates.mounting_std is not None:
            ok = np.isfinite(estimates.mounting_std).all(axis=1)
            m = estimates.mounting_std[ok]
            self._mounting_sums += np.array([ok.sum(), *np.sum(m**2, axis=0)])
        return estimates

    def clamp_many(self, X: np.ndarray) -> None:
        """Clamp the 1-DoF angles of many means (N, nx) to the joint limits in place."""
        if self.settings.joint_limits:
            par = self._params
            for i, c in enumerate(par.clamp_q):
                if c >= 0:
                    np.clip(X[:, c], par.lower[i], par.upper[i], out=X[:, c])

    def _process(self, recording: Recording) -> Estimates:
        n = len(recording)
        if n == 0:
            raise LimbtrackError(f"{recording.source}: no samples to track")
        L = self.layout
        Z = np.ascontiguousarray(recording.measurements(self.limb.imu_names), dtype=float)
        time = np.ascontiguousarray(recording.time, dtype=float)
        p = self._consider.G.shape[2]
        m = L.size
        out = {
            "x": np.empty((n, L.mean_size)),
            "var": np.empty((n, m)),
            "cvar": np.zeros((n, L.nv)),
            "flags": np.zeros(n, dtype=np.int64),
            "nis": np.empty(n),
            "nll": np.zeros(n),
            "nis_mean": np.empty(n),
            "innovation_sums": np.zeros((Z.shape[1], ukf.INNOVATION_SUMS)),
            "rot": np.empty((n, sum(j.is_rotation for j in self.limb.joints), 2, 3, 3)),
        }
        if self.record:
            out.update(P=np.empty((n, m, m)), Sc=np.empty((n, m, p)))
        outputs = ukf.Outputs(
            out["x"],
            out["var"],
            out["cvar"],
            out["flags"],
            out["nis"],
            out["nll"],
            out["nis_mean"],
            out["innovation_sums"],
            self.record,
            out.get("P", np.empty((1, 1, 1))),
            out.get("Sc", np.empty((1, 1, max(p, 1)))),
            out["rot"],
        )
        first_flags = 0
        if self.state is None:
            self._learn_rest_noise(Z, time)
            x, P = self._start_state(Z, recording.source, head_times=time)
            Sc = np.zeros((m, p))
            if p and self.mounting is not None:  # the start reads a held turn as its joint's
                Sc[: L.nv] = start_sensitivity(
                    self.limb, self.mounting.prior, self._consider.G, x[L.q]
                )
            monitor, t_prev = _new_monitor(len(self.limb.imus)), None
        else:
            st = self.state
            x, P, monitor, t_prev = st.x.copy(), st.P.copy(), st.monitor.copy(), st.time
            Sc = st.Sc.copy() if st.Sc.shape == (m, p) else np.zeros((m, p))
            if st.restart_pending:
                x, P = self._start_state(Z, recording.source, st.x, st.P, time)
                monitor[:3], monitor[6:] = 0.0, 0.0
                t_prev, first_flags = None, int(Flag.REINITIALIZED)
                self.restarts.append((self.samples_done, "pending from the previous chunk"))
        if self.record:  # where the chunk's first update starts from
            out.update(x_start=x.copy(), P_start=P.copy())
        rest = self._rest_mask(Z, time, x, monitor, t_prev)
        k, last_restart, pending = 0, -1, False
        while True:
            code, k = ukf.run(
                x,
                P,
                Sc,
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
                self._consider,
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
                x, P, Sc = self._predicted(x, P, Sc, float(time[k] - t_last))
            x, P = self._start_state(Z[k:], recording.source, x, P, time[k:], lost is not None)
            self._report_heading(P, self.samples_done + k)
            monitor[:3], monitor[6:] = 0.0, 0.0
            t_prev, first_flags, last_restart = None, int(Flag.REINITIALIZED), k
        self.samples_done += n
        self.last_out = out if self.record else None
        self.state = TrackerState(x, P, float(time[-1]), self.samples_done, monitor, pending, Sc=Sc)
        return self._estimates(recording.time, out)

    def _report_heading(self, P: np.ndarray, row: int) -> None:
        """After a restart at ``row``: say so when the heading about gravity the start had
        fixed is now unknown (its std along the heading above :data:`HEADING_LOST_STD`)."""
        d = self._heading_direction
        if d is None or self.unknown_heading.any() or self.heading_lost_at is not None:
            return
        nv = self.limb.nv
        std = math.sqrt(max(float(d @ P[:nv, :nv] @ d), 0.0))
        if std <= HEADING_LOST_STD:
            return
        self.heading_lost_at = row
        k, why = self.restarts[-1]
        self.restarts[-1] = (
            k,
            f"{why}; the heading about gravity was lost (std {math.degrees(std):.0f} deg at "
            "the restart): no reading fixes it, and its joints carry that std from here",
        )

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
            probe = self.with_settings(mounting=False, start_window=None)
            probe.reports_std = False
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

    def _predicted(
        self, x: np.ndarray, P: np.ndarray, Sc: np.ndarray, dt: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The process model's prediction dt [s] ahead of (x, P, Sc): mean, ``F P F^T +
        Q``, ``F Sc``."""
        n = self.layout.size
        F, Q = np.empty((n, n)), np.empty((n, n))
        chain = self.model.chain
        transition(chain.kind, chain.iq, chain.iv, self._layout_c, self._pp, x, dt, F, Q)
        x_next = np.empty_like(x)
        predict_mean(chain.kind, chain.iq, chain.iv, self._layout_c, self._pp, x, dt, x_next)
        return x_next, F @ P @ F.T + Q, F @ Sc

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
        q = X[:, L.q].copy()
        # A heading no reading fixes holds the truth only up to a turn: its hinges, free
        # of their limits, may wind past one; report each as the turn-equivalent angle
        # nearest the middle of its URDF range.
        for j in self.limb.joints:
            if j.kind == "revolute" and self.unknown_heading[j.idx_v]:
                if math.isfinite(j.upper - j.lower):
                    q[:, j.idx_q] = wrap_angle(q[:, j.idx_q], 0.5 * (j.lower + j.upper))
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
        mounting_std = None
        if self._consider.G.shape[2] > 0:
            mounting_std = np.sqrt(np.clip(out["cvar"], 0, None))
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
            mounting_std=mounting_std,
            rotation_cov=out.get("rot"),
            nll=out.get("nll"),
        )

    def _rotation_blocks(self, P: np.ndarray, Sc: np.ndarray | None = None) -> np.ndarray:
        """The covariance blocks (N, n_rot, 2, 3, 3) of every rotation's error and rate in
        covariances P (N, n, n) and, with sensitivities Sc (N, n, p), the parameters'
        share ``Sc Sc^T`` (as the filter's ``rot`` output)."""
        nv = self.limb.nv
        blocks = []
        for j in self.limb.joints:
            if j.is_rotation:
                pair = []
                for o in (j.idx_v, nv + j.idx_v):
                    e = slice(o, o + 3)
                    C = P[:, e, e]
                    if Sc is not None and Sc.shape[2]:
                        C = C + np.einsum("nip,njp->nij", Sc[:, e], Sc[:, e])
                    pair.append(C)
                blocks.append(np.stack(pair, axis=1))
        return np.stack(blocks, axis=1) if blocks else np.empty((len(P), 0, 2, 3, 3))

    def _to_user(self, est: Estimates) -> Estimates:
        """Estimates of the estimator's model as the URDF's joints (:class:`Charts`): a
        spherical triple's rotation as its three angles, their std from the rotation's
        covariance (scaled by what was added to its diagonal: the misfit, the smoother check)."""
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
        end = [None if x is None else x.copy() for x in self.charts.last_angles]

        def diagonal(std: np.ndarray | None) -> np.ndarray | None:
            """A diagonal variance of the estimator's tangent as the URDF joints' std."""
            if std is None:
                return None
            self.charts.last_angles = [None if x is None else x.copy() for x in last]
            return np.sqrt(
                self.charts.to_user(est.q, est.velocity, est.acceleration, std**2, std**2)[3]
            )

        mounting_std = diagonal(est.mounting_std)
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
            mounting_std=mounting_std,
            nll=est.nll,
        )

    def with_settings(self, **changes: object) -> Tracker:
        """A new tracker for the same limb with some settings changed (the same
        observability report, the same sites as given)."""
        tracker = Tracker(
            self.user_limb,
            replace(self.settings, **changes),  # type: ignore[arg-type]
            {n: (v, self.initial_std[n]) for n, v in self.user_initial_pose.items()},
            observability=self.observability,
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
        for group, joint, _ in self.charts.groups:
            stated = [n for n in group.names if n in pose]
            if not stated:
                continue
            if len(stated) < 3:
                missing = [n for n in group.names if n not in pose]
                raise LimbtrackError(
                    f"the starting angles of {', '.join(group.names)} are one rotation (their "
                    f"axes meet), so give all three or none; missing: {', '.join(missing)}"
                )
            angles = [float(pose[n]) for n in group.names]  # type: ignore[arg-type]
            import pinocchio as pin

            out[joint.name] = pin.Quaternion(group.rotation(angles)).coeffs().copy()
            for n in group.names:
                del out[n]
        return out


def _split_pose(pose: Mapping[str, object]) -> tuple[dict[str, object], dict[str, float]]:
    """A starting pose's values and the std of each: a value alone is known to
    :data:`STATED_ANGLE_STD`, ``(value, std)`` to std [rad] (a quaternion: the default)."""
    values: dict[str, object] = {}
    stds: dict[str, float] = {}
    for name, item in pose.items():
        if isinstance(item, tuple) and len(item) == 2 and np.ndim(item[0]) == 0:
            value, std = item
            if not (isinstance(std, (int, float)) and math.isfinite(std) and std > 0):
                raise LimbtrackError(
                    f"the stated accuracy of {name!r}'s starting angle must be a positive "
                    f"std [rad], got {std!r}"
                )
            values[name], stds[name] = value, float(std)
        else:
            values[name], stds[name] = item, STATED_ANGLE_STD
    return values, stds
