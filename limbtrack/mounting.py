"""Where each IMU sits on its segment: constant parameters of the recording.

A sensor strapped on by hand sits a few degrees and centimetres from the site the model
gives it. Each IMU's mounting is six constant parameters, ``theta_k = [turn of its axes
(3) [rad], offset of its origin in its joint's frame (3) [m]]``, with the true axes
``R_joint_imu exp(turn)`` and origin ``t_joint_imu + offset``, and a prior N(0, diag(
mount_std^2, mount_offset_std^2)) (``ProcessModel``: 5 deg, 3 cm). They are treated as
parameters, never as an adaptive state:

1. **What no reading can tell** (:func:`structural_directions`): turning an IMU, axes and
   position together, about its own joint (a hinge's axis; any axis for a ball joint or a
   moving root; a shift along a slider's) changes its readings exactly as that joint's
   value does. Unless the joint's starting value is stated, that direction of the mounting
   is left out of the fit and keeps its prior; stated, it is known to the stated accuracy
   (``--initial J=RAD+-SD``) and fitted with the rest.
2. **Fitted** (:func:`calibrate`): the filter runs over the start of the recording with
   the mountings as constant states (no process noise) from their prior; its posterior at
   the end of that span is the maximum a posteriori estimate of the span and its
   covariance (a combination only lever arms tell apart keeps what they tell).
3. **Judged on readings it was not fitted on**: the filter, mountings held, runs on from
   the start over the span after the fitted one, once with the sites as given and once
   with the fitted mounting; the fit is kept only when the readings of the span it never
   saw are more likely with it (their summed negative log-likelihood lower). Otherwise the
   sites as given are tracked: with the fit's covariance when they lie within it (the
   readings then say the sites are right to that accuracy: a simulation's exact sites),
   with the prior when they do not (a fit that moved far and predicts no better absorbed
   what the model lacks: soft tissue, a joint that is not quite a hinge, clipped samples).
4. **Separable or not**: in the prior's metric, the directions of the posterior whose
   variance the readings reduced by less than half (:data:`SEPARATED`) are not told by
   them; there the estimate is set back to the site and the variance to the prior, and
   :meth:`MountingEstimate.unseparated` says which they are.
5. **Carried**: the recording is tracked with the mounting held at the estimate (or the
   sites), and its covariance carried into every angle's std by the filter itself
   (:data:`limbtrack.ukf.Consider`: the error's sensitivity to the mounting propagated
   with it, forward and back through the smoother), never added afterwards.

Without a stated pose a turn about a hinge is thus carried at its prior (5 deg in the
joint's std); with one, at the accuracy the pose is stated to (``--initial J=RAD+-SD``).
``FilterSettings(mounting=False)`` vouches for the sites (a simulation, a machined rig):
nothing is fitted or carried; ``mounting=True`` keeps the fit without the judgement.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from limbtrack.errors import LimbtrackError

if TYPE_CHECKING:
    from limbtrack.io import Recording
    from limbtrack.limb import Limb
    from limbtrack.process import ProcessModel
    from limbtrack.tracker import Tracker

#: Seconds from the start the mounting is fitted on, and judged on after it; a recording
#: shorter than 2 x MIN_SPAN is tracked with the sites as given (and their prior).
FIT_SPAN = 60.0
CHECK_SPAN = 60.0
MIN_SPAN = 2.0
#: A direction of the mounting is told by the readings when they reduce its variance below
#: this fraction of the prior's.
SEPARATED = 0.5
#: The fraction of the prior the fit gives the directions no reading can tell (they are
#: held, and carried at the prior afterwards).
HELD_SLIVER = 1e-6
#: Seconds from the start the apparent starting angles are taken over, to tell the
#: structural directions a stated start fixes (:func:`fix_from_stated_start`).
START_SPAN = 5.0
#: Directions whose posterior variance is below this fraction of the prior's are not
#: carried in the std (they add nothing a reader can see), to keep the filter's work small.
NEGLIGIBLE = 1e-4


def prior_covariance(n_imu: int, process: ProcessModel) -> np.ndarray:
    """The mounting's prior covariance (6 n_imu, 6 n_imu): per IMU its turn (3) [rad^2]
    then its offset (3) [m^2], independent."""
    per = np.concatenate(
        [np.full(3, process.mount_std**2), np.full(3, process.mount_offset_std**2)]
    )
    return np.diag(np.tile(per, n_imu))


@dataclass
class MountingEstimate:
    """The IMUs' mountings as the recording is tracked with them.

    A mounting error is ``delta = sum_h psi_h g_h + delta_free``: along each direction no
    reading tells from a joint's value (:attr:`held`, :func:`structural_directions`) by
    ``psi_h``, at its prior, and the rest, independent of it (:func:`split_prior`), with
    the covariance :attr:`free` the readings left it.

    Attributes:
        imu_names: the IMUs, in the limb's order.
        value: per IMU [turn (3) [rad], offset (3) [m]], shape (n_imu, 6): where each IMU
            is taken to sit, relative to its site as given.
        free: the covariance (6 n_imu, 6 n_imu) [rad^2, m^2] of the error's part off the
            held directions.
        prior: the prior covariance it started from (same shape).
        kept: the fitted mounting is used (else the sites as given, with the prior).
        reason: why, one clause.
        fit_s, check_s: (start, end) [s] of the spans fitted on and judged on (None when
            there was no fit).
        nll_given, nll_fitted: the judged span's summed negative log-likelihood with the
            sites as given and with the fit (NaN when there was no judgement).
        samples: samples fitted on.
        held: the directions no reading tells from the joints' values
            (:func:`structural_directions`), at the sites as given.
        stated: the joints whose starting value was stated.
        held_cov: the covariance (h, h) of the held part in its whitened coordinates
            (:func:`held_columns`): the identity (the prior) unless a stated start told
            them (:func:`fix_from_stated_start`).
        fitted: the fit was kept (else the sites as given, turned by what a stated start
            told when :attr:`kept`).
    """

    imu_names: list[str]
    value: np.ndarray
    free: np.ndarray
    prior: np.ndarray
    kept: bool = False
    reason: str = ""
    fit_s: tuple[float, float] | None = None
    check_s: tuple[float, float] | None = None
    nll_given: float = float("nan")
    nll_fitted: float = float("nan")
    samples: int = 0
    notes: list[str] = field(default_factory=list)
    held: list[Direction] = field(default_factory=list)
    stated: set[str] = field(default_factory=set)
    held_cov: np.ndarray | None = None
    fitted: bool = False

    @property
    def covariance(self) -> np.ndarray:
        """The covariance (6 n_imu, 6 n_imu) of the mounting's error: the free part and
        the held directions' (their prior, or what a stated start left)."""
        H = self._held_factor(self.held)
        return _symmetric(self.free + H @ H.T)

    def _held_factor(self, directions: list[Direction]) -> np.ndarray:
        """Columns (6n, h) whose outer product is the held part's covariance."""
        H = held_columns(self.prior, directions)
        if self.held_cov is None or self.held_cov.shape != (H.shape[1], H.shape[1]):
            return H
        w, V = np.linalg.eigh(self.held_cov)
        return H @ (V * np.sqrt(np.clip(w, 0.0, None)))

    @property
    def std(self) -> np.ndarray:
        """1-sigma of each IMU's [turn (3) [rad], offset (3) [m]], shape (n_imu, 6)."""
        return np.sqrt(np.clip(np.diag(self.covariance), 0, None)).reshape(-1, 6)

    def placements(self, limb: Limb) -> dict[str, pin.SE3]:
        """Each IMU's placement in its joint's frame at :attr:`value`."""
        out = {}
        for k, imu in enumerate(limb.imus):
            T = imu.T_joint_imu
            turn, offset = self.value[k, :3], self.value[k, 3:]
            out[imu.name] = pin.SE3(T.rotation @ pin.exp3(turn), T.translation + offset)
        return out

    def consider_map(self, limb: Limb | None = None) -> np.ndarray:
        """G (n_imu, 6, p) with ``G G^T`` the covariance: what :data:`limbtrack.ukf.Consider`
        carries. Its columns are the free part's whitened factor (directions below
        :data:`NEGLIGIBLE` of the prior left out), then the held part's (one per held
        direction), taken at ``limb``'s placements when given (a turn about a hinge moves
        the IMU's origin about the hinge's axis from where it now sits): separate, so that
        what the readings tell of the free part never informs a held one."""
        n = len(self.imu_names)
        scale = np.sqrt(np.diag(self.prior))
        w, V = np.linalg.eigh(_symmetric(self.free) / np.outer(scale, scale))
        keep = w > NEGLIGIBLE
        free = (V[:, keep] * np.sqrt(w[keep])) * scale[:, None]  # (6n, p_free)
        held = self.held if limb is None else structural_directions(limb, set())
        F = np.concatenate([free, self._held_factor(held)], axis=1)
        return np.ascontiguousarray(F.reshape(n, 6, -1))

    def unseparated(self) -> list[str]:
        """What the readings did not tell: the turns of IMUs about their own joint, which
        read as that joint's value (unless its starting value is stated), then per IMU the
        turns and offsets (as axes in the IMU's own frame) whose variance the readings
        reduced by less than half."""
        out = [d.describe() for d in self.held]
        out = list(dict.fromkeys(out))
        scale = np.sqrt(np.diag(self.prior))
        free_prior = split_prior(self.prior, self.held)[0]
        for k, name in enumerate(self.imu_names):
            b = slice(6 * k, 6 * k + 6)
            C = self.free[b, b] / np.outer(scale[b], scale[b])
            C0 = free_prior[b, b] / np.outer(scale[b], scale[b])
            w, V = np.linalg.eigh(_symmetric(C))
            for lam, v in zip(w, V.T):
                prior_along = float(v @ C0 @ v)
                if prior_along < 0.5 or lam < SEPARATED * prior_along:
                    continue  # a held direction, or told
                part = "turn" if np.linalg.norm(v[:3]) >= np.linalg.norm(v[3:]) else "offset"
                axis = v[:3] if part == "turn" else v[3:]
                axis = axis / np.linalg.norm(axis) * np.sign(axis[np.argmax(np.abs(axis))])
                out.append(f"IMU {name!r} {part} about/along ({_axis(axis)})")
        return out

    def describe(self) -> str:
        """One line for the track summary."""
        if not self.fitted:
            return f"sites as given: {self.reason}"
        moves = ", ".join(
            f"{n} {np.degrees(np.linalg.norm(v[:3])):.1f} deg {1000 * np.linalg.norm(v[3:]):.0f} mm"
            for n, v in zip(self.imu_names, self.value)
        )
        return f"fitted ({moves}): {self.reason}"

    def as_dict(self) -> dict:
        """A JSON-ready record (for ``fit.json``)."""
        std = self.std
        names = self.imu_names
        return {
            "kept": self.kept,
            "reason": self.reason,
            "fit_s": self.fit_s,
            "check_s": self.check_s,
            "nll_given": self.nll_given,
            "nll_fitted": self.nll_fitted,
            "turn_deg": {
                n: [float(v) for v in np.degrees(x[:3])] for n, x in zip(names, self.value)
            },
            "turn_std_deg": {n: [float(v) for v in np.degrees(s[:3])] for n, s in zip(names, std)},
            "offset_mm": {n: [float(v) for v in 1000 * x[3:]] for n, x in zip(names, self.value)},
            "offset_std_mm": {n: [float(v) for v in 1000 * s[3:]] for n, s in zip(names, std)},
            "not_told_by_the_readings": self.unseparated(),
        }


