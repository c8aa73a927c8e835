"""Where each IMU sits on its segment: the mounting, calibrated from a stated pose and motion.

A sensor strapped on by hand sits a few degrees and centimetres from the site the model
gives it, and every reading then departs from the model: a 5 deg, 2 cm error costs the
paper's elbow/forearm 4-6 deg of RMSE. The readings of a moving limb that starts in a known
pose say where the sensor is, so by default (:attr:`FilterSettings.mounting` ``"auto"``)
the tracker calibrates the mounting before it tracks, whenever a starting pose is stated
(``initial_pose``, ``--initial``):

1. **Calibrate.** The first :data:`CALIBRATION_WINDOW` seconds are filtered twice: with the
   sites as given, and with each IMU's mounting rotation and offset as states of the
   filter (priors ``ProcessModel.mount_std`` and ``mount_offset_std``).
2. **Judge.** The calibrated mounting is kept only when it holds (:func:`judge`):

   * *significant*: it moved from the sites by more than its own uncertainty says chance
     would (Wald test, chi-square quantile :data:`SIGNIFICANCE` with the free mounting
     directions as degrees of freedom: 67 for 12). On simulated limbs with exact sites the
     statistic is about its degrees of freedom (7.9-28 for 12 or 18), and a mounting
     frozen from such noise made the UR5's wrist confidently wrong (0.75 deg at 25 std);
     a real mounting error stands far above (OpenAXES UR5: 3400-5000; 5 deg and 2 cm on
     the elbow: 1e5). The filter's covariance is only approximate on real data, hence a
     quantile far out in the tail, as the innovation gate's;
   * *explanatory*: it fits the readings better, the window's NIS summed over its samples
     lower than with the sites as given by more than the same quantile (a likelihood
     ratio, the log-determinants left out). Measured: mean NIS 0.31 against 10.7-17.0 for
     a 5 deg, 2 cm error over 12,000 samples; 2.7 against 4.7 on the real OpenAXES UR5
     (5,858 samples), 1.59 against 1.65 with the noise tuned for it (3,759); a simulated
     UR5 with exact sites, large gyro biases and a 10 s recording, 3.33 against 3.36 over
     1,001 samples (30, short of 67), where the Wald statistic alone (71) would have
     frozen a spurious 2.9 deg turn and left its wrist 3 deg off;
   * *material*: some IMU turned more than :data:`MIN_TURN` (2 deg) or moved more than
     :data:`MIN_SHIFT` (1 cm);
   * *plausible*: no IMU turned beyond :data:`FAR_STDS` prior stds (15 deg). A real Xsens
     knee on the skin calibrated to turns of 39-58 deg and offsets of 0.6-0.75 m: the
     mounting was soaking up soft tissue, and the knee tracked with it was worse (its rate
     correlation with the gyros 0.85 -> 0.67, a -33 deg minimum), so it is refused.

     An offset beyond its prior is kept, with a warning: on the OpenAXES UR5 the IMUs'
     offsets calibrate to 0.06-0.4 m (approximate lever arms and a tilted base) and wrist 1
     against its encoder improves from 1.52 / 1.07 deg to 0.74 / 0.48 deg with them.
3. **Hold.** The whole recording is then tracked with the kept mounting fixed, as if the
   sites had been given right (:meth:`Limb.remounted`): a mounting that keeps adapting
   goes on soaking up whatever the model lacks (the same UR5 wrist: 1.24 / 0.55 deg with the
   mounting estimated throughout, against 0.74 / 0.48 held).

The stated pose is trusted (``startup.KNOWN_ANGLE_STD``, 0.6 deg): a turn of an IMU about
its own hinge's axis is told from that joint's angle by the stated starting angle alone.
A starting angle stated 5 deg off therefore reads as a 5 deg turn of the IMU, and the
joint stays 5 deg off (no reading can tell the two apart); such turns beyond
:data:`ABOUT_HINGE_NOTE` are reported, and stating only the joints that are known leaves
them out.

``mounting=True`` (``--calibrate-mounting``) estimates the mounting throughout instead;
``False`` (``--no-calibrate-mounting``) takes the sites as given. Without a stated pose
``"auto"`` takes them as given: a turn of an IMU about its segment's hinge would read as
that joint's angle, which no reading can show, so the angles' std carries the mounting prior
for it (:func:`unknown_turn_std`; the same for the turns of IMUs on a ball joint or a moving
root, which are never calibrated). ``False`` vouches for the sites: nothing is added.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin
from scipy.special import gammaincinv

from limbtrack.errors import FilterDivergence

if TYPE_CHECKING:
    from limbtrack.io import Recording
    from limbtrack.limb import Limb
    from limbtrack.process import ProcessModel
    from limbtrack.tracker import Estimates, Tracker

#: Seconds at the start of a recording that the mounting is calibrated from [s].
CALIBRATION_WINDOW = 120.0
#: Chi-square probability of the Wald test that the mounting moved from the sites.
SIGNIFICANCE = 1 - 1e-9
#: Prior stds beyond which a calibrated mounting is far from its site.
FAR_STDS = 3.0
#: A calibration is held only when some IMU turned more than MIN_TURN [rad] or moved more
#: than MIN_SHIFT [m] along an axis: smaller corrections are within what a short or
#: stressed window gets wrong (a simulated arm on a trunk turning at 2 rad/s from the start,
#: exact sites, 10 s: 0.8 and 1.6 deg turns that passed the other tests and left the
#: forearm 1.6 deg off), and within what the filter's noise absorbs anyway.
MIN_TURN = np.radians(2.0)
MIN_SHIFT = 0.01


def far_from_site(
    names: list[str], rotation: np.ndarray, offset: np.ndarray, process: ProcessModel
) -> tuple[list[str], list[str]]:
    """The IMUs whose mounting is beyond :data:`FAR_STDS` prior stds from its site.

    Args:
        names: the IMUs' names.
        rotation: each IMU's mounting rotation vector [rad], shape (n_imu, 3).
        offset: each IMU's mounting offset [m], shape (n_imu, 3).
        process: the priors (``mount_std`` [rad], ``mount_offset_std`` [m]).

    Returns:
        Those turned too far and those moved too far, each as a phrase ("IMU 'wrist'
        38 deg", "IMU 'wrist' 650 mm"; the largest offset along one axis).
    """
    turned, moved = [], []
    for name, rot, off in zip(names, rotation, offset, strict=True):
        turn, shift = float(np.linalg.norm(rot)), float(np.abs(off).max())
        if turn > FAR_STDS * process.mount_std:
            turned.append(f"IMU {name!r} {np.degrees(turn):.0f} deg")
        if shift > FAR_STDS * process.mount_offset_std:
            moved.append(f"IMU {name!r} {1000 * shift:.0f} mm")
    return turned, moved


@dataclass
class MountingCalibration:
    """A mounting calibrated from the start of a recording, and whether it is kept.

    Attributes:
        imu_names: the IMUs, in the limb's order.
        rotation: each IMU's rotation from its site, a rotation vector in its own axes
            [rad], shape (n_imu, 3).
        offset: each IMU's move from its site, in its parent joint's frame [m], (n_imu, 3).
        window: the seconds calibrated from [s].
        samples: the samples calibrated from.
        wald: the Wald statistic of the move (chi-square, ``dof`` degrees of freedom).
        wald_limit: its :data:`SIGNIFICANCE` quantile.
        dof: the free mounting directions.
        nis_given, nis_calibrated: the window's mean NIS with the sites as given and with
            the calibrated mounting held.
        kept: the calibration holds and the recording is tracked with it.
        reason: why it was kept or not, one clause.
        warnings: what the user should know about a kept calibration (offsets far from the
            sites).
    """

    imu_names: list[str]
    rotation: np.ndarray
    offset: np.ndarray
    window: float
    samples: int = 0
    wald: float = 0.0
    wald_limit: float = 0.0
    dof: int = 0
    nis_given: float = float("nan")
    nis_calibrated: float = float("nan")
    kept: bool = False
    reason: str = ""
    warnings: list[str] = field(default_factory=list)

    def placements(self, limb: Limb) -> dict[str, pin.SE3]:
        """Each IMU's calibrated placement in its parent joint's frame (for
        :meth:`Limb.remounted`): the site's rotation turned by :attr:`rotation` in the
        IMU's axes, its position moved by :attr:`offset`."""
        out = {}
        for k, imu in enumerate(limb.imus):
            T = imu.T_joint_imu
            out[imu.name] = pin.SE3(
                T.rotation @ pin.exp3(self.rotation[k]), T.translation + self.offset[k]
            )
        return out

    def describe(self) -> str:
        """One line for the track summary."""
        moves = ", ".join(
            f"{n} {np.degrees(np.linalg.norm(r)):.1f} deg {1000 * np.linalg.norm(o):.0f} mm"
            for n, r, o in zip(self.imu_names, self.rotation, self.offset, strict=True)
        )
        if self.kept:
            return f"calibrated over the first {self.window:.0f} s and held ({moves})"
        return f"taken as given: calibration over the first {self.window:.0f} s {self.reason}"

    def as_dict(self) -> dict:
        """A JSON-ready record (for ``fit.json``)."""
        return {
            "kept": self.kept,
            "reason": self.reason,
            "window_s": self.window,
            "rotation_deg": {
                n: [float(v) for v in np.degrees(r)]
                for n, r in zip(self.imu_names, self.rotation, strict=True)
            },
            "offset_mm": {
                n: [float(v) for v in 1000 * o]
                for n, o in zip(self.imu_names, self.offset, strict=True)
            },
            "wald": self.wald,
            "wald_limit": self.wald_limit,
            "nis_given": self.nis_given,
            "nis_calibrated": self.nis_calibrated,
        }


def _mean_nis(est: Estimates) -> float:
    nis = est.nis[np.isfinite(est.nis)]
    return float(nis.mean()) if nis.size else float("nan")


def calibrate_mounting(tracker: Tracker, recording: Recording) -> MountingCalibration:
    """Calibrate the mounting of ``tracker``'s IMUs from the start of ``recording`` and
    judge whether it holds (steps 1-2 of the module's description).

    Args:
        tracker: a tracker whose limb has the sites as given and whose starting pose is
            stated; it is not changed.
        recording: the recording (or its first chunk), from its first sample.

    Returns:
        The calibration, :attr:`~MountingCalibration.kept` or not, with the reason.
    """
    t = recording.time
    n = max(2, int(np.searchsorted(t, t[0] + CALIBRATION_WINDOW, side="right")))
    window = recording.slice(0, min(n, len(recording)))
    names = tracker.limb.imu_names
    none = np.zeros((len(names), 3))
    seconds = float(window.time[-1] - window.time[0])
    free = tracker.with_settings(mounting=True, model_check=False)
    free.reports_std = False
    try:
        free.track(window)
    except FilterDivergence as e:
        return MountingCalibration(names, none, none, seconds, reason=f"failed ({e})")
    L, state = free.layout, free.state
    assert state is not None
    rot_idx, off_idx = L.block("mount_rotation"), L.block("mount_offset")
    rotation = state.x[L.mean(rot_idx)].reshape(-1, 3)
    offset = state.x[L.mean(off_idx)].reshape(-1, 3)
    cal = MountingCalibration(names, rotation.copy(), offset.copy(), seconds, len(window))

    def fit() -> tuple[float, float]:
        # the window's mean NIS with the sites as given and with the mounting held, as it
        # would be tracked: the same states (the pass with the mounting as states has more
        # uncertainty in its predictions and so a smaller NIS for the same fit). Run only
        # when the cheaper tests have passed.
        given = tracker.with_settings(mounting=False, model_check=False)
        held = given.given_limb.remounted(cal.placements(given.given_limb))
        try:
            nis_given = _mean_nis(given.track(window))
            rerun = type(tracker)(held, given.settings, tracker.initial_pose)
            nis_held = _mean_nis(rerun.track(window))
        except FilterDivergence:
            return float("nan"), float("nan")
        return nis_given, nis_held

    # the Wald statistic over the directions the prior leaves free (a turn about an
    # unstated hinge is held at zero and is no evidence either way)
    pm = tracker.settings.process
    basis = []
    for k, prior in enumerate(free.mount_rotation_prior()):
        w, v = np.linalg.eigh(prior)
        for j in np.flatnonzero(w > 0.25 * pm.mount_std**2):
            e = np.zeros(L.size)
            e[rot_idx.start + 3 * k : rot_idx.start + 3 * k + 3] = v[:, j]
            basis.append(e)
    for i in range(off_idx.start, off_idx.stop):
        e = np.zeros(L.size)
        e[i] = 1.0
        basis.append(e)
    B = np.array(basis)
    d = B[:, L.mean(rot_idx)] @ rotation.reshape(-1) + B[:, L.mean(off_idx)] @ offset.reshape(-1)
    cal.dof = len(B)
    cal.wald = float(d @ np.linalg.solve(B @ state.P @ B.T, d))
    cal.wald_limit = float(2.0 * gammaincinv(cal.dof / 2.0, SIGNIFICANCE))
    judge(cal, free.restarts, pm, fit)
    if cal.kept:
        cal.warnings += _read_against_the_pose(tracker, cal.rotation)
    return cal


#: A calibrated turn about an IMU's own hinge beyond this is reported [rad].
ABOUT_HINGE_NOTE = np.radians(2.0)


def _read_against_the_pose(tracker: Tracker, rotation: np.ndarray) -> list[str]:
    """Warnings for calibrated turns of an IMU about its own hinge's axis: only the stated
    starting angle tells such a turn from that joint's angle, so a starting angle off by
    that much would leave the joint off by it for the whole recording (measured: a
    forearm pronation stated 5 deg off is then tracked 5.2 deg off at 49 std; 0.18 deg
    without the calibration)."""
    out = []
    limb = tracker.given_limb
    for k, imu in enumerate(limb.imus):
        joint = limb.joints[imu.parent_joint - 1]
        if joint.kind not in ("revolute", "continuous") or joint.name not in tracker.initial_pose:
            continue
        axis = imu.T_joint_imu.rotation.T @ tracker.model.chain.axis[imu.parent_joint]
        turn = float(rotation[k] @ axis)
        if abs(turn) > ABOUT_HINGE_NOTE:
            out.append(
                f"IMU {imu.name!r} calibrated {np.degrees(turn):+.1f} deg about the axis of "
                f"{joint.name!r}, which only the stated starting angle tells from that joint's "
                "angle: if that angle was not known to within a degree, state only the joints "
                "you know (--initial) or pass --no-calibrate-mounting"
            )
    return out


def judge(
    cal: MountingCalibration,
    restarts: list,
    process: ProcessModel,
    fit: Callable[[], tuple[float, float]],
) -> None:
    """Decide whether a calibration is kept (sets ``kept``, ``reason``, ``warnings``).
    ``fit`` gives the window's mean NIS with the sites as given and with the mounting held
    (two more passes): it is called, and ``nis_given`` / ``nis_calibrated`` set, only when
    the other tests pass."""
    turned, moved = far_from_site(cal.imu_names, cal.rotation, cal.offset, process)
    if turned:
        cal.reason = (
            f"turned {', '.join(turned)}: beyond "
            f"{FAR_STDS:.0f} prior stds ({np.degrees(FAR_STDS * process.mount_std):.0f} deg), "
            "so the mounting was absorbing a misfit (soft tissue, a joint that is not a "
            "hinge, a wrong frame) and the sites as given are the better guess"
        )
        cal.warnings.append(
            f"the mounting calibrated from the stated pose {cal.reason}; if the sensors "
            "are rigidly mounted, check each IMU's site and axes (--imu)"
        )
    elif restarts:
        cal.reason = f"restarted the filter ({restarts[0][1]})"
    elif not cal.wald > cal.wald_limit:
        cal.reason = (
            f"found no significant mounting error (Wald {cal.wald:.0f} <= {cal.wald_limit:.0f})"
        )
    elif not (
        np.linalg.norm(cal.rotation, axis=1).max() > MIN_TURN
        or np.abs(cal.offset).max() > MIN_SHIFT
    ):
        cal.reason = (
            f"found no material mounting error (no IMU turned more than "
            f"{np.degrees(MIN_TURN):.0f} deg or moved more than {1000 * MIN_SHIFT:.0f} mm)"
        )
    else:
        cal.nis_given, cal.nis_calibrated = fit()
        gain = cal.samples * (cal.nis_given - cal.nis_calibrated)
        if not gain > cal.wald_limit:
            cal.reason = (
                f"did not fit the readings better enough (mean NIS {cal.nis_calibrated:.2f} "
                f"against {cal.nis_given:.2f} with the sites as given: summed over "
                f"{cal.samples} samples {gain:.0f} lower, needs {cal.wald_limit:.0f})"
            )
            return
        cal.kept = True
        cal.reason = (
            f"fits the readings better (mean NIS {cal.nis_calibrated:.2f} against "
            f"{cal.nis_given:.2f}; Wald {cal.wald:.0f} > {cal.wald_limit:.0f})"
        )
        for phrase in moved:
            cal.warnings.append(
                f"the calibrated mounting moved {phrase} from its site, beyond "
                f"{FAR_STDS:.0f} prior stds ({1000 * FAR_STDS * process.mount_offset_std:.0f} "
                "mm): the site's position, the model's lever arm or the accelerometers' "
                "error was absorbed there; held because it fits the readings better"
            )


# ---------------------------------------------------------------- what no reading can tell
#: The readings' Jacobians for :func:`unknown_turn_std` are taken every this long [s] ...
TURN_STEP = 0.2
#: ... and their information summed over this long a window centred on each row [s].
TURN_WINDOW = 10.0


def held_turns(tracker: Tracker) -> list[tuple[int, np.ndarray]]:
    """The mounting directions ``tracker`` holds at the site because no reading tells them
    from a joint's angle (:meth:`Tracker.mount_rotation_prior`), each as the tangent
    direction of the joint it reads as.

    Returns:
        Per held direction, the IMU's index and the tangent (nv,) that a turn of the IMU by
        1 rad about that direction reads as: for a hinge, +-1 on its angle; for a ball
        joint or a moving root, the turn in the joint's child axes (turned into the
        filter's chart, the parent's axes, row by row in :func:`unknown_turn_std`).
    """
    limb, std = tracker.limb, tracker.settings.process.mount_std
    out = []
    for k, (imu, prior) in enumerate(zip(limb.imus, tracker.mount_rotation_prior())):
        joint = limb.joints[imu.parent_joint - 1]
        R_joint_imu = imu.T_joint_imu.rotation
        w, U = np.linalg.eigh(prior)
        for u in U.T[w < 0.01 * std**2]:
            t = np.zeros(limb.nv)
            if joint.nv == 1:
                axis = tracker.model.chain.axis[imu.parent_joint]
                t[joint.idx_v] = float(u @ (R_joint_imu.T @ axis))
            else:
                t[joint.idx_v : joint.idx_v + 3] = R_joint_imu @ u
            out.append((k, t))
    return out


def unknown_turn_std(tracker: Tracker, estimates: Estimates) -> np.ndarray | None:
    """The std [rad] per row and tangent coordinate (N, nv) that the turns of the IMUs held
    at their sites (:func:`held_turns`) leave in the angles, or None when none is held.

    A turn of an IMU about its own hinge's axis changes its readings exactly as that joint's
    angle does: the filter reads the turn as angle, and neither its covariance nor any
    innovation can show it. Only the prior on the mounting (``ProcessModel.mount_std``)
    says how large it may be, so its effect is carried into the std as a consider
    covariance (Schmidt): with ``H_k`` IMU ``k``'s whitened Jacobian in the angles at the
    estimates (:func:`limbtrack.bound.imu_jacobians`; the rates and accelerations as
    estimated: the gyros and the process model fix them, and a floating root's
    acceleration, free in any one row, averages out over the window), a turn ``e`` of IMU
    ``k`` about a held direction reading as the tangent ``t`` moves the angles that fit
    the readings of a window best by ::

        dq = (sum H^T H)^-1 (sum H_k^T H_k t) e         (sums over the window, all IMUs)
        added variance = mount_std^2 * sum over held directions of dq dq^T (diagonal)

    One IMU alone on a hinge: the joint's angle moves by the whole turn (5.2 deg at the
    default prior); two on the same segment share it; a joint between two IMUs carries
    both. Measured on the real UR5 of OpenAXES without a stated pose (sites as given, lift
    and wrist 1 off by 1.4 / 0.9 deg on circle-100): errors within 2 std went from 59 / 58
    % to 100 / 100 % (added 5.2 / 7.3 deg). With a stated starting pose every hinge's turn
    is calibrated instead; ball joints and a moving root keep theirs. A moving root's own
    orientation carries none: nothing but its IMU's site defines its axes (one IMU on a
    free body is the body), but the joints next to it carry what its IMU's turn does to
    them.
    """
    from limbtrack.bound import chart_rotations as bound_chart_rotations
    from limbtrack.bound import imu_jacobians

    held = held_turns(tracker)
    n = len(estimates)
    if not held or n == 0:
        return None
    limb, nv = tracker.limb, tracker.limb.nv
    step = turn_rows(estimates.time)
    rows = np.arange(0, n, step)
    whiten = 1.0 / np.sqrt(tracker.settings.noise.variances(1))[None, :, None]
    base = estimates.sensors.get("base_accel")
    data = limb.model.createData()
    jacobians = np.full((len(rows), len(limb.imus), 6, nv), np.nan)
    for r, i in enumerate(rows):
        J = imu_jacobians(
            limb,
            estimates.q[i],
            estimates.velocity[i],
            estimates.acceleration[i],
            data,
            None if base is None else base[i, 0],
        )
        jacobians[r] = J[:, :, :nv] * whiten  # the rates and accelerations as estimated
    # a rotation's turn, in its child's axes, is in the chart's parent axes R(q) t
    rot = bound_chart_rotations(limb, estimates.q[rows[0]])
    if rot:
        per_row = []
        for k, tangent in held:
            t_rows = np.tile(tangent, (len(rows), 1))
            for r, i in enumerate(rows):
                for b, R in bound_chart_rotations(limb, estimates.q[i]):
                    t_rows[r, b : b + 3] = R @ tangent[b : b + 3]
            per_row.append((k, t_rows))
        held = per_row
    var = turn_variance(limb, jacobians, held, tracker.settings.process.mount_std)
    return np.sqrt(var[np.minimum(np.arange(n) // step, len(rows) - 1)])


def turn_rows(time: np.ndarray) -> int:
    """Every how many samples of ``time`` [s] :func:`turn_variance` takes a row (about
    ``TURN_STEP`` apart)."""
    n = len(time)
    span = float(time[-1] - time[0]) if n > 1 else 0.0
    return max(1, int(round(TURN_STEP * (n - 1) / span))) if span > 0 else 1


def turn_variance(
    limb: Limb,
    jacobians: np.ndarray,
    held: Sequence[tuple[int, np.ndarray]],
    mount_std: float,
) -> np.ndarray:
    """The variance [rad^2] per row and tangent coordinate, shape (R, nv), that the held
    turns leave in the angles (the equation of :func:`unknown_turn_std`).

    Args:
        limb: the limb (its joints: a floating root's own coordinates carry none).
        jacobians: per row (about ``TURN_STEP`` apart) and IMU, the whitened Jacobian of
            its six readings in the angles, shape (R, n_imu, 6, nv); a row with a
            non-finite entry is left out of the windows.
        held: per held direction, the IMU's index into ``jacobians`` and the tangent (nv,)
            its turn reads as (:func:`held_turns`), or per row (R, nv).
        mount_std: the prior std of the mounting turn [rad].
    """
    nv = jacobians.shape[-1]
    ok = np.isfinite(jacobians).all(axis=(1, 2, 3))
    Jq = np.where(ok[:, None, None, None], jacobians, 0.0)
    info = np.einsum("rkai,rkaj->rij", Jq, Jq)
    moved = np.zeros((len(Jq), nv, len(held)))
    for c, (k, tangent) in enumerate(held):
        t = np.broadcast_to(np.asarray(tangent, dtype=float), (len(Jq), nv))
        moved[:, :, c] = np.einsum("rai,ra->ri", Jq[:, k], np.einsum("raj,rj->ra", Jq[:, k], t))
    half = max(1, int(round(0.5 * TURN_WINDOW / TURN_STEP)))  # rows TURN_STEP apart
    idx = np.arange(len(Jq))
    lo, hi = np.clip(idx - half, 0, len(Jq)), np.clip(idx + half + 1, 0, len(Jq))

    def window(a: np.ndarray) -> np.ndarray:
        c = np.concatenate([np.zeros((1, *a.shape[1:])), np.cumsum(a, axis=0)])
        return c[hi] - c[lo]

    S = np.linalg.pinv(window(info), rcond=1e-9, hermitian=True) @ window(moved)
    var = mount_std**2 * np.einsum("rjc,rjc->rj", S, S)
    for joint in limb.joints:
        if joint.kind == "floating":  # the root's axes are where its IMU's site puts them
            var[:, joint.idx_v : joint.idx_v + 3] = 0.0
    return var
