"""Where to put the sensors: the bound (:mod:`limbtrack.bound`) for candidate IMU sets.

Every candidate IMU site is put on one limb, so that all sets share the same tracked
joints; each site's whitened measurement Jacobians are computed once along the motion, and
a set's bound is the covariance recursion over the rows of its sites (and their gyro
biases). A set is ranked by how many joints it leaves weak (bound above ``weak_deg``),
then by the RMS over joints of the per-joint bound (each capped at 180 deg), then by its
size. Without a budget every subset is evaluated when there are at most 64; with a budget
of N sites the subsets of N are searched exhaustively when there are at most 64 of them,
else greedily (one site at a time, the one that lowers the score most). Below the bound,
each set also carries what its IMUs' turns that no reading tells from an angle add to the
tracker's std (:attr:`SetBound.mounting_deg`).

Also here: the motions to evaluate on (synthetic with per-joint ranges and a bandwidth, a
recorded estimates or truth CSV, or drawn from the tracker's own process model), and the
tracker run against the bound (:func:`filter_against_bound`).
"""

from __future__ import annotations

import inspect
import itertools
import math
import time
from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from limbtrack.bound import (
    Bound,
    _bound_per_motion,
    _heading_and_tilt,
    assemble_factors,
    heading_variance,
    joint_angle_bound,
    known_mask,
    root_heading,
    start_covariance,
    whitened_jacobians,
)
from limbtrack.errors import LimbtrackError
from limbtrack.limb import ImuSite, Limb
from limbtrack.measurement import SensorNoise
from limbtrack.mounting import prior_covariance
from limbtrack.process import ProcessModel
from limbtrack.simulate import Trajectory, imu_readings, random_trajectory
from limbtrack.startup import KNOWN_ANGLE_STD
from limbtrack.writer import save_figure

#: Largest number of subsets searched exhaustively.
MAX_EXHAUSTIVE = 64
#: Per-joint bound above which the score stops counting [deg] (the joint is lost anyway).
SCORE_CAP_DEG = 180.0


# ---------------------------------------------------------------------- motions
def synthetic_motions(
    limb: Limb,
    duration: float,
    rate_hz: float = 100.0,
    n_motions: int = 4,
    seed: int = 0,
    ranges: Mapping[str, tuple[float, float]] | None = None,
    bandwidth: float | None = None,
) -> list[Trajectory]:
    """Smooth random motions (:func:`~limbtrack.simulate.random_trajectory`) of every joint.

    Args:
        limb: the limb.
        duration: length of each motion [s].
        rate_hz: sampling rate [Hz].
        n_motions: how many (seeds ``seed``, ``seed + 1``, ...).
        seed: first seed.
        ranges: coordinate -> (low, high) [rad] it moves within (default: its limits, as
            the simulator's default): a 1-DoF joint by name, a rotation's z-y-x angles by
            ``J_z``, ``J_y``, ``J_x`` (:attr:`~limbtrack.limb.Limb.tangent_names`).
        bandwidth: highest frequency of the motion [Hz] (default: the simulator's 0.8 Hz).

    Returns:
        ``n_motions`` trajectories with the same time stamps.
    """
    ranges = dict(ranges or {})
    for name, (lo, hi) in ranges.items():
        if name not in limb.tangent_names:
            from limbtrack.errors import JointNotFound

            raise JointNotFound(name, limb.tangent_names)
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise LimbtrackError(
                f"range of {name!r} must be LO:HI with LO < HI [rad], got {lo}:{hi}"
            )
    if not (duration > 0 and rate_hz > 0 and n_motions >= 1):
        raise LimbtrackError("duration, rate and the number of motions must be positive")
    # the simulator's own default bandwidth unless one is given
    default = inspect.signature(random_trajectory).parameters["max_frequency"].default
    max_frequency = float(default if bandwidth is None else bandwidth)
    if not max_frequency > 0:
        raise LimbtrackError(f"the bandwidth must be positive [Hz], got {bandwidth}")
    out = []
    for i in range(n_motions):
        tr = random_trajectory(
            limb, duration, rate_hz, seed=seed + i, max_frequency=max_frequency, ranges=ranges
        )
        out.append(tr)
    return out


