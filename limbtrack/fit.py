"""Does the recording fit the model? Checks before the run and a fit summary after it.

A recording that does not fit the limb's model (a flipped or swapped axis, a wrong unit, a
wrong gravity, readings that are noise) still gives the filter numbers to fuse; without a
check it returns a confident wrong answer. This module refuses what is certain and warns,
naming the likely cause, about the rest.

Before the run (:func:`check_recording`, on the first chunk):

* **Gyro against accelerometer.** Gravity is fixed in the world, so in the IMU's axes the
  specific force f turns as ``df/dt = -omega x f`` (plus the change of the IMU's linear
  acceleration). Over windows of ``dt_w`` the least-squares gain
  ``k = sum(df . p) / sum(p . p)`` with ``p = -(omega x f) dt_w`` is about 1 for consistent
  readings, about 1/57 when the gyro is in deg/s (57 when rad/s data were converted as
  deg/s), about -1 for a left-handed frame (a swap of two axes of both sensors: a
  reflection), and near 0 when only one sensor's axes are swapped or the readings are noise.
  The correlation ``rho`` of df with p says how much of the accelerometer's turning the
  gyro explains. An accelerometer whose sign is flipped (f -> -f) leaves k unchanged: this
  test cannot see it.
* **Accelerometer magnitude.** The median of |f| over a human limb's motion is near g;
  about 9.8 g means ``--accel-unit g`` on data already in m/s^2.
* **Start-up residual.** The start-up fit (:func:`limbtrack.startup.initial_state`) is run
  on a few windows of the first seconds; when no pose explains the accelerometers (RMS
  residual above :data:`START_RESIDUAL` in every window) but the negated accelerometers fit,
  the accelerometer sign or the gravity sign is wrong; when neither fits, the gravity
  direction or the IMU frame is.
* **Dropouts written as zeros** (:func:`zero_dropouts`): a real accelerometer never reads
  exactly (0, 0, 0); such rows are made missing (NaN, flagged MISSING) with a warning.

After the run (:class:`FitAccumulator` -> :class:`FitSummary`): the normalised innovation
squared (NIS) per channel, which averages 1 for a filter whose noise and model are right,
and per IMU and sensor (:class:`SensorFit`) the NIS of each axis alone, the fraction of
innovations beyond 3 sigma and the RMS innovation in the reading's units, so that the
summary names the sensor that does not fit. A run that stops early still gets its summary,
marked partial (:attr:`FitSummary.partial`).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from scipy.special import gammaincinv

from limbtrack.errors import RecordingError

if TYPE_CHECKING:
    from limbtrack.io import Recording
    from limbtrack.tracker import Estimates, Tracker

#: Window of the gyro-accelerometer consistency test [s] (long enough that the
#: accelerometer's turn stands above its noise, short enough for small-angle rotation).
CONSISTENCY_WINDOW = 0.1
#: Below this predicted turn of gravity (sum over windows of |p|/|f| [rad]) the consistency
#: test cannot tell: the limb hardly turns.
MIN_TURN = 2.0
#: Start-up accelerometer residual [m/s^2] (RMS per channel) above which no pose explains
#: the readings. Clean simulations fit to the noise (0.05-0.3), real skin-mounted starts
#: to about 1; 2 m/s^2 is 0.2 g (a gravity along the wrong axis of the elbow: 2.5).
START_RESIDUAL = 2.0
#: Verdict thresholds on the NIS per channel (1 for a consistent filter): the median, and
#: the mean of log10 (robust to single spikes). See :meth:`FitSummary.verdict`.
POOR_MEDIAN_NIS = 2.0
BAD_MEDIAN_NIS = 100.0
#: Fraction of updated rows above their 99 % chi-square quantile beyond which the fit is
#: poor (1 % expected). No fraction means "does not fit": soft tissue (real RING,
#: non-rigid mounting: 98 %) reaches what a wrong model does.
POOR_FRACTION = 0.2
#: RMS accelerometer innovation [m/s^2] of any IMU above which the fit is poor, whatever
#: the NIS: a noise setting as large as the fixed root's default (2 m/s^2) makes a
#: misfit's NIS small (gravity along the elbow's wrong axis past --no-fit-check: median
#: 0.94, RMS 2.5 m/s^2). The start-up's bound (:data:`START_RESIDUAL`): no pose explains
#: more. Measured RMS: clean simulations 0.12-0.32, OpenAXES 0.33-0.42, BROAD 0.16-0.35,
#: the Xsens knee 0.8-1.3, RING rigid 1.0-1.6 and foam 2.0-4.0 (both already poor).
ACCEL_MISFIT = START_RESIDUAL
#: Histogram of NIS per channel: log10 bins from 1e-4 to 1e6.
_EDGES = np.linspace(-4.0, 6.0, 201)
FIT_WORDS = {"poor": "fits the model poorly", "does not fit": "does not fit the model"}


# --------------------------------------------------------------------------- before the run
def zero_dropouts(recording: Recording) -> np.ndarray:
    """Rows where all six channels of an IMU are exactly 0.0, shape (N, n_imu), made NaN
    in place (a dropout some loggers write as zeros; no accelerometer reads (0, 0, 0))."""
    zero = (recording.gyro == 0.0).all(axis=2) & (recording.accel == 0.0).all(axis=2)
    if zero.any():
        recording.gyro[zero] = np.nan
        recording.accel[zero] = np.nan
    return zero


#: A sensor (an IMU's gyro or accelerometer) that repeats one reading exactly, all three
#: axes, for longer than this [s] while its IMU moves is frozen (a stream that repeats its
#: last packet, a dead gyro reading zeros): see :class:`StuckReadings`.
STUCK_SECONDS = 0.25
#: "Its IMU moves": the gyro reads more than this [rad/s] (a turning sensor never repeats
#: itself) ...
STUCK_RATE = 0.05
#: ... or the other sensor changed this much since the repeated reading began: 1 m/s^2 for
#: the accelerometer, 0.1 rad/s for the gyro (far above the noise of either at rest).
STUCK_ACCEL_CHANGE = 1.0
STUCK_GYRO_CHANGE = 0.1
#: A sensor whose readings repeat the row before exactly (all three axes) on more than this
#: share of the rows in which its IMU moves holds each sample over several rows (a logger
#: clocked faster than the sensor): its repeats are not new readings. Measured: 0 % on
#: every real recording of ../shared/data, 50-75 % on a stream held over 2-4 rows.
HELD_SHARE = 0.2
#: ... judged once this many moving rows have been seen.
HELD_MIN_ROWS = 50


class StuckReadings:
    """Frozen sensors in a stream of chunks: readings repeated exactly while the IMU moves.

    A real gyro or accelerometer has noise, so one reading repeated exactly on all three
    axes means the sensor is not measuring: a logger repeating its last packet, a dead
    gyro reading zeros. Once a sensor has repeated a reading for more than
    :data:`STUCK_SECONDS` while its IMU moves (its gyro above :data:`STUCK_RATE`, or the
    other sensor changed by :data:`STUCK_ACCEL_CHANGE` / :data:`STUCK_GYRO_CHANGE` since),
    its repeats are made NaN (missing, flagged MISSING), from the run's start (within the
    chunk; a run carried over from an earlier chunk, from the chunk's start). A limb at
    rest in a noiseless simulation repeats too, but both sensors hold still: it is left
    alone.
    """

    def __init__(self, n_imu: int) -> None:
        #: per sensor (0 gyro, 1 accelerometer): the last row's reading (n_imu, 3), the
        #: time its repeated value began (n_imu,), and the other sensor's reading then
        self._last = np.full((2, n_imu, 3), np.nan)
        self._since = np.full((2, n_imu), np.nan)
        self._other = np.full((2, n_imu, 3), np.nan)
        #: rows made missing per IMU and sensor, and the first time of each [s]
        self.rows = np.zeros((n_imu, 2), dtype=int)
        self.first_time = np.full((n_imu, 2), np.nan)
        #: held samples (see :data:`HELD_SHARE`): per IMU and sensor, the rows in which the
        #: IMU moved, those that repeated the row before, and the repeats made missing
        self.moving_rows = np.zeros((n_imu, 2), dtype=int)
        self.repeat_rows = np.zeros((n_imu, 2), dtype=int)
        self.held_rows = np.zeros((n_imu, 2), dtype=int)
        #: rows seen and their time span [s], for the effective rates
        self.rows_seen = 0
        self.span = [math.nan, math.nan]

    def apply(self, recording: Recording) -> np.ndarray:
        """Make the frozen readings of this chunk NaN in place; the mask (N, n_imu, 2)."""
        time = recording.time
        n = len(time)
        sensors = (recording.gyro, recording.accel)
        gyro_rate = np.linalg.norm(recording.gyro, axis=2)  # (N, n_imu), NaN where missing
        stuck = np.zeros((n, recording.gyro.shape[1], 2), dtype=bool)
        held = np.zeros_like(stuck)
        if n == 0:
            return stuck
        self.rows_seen += n
        self.span = [float(np.nanmin([self.span[0], time[0]])), float(time[-1])]
        rows = np.arange(n)
        for s, (x, other) in enumerate(((sensors[0], sensors[1]), (sensors[1], sensors[0]))):
            prev = np.concatenate([self._last[s][None], x[:-1]])
            same = np.all(x == prev, axis=2)  # (N, n_imu): NaN never repeats
            # the row where each row's repeated value began (-1: in an earlier chunk)
            began = np.maximum.accumulate(np.where(same, -1, rows[:, None]), axis=0)
            t_began = np.where(began >= 0, time[np.maximum(began, 0)], self._since[s][None])
            o_began = np.where(
                (began >= 0)[:, :, None],
                other[np.maximum(began, 0), np.arange(x.shape[1])[None]],
                self._other[s][None],
            )
            change = np.linalg.norm(other - o_began, axis=2)
            limit = STUCK_ACCEL_CHANGE if s == 0 else STUCK_GYRO_CHANGE
            moving = (gyro_rate > STUCK_RATE) | (change > limit)
            frozen = same & (time[:, None] - t_began > STUCK_SECONDS) & moving
            for i in np.flatnonzero(frozen.any(axis=0)):  # the whole run, from its start
                frozen[:, i] = same[:, i] & np.isin(began[:, i], began[frozen[:, i], i])
            # held samples: repeats too short to be frozen, on a share of the moving rows
            self.moving_rows[:, s] += np.count_nonzero(moving, axis=0)
            self.repeat_rows[:, s] += np.count_nonzero(same & moving & ~frozen, axis=0)
            held[:, :, s] = same & self.holds(s)[None, :] & ~frozen
            self.held_rows[:, s] += np.count_nonzero(held[:, :, s], axis=0)
            stuck[:, :, s] = frozen
            self._last[s] = x[-1]
            self._since[s] = t_began[-1]
            self._other[s] = o_began[-1]
        for s, x in enumerate(sensors):
            mask = stuck[:, :, s]
            if mask.any():
                count = mask.sum(axis=0)
                first = np.where(count > 0, time[np.argmax(mask, axis=0)], np.nan)
                self.first_time[:, s] = np.where(self.rows[:, s] > 0, self.first_time[:, s], first)
                self.rows[:, s] += count
                x[mask] = np.nan
            x[held[:, :, s]] = np.nan
        return stuck | held

    def holds(self, sensor: int) -> np.ndarray:
        """Per IMU (n_imu,): does its gyro (``sensor`` 0) or accelerometer (1) hold each
        sample over several rows (:data:`HELD_SHARE`), from what has been seen so far?"""
        moving = self.moving_rows[:, sensor]
        return (moving >= HELD_MIN_ROWS) & (
            self.repeat_rows[:, sensor] > HELD_SHARE * np.maximum(moving, 1)
        )

    def effective_rate(self) -> np.ndarray:
        """Per IMU and sensor (n_imu, 2): new readings per second [Hz] (the rows' rate, less
        the repeats of a held stream)."""
        t0, t1 = self.span
        if not self.rows_seen or not t1 > t0:
            return np.full(self.rows.shape, np.nan)
        rate = (self.rows_seen - 1) / (t1 - t0)
        return rate * (1.0 - self.held_rows / self.rows_seen)

    def warnings(self, imu_names: Sequence[str]) -> list[str]:
        """One line per IMU with frozen readings."""
        out = []
        for k, name in enumerate(imu_names):
            which = [w for w, r in zip(("gyro", "accelerometer"), self.rows[k]) if r]
            if not which:
                continue
            rows = int(self.rows[k].max())
            t0 = float(np.nanmin(self.first_time[k]))
            out.append(
                f"IMU {name!r}: its {' and '.join(which)} repeated one reading exactly, on "
                f"all three axes, for more than {STUCK_SECONDS:g} s while the IMU moved (a "
                f"frozen stream or a dead sensor), from t = {t0:.3f} s: {rows} rows taken as "
                "missing for it and flagged MISSING"
            )
        rates = self.effective_rate()
        for k, name in enumerate(imu_names):
            for s, sensor in enumerate(("gyro", "accelerometer")):
                if not self.held_rows[k, s]:
                    continue
                share = self.repeat_rows[k, s] / max(self.moving_rows[k, s], 1)
                out.append(
                    f"IMU {name!r}: its {sensor} holds each sample over several rows "
                    f"({100 * share:.0f} % of the rows while it moved repeat the row before "
                    f"exactly): about {rates[k, s]:.0f} new readings per second; the "
                    f"{int(self.held_rows[k, s])} repeats are not new readings and are taken "
                    "as missing (flagged MISSING)"
                )
        return out


class AccelerometerAlone:
    """Runs of rows in which an IMU's accelerometer reads and its gyro does not (missing in
    the file, or made missing as frozen), chunk by chunk.

    An accelerometer sees the direction of gravity and the limb's accelerations, not a
    turn about gravity: the joints that only this IMU sees are then tracked from readings
    that cannot fix them, and the filter's std does not know it (the 3-IMU arm with the
    hand's gyro dead: wrist 23-104 deg off at up to 20 std with an accelerometer noise
    of 0.3 m/s^2, up to 6.6 std with the fixed root's 2.0). Runs longer than
    :data:`STUCK_SECONDS` are counted and reported; when the gyro reads again after more
    than ``max_gap``, the tracker restarts what it alone saw, as after a dropout.
    """

    def __init__(self, n_imu: int) -> None:
        #: per IMU, the run reaching the last row: when it began [s] (NaN: none), its rows so
        #: far, and whether it is counted yet
        self._since = np.full(n_imu, np.nan)
        self._run = np.zeros(n_imu, dtype=int)
        self._counted = np.zeros(n_imu, dtype=bool)
        #: per IMU: rows in runs longer than STUCK_SECONDS, and the first such run's start [s]
        self.rows = np.zeros(n_imu, dtype=int)
        self.first_time = np.full(n_imu, np.nan)

    def add(self, recording: Recording) -> None:
        """The next chunk, after every reading that is not one has been made NaN."""
        time = recording.time
        n = len(time)
        gyro_gone = ~np.isfinite(recording.gyro).any(axis=2)
        alone = gyro_gone & np.isfinite(recording.accel).all(axis=2)
        for k in range(alone.shape[1] if n else 0):
            edges = np.flatnonzero(np.diff(np.concatenate([[0], alone[:, k].astype(int), [0]])))
            since, run, counted = math.nan, 0, False
            for start, stop in zip(edges[::2], edges[1::2]):  # runs [start, stop)
                carried = start == 0 and math.isfinite(self._since[k])
                since = float(self._since[k]) if carried else float(time[start])
                run = (int(self._run[k]) if carried else 0) + int(stop - start)
                counted = bool(self._counted[k]) if carried else False
                if time[stop - 1] - since >= STUCK_SECONDS:
                    self.rows[k] += int(stop - start) if counted else run
                    counted = True
                    if not math.isfinite(self.first_time[k]):
                        self.first_time[k] = since
            ends = len(edges) > 0 and edges[-1] == n
            self._since[k] = since if ends else math.nan
            self._run[k] = run if ends else 0
            self._counted[k] = counted if ends else False

    def warnings(self, imu_names: Sequence[str], alone: Mapping[str, Sequence[str]]) -> list[str]:
        """One line per IMU whose accelerometer was left alone on joints no other IMU sees
        (``alone``: :func:`~limbtrack.observability.joints_only_seen_by`)."""
        out = []
        for k, name in enumerate(imu_names):
            joints = list(alone.get(name, ()))
            if not self.rows[k] or not joints:
                continue
            out.append(
                f"IMU {name!r}: its gyro gave no reading in {int(self.rows[k])} rows (from t = "
                f"{self.first_time[k]:.3f} s) while its accelerometer did, and it alone sees "
                f"joint{'s' if len(joints) > 1 else ''} {', '.join(map(repr, joints))}: an "
                "accelerometer cannot tell a turn about gravity, so those angles may be far "
                "off there at a std too small to show it"
            )
        return out


@dataclass(frozen=True)
class Consistency:
    """Gyro against accelerometer for one IMU (see the module docstring).

    Attributes:
        gain: k, how far the accelerometers see gravity turn per turn the gyros predict.
        rho: correlation of the accelerometer's change with the gyro's prediction, -1..1.
        turn: the turn of gravity the gyros predict, summed over windows [rad].
        z: k over its standard error (how sure the gain is; noise alone gives |z| ~ 1).
    """

    gain: float
    rho: float
    turn: float
    z: float


#: Axis swaps tried on one sensor when gyro and accelerometer disagree.
SWAPS = {"x/y": [1, 0, 2], "y/z": [0, 2, 1], "x/z": [2, 1, 0]}


def _consistency(t: np.ndarray, f: np.ndarray, w: np.ndarray, step: int) -> Consistency:
    i0 = np.arange(0, len(t) - step, step)
    i1 = i0 + step
    dt = (t[i1] - t[i0])[:, None]
    cw = np.concatenate([np.zeros((1, 3)), np.cumsum(w, axis=0)])  # NaN rows drop their window
    w_mean = (cw[i1] - cw[i0]) / step
    f_mid = 0.5 * (f[i0] + f[i1])
    p = -np.cross(w_mean, f_mid) * dt
    df = f[i1] - f[i0]
    ok = np.isfinite(p).all(axis=1) & np.isfinite(df).all(axis=1)
    p, df, fm = p[ok], df[ok], f_mid[ok]
    pp, dd = float(np.sum(p * p)), float(np.sum(df * df))
    if pp <= 0 or dd <= 0:
        return Consistency(math.nan, math.nan, 0.0, 0.0)
    k = float(np.sum(df * p)) / pp
    resid = float(np.sum((df - k * p) ** 2)) / max(df.size - 1, 1)
    se = math.sqrt(resid / pp) if resid > 0 else 1e-12
    norm = np.maximum(np.linalg.norm(fm, axis=1), 1e-9)
    turn = float(np.sum(np.linalg.norm(p, axis=1) / norm))
    return Consistency(k, k * math.sqrt(pp / dd), turn, k / se)


def consistency(
    recording: Recording,
    window: float = CONSISTENCY_WINDOW,
    gyro_axes: list[int] | None = None,
    accel_axes: list[int] | None = None,
) -> list[Consistency]:
    """Per IMU, :class:`Consistency` of the gyro with the accelerometer's turning.

    Args:
        recording: readings in SI units.
        window: window length [s].
        gyro_axes, accel_axes: read the sensor's axes in this order (a hypothesis: [1, 0, 2]
            undoes an x/y swap); None as recorded.
    """
    t = recording.time
    if len(t) < 3:
        return [Consistency(math.nan, math.nan, 0.0, 0.0) for _ in recording.imu_names]
    step = max(1, int(round(window / float(np.median(np.diff(t))))))
    out = []
    for k in range(len(recording.imu_names)):
        f, w = recording.accel[:, k], recording.gyro[:, k]
        if gyro_axes is not None:
            w = w[:, gyro_axes]
        if accel_axes is not None:
            f = f[:, accel_axes]
        out.append(_consistency(t, f, w, step))
    return out


def start_residuals(
    tracker: Tracker, recording: Recording, n_windows: int = 3, flip_above: float = 0.0
) -> np.ndarray:
    """RMS accelerometer residual [m/s^2] of the start-up fit, per window of the first
    10 s (rows (n_windows, 2): as read, and with the accelerometers negated; the second is
    NaN where the first is at most ``flip_above``)."""
    from limbtrack.startup import initial_state

    s = tracker.settings
    Z = recording.measurements(tracker.limb.imu_names)
    n = len(Z)
    m = s.startup_samples
    span = min(n, int(10.0 * max(recording.rate_hz, 1.0))) if n > 1 else n
    starts = np.unique(np.linspace(0, max(span - m, 0), n_windows).astype(int))
    n_imu = len(tracker.limb.imus)
    acc = np.concatenate([np.arange(6 * i + 3, 6 * i + 6) for i in range(n_imu)])
    flip = np.ones(Z.shape[1])
    flip[acc] = -1.0
    out = []
    for i0 in starts:
        head = Z[i0 : i0 + m]
        times = recording.time[i0 : i0 + m]
        row: list[float] = []
        for sign in (np.ones(Z.shape[1]), flip):
            zh = head * sign
            if row and not row[0] > flip_above:
                row.append(math.nan)  # fits as read: the negated readings need no fit
                continue
            if not np.isfinite(zh[:, acc]).any():
                row.append(math.nan)
                continue
            fit = initial_state(
                tracker.model,
                zh,
                s.noise,
                known=tracker.initial_pose or None,
                times=times,
                gyro_bias_std=s.process.gyro_bias_std if s.gyro_bias else 0.0,
                accel_std=s.process.accel_std,
                base_accel_std=s.process.base_accel_std,
                n_candidates=200,
            )
            tk = times - times[0]
            res = []
            for k in range(len(zh)):
                q = tracker.limb.integrate(fit.q, tk[k] * fit.v + 0.5 * tk[k] ** 2 * fit.a)
                base = fit.base_accel if tracker.limb.floating else None
                r = tracker.model(q, fit.v + tk[k] * fit.a, fit.a, base)[acc] - zh[k, acc]
                res.append(r)
            r = np.concatenate(res)
            row.append(float(np.sqrt(np.nanmean(r * r))))
        out.append(row)
    return np.array(out)


def check_recording(
    tracker: Tracker,
    recording: Recording,
    accel_unit: str = "m/s2",
    gravity_given: bool | None = None,
) -> list[str]:
    """Check that the first chunk of a recording fits the limb's model.

    Args:
        tracker: the tracker (its limb, gravity, settings and initial pose).
        recording: the first chunk, in SI units (after :func:`~limbtrack.checks.convert_units`).
        accel_unit: the unit the accelerometer columns were converted from.
        gravity_given: the user gave the gravity vector (the message then suspects it first;
            None: when it is not the default (0, 0, -9.81)).

    Returns:
        Warnings (one line each) for what is likely but not certain.

    Raises:
        RecordingError: for what is certain, naming the cause and the fix.
    """
    src = recording.source
    if gravity_given is None:
        gravity_given = not np.allclose(tracker.limb.gravity_world, (0.0, 0.0, -9.81))
    g = float(np.linalg.norm(tracker.limb.gravity_world))
    warnings: list[str] = []
    for k, name in enumerate(recording.imu_names):
        mag = np.linalg.norm(recording.accel[:, k], axis=1)
        mag = mag[np.isfinite(mag)]
        if not mag.size:
            continue
        med = float(np.median(mag))
        if accel_unit == "g" and 5.0 * g < med < 20.0 * g:
            raise RecordingError(
                f"{src}: IMU {name!r} accelerometer magnitude has median {med:.0f} m/s^2 after "
                f"--accel-unit g, {med / g:.1f} times gravity: the data are already in m/s^2. "
                "Drop --accel-unit g"
            )
        if not 0.5 * g < med < 2.0 * g:
            warnings.append(
                f"IMU {name!r} accelerometer magnitude has median {med:.1f} m/s^2, far from "
                f"gravity ({g:.2f}): wrong unit or scale, or readings that are not an "
                "accelerometer's (check the columns and --accel-unit)"
            )
    # a short window for fast motion, a long one for slow (the accelerometer's turn over
    # the window must stand above its noise); the surer of the two decides
    as_read = [
        max(pair, key=lambda c: abs(c.z) if math.isfinite(c.z) else -1.0)
        for pair in zip(consistency(recording), consistency(recording, 5 * CONSISTENCY_WINDOW))
    ]
    hypotheses = {
        f"{sensor} {swap} swapped": consistency(
            recording,
            **{f"{sensor}_axes": axes},  # type: ignore[arg-type]
        )
        for sensor in ("gyro", "accel")
        for swap, axes in SWAPS.items()
    }
    noise_like = set()
    for k, name in enumerate(recording.imu_names):
        c = as_read[k]
        # the turn the gyros predict, or (a gyro read 57 times too small) the one seen
        if not (math.isfinite(c.gain) and c.turn * max(1.0, abs(c.gain)) >= MIN_TURN):
            continue
        if 0.008 < c.gain < 0.04 and c.z > 8:
            raise RecordingError(
                f"{src}: IMU {name!r}: the accelerometers see gravity turn {c.gain:.3f} times as "
                "far as the gyros say (1/57 = 0.017 for deg/s): the gyro is in deg/s, not "
                "rad/s. Pass --gyro-unit deg/s"
            )
        if 25.0 < c.gain < 130.0 and c.z > 8:
            raise RecordingError(
                f"{src}: IMU {name!r}: the accelerometers see gravity turn {c.gain:.0f} times as "
                "far as the gyros say (57 when rad/s are read as deg/s): the gyro is already in "
                "rad/s. Drop --gyro-unit deg/s"
            )
        if c.rho > 0.8:
            continue
        best, z_best, fixed = max(
            ((h[k].rho, h[k].z, what) for what, h in hypotheses.items()), default=(0.0, 0.0, "")
        )
        # a swap on one sensor: undoing it fits better than as read or than mirrored (a
        # left-handed frame on both sensors reads k = -1 and is caught below)
        if best > max(c.rho + 0.2, 0.4, 0.1 - c.rho) and z_best > 10:
            raise RecordingError(
                f"{src}: IMU {name!r}: its gyro does not explain how its accelerometer turns "
                f"(correlation {c.rho:+.2f}) but does with the {fixed.split()[0]} axes "
                f"{fixed.split()[1]} exchanged ({best:+.2f}): the {fixed} (a left-handed frame "
                "between the two sensors). Put the columns in the sensor's x, y, z order"
            )
        if c.gain < -0.5 and c.rho < -0.3 and c.z < -10:
            raise RecordingError(
                f"{src}: IMU {name!r}: gyro and accelerometer turn in opposite senses "
                f"(gain {c.gain:+.2f}, correlation {c.rho:+.2f}; +1 expected): a left-handed "
                "frame (two axes swapped, or one negated, on one or both sensors). Put the "
                "columns in a right-handed x, y, z order"
            )
        if c.rho < 0.3:
            noise_like.add(name)
            warnings.append(
                f"IMU {name!r}: the gyro does not explain how the accelerometer turns "
                f"(correlation {c.rho:+.2f}, about +1 expected): an axis of one sensor "
                "negated, the columns of different IMUs mixed, or readings that are noise"
            )
    res = start_residuals(tracker, recording, flip_above=0.5)
    finite = res[np.isfinite(res[:, 0])]
    flipped = (
        finite.size
        and float(np.median(finite[:, 0])) > START_RESIDUAL
        and bool((finite[:, 0] > 4.0 * np.nan_to_num(finite[:, 1], nan=np.inf) + 0.2).all())
    )
    if flipped:
        cause = (
            "the gravity you gave (--gravity) points up: give the downward vector "
            "(0,0,-9.81 for the shipped models), or the accelerometer sign is flipped"
            if gravity_given
            else "the accelerometer sign is flipped (it reads -g at rest): negate its "
            "columns, or --gravity points up"
        )
        raise RecordingError(
            f"{src}: no pose of the limb explains the accelerometers (start-up residual "
            f"{float(np.median(finite[:, 0])):.1f} m/s^2 RMS, median of {len(finite)} windows; "
            f"{START_RESIDUAL:g} allowed), but the negated readings fit "
            f"({float(finite[:, 1].max()):.1f} m/s^2): {cause}"
        )
    if finite.size and (finite[:, 0] > START_RESIDUAL).all():
        worst = float(finite[:, 0].min())
        if noise_like:
            raise RecordingError(
                f"{src}: the readings look like noise: no pose of the limb explains the "
                f"accelerometers (start-up residual {worst:.1f} m/s^2 RMS at best) and the "
                f"gyro does not explain how they turn (IMU {', '.join(sorted(noise_like))}). "
                "Check that the columns are this limb's IMU readings"
            )
        raise RecordingError(
            f"{src}: no pose of the limb explains the accelerometers (start-up residual "
            f"{worst:.1f} m/s^2 RMS at best over {len(finite)} windows, {START_RESIDUAL:g} "
            "allowed): check --gravity (the URDF root's downward vector; "
            f"{_vec(tracker.limb.gravity_world)} given), the IMU frames (--imu) and the "
            "accelerometer's axes and units"
        )
    return warnings


def _vec(v: np.ndarray) -> str:
    return ",".join(f"{float(c):g}" for c in v)


# --------------------------------------------------------------------------- after the run
def chi2_quantile(dim: int, p: float = 0.99) -> float:
    """The chi-square quantile of ``dim`` degrees of freedom at probability p."""
    return float(2.0 * gammaincinv(0.5 * dim, p))


#: Units of the RMS innovation per sensor.
SENSOR_UNITS = {"gyro": "rad/s", "accel": "m/s^2"}


@dataclass
class SensorFit:
    """How one sensor (3 axes) of one IMU fits the model over a run.

    Per axis a with innovation ``y_a = z_a - z_hat_a`` and predicted variance ``S_aa`` (the
    state's uncertainty mapped through the model plus the sensor noise), over the samples
    that updated with it (:data:`limbtrack.ukf.INNOVATION_SUMS`).

    Attributes:
        samples: axis-samples updated with (up to 3 per row).
        mean_nis_per_axis: mean of ``y_a^2 / S_aa`` (each sample counted at most
            :data:`~limbtrack.ukf.NIS_CAP`). At most about 1 for a sensor that fits: 1 where
            the sensor noise dominates ``S_aa``, less where the prediction's uncertainty
            (the process model keeps it generous) does; clean simulations read 0.02-0.9.
            Far above 1 the sensor departs from the model (a swapped or flipped axis, a
            loose strap, noise settings too small for it).
        axis_mean_nis: the same per axis (x, y, z); None for an axis never updated.
        fraction_beyond_3_sigma: axis-samples with ``|y_a| > 3 sqrt(S_aa)`` (0.27 % for
            Gaussian innovations of the predicted size; 0 on clean simulations).
        rms_innovation: root mean square of ``y_a`` in the reading's units (:attr:`unit`).
        unit: ``"rad/s"`` (gyro) or ``"m/s^2"`` (accelerometer).
    """

    samples: int = 0
    mean_nis_per_axis: float = math.nan
    axis_mean_nis: list[float] = field(default_factory=list)
    fraction_beyond_3_sigma: float = math.nan
    rms_innovation: float = math.nan
    unit: str = ""

    @staticmethod
    def from_sums(sums: np.ndarray, unit: str) -> SensorFit:
        """From the innovation sums of the sensor's 3 channels, shape (3, 4)."""
        n = float(sums[:, 0].sum())
        with np.errstate(invalid="ignore", divide="ignore"):
            axes = sums[:, 1] / sums[:, 0]
        if not n:
            return SensorFit(0, math.nan, [math.nan] * 3, math.nan, math.nan, unit)
        return SensorFit(
            samples=int(n),
            mean_nis_per_axis=float(sums[:, 1].sum() / n),
            axis_mean_nis=[float(v) for v in axes],
            fraction_beyond_3_sigma=float(sums[:, 2].sum() / n),
            rms_innovation=float(math.sqrt(sums[:, 3].sum() / n)),
            unit=unit,
        )

    def describe(self, sensor: str) -> str:
        """``gyro NIS per axis 0.25 (x 0.42, y 0.12, z 0.21), 0.0 % beyond 3 sigma, RMS
        0.0145 rad/s``."""
        if not self.samples:
            return f"{sensor} no reading"
        axes = ", ".join(
            f"{a} {v:.2g}" if math.isfinite(v) else f"{a} -"
            for a, v in zip("xyz", self.axis_mean_nis)
        )
        return (
            f"{sensor} NIS per axis {self.mean_nis_per_axis:.2g} ({axes}), "
            f"{100 * self.fraction_beyond_3_sigma:.1f} % beyond 3 sigma, "
            f"RMS {self.rms_innovation:.3g} {self.unit}"
        )


@dataclass
class FitSummary:
    """How well the readings fit the model over a run.

    Attributes:
        rows: rows tracked.
        updated_rows: rows with a measurement update (a finite NIS).
        mean_nis_per_channel: mean over updated rows of NIS / channels (1 when consistent).
        median_nis_per_channel: its median (from a log histogram, to 5 %).
        fraction_above_99: fraction of updated rows whose NIS exceeds the 99 % chi-square
            quantile of their number of channels (0.01 when consistent).
        outlier_rows, predict_only_rows, missing_rows: rows flagged so.
        zero_dropout_rows: rows where an IMU read exactly zero on all six channels (made
            missing).
        restarts: filter restarts.
        verdict: ``"ok"``, ``"poor"`` or ``"does not fit"`` (see :meth:`judge`).
        causes: likely causes, one sentence each, for a verdict other than ok.
        warnings: what the checks before the run said.
        imus: per IMU name, per sensor (``"gyro"``, ``"accel"``), how it fits
            (:class:`SensorFit`); empty when the estimates carried no innovation sums.
        worst_imu: the IMU whose readings fit worst (highest mean NIS per axis over its
            six channels), None without per-IMU statistics.
        partial: the run stopped early: the summary covers the first :attr:`rows` rows
            (those written to the estimates), not the whole recording.
        stopped: why the run stopped early (None for a complete run).
        settings_used: what the filter ran with where the defaults depend on the
            recording (the noise, the gyro noise at rest measured from still periods,
            whether the mounting was calibrated; see ``pipeline.settings_used``).
    """

    rows: int = 0
    updated_rows: int = 0
    mean_nis_per_channel: float = math.nan
    median_nis_per_channel: float = math.nan
    fraction_above_99: float = math.nan
    outlier_rows: int = 0
    predict_only_rows: int = 0
    missing_rows: int = 0
    zero_dropout_rows: int = 0
    restarts: int = 0
    verdict: str = "ok"
    causes: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    imus: dict[str, dict[str, SensorFit]] = field(default_factory=dict)
    worst_imu: str | None = None
    partial: bool = False
    stopped: str | None = None
    settings_used: dict = field(default_factory=dict)

    def worst(self) -> str | None:
        """One phrase on the worst-fitting IMU and the worse of its two sensors (``IMU
        'fore': accel NIS per axis 3.5 (x 0.31, y 4.3, z 6), ...``); None without per-IMU
        statistics."""
        if self.worst_imu is None:
            return None
        per = self.imus[self.worst_imu]
        sensor = max(per, key=lambda k: per[k].mean_nis_per_axis if per[k].samples else -1.0)
        return f"IMU {self.worst_imu!r}: {per[sensor].describe(sensor)}"

    def brief(self) -> str | None:
        """One phrase for a verdict other than ok, naming the worst IMU's worse sensor
        (``fits the model poorly: NIS per channel median 4.2, 0 restarts; worst IMU 'fore':
        accel NIS per axis ...``); None when ok."""
        if self.verdict == "ok":
            return None
        worst = self.worst()
        return (
            f"{FIT_WORDS[self.verdict]}: NIS per channel median "
            f"{self.median_nis_per_channel:.1f}, {self.restarts} restarts"
            + (f"; worst {worst}" if worst else "")
        )

    def _accel_misfit(self) -> tuple[str, float] | None:
        """The IMU whose accelerometer's RMS innovation is largest, with it [m/s^2], when
        above :data:`ACCEL_MISFIT`; None otherwise."""
        rms = {
            name: per["accel"].rms_innovation
            for name, per in self.imus.items()
            if "accel" in per and per["accel"].samples
            and math.isfinite(per["accel"].rms_innovation)
        }  # fmt: skip
        if not rms:
            return None
        name = max(rms, key=rms.get)
        return (name, float(rms[name])) if rms[name] > ACCEL_MISFIT else None

    def judge(self) -> None:
        """Set :attr:`verdict` and :attr:`causes`.

        ``does not fit``: median NIS per channel above :data:`BAD_MEDIAN_NIS`, or more than
        one restart per 1000 updated rows (the filter keeps losing the limb). ``poor``:
        median above :data:`POOR_MEDIAN_NIS`, more than :data:`POOR_FRACTION` of the rows
        beyond their 99 % quantile (the noise settings or the model are off), or an IMU's
        accelerometer innovations above :data:`ACCEL_MISFIT` RMS. Measured on
        20 s simulations (benchmarks/bench_bad_inputs.py --no-fit-check, tests/test_fit.py)
        and the real RING chain (66 s, 5 IMUs): clean elbow and arm with the default noise
        have a median 0.04-0.2 and 0-3 % beyond; the elbow with noise settings 2x too small
        1.7 and 26 %, 3.3x too small 4.7 and 70 %; RING rigid 3.4 and 80 %, non-rigid (soft
        mounting) 42 and 98 %, 1 restart in 2650 rows: all poor, since the estimates are
        usable (RING beats VQF) but their std is too small. The broken recordings: gravity
        along x 19 and 81 %, gyro x/y swapped 47 and 94 % (the fraction alone cannot tell
        them from soft tissue: poor); accel x/y swapped 106, gravity up 300, accel flipped
        376, gyro in deg/s 335, noise 530, accel in g twice 10,600, all with 99-100 % beyond
        and 4-9 restarts (does not fit). Those figures are with an accelerometer noise of
        0.3 m/s^2; with the fixed root's default of 2.0 the accelerometer's share falls
        (accel flipped: 10.6, x/y swapped on one of two IMUs: 3.0, both poor), and the
        checks before the run are what refuse them.
        """
        causes = []
        if not self.updated_rows:
            self.verdict = "does not fit" if self.rows else "ok"
            if self.rows:
                causes.append("no row had a reading to update with")
            self.causes = causes
            return
        med, frac = self.median_nis_per_channel, self.fraction_above_99
        restart_rate = self.restarts / max(self.updated_rows, 1) * 1000
        misfit = self._accel_misfit()
        if med > BAD_MEDIAN_NIS or restart_rate > 1.0:
            self.verdict = "does not fit"
            causes.append(
                "the readings do not follow the model: an axis swapped or negated, a wrong "
                "unit, a wrong --gravity or --imu frame, an IMU on another segment, readings "
                "that are noise, or --gyro-noise / --accel-noise far too small"
            )
        elif med > POOR_MEDIAN_NIS or frac > POOR_FRACTION or misfit:
            self.verdict = "poor"
            if misfit:
                imu, rms = misfit
                causes.append(
                    f"IMU {imu!r}: its accelerometer departs from the model by {rms:.2g} m/s^2 "
                    f"RMS, more than any pose explains ({ACCEL_MISFIT:g} allowed): a wrong "
                    "--gravity or --imu frame, an axis, a unit"
                )
            causes.append(
                "the readings depart from the model far more than the noise settings allow: "
                "soft tissue, a clipped or held sensor the checks did not catch (state its "
                "--gyro-range / --accel-range), a joint that is not quite the URDF's, noise "
                "settings too small (raise --gyro-noise / --accel-noise), or a model error the "
                "checks before the run missed (an axis, a unit, --gravity, --imu)"
            )
        else:
            self.verdict = "ok"
        self.causes = causes

    def lines(self) -> list[str]:
        """Human-readable summary lines."""
        out = [
            f"  fit: {self.verdict}; NIS per channel mean {self.mean_nis_per_channel:.2f}, "
            f"median {self.median_nis_per_channel:.2f} (1 expected); "
            f"{100 * self.fraction_above_99:.1f} % of rows above the 99 % quantile (1 % expected)"
        ]
        if self.partial:
            out.append(f"  fit: partial run, the first {self.rows} rows ({self.stopped})")
        if self.imus:
            out.append(
                "  fit per IMU (NIS per axis: 1 or less expected; 0.3 % beyond 3 sigma expected):"
            )
        for name, per in self.imus.items():
            for sensor, sf in per.items():
                out.append(f"    {name} {sf.describe(sensor)}")
        if self.imus and self.verdict != "ok" and self.worst_imu is not None:
            out.append(f"  fits worst: IMU {self.worst_imu!r}")
        if self.zero_dropout_rows:
            out.append(f"  {self.zero_dropout_rows} rows read all zeros: taken as missing")
        return out

    def warning(self) -> str | None:
        """The one-line warning for a verdict other than ok (None when ok)."""
        if self.verdict == "ok":
            return None
        worst = self.worst()
        return (
            f"the recording {FIT_WORDS[self.verdict]} "
            f"(NIS per channel median {self.median_nis_per_channel:.1f}, "
            f"{100 * self.fraction_above_99:.0f} % of rows beyond the 99 % quantile, "
            f"{self.restarts} restarts"
            + (f"; worst {worst}" if worst else "")
            + f"): {' '.join(self.causes)}; the angles and their std are not to be trusted"
        )

    def to_dict(self) -> dict:
        """As JSON-ready data: nested dicts and lists, NaN as None."""
        return {k: _json_ready(v) for k, v in asdict(self).items()}

    def write_json(self, path: str | Path) -> Path:
        """Write as JSON, atomically (a temporary file in the same folder, then replace)."""
        from limbtrack.io import atomic_text

        path = Path(path)
        with atomic_text(path) as f:
            json.dump(self.to_dict(), f, indent=2)
            f.write("\n")
        return path


def _json_ready(value: object) -> object:
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_ready(v) for v in value]
    return value


