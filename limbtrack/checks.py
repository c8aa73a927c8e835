"""Checks on recordings before tracking: units, and saturated samples.

The most common mistakes with real IMU exports are units: a gyroscope in deg/s read as
rad/s (every rate 57 times too large), an accelerometer in g read as m/s^2 (gravity reads
1.0). :func:`check_units` detects both from the data and names the fix; :func:`convert_units`
applies it. Saturated samples — a channel pinned at the sensor's range — are found by the
range when it is known, else by a flat top at the channel's extreme; they are left out of
the update and flagged.

The range check on the gyro only sees deg/s when the limb moves fast (a slow motion in deg/s
stays under :data:`MAX_PLAUSIBLE_RATE`); :func:`limbtrack.fit.check_recording` catches it at
any speed, from how far the accelerometers see gravity turn per turn the gyros predict.
"""

from __future__ import annotations

import numpy as np

from limbtrack.errors import RecordingError
from limbtrack.io import Recording

DEG = np.pi / 180.0
G0 = 9.80665  # [m/s^2]
GYRO_UNITS = {"rad/s": 1.0, "deg/s": DEG}
ACCEL_UNITS = {"m/s2": 1.0, "m/s^2": 1.0, "g": G0}
#: A gyro whose 99th-percentile rate exceeds this is taken to be in deg/s [rad/s] (human
#: limbs rarely pass 20 rad/s; 35 rad/s is 2000 deg/s, the range of most MEMS gyros).
MAX_PLAUSIBLE_RATE = 35.0
#: Below this median gyro rate the limb is taken to be at rest, and the readings do not tell
#: the unit of the time stamps [rad/s].
MIN_MOTION_RATE = 0.1


def convert_units(
    recording: Recording, gyro_unit: str = "rad/s", accel_unit: str = "m/s2"
) -> Recording:
    """The recording in SI units (rad/s, m/s^2) from the given units, in place.

    Raises:
        RecordingError: for an unknown unit, naming the valid ones.
    """
    if gyro_unit not in GYRO_UNITS:
        raise RecordingError(f"unknown gyro unit {gyro_unit!r}; valid: {', '.join(GYRO_UNITS)}")
    if accel_unit not in ACCEL_UNITS:
        raise RecordingError(
            f"unknown accelerometer unit {accel_unit!r}; valid: {', '.join(ACCEL_UNITS)}"
        )
    recording.gyro *= GYRO_UNITS[gyro_unit]
    recording.accel *= ACCEL_UNITS[accel_unit]
    return recording


def _gyro_over_gravity(recording: Recording) -> float | None:
    """How much the gyros say the gravity direction turned, over how much it turned.

    Between samples i and i+1 the accelerometer's direction a_i/|a_i| turns by an angle
    o_i; the gyro predicts |omega_i x a_i/|a_i|| dt_i (only rotation about an axis other
    than gravity turns it). Summed over the recording, the ratio is about 1 (or below: linear
    acceleration and noise turn the accelerometer too) when the time stamps are in seconds,
    and about 1000 when they are in milliseconds. None when the readings cannot tell: no
    finite readings, an accelerometer that never turns, or a limb at rest (median rate below
    :data:`MIN_MOTION_RATE`, where sensor noise alone turns the directions).
    """
    dt = np.diff(recording.time)
    with np.errstate(invalid="ignore"):
        rates = np.linalg.norm(recording.gyro, axis=2)
    if not np.isfinite(rates).any() or np.nanmedian(rates) < MIN_MOTION_RATE:
        return None
    predicted = observed = 0.0
    for k in range(len(recording.imu_names)):
        acc, gyr = recording.accel[:, k], recording.gyro[:, k]
        with np.errstate(invalid="ignore", divide="ignore"):
            unit = acc / np.linalg.norm(acc, axis=1, keepdims=True)
            turn = np.arccos(np.clip(np.sum(unit[:-1] * unit[1:], axis=1), -1.0, 1.0))
            rate = np.linalg.norm(np.cross(gyr[:-1], unit[:-1]), axis=1)
        ok = np.isfinite(turn) & np.isfinite(rate)
        predicted += float(np.sum(rate[ok] * dt[ok]))
        observed += float(np.sum(turn[ok]))
    return predicted / observed if observed > 1e-9 else None