def model_motions(
    limb: Limb,
    duration: float,
    rate_hz: float,
    process: ProcessModel,
    n_motions: int = 4,
    seed: int = 0,
    start_rate_std: float = 0.5,
    start: np.ndarray | None = None,
) -> list[Trajectory]:
    """Motions drawn from the tracker's own process model: ``x' = f(x) (+) w, w ~ N(0, Q)``.

    f is the filter's own prediction (:func:`~limbtrack.process.predict_mean`, for a 1-DoF
    chain ``x' = F x``) and Q its process noise, drawn in the tangent and retracted
    (``exp(w_q) q`` for a rotation, :meth:`~limbtrack.limb.Limb.retract`), as the filter's
    covariance assumes. Every tangent
    coordinate's acceleration is the Gauss-Markov process of :mod:`limbtrack.process`,
    started at its stationary std, and so are a floating root's linear velocity and
    acceleration (world frame). The configuration starts at ``start`` (shape (nq,); default
    the reference pose, ``Limb.reference``: zero angles, identity rotations; a chain whose
    reference is a kinematic singularity, as the UR5's stretched arm with parallel wrist
    axes, should start elsewhere), the rates from N(0, start_rate_std^2).

    Along these motions there is no model mismatch, and Tichavsky's bound proper
    (:func:`~limbtrack.bound.joint_angle_bound` with ``average="information"``) is a lower
    bound of the tracker's mean square error. The per-motion bound (the default average)
    is the better guide to what a filter reaches, but not a strict floor: where a motion
    passes a singularity (a hip or shoulder at gimbal lock) it rises further than a
    filter's error does. The angles leave the joint limits (a
    random walk of the rate); track them with ``joint_limits=False``.
    """
    from limbtrack.bound import _transition, state_layout
    from limbtrack.process import predict_mean, process_params

    if limb.spherical:  # drawn on the estimator's model, then as the URDF's joints
        from limbtrack.spherical import Charts

        charts = Charts(limb)
        if start is not None:
            start = np.asarray(start, dtype=float)
            if start.shape != (limb.nq,) or not np.all(np.isfinite(start)):
                raise LimbtrackError(
                    f"start must be {limb.nq} finite configuration values, got {start!r}"
                )
            start = charts.to_estimator(start)[0][0]
        out = []
        for m in model_motions(
            charts.est, duration, rate_hz, process, n_motions, seed, start_rate_std, start
        ):
            charts.reset()
            zeros = np.zeros_like(m.v)
            q, v, a, _, _ = charts.to_user(m.q, m.v, m.a, zeros, zeros)
            out.append(
                Trajectory(m.time, list(limb.joint_names), q, v, a, m.base_accel, m.base_velocity)
            )
        return out
    nq, nv, dt = limb.nq, limb.nv, 1.0 / rate_hz
    n = int(round(duration * rate_hz)) + 1
    if start is not None:
        start = np.asarray(start, dtype=float)
        if start.shape != (nq,) or not np.all(np.isfinite(start)):
            raise LimbtrackError(f"start must be {nq} finite configuration values, got {start!r}")
    layout = state_layout(limb, 0, False)
    chain = (limb.kind_codes, limb.iq, limb.iv)
    lay, pp = layout.compiled(), process_params(layout, process)
    _, Q = _transition(layout, chain, process, np.zeros(layout.mean_size), dt, pp)
    C = np.linalg.cholesky(Q + 1e-300 * np.eye(layout.size))
    base = layout.mean(layout.block("base_accel"))
    bvel = layout.mean(layout.block("base_velocity"))
    t = np.arange(n) * dt
    out = []
    for i in range(n_motions):
        rng = np.random.default_rng(seed + i)
        x = np.zeros((n, layout.mean_size))
        x[0, :nq] = limb.reference() if start is None else start
        x[0, nq : nq + nv] = rng.normal(0.0, start_rate_std, nv)
        x[0, nq + nv : nq + 2 * nv] = rng.normal(0.0, process.accel_std, nv)
        x[0, base] = rng.normal(0.0, process.base_accel_std, base.stop - base.start)
        x[0, bvel] = rng.normal(0.0, process.base_velocity_std, bvel.stop - bvel.start)
        w = rng.standard_normal((n, layout.size)) @ C.T
        for k in range(1, n):
            predict_mean(limb.kind_codes, limb.iq, limb.iv, lay, pp, x[k - 1], dt, x[k])
            x[k, :nq] = limb.retract(x[k, :nq], w[k, :nv])
            x[k, nq:] += w[k, nv:]
        out.append(
            Trajectory(
                t.copy(),
                list(limb.joint_names),
                x[:, :nq],
                x[:, nq : nq + nv],
                x[:, nq + nv : nq + 2 * nv],
                x[:, base] if limb.floating else None,
                x[:, bvel] if limb.floating else None,
            )
        )
    return out


