"""limbtrack: joint angles of human limbs from wearable IMUs.

The data flow, one module each::

    URDF --> limb.Limb --> measurement.MeasurementModel --> tracker.Tracker --> Estimates
            (joints, IMUs)   (gyro + accelerometer, by        (UKF over angle,
                              Pinocchio)                       velocity, acceleration)

after El-Gohary & McNames, "Human joint angles tracking with inertial sensors".
"""

from limbtrack.catalog import find_urdf
from limbtrack.errors import LimbtrackError
from limbtrack.io import Recording, read_recording_csv
from limbtrack.limb import ImuSite, Limb
from limbtrack.measurement import MeasurementModel, SensorNoise
from limbtrack.observability import analyze_observability
from limbtrack.process import ProcessModel
from limbtrack.scaling import scale_urdf
from limbtrack.tracker import Estimates, FilterSettings, Flag, Tracker

__version__ = "0.1.0"

__all__ = [
    "Estimates",
    "FilterSettings",
    "Flag",
    "ImuSite",
    "Limb",
    "LimbtrackError",
    "MeasurementModel",
    "ProcessModel",
    "Recording",
    "SensorNoise",
    "Tracker",
    "__version__",
    "analyze_observability",
    "find_urdf",
    "read_recording_csv",
    "scale_urdf",
]