def fit_path(out: str | Path) -> Path:
    """``ESTIMATES.fit.json`` beside ``ESTIMATES.csv`` (same folder, same stem)."""
    out = Path(out)
    return out.with_name(out.stem + ".fit.json")


class FitAccumulator:
    """Running statistics of a run's innovations, chunk by chunk, in bounded memory.

    Args:
        imu_names: the IMUs in the order of the readings' channels (6 per IMU), for the
            per-IMU statistics (None: ``imu0``, ``imu1``, ...).
    """

    def __init__(self, imu_names: Sequence[str] | None = None) -> None:
        self.imu_names = list(imu_names) if imu_names is not None else None
        self.innovation_sums: np.ndarray | None = None
        self.rows = 0
        self.updated = 0
        self.sum_nis = 0.0
        self.above = 0
        self.hist = np.zeros(len(_EDGES) + 1, dtype=np.int64)
        self.flag_rows = {"outlier": 0, "predict_only": 0, "missing": 0}
        self.zero_rows = 0
        self._quantiles: dict[int, float] = {}

    def add(self, estimates: Estimates, valid_channels: np.ndarray) -> None:
        """One chunk: its estimates and the number of finite channels per row, (N,)."""
        from limbtrack.tracker import Flag

        nis = np.asarray(estimates.nis, float)
        dim = np.asarray(valid_channels, int)
        ok = np.isfinite(nis) & (dim > 0)
        per = nis[ok] / dim[ok]
        self.rows += len(nis)
        self.updated += int(ok.sum())
        self.sum_nis += float(per.sum())
        with np.errstate(divide="ignore"):
            self.hist += np.bincount(
                np.searchsorted(_EDGES, np.log10(np.maximum(per, 1e-300))),
                minlength=len(self.hist),
            )
        for d in np.unique(dim[ok]):
            if d not in self._quantiles:
                self._quantiles[int(d)] = chi2_quantile(int(d))
            sel = ok & (dim == d)
            self.above += int(np.count_nonzero(nis[sel] > self._quantiles[int(d)]))
        if estimates.innovation_sums is not None:
            sums = np.asarray(estimates.innovation_sums, float)
            self.innovation_sums = (
                sums.copy() if self.innovation_sums is None else (self.innovation_sums + sums)
            )
        flags = np.asarray(estimates.flags)
        self.flag_rows["outlier"] += int(np.count_nonzero(flags & Flag.OUTLIER))
        self.flag_rows["predict_only"] += int(np.count_nonzero(flags & Flag.PREDICT_ONLY))
        self.flag_rows["missing"] += int(np.count_nonzero(flags & Flag.MISSING))

    def median(self) -> float:
        if not self.updated:
            return math.nan
        c = np.cumsum(self.hist)
        i = int(np.searchsorted(c, 0.5 * self.updated))
        lo = _EDGES[max(i - 1, 0)]
        hi = _EDGES[min(i, len(_EDGES) - 1)]
        return float(10 ** (0.5 * (lo + hi)))

    def per_imu(self) -> tuple[dict[str, dict[str, SensorFit]], str | None]:
        """Per IMU and sensor, :class:`SensorFit`; and the IMU that fits worst."""
        sums = self.innovation_sums
        if sums is None:
            return {}, None
        n_imu = sums.shape[0] // 6
        names = self.imu_names or [f"imu{k}" for k in range(n_imu)]
        if len(names) != n_imu:
            raise ValueError(f"{len(names)} IMU names for {n_imu} IMUs' innovation sums")
        imus = {
            name: {
                sensor: SensorFit.from_sums(sums[6 * k + 3 * j : 6 * k + 3 * j + 3], unit)
                for j, (sensor, unit) in enumerate(SENSOR_UNITS.items())
            }
            for k, name in enumerate(names)
        }
        score = {}
        for k, name in enumerate(names):
            block = sums[6 * k : 6 * k + 6]
            if block[:, 0].sum() > 0:
                score[name] = block[:, 1].sum() / block[:, 0].sum()
        worst = max(score, key=score.__getitem__) if score else None
        return imus, worst

    def summary(
        self,
        restarts: int = 0,
        warnings: list[str] | None = None,
        stopped: str | None = None,
    ) -> FitSummary:
        """The :class:`FitSummary` of the rows added so far, judged.

        Args:
            restarts: filter restarts over those rows.
            warnings: what the checks before the run said.
            stopped: why the run stopped early (the summary is then marked partial).
        """
        imus, worst = self.per_imu()
        s = FitSummary(
            rows=self.rows,
            updated_rows=self.updated,
            mean_nis_per_channel=self.sum_nis / self.updated if self.updated else math.nan,
            median_nis_per_channel=self.median(),
            fraction_above_99=self.above / self.updated if self.updated else math.nan,
            outlier_rows=self.flag_rows["outlier"],
            predict_only_rows=self.flag_rows["predict_only"],
            missing_rows=self.flag_rows["missing"],
            zero_dropout_rows=self.zero_rows,
            restarts=restarts,
            warnings=list(warnings or []),
            imus=imus,
            worst_imu=worst,
            partial=stopped is not None,
            stopped=stopped,
        )
        s.judge()
        return s