def motion_from_csv(path: str | Path, limb: Limb) -> Trajectory:
    """A motion from an estimates or truth CSV: ``time`` [s] and one column per joint [rad].

    Rates and accelerations are the numerical derivatives (``numpy.gradient`` over the
    actual time stamps) of the angles.
    """
    from limbtrack.io import read_estimates_csv, require_file

    path = Path(path)
    rotations = [j.name for j in limb.joints if j.is_rotation]
    if rotations:
        raise LimbtrackError(
            f"a motion file for {', '.join(rotations)} (a ball joint or moving root) is not "
            "supported yet: its rates and accelerations would come from differences of "
            "quaternions, and a floating root's linear acceleration, which every "
            "accelerometer reads, is not in an estimates CSV; use synthetic motions"
        )
    require_file(path, "motion file")
    try:
        cols = read_estimates_csv(path)
    except ValueError as e:
        raise LimbtrackError(f"{path}: not a table of numbers ({e})") from None
    missing = [n for n in ["time", *limb.joint_names] if n not in cols]
    if missing:
        from limbtrack.errors import MissingColumns

        raise MissingColumns(str(path), missing, list(cols))
    t = cols["time"]
    if len(t) < 3 or not np.all(np.diff(t) > 0):
        raise LimbtrackError(f"{path}: needs at least 3 rows with strictly increasing time")
    theta = np.column_stack([cols[n] for n in limb.joint_names])
    dtheta = np.gradient(theta, t, axis=0)
    ddtheta = np.gradient(dtheta, t, axis=0)
    return Trajectory(t, list(limb.joint_names), theta, dtheta, ddtheta)


# ---------------------------------------------------------------------- the search
@dataclass(frozen=True)
class SetBound:
    """The bound of one IMU set.

    Attributes:
        imus: the set's IMU names.
        rms_deg: steady-state bound per joint (RMS after the start) [deg], shape (nv,).
        weak: joints whose bound is above the weak threshold.
        score: RMS over joints of ``rms_deg`` (each capped at 180 deg) [deg]; for a ball or
            floating root its tilt stands for its x, y, z (its heading keeps the start's
            uncertainty whatever the set), in the score and in ``weak``.
        angle_std_deg: the bound per sample [deg], shape (N, nv).
        root_deg: a ball or floating root's (heading, tilt) bound [deg], or None.
        mounting_deg: what the set's unstated mounting directions add to the tracker's
            std per joint [deg], shape (nv,), or None when the set holds none: along them
            (a turn of an IMU about its own hinge; of a chain's IMUs about a ball joint or a
            moving root the joints below can follow) the readings are those of the joints
            moved instead, so no estimator can tell them, and the tracker carries their
            mounting prior (:func:`~limbtrack.mounting.structural_directions`). Not in the
            bound, the score or ``weak``: it is the sites' uncertainty, not the readings'.
    """

    imus: tuple[str, ...]
    rms_deg: np.ndarray
    weak: tuple[str, ...]
    score: float
    angle_std_deg: np.ndarray = field(repr=False)
    root_deg: tuple[float, float] | None = None
    mounting_deg: np.ndarray | None = None

    @property
    def key(self) -> tuple[int, float, int]:
        return (len(self.weak), self.score, len(self.imus))


@dataclass(frozen=True)
class PlanResult:
    """Candidate IMU sets ranked best first, and how they were searched."""

    joint_names: list[str]
    time: np.ndarray
    sets: list[SetBound]
    method: str
    weak_deg: float
    seconds: float
    heading_joints: tuple[str, ...] = ()
    root: str | None = None
    mount_std_deg: float = 0.0
    known_start: bool = False
    smoothed: bool = False

    def lines(self, columns: int = 8) -> list[str]:
        """The table ``limbtrack plan`` prints: the ranked sets, then the bound per joint
        [deg] of the best ``columns`` sets."""
        out = [
            f"search: {self.method}",
            f"IMU sets, best first (weak: bound above {self.weak_deg:g} deg):",
        ]
        for rank, s in enumerate(self.sets, 1):
            weak = ", ".join(s.weak) if s.weak else "none"
            out.append(
                f"  #{rank:<3} {' + '.join(s.imus):<40} score {_fmt(s.score):>7}   weak: {weak}"
            )
        if self.heading_joints:
            out.append(
                "  heading: turning the chain about gravity changes no reading, so "
                + ", ".join(self.heading_joints)
                + " keep the start's uncertainty; give the starting pose (--known-start here,"
                " --initial to track)"
            )
        if self.root:
            out.append(
                f"  heading: turning the limb about gravity changes no reading, so {self.root}'s"
                " heading keeps the start's uncertainty (1 rad) in every set; its x, y, z rows"
                " mix heading and tilt (both shown apart below; weak and score count the tilt)"
            )
        shown = self.sets[:columns]
        names = [*self.joint_names, "score (RMS)", f"{self.root} heading" if self.root else ""]
        width = max(len(n) for n in names)
        what = "a smoother's" if self.smoothed else "a filter's"
        out.append(f"bound per joint [deg] ({what}; steady-state RMS over the motion):")
        out.append(
            f"  {'joint':<{width}}"
            + "".join(f"{'#' + str(r):>8}" for r in range(1, len(shown) + 1))
        )
        for j, name in enumerate(self.joint_names):
            out.append(f"  {name:<{width}}" + "".join(f"{_fmt(s.rms_deg[j]):>8}" for s in shown))
        if self.root:
            for i, what in enumerate(("heading", "tilt")):
                label = f"{self.root} {what}"
                out.append(
                    f"  {label:<{width}}"
                    + "".join(f"{_fmt(s.root_deg[i]) if s.root_deg else '-':>8}" for s in shown)
                )
        out.append(f"  {'score (RMS)':<{width}}" + "".join(f"{_fmt(s.score):>8}" for s in shown))
        out.extend(self._mounting_lines(shown, width))
        return out

    def _mounting_lines(self, shown: Sequence[SetBound], width: int) -> list[str]:
        """The std the unstated mounting turns add, per joint of the shown sets."""
        added = [s.mounting_deg for s in shown]
        if all(m is None for m in added):
            return []
        table = np.array([np.zeros(len(self.joint_names)) if m is None else m for m in added])
        last = (
            "  a hinge's turn is calibrated, a ball joint's or a moving root's is not."
            if self.known_start
            else "  (--known-start here, --initial in track) a hinge's turn is calibrated."
        )
        out = [
            "unstated mounting: a turn of an IMU about its own joint reads as that joint's"
            " angle, so the",
            f"  tracker's std carries its prior ({self.mount_std_deg:.1f} deg) there on top"
            " of the bound; with a stated pose",
            last,
            f"  {'added std [deg]':<{width}}"
            + "".join(f"{'#' + str(r):>8}" for r in range(1, len(shown) + 1)),
        ]
        for j, name in enumerate(self.joint_names):
            if table[:, j].max() > 1e-3:
                out.append(f"  {name:<{width}}" + "".join(f"{v:>8.3f}" for v in table[:, j]))
        return out