@dataclass(frozen=True)
class Direction:
    """A direction of the mountings that no reading tells from the joints' values.

    Attributes:
        g: the mounting change per unit (6 n_imu,): per IMU [turn (3) [rad], offset (3)
            [m]], as :class:`MountingEstimate`'s value.
        joints: the joints it reads as (their names, in the limb's order).
        imus: the IMUs it moves.
    """

    g: np.ndarray
    joints: tuple[str, ...]
    imus: tuple[str, ...]

    def describe(self) -> str:
        """One clause: which IMUs turn, read as which joints."""
        who = " and ".join(repr(n) for n in self.imus)
        return f"IMU {who} turned as {', '.join(repr(j) for j in self.joints)} (reads as its angle)"


#: Random configurations (besides the reference) the structural directions must hold at.
STRUCTURAL_CONFIGS = 4
#: Singular values below this (relative to the largest) span a null space.
NULL_TOL = 1e-8


def pose_jacobians(
    limb: Limb, q: np.ndarray, imus: Sequence[int] | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """How every IMU's pose in the world moves at configuration q (nq,).

    Rows: per IMU its origin's displacement [m] then its axes' turn [rad], world axes (6
    n_imu). Returns (J_q (6n, nv): per unit of the filter's tangent (a rotation's error in
    its parent's axes), J_m (6n, 6n): per unit of the mountings [turn in the IMU's axes,
    offset in its joint's frame], J_g (6n, 4 (+3)): per unit of what no reading sees of the
    world (a turn about gravity through the origin, a shift; a floating root's position,
    which is not estimated)). ``imus``: only these IMUs (their rows and mountings), in
    this order."""
    from limbtrack.bound import chart_rotations, tangent_columns

    model, data = limb.model, limb.model.createData()
    q_pin = limb.configuration(q)
    pin.computeJointJacobians(model, data, q_pin)
    pin.updateFramePlacements(model, data)
    cols, base = tangent_columns(limb)
    chosen = [limb.imus[k] for k in (range(len(limb.imus)) if imus is None else imus)]
    n = len(chosen)
    Jq = np.zeros((6 * n, limb.nv))
    Jm = np.zeros((6 * n, 6 * n))
    Jg = np.zeros((6 * n, 4 + len(base)))
    up = -limb.gravity_world / np.linalg.norm(limb.gravity_world)
    for k, imu in enumerate(chosen):
        # (6, model.nv); Pinocchio hands a one-column Jacobian back flat
        J = pin.getFrameJacobian(model, data, imu.frame_id, pin.LOCAL_WORLD_ALIGNED)
        J = np.asarray(J).reshape(6, model.nv)
        r = slice(6 * k, 6 * k + 6)
        Jq[r] = J[:, cols]
        T = data.oMf[imu.frame_id]
        R_wj = data.oMi[imu.parent_joint].rotation
        Jm[6 * k + 3 : 6 * k + 6, 6 * k : 6 * k + 3] = T.rotation  # a turn in the IMU's axes
        Jm[6 * k : 6 * k + 3, 6 * k + 3 : 6 * k + 6] = R_wj  # an offset in the joint's frame
        Jg[6 * k : 6 * k + 3, 0] = np.cross(up, T.translation)
        Jg[6 * k + 3 : 6 * k + 6, 0] = up
        Jg[6 * k : 6 * k + 3, 1:4] = np.eye(3)
        if len(base):
            Jg[r, 4:] = J[:, base]
    for b, R in chart_rotations(limb, q):
        Jq[:, b : b + 3] = Jq[:, b : b + 3] @ R.T
    return Jq, Jm, Jg


def joint_image(
    limb: Limb, q: np.ndarray, G: np.ndarray, imus: Sequence[int] | None = None
) -> np.ndarray:
    """The joints' change (nv, p) that moves every IMU (of ``imus``) as the mounting
    changes G (6n, p) do, at q: least squares ``J_q D + J_g W = J_m G`` (exact along a
    structural direction)."""
    Jq, Jm, Jg = pose_jacobians(limb, q, imus)
    A = np.concatenate([Jq, Jg], axis=1)
    sol = np.linalg.lstsq(A, Jm @ G, rcond=None)[0]
    return sol[: limb.nv]


def structural_basis(limb: Limb, imus: Sequence[int] | None = None) -> np.ndarray:
    """An orthonormal basis (6n, r) of the mounting changes that some change of the joints
    (and of what no reading sees of the world) matches at every configuration, the IMUs'
    poses unchanged: a turn of an IMU about its own hinge, of a chain's IMUs about a ball
    joint or a moving root that the joints below can follow, a shift along a slider.

    Found numerically, as the null space of the stacked pose Jacobians at the reference and
    at :data:`STRUCTURAL_CONFIGS` random configurations (fixed seed): exact where the
    geometry makes it so, whatever the chain. ``imus``: a set of the limb's IMUs alone."""
    rng = np.random.default_rng(0)
    qs = [limb.reference()] + [limb.random_configuration(rng) for _ in range(STRUCTURAL_CONFIGS)]
    n6 = 6 * (len(limb.imus) if imus is None else len(imus))
    blocks = [pose_jacobians(limb, q, imus) for q in qs]
    # per configuration: the joints' change and a floating root's position (its linear
    # acceleration is a state: any trajectory of it is read alike); shared by all: the
    # world's turn about gravity and shift (a constant one is read alike), and the mounting
    nq_, ng = blocks[0][0].shape[1], blocks[0][2].shape[1]
    per = nq_ + ng - 4
    shared = per * len(qs)
    A = np.zeros((n6 * len(qs), shared + 4 + n6))
    for i, (Jq, Jm, Jg) in enumerate(blocks):
        rows = slice(n6 * i, n6 * (i + 1))
        A[rows, per * i : per * i + nq_] = Jq
        A[rows, per * i + nq_ : per * (i + 1)] = Jg[:, 4:]
        A[rows, shared : shared + 4] = Jg[:, :4]
        A[rows, shared + 4 :] = -Jm
    _, sv, Vt = np.linalg.svd(A)
    sv = np.r_[sv, np.zeros(A.shape[1] - len(sv))]
    null = Vt[sv <= NULL_TOL * max(sv[0], 1e-300)].T
    M = null[shared + 4 :]
    if M.size == 0:
        return np.zeros((n6, 0))
    U, s, _ = np.linalg.svd(M, full_matrices=False)
    return U[:, s > 1e-6]


def structural_directions(
    limb: Limb, stated: set[str], imus: Sequence[int] | None = None
) -> list[Direction]:
    """The mounting directions no reading tells from the joints' values and no stated
    starting value fixes.

    Along :func:`structural_basis` the readings are those of the joints moved instead;
    a direction that moves a joint whose starting value is stated is told by that (to the
    accuracy stated) and is fitted with the rest, the others are held at their prior. Each
    held direction is returned with the joints it reads as (at the reference) and the IMUs
    it moves.

    Args:
        limb: the estimator's limb, its IMUs where they are taken to sit.
        stated: the joints whose starting value is stated.
        imus: a set of the limb's IMUs alone (default all); the directions' ``g`` are then
            over those IMUs, in this order.
    """
    S = structural_basis(limb, imus)
    if S.shape[1] == 0:
        return []
    D = joint_image(limb, limb.reference(), S, imus)
    rows = [i for j in limb.joints if j.name in stated for i in range(j.idx_v, j.idx_v + j.nv)]
    if rows:
        _, s, Vt = np.linalg.svd(D[rows], full_matrices=True)
        s = np.r_[s, np.zeros(Vt.shape[0] - len(s))]
        keep = Vt[s <= 1e-6 * max(1.0, s[0])].T
        S, D = S @ keep, D @ keep
    if S.shape[1] == 0:
        return []
    # one direction per joint where they can be told apart: a basis in which each reads as
    # few joints as it can (reduced row echelon of the joint image)
    S, D = _by_joint(S, D)
    out = []
    names = [limb.imus[k].name for k in (range(len(limb.imus)) if imus is None else imus)]
    for c in range(S.shape[1]):
        d, g = D[:, c], S[:, c]
        big = np.abs(d) > 0.3 * np.abs(d).max()
        joints = tuple(j.name for j in limb.joints if big[j.idx_v : j.idx_v + j.nv].any())
        per_imu = np.linalg.norm(g.reshape(-1, 6), axis=1)
        imus = tuple(n for n, w in zip(names, per_imu) if w > 0.3 * per_imu.max())
        out.append(Direction(g, joints, imus))
    return out


def _by_joint(S: np.ndarray, D: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """S (6n, r) and its joint image D (nv, r) recombined (S T, D T) so that D is in
    reduced row echelon form: the first direction moves the first joint it can, and so on."""
    r = S.shape[1]
    T = np.eye(r)
    Dw = D.copy()
    row = 0
    for col in range(r):
        while row < Dw.shape[0] and np.all(np.abs(Dw[row, col:]) < 1e-9):
            row += 1
        if row >= Dw.shape[0]:
            break
        piv = col + int(np.argmax(np.abs(Dw[row, col:])))
        Dw[:, [col, piv]] = Dw[:, [piv, col]]
        T[:, [col, piv]] = T[:, [piv, col]]
        scale = Dw[row, col]
        Dw[:, col] /= scale
        T[:, col] /= scale
        for c in range(r):
            if c != col:
                f = Dw[row, c]
                Dw[:, c] -= f * Dw[:, col]
                T[:, c] -= f * T[:, col]
        row += 1
    return S @ T, D @ T


def split_prior(prior: np.ndarray, directions: list[Direction]) -> tuple[np.ndarray, np.ndarray]:
    """The prior (6n, 6n) of a mounting error, ``delta = G psi + delta_free`` (G the held
    directions as columns), split into the covariance of the free part and of the held
    part, the two independent: ``psi = (G^T C^-1 G)^-1 G^T C^-1 delta`` (C the prior),
    ``held = G (G^T C^-1 G)^-1 G^T``, ``free = prior - held``."""
    if not directions:
        return _symmetric(prior.copy()), np.zeros_like(prior)
    G = np.column_stack([d.g for d in directions])
    Ci = np.linalg.inv(prior)
    held = G @ np.linalg.solve(G.T @ Ci @ G, G.T)
    return _symmetric(prior - held), _symmetric(held)


def held_columns(prior: np.ndarray, directions: list[Direction]) -> np.ndarray:
    """Columns (6n, h) whose outer product is the held part of the prior, one per
    direction: ``G (G^T C^-1 G)^-1/2``."""
    if not directions:
        return np.zeros((prior.shape[0], 0))
    G = np.column_stack([d.g for d in directions])
    w, V = np.linalg.eigh(G.T @ np.linalg.solve(prior, G))
    return G @ (V / np.sqrt(w)) @ V.T


def _symmetric(A: np.ndarray) -> np.ndarray:
    return 0.5 * (A + A.T)


def _axis(v: np.ndarray) -> str:
    return ", ".join(f"{c:+.2f}" for c in v)


def as_given(
    names: list[str],
    process: ProcessModel,
    reason: str,
    held: list[Direction] | None = None,
    stated: set[str] | None = None,
) -> MountingEstimate:
    """The sites as given, carried at their prior."""
    prior = prior_covariance(len(names), process)
    held = held or []
    return MountingEstimate(
        names,
        np.zeros((len(names), 6)),
        split_prior(prior, held)[0],
        prior,
        False,
        reason,
        held=held,
        stated=set(stated or ()),
    )


def start_sensitivity(limb: Limb, prior: np.ndarray, G: np.ndarray, q: np.ndarray) -> np.ndarray:
    """The start's sensitivity (nv, p) to the considered mountings (whitened as G (n_imu,
    6, p)) along the directions no reading tells from the joints' values, held or fitted:
    the filter, tracking with the mountings' estimate, reads what is left of such a turn as
    the joints moved by as much (:func:`joint_image` at the start's configuration q), so
    their error starts at minus that. ``prior`` (6n, 6n) is the metric the consider
    columns' structural part is taken in."""
    S = structural_basis(limb)
    G = G.reshape(-1, G.shape[2])
    if S.shape[1] == 0 or G.shape[1] == 0:
        return np.zeros((limb.nv, G.shape[1]))
    Ci_S = np.linalg.solve(prior, S)
    psi = np.linalg.solve(S.T @ Ci_S, Ci_S.T @ G)  # (r, p): G's part along S
    return -joint_image(limb, q, S @ psi)


def _fit(
    tracker: Tracker, recording: Recording, prior: np.ndarray, passes: int = 2
) -> tuple[np.ndarray, np.ndarray, int]:
    """The mounting's posterior (n_imu, 6), (6n, 6n) from the filter with the mountings as
    constant states from ``prior`` (6n, 6n) over ``recording`` (from its start).

    A filter linearises where its estimate is: a mounting a few sigma off is first seen
    through the wrong lever arms and axes. Each further pass runs again from the last
    estimate (the IMUs placed there, the states' prior N(0, prior) about it) and moves the
    prior back to the sites, in information form: with the pass's posterior (m, C) about
    the last estimate v, the data's information is ``C^-1 - prior^-1`` and the posterior
    about the sites ``C (C^-1 (v + m) - prior^-1 v)``, C unchanged."""
    n = len(tracker.limb.imus)
    given = tracker.given_limb
    value = np.zeros((n, 6))
    C = prior
    Pinv = np.linalg.inv(prior)
    for k in range(passes):
        run = tracker.with_settings(mounting="states")
        if k:
            moved = MountingEstimate(list(tracker.limb.imu_names), value, prior, prior)
            run.given_limb = given.remounted(moved.placements(given))
            run._use_limb(run.given_limb)
        run.reports_std = False
        run.mount_prior = prior
        run.track(recording)
        L, state = run.layout, run.state
        assert state is not None
        rot, off = L.block("mount_rotation"), L.block("mount_offset")
        m = np.concatenate(
            [state.x[L.mean(rot)].reshape(n, 3), state.x[L.mean(off)].reshape(n, 3)], axis=1
        )
        idx = np.concatenate(
            [
                np.r_[
                    rot.start + 3 * i : rot.start + 3 * i + 3,
                    off.start + 3 * i : off.start + 3 * i + 3,
                ]
                for i in range(n)
            ]
        )
        C = _symmetric(state.P[np.ix_(idx, idx)])
        v = value.reshape(-1)
        total = v + m.reshape(-1)
        value = (C @ (np.linalg.solve(C, total) - Pinv @ v)).reshape(n, 6)
    return value, C, len(recording)


def _split_scale(
    tracker: Tracker, after: Recording, prior: np.ndarray, value: np.ndarray, C: np.ndarray
) -> float:
    """How much larger the fit's covariance is than the filter says, from a second fit on
    the span after it (independent readings): ``d^T (C + C_b)^-1 d / dof`` for the two fits'
    difference d, over the directions both tell (at least 1; 1 when the span is too short
    or its fit fails). A filter's posterior of constants is only as right as its
    linearisation and its process model; two fits on separate readings show by how much."""
    if len(after) < 4 or after.time[-1] - after.time[0] < MIN_SPAN:
        return 1.0
    try:
        # the span starts mid-motion: no stated pose there
        from limbtrack.tracker import Tracker as _Tracker

        free = _Tracker(tracker.user_limb, tracker.settings, {})
        if tracker.given_limb is not free.given_limb:
            free.given_limb = tracker.given_limb
            free._use_limb(tracker.given_limb)
        value_b, C_b, _ = _fit(free, after, prior)
    except LimbtrackError:
        return 1.0
    scale = np.sqrt(np.diag(prior))
    S = _symmetric((C + C_b) / np.outer(scale, scale))
    w, V = np.linalg.eigh(S)
    told = w < SEPARATED
    if not told.any():
        return 1.0
    d = ((value - value_b).reshape(-1) / scale) @ V[:, told]
    return max(1.0, float(np.mean(d**2 / w[told])))


def _held_out_nll(tracker: Tracker, limb: Limb, recording: Recording, start: float) -> float:
    """The summed negative log-likelihood of the readings from ``start`` [s] on, the
    recording tracked from its beginning with the mountings of ``limb`` held and exact."""
    held = tracker.with_settings(mounting=False)
    held.reports_std = False
    held.given_limb = limb
    held._use_limb(limb)
    est = held._process_chunk(recording)
    return float(np.sum(est.nll[recording.time >= start]))


def _project(
    value: np.ndarray, C: np.ndarray, prior: np.ndarray, free_prior: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The estimate and the free part's covariance with every direction the readings did
    not separate (variance above :data:`SEPARATED` of the prior's, in its metric) set back
    to the site and to the free prior; the held directions (variance near zero in the fit)
    are left as they are."""
    scale = np.sqrt(np.diag(prior))
    Ct = _symmetric(C / np.outer(scale, scale))
    w, V = np.linalg.eigh(Ct)
    xt = (value.reshape(-1) / scale) @ V  # coordinates along the directions
    F0 = _symmetric(free_prior / np.outer(scale, scale))
    prior_along = np.einsum("ij,ik,kj->j", V, F0, V)
    told = w < SEPARATED * np.maximum(prior_along, 1e-300)
    xt[~told] = 0.0
    w = np.where(told, w, prior_along)
    x = (V @ xt) * scale
    Cn = (V * w) @ V.T * np.outer(scale, scale)
    return x.reshape(value.shape), _symmetric(Cn)


def _distance(value: np.ndarray, C: np.ndarray, prior: np.ndarray) -> tuple[float, int]:
    """The sites' squared Mahalanobis distance from the fit (value, C), over the directions
    the readings told (variance below :data:`SEPARATED` of the prior's), and their number."""
    scale = np.sqrt(np.diag(prior))
    w, V = np.linalg.eigh(_symmetric(C / np.outer(scale, scale)))
    told = w < SEPARATED
    xt = (value.reshape(-1) / scale) @ V[:, told]
    return float(np.sum(xt**2 / np.maximum(w[told], 1e-300))), int(told.sum())


def _prior_distance(
    value: np.ndarray, prior: np.ndarray, held: list[Direction]
) -> tuple[float, int]:
    """The fit's squared Mahalanobis distance from the sites in the prior's metric, and its
    degrees of freedom (the directions fitted: all but the held)."""
    x = value.reshape(-1)
    return float(x @ np.linalg.solve(prior, x)), max(1, len(x) - len(held))


def _chi2(dof: int, p: float = 0.99) -> float:
    """The chi-square quantile ``p`` with ``dof`` degrees of freedom."""
    from scipy.special import gammaincinv

    return float(2.0 * gammaincinv(0.5 * dof, p)) if dof else math.inf


def calibrate(tracker: Tracker, recording: Recording) -> MountingEstimate:
    """Fit each IMU's mounting at the start of ``recording``, judge it on the span after,
    fix what a stated start fixes, and return the mounting to track with (steps 1-4 of the
    module's description).

    Args:
        tracker: a tracker whose limb has the sites as given; it is not changed.
        recording: the recording (or its first chunk), from its first sample.
    """
    return fix_from_stated_start(tracker, recording, _fitted_or_given(tracker, recording))


def _fitted_or_given(tracker: Tracker, recording: Recording) -> MountingEstimate:
    """Steps 1-3: the fit of every direction the readings can tell, judged (the structural
    directions held at their prior)."""
    names = list(tracker.limb.imu_names)
    process = tracker.settings.process
    prior = prior_covariance(len(names), process)
    stated = set(tracker.initial_pose)
    held = structural_directions(tracker.given_limb, set())
    free_prior, held_prior = split_prior(prior, held)
    t = recording.time
    if len(t) < 4 or t[-1] - t[0] < 2 * MIN_SPAN:
        return as_given(
            names, process, f"the recording is shorter than {2 * MIN_SPAN:g} s", held, stated
        )
    duration = float(t[-1] - t[0])
    fit_end = float(t[0] + min(FIT_SPAN, 0.5 * duration))
    check_end = float(min(fit_end + CHECK_SPAN, t[-1]))
    n_fit = int(np.searchsorted(t, fit_end, side="right"))
    n_all = int(np.searchsorted(t, check_end, side="right"))
    try:
        # (a sliver of the held part keeps the filter's covariance positive definite)
        fit_prior = free_prior + HELD_SLIVER * held_prior
        value, C, samples = _fit(tracker, recording.slice(0, n_fit), fit_prior)
        C = _symmetric(C - HELD_SLIVER * held_prior)  # the free part's posterior
        scale = _split_scale(tracker, recording.slice(n_fit, n_all), fit_prior, value, C)
        C = C * scale
    except LimbtrackError as e:
        return as_given(names, process, f"the fit failed ({e})", held, stated)
    value, C = _project(value, C, prior, free_prior)
    fitted = MountingEstimate(
        names, value, C, prior, True, "", (float(t[0]), fit_end),
        (fit_end, check_end), samples=samples, held=held, stated=stated, fitted=True,
    )  # fmt: skip
    # a mounting is a few degrees and centimetres: a fit far beyond its prior is no mounting
    # but what the model lacks (swapped or flipped axes, the wrong segment, a missing joint)
    d2, dof = _prior_distance(value, prior, held)
    if d2 > _chi2(dof, 0.999) and tracker.settings.mounting != "states":
        sigmas = np.linalg.norm(value / np.sqrt(np.diag(prior)).reshape(-1, 6), axis=1)
        far = (names[int(np.argmax(sigmas))], value[int(np.argmax(sigmas))])
        why = (
            f"the fit moved IMU {far[0]!r} {np.degrees(np.linalg.norm(far[1][:3])):.0f} deg "
            f"{1000 * np.linalg.norm(far[1][3:]):.0f} mm, {math.sqrt(d2):.0f} sigma of the "
            "mountings' prior all told: no mounting explains these readings (swapped or "
            "flipped axes, the wrong segment, a joint the model lacks): carried at their prior"
        )
        out = as_given(names, process, why, held, stated)
        out.fit_s, out.samples = fitted.fit_s, samples
        return out
    if tracker.settings.mounting is True:
        fitted.reason = "kept as asked (mounting=True), not judged"
        fitted.check_s = None
        return fitted
    span = recording.slice(0, n_all)
    given = tracker.given_limb
    try:
        nll_given = _held_out_nll(tracker, given, span, fit_end)
        nll_fit = _held_out_nll(tracker, given.remounted(fitted.placements(given)), span, fit_end)
    except LimbtrackError as e:
        return as_given(names, process, f"the fit could not be judged ({e})", held, stated)
    fitted.nll_given, fitted.nll_fitted = nll_given, nll_fit
    judged = f"{check_end - fit_end:.0f} s after the {fit_end - t[0]:.0f} s fitted"
    # better by more than chance: half the 99 % chi-square quantile of the directions fitted
    # (what a likelihood ratio would allow an exact mounting)
    margin = 0.5 * _chi2(dof)
    if not nll_fit < nll_given - margin:
        why = (
            f"the fit did not predict the readings of the {judged} better (negative "
            f"log-likelihood {nll_fit:.0f} against {nll_given:.0f} with the sites as given; "
            f"{margin:.0f} less needed, more than chance allows {dof} directions fitted)"
        )
        out = as_given(names, process, why, held, stated)
        out.fit_s, out.check_s = fitted.fit_s, fitted.check_s
        out.nll_given, out.nll_fitted, out.samples = nll_given, nll_fit, samples
        distance, dof = _distance(value, fitted.covariance, prior)
        if distance <= _chi2(dof):  # the sites lie within the fit: its covariance holds
            out.free = fitted.free
            out.reason = (
                f"{why}; they lie within the fit (distance {distance:.1f} for {dof} "
                "directions told), which carries its covariance"
            )
        else:
            out.reason = (
                f"{why}, and lie outside it (distance {distance:.1f} for {dof} directions "
                "told): carried at their prior"
            )
        return out
    fitted.reason = (
        f"it predicts the readings of the {judged} better (negative log-likelihood "
        f"{nll_fit:.0f} against {nll_given:.0f} with the sites as given)"
    )
    return fitted


def fix_from_stated_start(
    tracker: Tracker, recording: Recording, estimate: MountingEstimate
) -> MountingEstimate:
    """Step 4: the structural directions a stated starting angle tells, from the start.

    Along a held direction ``H psi`` (psi ~ N(0, I), H = :func:`held_columns`) the readings
    see the joints at ``s = q + D psi`` (D its :func:`joint_image` at the start), never q
    itself; a stated start ``q0 ~ N(q0s, Sigma_s)`` (``--initial J=RAD+-SD``) makes the
    apparent start ``s0 ~ N(q0s, Pi)``, ``Pi = Sigma_s + D D^T``, with ``Cov(psi, s0) = D^T``.
    The filter and smoother over the first :data:`START_SPAN` seconds, started from that
    prior with the mounting held, give the apparent start's posterior ``(s0_hat, P_s)``; psi
    is seen through it alone, so

        psi_hat = D^T Pi^-1 (s0_hat - q0s),
        Var(psi) = I - D^T Pi^-1 D + D^T Pi^-1 P_s Pi^-1 D,

    the mounting moves by ``H psi_hat`` and those directions are carried with Var(psi)
    instead of their prior. Only 1-DoF joints' stated angles are used (a stated spherical
    triple or ball joint leaves its directions at the prior). A pose stated wrongly by
    ``e`` moves psi by at most the shrunk ``D^T Pi^-1 e``, and its Var covers the rest.
    """
    limb = tracker.given_limb.remounted(estimate.placements(tracker.given_limb))
    dirs = structural_directions(limb, set())
    stated = {
        j.name: j for j in limb.joints
        if j.nv == 1 and j.name in tracker.user_initial_pose and j.name in tracker.initial_pose
    }  # fmt: skip
    if not dirs or not stated or len(recording) < 4:
        return estimate
    H = held_columns(estimate.prior, dirs)  # (6n, h)
    q_ref = limb.reference()
    for name, j in stated.items():
        q_ref[j.idx_q] = float(tracker.initial_pose[name])
    D_all = joint_image(limb, q_ref, H)
    rows = [j.idx_v for j in stated.values()]
    D = D_all[rows]  # (s, h)
    touched = np.abs(D).max(axis=0) > 1e-6
    if not touched.any():
        return estimate
    sig_s = np.array([tracker.initial_std[n] for n in stated])
    Pi = np.diag(sig_s**2) + D @ D.T
    widened = {
        n: (float(tracker.user_initial_pose[n]), float(math.sqrt(Pi[i, i])))
        for i, n in enumerate(stated)
    }
    pose = {
        n: (v, tracker.initial_std[n])
        for n, v in tracker.user_initial_pose.items()
        if n not in widened
    }
    pose.update(widened)
    from limbtrack.tracker import Tracker as _Tracker

    start = _Tracker(
        tracker.user_limb,
        replace(tracker.settings, mounting=False),
        pose,
        observability=tracker.observability,
    )
    start.reports_std = True
    start.given_limb = limb
    start._use_limb(limb)
    n = int(np.searchsorted(recording.time, recording.time[0] + START_SPAN, side="right"))
    try:
        est = start._process_chunk(recording.slice(0, max(n, 2)), smooth=True)
    except LimbtrackError:
        return estimate
    s0 = np.array([est.q[0, j.idx_q] for j in stated.values()])
    Ps = np.diag(np.array([est.q_std[0, j.idx_v] for j in stated.values()]) ** 2)
    q0s = np.array([float(tracker.initial_pose[nm]) for nm in stated])
    Pi_inv_D = np.linalg.solve(Pi, D)
    psi = Pi_inv_D.T @ (s0 - q0s)
    var = np.eye(H.shape[1]) - D.T @ Pi_inv_D + Pi_inv_D.T @ Ps @ Pi_inv_D
    out = replace(estimate)
    out.value = estimate.value + (H @ psi).reshape(estimate.value.shape)
    out.held = dirs
    out.held_cov = _symmetric(var)
    moved = ", ".join(
        f"{d.imus[0]!r} {math.degrees(float(np.linalg.norm(H[:, c]) * psi[c])):+.1f} "
        f"+- {math.degrees(float(np.linalg.norm(H[:, c]) * math.sqrt(max(var[c, c], 0)))):.1f}"
        " deg"
        for c, d in enumerate(dirs)
        if touched[c]
    )
    out.notes = [*estimate.notes, f"turned from the stated start: {moved}"]
    out.kept = True
    out.reason = f"{estimate.reason}; {out.notes[-1]}"
    return out