def time_unit_problem(recording: Recording) -> str | None:
    """Why the time stamps look like milliseconds or microseconds rather than seconds, or
    None if they look like seconds.

    The rule, for the median step dt of the time column:

    * dt < 0.5: seconds (a rate above 2 Hz). Never refused.
    * otherwise the readings decide (:func:`_gyro_over_gravity`): if the gyros turn the
      gravity direction more than 10 times as far as the accelerometers see it turn, the
      time stamps are too large, i.e. not seconds; below 3 times they are seconds (a
      genuine 2 Hz recording of a moving limb passes).
    * if the readings cannot tell (a limb at rest, or a ratio from 3 to 10): steps of 1 or
      more that are whole numbers (1, 4, 8, 10 ms; 1000, 8000 us) are counts of ms or us;
      other steps are taken as seconds.

    A limb at rest recorded at 2 kHz with time stamps in ms (steps of 0.5) cannot be told
    from a 2 Hz recording in seconds, and passes.
    """
    if len(recording) < 3:
        return None
    steps = np.diff(recording.time)
    step = float(np.median(steps))
    if step < 0.5:
        return None
    ratio = _gyro_over_gravity(recording)
    if ratio is not None and ratio > 10.0:
        why = f"the gyros turn {ratio:.0f} times as far as the accelerometers"
    elif ratio is not None and ratio < 3.0:
        return None
    elif step >= 1.0 and float(np.median(np.abs(steps - np.round(steps)))) < 1e-6 * step:
        why = "whole-number steps"
    else:
        return None
    unit = "microseconds" if step >= 500 else "milliseconds"
    return (
        f"{recording.source}: the time column steps by {step:g} (median; {why}): it looks "
        f"like {unit}, not seconds. Convert the 'time' column to seconds [s]"
    )


def check_units(recording: Recording, gravity: float = 9.81) -> None:
    """Raise if the readings look like deg/s or g rather than rad/s and m/s^2, or the time
    stamps like milliseconds or microseconds rather than seconds (see
    :func:`time_unit_problem` for the rule).

    Raises:
        RecordingError: naming the IMU, what was seen and the fix (``--gyro-unit deg/s`` or
            ``--accel-unit g``).
    """
    problem = time_unit_problem(recording)
    if problem is not None:
        raise RecordingError(problem)
    for k, name in enumerate(recording.imu_names):
        acc = np.linalg.norm(recording.accel[:, k], axis=1)
        acc = acc[np.isfinite(acc)]
        if acc.size and 0.3 * gravity / G0 < np.median(acc) < 3.0 * gravity / G0:
            raise RecordingError(
                f"{recording.source}: IMU {name!r} accelerometer magnitude has median "
                f"{np.median(acc):.2f}; at about 1 it is in g, not m/s^2. Convert it or pass "
                "--accel-unit g (API: limbtrack.checks.convert_units)"
            )
        rate = np.linalg.norm(recording.gyro[:, k], axis=1)
        rate = rate[np.isfinite(rate)]
        if rate.size and np.percentile(rate, 99) > MAX_PLAUSIBLE_RATE:
            raise RecordingError(
                f"{recording.source}: IMU {name!r} gyro reaches {np.percentile(rate, 99):.0f} "
                f"(99th percentile), beyond {MAX_PLAUSIBLE_RATE:g} rad/s; it is probably in deg/s. "
                "Convert it or pass --gyro-unit deg/s (API: limbtrack.checks.convert_units)"
            )


#: A clipped sensor with a noisy plateau: a sensor whose magnitude on any axis comes, at
#: least :data:`CLIP_EVENTS` separate times (over its three axes, which share one full
#: scale) and each time for two samples or more, within :data:`CLIP_BAND` of its largest
#: is clipped there (smooth motion does not bring separate
#: peaks to one ceiling). Only above a magnitude limb motion of this kind rarely reaches:
#: gyro 4 rad/s, accelerometer 1.5 g. Measured: no channel of the real recordings in
#: ../shared/data (OpenAXES, RING, Xsens, APDM); a 2-6 sample noise band (6 std) widened
#: the band with the motion and flagged RING's fastest swings.
CLIP_EVENTS = 3
CLIP_BAND = 0.01
CLIP_LEVELS = (4.0, 1.5 * G0)