def _fmt(value: float) -> str:
    return f">{SCORE_CAP_DEG:.0f}" if value > SCORE_CAP_DEG else f"{value:.3f}"


class _Evaluator:
    """The bound of any subset of a limb's IMUs along fixed motions (Jacobians computed once)."""

    def __init__(
        self,
        limb: Limb,
        motions: Sequence[Trajectory],
        noise: SensorNoise,
        process: ProcessModel,
        gyro_bias: bool,
        known_start: bool | Collection[str] | None,
        weak_deg: float,
        skip_s: float,
        smoothed: bool = False,
    ) -> None:
        from limbtrack.bound import estimator_motions
        from limbtrack.spherical import Charts

        #: the limb as given, and the estimator's model of it, on which the bound runs (a
        #: spherical triple one rotation, bounded as a ball joint)
        self.user, self.user_motions = limb, list(motions)
        self.charts = Charts(limb)
        self.limb = limb = self.charts.est
        self.process, self.gyro_bias = process, gyro_bias
        self.smoothed = smoothed
        self.motions = motions = estimator_motions(self.user, self.user_motions)
        self.white = np.stack([whitened_jacobians(limb, m, noise, gyro_bias) for m in motions])
        self.time = motions[0].time
        if known_start is None or known_start is False or known_start is True:
            known_est = known_start
            stated_user = (
                [j.name for j in self.user.joints if not j.is_rotation] if known_start else []
            )
        else:
            grouped = {n for g in self.user.spherical for n in g.names}
            known_est = [n for n in known_start if n not in grouped]
            stated_user = list(known_start)
        self.known = known_mask(limb, known_est)
        #: the triples whose three starting angles are stated (their start covariance)
        self.stated_groups = [
            i for i, (g, _, _) in enumerate(self.charts.groups) if set(g.names) <= set(stated_user)
        ]
        self.stated_user = stated_user
        # An unknown heading (turning the chain about gravity changes no reading of any set).
        extra = [heading_variance(limb, m, self.known) for m in motions]
        self.heading = None if extra[0] is None else np.mean(extra, axis=0)  # (N, nv)
        #: A rotation root: its heading is the recursion's own (no set sees it).
        self.root = limb.joints[0].name if limb.joints[0].is_rotation else None
        self.weak_deg, self.skip_s = weak_deg, skip_s
        self._cache: dict[tuple[int, ...], SetBound] = {}
        # The mounting directions the tracker holds at their prior (no reading tells them
        # from the joints' values), as it would with these sites and this start.
        from limbtrack.tracker import FilterSettings, Tracker

        stated = {
            j.name: float(self.user_motions[0].q[0, j.idx_q])
            for j in self.user.joints
            if j.nv == 1 and j.name in set(self.stated_user)
        }
        tracker = Tracker(
            self.user, FilterSettings(noise=noise, process=process), initial_pose=stated
        )
        self.stated_estimator = set(tracker.initial_pose)
        self.mount_prior = prior_covariance(1, process or ProcessModel())[:6, :6]

    def __call__(self, imus: tuple[int, ...]) -> SetBound:
        imus = tuple(sorted(imus))
        if imus not in self._cache:
            limb, nv = self.limb, self.limb.nv
            factors = assemble_factors(self.white, imus, nv, limb.floating)
            P0 = start_covariance(
                nv, len(imus), self.process, self.gyro_bias, self.known, limb.floating
            )
            for i in self.stated_groups:
                _, joint, trio = self.charts.groups[i]
                angles = [self.user_motions[0].q[0, j.idx_q] for j in trio]
                b = slice(joint.idx_v, joint.idx_v + 3)
                P0[b, b] = self.charts.angle_covariance(i, angles, np.eye(3) * KNOWN_ANGLE_STD**2)
            block = slice(0, 3) if self.root else None
            variances, blocks = _bound_per_motion(
                limb,
                self.motions,
                factors,
                P0,
                self.process,
                self.gyro_bias,
                len(imus),
                block,
                self.smoothed,
            )
            heading = tilt = None
            if blocks is not None:
                heading, tilt = _heading_and_tilt(limb, self.motions, blocks)
            variances = variances.mean(axis=0)
            if self.heading is not None:
                variances[:, :nv] += self.heading
            names = limb.tangent_names
            bound = Bound(
                self.time,
                list(names),
                [limb.imu_names[i] for i in imus],
                variances,
                heading,
                tilt,
                self.smoothed,
            )
            rms = bound.rms_deg(self.skip_s)
            root = bound.root_rms_deg(self.skip_s)
            scored_names, scored = list(names), rms
            if root is not None:  # the heading is the start's in every set: rank by the tilt
                scored_names = [f"{self.root} tilt", *names[3:]]
                scored = np.concatenate([[root[1]], rms[3:]])
            weak = tuple(n for n, v in zip(scored_names, scored) if v > self.weak_deg)
            score = float(np.sqrt(np.mean(np.minimum(scored, SCORE_CAP_DEG) ** 2)))
            self._cache[imus] = SetBound(
                tuple(bound.imu_names),
                rms,
                weak,
                score,
                bound.angle_std_deg,
                bound.root_rms_deg(self.skip_s),
                self._mounting_deg(imus),
            )
        return self._cache[imus]

    def _mounting_deg(self, imus: tuple[int, ...]) -> np.ndarray | None:
        """What the set's held mounting directions add to the std per tangent coordinate
        [deg] (RMS over the true motions' samples, a rotation's in its chart there); None
        when the set holds none. Along such a direction the readings are those of the
        joints moved by its image (:func:`limbtrack.mounting.joint_image`): the error is
        that image times the direction's prior, whatever the motion."""
        from limbtrack.mounting import held_columns, joint_image, structural_directions

        held = structural_directions(self.limb, self.stated_estimator, imus)
        if not held:
            return None
        n = len(imus)
        prior = np.kron(np.eye(n), self.mount_prior)
        cols = held_columns(prior, held)
        rows = np.linspace(0, len(self.time) - 1, 8).astype(int)
        var = np.mean(
            [
                np.sum(joint_image(self.limb, m.q[r], cols, imus) ** 2, axis=1)
                for m in self.motions
                for r in rows
            ],
            axis=0,
        )
        for joint in self.limb.joints:
            if joint.kind == "floating":  # the root's axes are where its IMU's site puts them
                var[joint.idx_v : joint.idx_v + 3] = 0.0
        return np.degrees(np.sqrt(var))


