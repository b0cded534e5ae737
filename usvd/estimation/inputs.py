"""The filter's inputs: plain dataclasses, each with its own timestamp, whatever the source.

The same dataclasses serve MAVLink (GPS_RAW_INT, RAW_IMU / SCALED_IMU, ATTITUDE, HEARTBEAT,
VFR_HUD) and
a serial GPS, so the filter knows nothing of either. Conventions, stated once:

- `t`: seconds on one clock shared by all inputs of a filter, taken from the message (e.g. the
  autopilot's time_boot_ms / time_usec), not from its arrival.
- Headings and courses: radians clockwise from true north, like MAVLink ATTITUDE.yaw and a
  compass (0 = north, pi/2 = east); any range, the filter wraps them.
- Yaw rate: radians per second about the body z axis pointing down (FRD, as RAW_IMU zgyro), so
  positive = turning to starboard = heading increasing.
- Accelerations: the accelerometer's specific force in the body frame (FRD: x forward, y
  starboard, z down), m/s^2, as RAW_IMU / SCALED_IMU xacc, yacc, zacc: a boat at rest and level
  reads (0, 0, -9.81). Roll and pitch: radians, as MAVLink ATTITUDE (roll right, pitch nose up).
- Velocities: metres per second over ground, north and east components.
- Fix type: MAVLink GPS_FIX_TYPE (0 no GPS, 1 no fix, 2 2D, 3 3D, 4 DGPS, 5 RTK float, 6 RTK fixed).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

FIX_NONE, FIX_NO_FIX, FIX_2D, FIX_3D, FIX_DGPS, FIX_RTK_FLOAT, FIX_RTK_FIXED = range(7)


@dataclass(frozen=True)
class GpsFix:
    """One GPS solution: position (degrees), its 1-sigma horizontal accuracy, optional velocity.

    `h_acc_m` is the receiver's 1-sigma horizontal accuracy (GPS_RAW_INT h_acc, u-blox hAcc),
    used as the standard deviation of each of east and north; None = not reported.
    `vel_n` / `vel_e` are None when the source gives no velocity; `vel_acc` (m/s, 1-sigma per
    axis) None = not reported.
    """

    t: float
    lat: float
    lon: float
    h_acc_m: float | None = None
    fix_type: int = FIX_3D
    sats: int | None = None
    vel_n: float | None = None
    vel_e: float | None = None
    vel_acc: float | None = None


@dataclass(frozen=True)
class Imu:
    """One IMU sample: the yaw rate (rad/s, positive turning to starboard) and, if the source
    has one, the accelerometer's specific force (x, y, z body FRD, m/s^2)."""

    t: float
    rate_rad_s: float
    accel: tuple[float, float, float] | None = None


@dataclass(frozen=True)
class Heading:
    """One heading (rad clockwise from north) from the autopilot's attitude or a compass, with
    the roll and pitch of the same attitude when the source has them (they level the
    accelerometer)."""

    t: float
    heading_rad: float
    sigma_rad: float
    roll_rad: float | None = None
    pitch_rad: float | None = None


@dataclass(frozen=True)
class Propulsion:
    """Whether the autopilot is driving the boat's motors: False in HOLD or disarmed (the
    motors are stopped, the boat slows to a stop through the water)."""

    t: float
    driving: bool


@dataclass(frozen=True)
class Throttle:
    """The autopilot's throttle output as a fraction of full forward thrust (0..1; MAVLink
    VFR_HUD.throttle / 100): with the speed through the water it teaches the filter the hull's
    throttle-to-speed relation (`usvd.estimation.throttle`)."""

    t: float
    fraction: float


Measurement = GpsFix | Imu | Heading | Propulsion | Throttle


def velocity_from_course(speed_m_s: float, course_rad: float) -> tuple[float, float]:
    """Speed and course over ground (GPS_RAW_INT vel / cog, NMEA RMC) -> (vel_n, vel_e)."""
    return speed_m_s * math.cos(course_rad), speed_m_s * math.sin(course_rad)