def saturation_mask(
    recording: Recording,
    gyro_range: float | None = None,
    accel_range: float | None = None,
    flat_run: int = 3,
) -> np.ndarray:
    """Channels at the sensor's range, shape (N, n_imu, 6) of bool ([gyro xyz, accel xyz]).

    With a range [rad/s, m/s^2], a channel is saturated at 99.5 % of it or beyond. Without,
    a channel is saturated where it sits at its own largest magnitude for ``flat_run`` or more
    samples in a row, above a level no human limb reaches unsaturated-free (gyro 10 rad/s,
    accelerometer 4 g): the flat top of a clipped signal; or where its peaks reach a noisy
    plateau (:data:`CLIP_EVENTS`): every sample within the plateau's band of the largest
    magnitude, of either sign, is saturated.
    """
    data = np.concatenate([recording.gyro, recording.accel], axis=2)
    mask = np.zeros(data.shape, dtype=bool)
    with np.errstate(invalid="ignore"):
        for block, rng, level, clip_level in (
            (slice(0, 3), gyro_range, 10.0, CLIP_LEVELS[0]),
            (slice(3, 6), accel_range, 4 * G0, CLIP_LEVELS[1]),
        ):
            values = np.abs(data[:, :, block])
            if rng is not None:
                mask[:, :, block] = values >= 0.995 * rng
                continue
            peak = np.nanmax(np.where(np.isfinite(values), values, -np.inf), axis=0)
            mask[:, :, block] = _runs_at(values == peak, flat_run) & (peak > level)
            mask[:, :, block] |= _noisy_plateau(data[:, :, block], peak, clip_level)
    return mask


def _runs_at(at: np.ndarray, length: int) -> np.ndarray:
    """The samples (N, ...) of runs of ``at`` at least ``length`` long."""
    run = np.zeros(at.shape[1:], dtype=int)
    runs = np.zeros(at.shape, dtype=int)
    for i in range(len(at)):
        run = np.where(at[i], run + 1, 0)
        runs[i] = run
    keep = runs >= length
    for i in range(len(at) - 2, -1, -1):
        keep[i] |= at[i] & keep[i + 1]
    return keep


def _noisy_plateau(x: np.ndarray, peak: np.ndarray, level: float) -> np.ndarray:
    """The samples (N, n_imu, 3) of a sensor's three axes x that reach a noisy plateau at
    its largest magnitude (``peak`` (n_imu, 3): per axis; the three share one full scale):
    see :data:`CLIP_EVENTS`."""
    top = np.max(np.where(np.isfinite(peak), peak, -np.inf), axis=1)  # (n_imu,)
    # a missing sample (a held repeat made NaN) continues the run it interrupts
    rows = np.where(np.isfinite(x), np.arange(len(x))[:, None, None], 0)
    filled = np.take_along_axis(x, np.maximum.accumulate(rows, axis=0), axis=0)
    near = np.abs(filled) >= ((1.0 - CLIP_BAND) * top)[None, :, None]
    long = _runs_at(near, 2)
    starts = long & ~np.concatenate([np.zeros((1, *near.shape[1:]), bool), long[:-1]])
    events = np.count_nonzero(starts, axis=(0, 2))  # (n_imu,), over the three axes
    clipped = (events >= CLIP_EVENTS) & (top > level) & np.isfinite(top)
    out = np.zeros(x.shape, dtype=bool)
    for k in np.flatnonzero(clipped):
        # the plateau's level and noise from its samples: its largest lies about 3 of its
        # stds above the level, so everything down to about 6 stds below is the plateau
        level_k = float(np.median(np.abs(filled[:, k][near[:, k]])))
        out[:, k] = np.abs(x[:, k]) >= level_k - 2.0 * (top[k] - level_k)  # NaN: False
    return out