def plan_placement(
    limb: Limb,
    motions: Trajectory | Sequence[Trajectory],
    noise: SensorNoise | None = None,
    process: ProcessModel | None = None,
    budget: int | None = None,
    weak_deg: float = 2.0,
    known_start: bool | Collection[str] | None = None,
    gyro_bias: bool = True,
    skip_s: float = 1.0,
    smoothed: bool = False,
) -> PlanResult:
    """Rank sets of the limb's IMUs (the candidates) by the bound they give.

    Args:
        limb: the limb with every candidate IMU.
        motions: the motion(s) to evaluate on (several: the bounds are averaged).
        noise, process: sensor noise and process model (defaults: the tracker's).
        budget: number of sites to choose (None: sets of every size).
        weak_deg: a joint whose bound is above this is weak [deg].
        known_start: starting angles given to the tracker (see
            :func:`~limbtrack.bound.joint_angle_bound`).
        gyro_bias: the tracker estimates gyro biases (its default).
        skip_s: the start left out of the steady-state RMS [s].
        smoothed: the bound of a smoother, which sees the whole recording (the CLI's
            ``track`` smooths by default), instead of a filter's
            (:func:`~limbtrack.bound.joint_angle_bound`).

    Returns:
        A :class:`PlanResult`, best set first.
    """
    t0 = time.perf_counter()
    motions = [motions] if isinstance(motions, Trajectory) else list(motions)
    n = len(limb.imus)
    if budget is not None and not 1 <= budget <= n:
        raise LimbtrackError(
            f"--budget {budget} must be between 1 and the number of candidates ({n}: "
            f"{', '.join(limb.imu_names)})"
        )
    if not weak_deg > 0:
        raise LimbtrackError(f"the weak threshold must be positive [deg], got {weak_deg}")
    evaluate = _Evaluator(
        limb,
        motions,
        (noise or SensorNoise()).for_limb(limb),
        process or ProcessModel(),
        gyro_bias,
        known_start,
        weak_deg,
        skip_s,
        smoothed,
    )
    everything = tuple(range(n))
    if budget is None:
        if 2**n - 1 <= MAX_EXHAUSTIVE:
            subsets = [c for k in range(1, n + 1) for c in itertools.combinations(everything, k)]
            method = f"exhaustive: all {len(subsets)} subsets of the {n} candidates"
        else:
            subsets = [everything] + [tuple(i for i in everything if i != j) for j in everything]
            method = (
                f"the full set and each set without one site ({2**n - 1} subsets are more than "
                f"{MAX_EXHAUSTIVE}; give --budget for a search)"
            )
        sets = [evaluate(s) for s in subsets]
    elif math.comb(n, budget) <= MAX_EXHAUSTIVE:
        sets = [evaluate(c) for c in itertools.combinations(everything, budget)]
        method = f"exhaustive: all {len(sets)} sets of {budget} of the {n} candidates"
    else:
        chosen: tuple[int, ...] = ()
        sets = []
        for _ in range(budget):
            best = min(
                (evaluate(chosen + (i,)) for i in everything if i not in chosen),
                key=lambda s: s.key,
            )
            chosen = tuple(limb.imu_names.index(name) for name in best.imus)
            sets.append(best)
        method = (
            f"greedy: {math.comb(n, budget)} sets of {budget} are more than {MAX_EXHAUSTIVE}; "
            "one site added at a time (the best set of each size is listed)"
        )
    sets.sort(key=lambda s: s.key)
    heading: tuple[str, ...] = ()
    if evaluate.heading is not None:
        involved = evaluate.heading.max(axis=0) > 1e-12
        heading = tuple(n for n, inv in zip(evaluate.limb.tangent_joint, involved) if inv)
        heading = tuple(dict.fromkeys(heading))
    return PlanResult(
        list(evaluate.limb.tangent_names),
        motions[0].time,
        sets,
        method,
        weak_deg,
        time.perf_counter() - t0,
        heading,
        evaluate.root,
        math.degrees((process or ProcessModel()).mount_std),
        bool(evaluate.known.any()),
        smoothed,
    )


