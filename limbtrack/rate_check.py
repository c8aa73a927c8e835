"""Does a stated sampling rate fit the readings? (``--rate`` for a recording without time)

Between two samples a time ``dt`` apart, an IMU's accelerometer sees the gravity direction
turn by what its gyro says the sensor turned: ``df = -(omega x f) dt`` (in the sensor's
axes, while linear acceleration is small next to gravity). :func:`limbtrack.fit.consistency`
fits the gain ``k`` of the accelerometer's change on the gyro's prediction over windows of
the recording; with the true ``dt`` it is about 1. A rate stated ``c`` times too high makes
every ``dt`` ``c`` times too short and the gain ``c``: the readings then suggest the rate
``rate / k``.

Only IMUs whose gyro explains their accelerometer well (correlation at least
:data:`MIN_CORRELATION`) vote, so that soft tissue or large linear accelerations do not
decide; with none, the readings cannot tell and the rate is taken as stated.
"""

from __future__ import annotations

import numpy as np

from limbtrack.errors import RecordingError
from limbtrack.fit import consistency
from limbtrack.io import Recording

#: Windows of the consistency fit [s of the stated time]: long enough that noise and the
#: wobble of a soft mounting average out, short enough that turns stay small.
WINDOW = 0.4
#: An IMU votes when the gyro's prediction explains its accelerometer this well.
MIN_CORRELATION = 0.6
#: The gain a true rate gives lies within this factor of 1 (measured: RING rigid and foam,
#: simulated chains: 0.9 to 1.2).
TOLERANCE = 1.4
#: Rates vendors commonly use [Hz], offered when one lies close to the suggestion.
USUAL_RATES = (25, 30, 40, 50, 60, 64, 100, 120, 128, 200, 240, 250, 256, 400, 500, 512, 1000)


def suggested_rate(recording: Recording, rate_hz: float) -> float | None:
    """The sampling rate [Hz] the readings suggest, for a recording timed at ``rate_hz``;
    None when no IMU's gyro explains its accelerometer well enough to tell."""
    gains = [
        c.gain
        for c in consistency(recording, window=WINDOW)
        if np.isfinite(c.gain) and c.gain > 0 and c.rho >= MIN_CORRELATION
    ]
    if not gains:
        return None
    return float(rate_hz / np.median(gains))


def check_rate(recording: Recording, rate_hz: float) -> None:
    """Raise when the readings suggest a rate far from ``rate_hz`` (see the module docstring).

    Raises:
        RecordingError: naming the stated rate and the rate the readings suggest.
    """
    rate = suggested_rate(recording, rate_hz)
    if rate is None or 1 / TOLERANCE < rate / rate_hz < TOLERANCE:
        return
    usual = min(USUAL_RATES, key=lambda r: abs(np.log(r / rate)))
    nearby = f" (perhaps {usual} Hz)" if abs(np.log(usual / rate)) < np.log(1.15) else ""
    raise RecordingError(
        f"{recording.source}: --rate {rate_hz:g} Hz does not fit the readings: the gyros and "
        f"the accelerometers agree at about {rate:.3g} Hz{nearby}; give the recording's true "
        "sampling rate"
    )
