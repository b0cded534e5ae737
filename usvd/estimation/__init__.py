"""GPS/IMU fusion: the input dataclasses and the pose filter the daemon runs."""

from usvd.estimation.filter import Estimate, FilterConfig, InitialGuess, PoseFilter, Verdict
from usvd.estimation.inputs import (
    FIX_2D,
    FIX_3D,
    FIX_NO_FIX,
    GpsFix,
    Heading,
    Imu,
    Measurement,
    Propulsion,
    Throttle,
    velocity_from_course,
)
from usvd.estimation.motion import ProcessNoise

__all__ = [
    "FIX_2D",
    "FIX_3D",
    "FIX_NO_FIX",
    "Estimate",
    "FilterConfig",
    "GpsFix",
    "Heading",
    "Imu",
    "InitialGuess",
    "Measurement",
    "PoseFilter",
    "Propulsion",
    "ProcessNoise",
    "Throttle",
    "Verdict",
    "velocity_from_course",
]