# ---------------------------------------------------------------------- filter vs bound
@dataclass(frozen=True)
class FilterComparison:
    """The tracker's error against the bound, per tangent coordinate, over Monte-Carlo motions.

    Attributes:
        joint_names: the tangent coordinates (``Limb.tangent_names``: joint names of a
            1-DoF chain, ``J_x, J_y, J_z`` for a rotation).
        rmse_deg: the tracker's RMSE over the motions after the start [deg], shape (nv,).
        rmse_se_deg: its Monte-Carlo standard error (spread across motions) [deg], (nv,).
        bound_deg: the bound over the same samples [deg], shape (nv,).
        restarts: filter restarts summed over the motions.
        restarted: per motion, did the filter restart (diverge) on it, shape (M,).
        error_rad: the tracker's error per motion, ``q_true^-1 q_est`` in the tangent
            (:meth:`~limbtrack.limb.Limb.difference`) [rad], shape (M, N, nv).
        bound: the :class:`~limbtrack.bound.Bound`.
        root_rmse_deg, root_rmse_se_deg, root_bound_deg: for a ball or floating root, its
            (heading, tilt) error: the RMS of the root error's component about gravity and
            of the angle of the rest, with standard errors, and their bounds [deg], (2,)
            each; None otherwise.
    """

    joint_names: list[str]
    rmse_deg: np.ndarray
    rmse_se_deg: np.ndarray
    bound_deg: np.ndarray
    restarts: int
    error_rad: np.ndarray = field(repr=False)
    bound: Bound = field(repr=False)
    restarted: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0, bool))
    root_rmse_deg: np.ndarray | None = None
    root_rmse_se_deg: np.ndarray | None = None
    root_bound_deg: np.ndarray | None = None

    @property
    def ratio(self) -> np.ndarray:
        """RMSE / bound per coordinate."""
        return self.rmse_deg / self.bound_deg

    @property
    def root_ratio(self) -> np.ndarray | None:
        """RMSE / bound of the root's (heading, tilt), or None."""
        if self.root_rmse_deg is None or self.root_bound_deg is None:
            return None
        return self.root_rmse_deg / self.root_bound_deg


def _rmse_deg(mse: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """RMSE and its Monte-Carlo standard error [deg] from per-motion mean squares [rad^2],
    shape (M, ...)."""
    rmse = np.sqrt(mse.mean(axis=0))
    se_mse = mse.std(axis=0, ddof=1) / math.sqrt(len(mse)) if len(mse) > 1 else 0 * rmse
    return np.degrees(rmse), np.degrees(se_mse / (2 * rmse))


def filter_against_bound(
    limb: Limb,
    motions: Sequence[Trajectory],
    noise: SensorNoise,
    process: ProcessModel | None = None,
    known_start: bool = False,
    seed: int = 0,
    skip_s: float = 1.0,
    joint_limits: bool = True,
    exclude_restarted: bool = False,
    smooth: bool = False,
) -> FilterComparison:
    """Track simulated readings of each motion and compare the RMSE with the bound.

    The readings are drawn as the bound assumes: white noise ``noise``, a constant gyro
    bias per IMU axis from the tracker's prior N(0, gyro_bias_std^2), and, with a known
    start, a starting pose of the 1-DoF joints given with the tracker's assumed error
    N(0, KNOWN_ANGLE_STD^2) (rotations start from the readings). The errors are in the
    coordinates of the bound, the estimator's model (a spherical triple one rotation): a
    rotation's is ``q_est q_true^-1`` as a rotation vector in the parent's axes
    (:meth:`~limbtrack.limb.Limb.difference`), for a ball or floating root also split into
    heading and tilt.
    ``exclude_restarted`` leaves the motions on which the filter restarted (diverged) out
    of the RMSE and the bound (unless it restarted on all). ``smooth``: the tracker's
    smoothed estimates against the smoother's bound.
    """
    from limbtrack.tracker import FilterSettings, Tracker

    process = process or ProcessModel()
    # the bound is the tracker's with the sites as given, and the readings are drawn from
    # exact sites: no mounting calibration at the start
    settings = FilterSettings(
        noise=noise, process=process, joint_limits=joint_limits, mounting=False
    )
    from limbtrack.spherical import Charts

    scalar = limb.scalar_mask
    charts = Charts(limb)
    model = charts.est
    errors, restarted = [], []
    for i, motion in enumerate(motions):
        rng = np.random.default_rng(seed + 1000 * i + 17)
        bias = rng.normal(0.0, process.gyro_bias_std, (len(limb.imus), 3))
        rec = imu_readings(limb, motion, noise, seed=seed + 1000 * i + 18, gyro_bias=bias)
        initial = None
        if known_start:
            given = rng.normal(0.0, KNOWN_ANGLE_STD, limb.nv)
            initial = {
                j.name: float(motion.q[0, j.idx_q] + given[j.idx_v])
                for j in limb.joints
                if not j.is_rotation
            }
        tracker = Tracker(limb, settings, initial_pose=initial)
        est = tracker.track(rec, smooth=smooth)
        restarted.append(len(tracker.restarts))
        if scalar.all() and not limb.spherical:
            errors.append(est.q - motion.q)
        else:  # the estimator's coordinates (a spherical triple's rotation: no gimbal lock)
            truth_q, est_q = charts.to_estimator(motion.q)[0], charts.to_estimator(est.q)[0]
            errors.append(np.array([model.difference(t, e) for t, e in zip(truth_q, est_q)]))
    error, restarted_mask = np.array(errors), np.array(restarted) > 0
    ok = (
        ~restarted_mask
        if (exclude_restarted and not restarted_mask.all())
        else np.ones(len(motions), bool)
    )
    kept = [m for m, use in zip(motions, ok) if use]
    bound = joint_angle_bound(limb, kept, noise, process, known_start=known_start, smoothed=smooth)
    keep = motions[0].time >= motions[0].time[0] + skip_s
    rmse, se = _rmse_deg((error[ok][:, keep] ** 2).mean(axis=1))  # per motion (M, nv)
    root_rmse = root_se = root_bound = None
    if model.joints[0].is_rotation:
        u = np.array([root_heading(model, m) for m in kept])  # (M, N, 3)
        e = error[ok][..., :3]
        heading = np.einsum("mni,mni->mn", u, e)
        tilt2 = np.clip((e * e).sum(axis=-1) - heading**2, 0.0, None)
        mse = np.stack([(heading[:, keep] ** 2).mean(axis=1), tilt2[:, keep].mean(axis=1)], 1)
        root_rmse, root_se = _rmse_deg(mse)
        root_bound = np.array(bound.root_rms_deg(skip_s))
    return FilterComparison(
        list(model.tangent_names),
        rmse,
        se,
        bound.rms_deg(skip_s),
        int(sum(restarted)),
        error,
        bound,
        restarted_mask,
        root_rmse,
        root_se,
        root_bound,
    )


# ---------------------------------------------------------------------- figure
def plot_plan(
    result: PlanResult,
    path: str | Path,
    error_rad: np.ndarray | None = None,
    n_sets: int = 3,
    title: str = "",
    error_label: str = "|filter error|",
) -> Path:
    """The bound per joint over time for the best sets, the filter's |error| beside it.

    Args:
        result: from :func:`plan_placement`.
        path: the PNG to write.
        error_rad: the filter's error [rad], shape (N, nv), or None.
        n_sets: how many of the best sets to draw.
        title: figure title (default: says what is drawn).
        error_label: legend of the error curve.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    nv = len(result.joint_names)
    fig, axes = plt.subplots(nv, 1, figsize=(10, 2.0 * nv + 0.8), sharex=True, squeeze=False)
    for j, ax in enumerate(axes[:, 0]):
        if error_rad is not None:
            ax.plot(
                result.time,
                np.degrees(np.abs(error_rad[:, j])),
                color="0.6",
                lw=0.6,
                label=error_label,
            )
        for s in result.sets[:n_sets]:
            ax.plot(
                result.time, s.angle_std_deg[:, j], lw=1.2, label="bound: " + " + ".join(s.imus)
            )
        ax.axhline(result.weak_deg, color="tab:red", ls=":", lw=0.8)
        ax.set_yscale("log")
        ax.set_ylabel(f"{result.joint_names[j]}\n[deg]")
        ax.grid(alpha=0.3)
    axes[0, 0].legend(loc="upper right", fontsize=7)
    axes[-1, 0].set_xlabel("time [s]")
    what = "a smoother's" if result.smoothed else "a filter's"
    fig.suptitle(title or f"posterior Cramér–Rao bound per joint (1-sigma, {what})")
    fig.tight_layout()
    try:
        return save_figure(fig, path, dpi=110)
    finally:
        plt.close(fig)


# ---------------------------------------------------------------------- command line
@dataclass(frozen=True)
class MotionSpec:
    """The motion ``limbtrack plan`` evaluates on.

    Attributes:
        motion: an estimates CSV (``time``, one column per joint [rad]), or None.
        truth: a truth CSV of the same form, or None; the bound is taken along it, and the
            figure shows the filter's error (estimates minus truth with ``motion``, else a
            simulated recording of the best set tracked).
        duration, rate_hz, n_motions, seed, ranges, bandwidth: the synthetic motions (see
            :func:`synthetic_motions`) when neither file is given.
    """

    motion: Path | None = None
    truth: Path | None = None
    duration: float = 20.0
    rate_hz: float = 100.0
    n_motions: int = 4
    seed: int = 0
    ranges: Mapping[str, tuple[float, float]] | None = None
    bandwidth: float | None = None

    def motions(self, limb: Limb) -> list[Trajectory]:
        if self.truth is not None:
            return [motion_from_csv(self.truth, limb)]
        if self.motion is not None:
            return [motion_from_csv(self.motion, limb)]
        return synthetic_motions(
            limb,
            self.duration,
            self.rate_hz,
            self.n_motions,
            self.seed,
            self.ranges,
            self.bandwidth,
        )


def filter_error(
    result: PlanResult,
    limb_args: Mapping[str, object],
    candidates: Mapping[str, str | ImuSite],
    spec: MotionSpec,
    noise: SensorNoise,
    known_start: bool,
    smooth: bool = False,
) -> np.ndarray | None:
    """The tracker's error along the truth for the figure [rad], shape (N, nv), or None.

    Args:
        result: the ranked sets.
        limb_args: the keyword arguments the candidates' :class:`Limb` was built with,
            without ``imus`` (``urdf``, ``joints``, ``reference_pose``, ``gravity``).
        candidates: IMU name -> frame or :class:`~limbtrack.limb.ImuSite`, every candidate.
        spec: the motion; without ``spec.truth`` there is no error to show.
        noise: sensor noise of the simulated recording.
        known_start: the tracker is given the starting pose.
        smooth: the tracker's smoothed estimates (else filtered).
    """
    if spec.truth is None:
        return None
    best = result.sets[0].imus
    limb = Limb(imus={n: candidates[n] for n in best}, **limb_args)  # type: ignore[arg-type]
    truth = motion_from_csv(spec.truth, limb)
    if spec.motion is not None:
        est = motion_from_csv(spec.motion, limb)
        if est.time.shape != truth.time.shape or not np.allclose(est.time, truth.time, atol=1e-6):
            raise LimbtrackError(
                f"{spec.motion} and {spec.truth} must have the same time stamps to compare them"
            )
        return est.theta - truth.theta
    comparison = filter_against_bound(limb, [truth], noise, known_start=known_start, smooth=smooth)
    return comparison.error_rad[0]
