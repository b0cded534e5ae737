"""ArduPilot's MAVLink streams -> the filter's inputs: units, conventions, what "unknown" means.

Each function takes a pymavlink message (or anything with its fields) and the time it is
assigned on the filter's clock; mapping the autopilot's stamps onto that clock is the link's
job (`usvd.autopilot`), so these stay pure conversions. Units as MAVLink sends them:

- GPS_RAW_INT: lat/lon degE7, h_acc / vel_acc mm and mm/s (0 = not reported), eph = HDOP x 100
  (65535 = unknown), vel cm/s and cog cdeg (65535 = unknown).
- SCALED_IMU / RAW_IMU: gyro mrad/s, accelerometer mG, body FRD (ArduPilot fills RAW_IMU with
  the same scaled values).
- ATTITUDE: roll, pitch, yaw in rad (yaw clockwise from north).
- HEARTBEAT: base_mode's armed flag and Rover's custom_mode (HOLD stops the motors).
- VFR_HUD: throttle in integer percent, Rover's motor output -100..100 wrapped into a uint16.
"""

from __future__ import annotations

import math

from usvd.estimation.inputs import (
    GpsFix,
    Heading,
    Imu,
    Propulsion,
    Throttle,
    velocity_from_course,
)

GRAVITY = 9.80665  # m/s^2 per G
GPS_UERE_M = 2.0  # 1-sigma range error per unit HDOP, used when the receiver gives no h_acc
ATTITUDE_SIGMA_RAD = math.radians(3.0)  # ATTITUDE carries no accuracy; the EKF yaw is ~3 deg
ARMED_FLAG = 128  # MAV_MODE_FLAG_SAFETY_ARMED
ROVER_HOLD = 4  # Rover custom_mode HOLD: motors stopped


def gps_fix(msg, t: float) -> GpsFix:
    """GPS_RAW_INT -> GpsFix (no h_acc: HDOP x GPS_UERE_M when HDOP is known)."""
    h_acc = msg.h_acc / 1000.0 if getattr(msg, "h_acc", 0) else None
    if h_acc is None and msg.eph not in (0, 65535):
        h_acc = msg.eph / 100.0 * GPS_UERE_M
    vel_n = vel_e = None
    if msg.vel != 65535 and msg.cog != 65535:
        vel_n, vel_e = velocity_from_course(msg.vel / 100.0, math.radians(msg.cog / 100.0))
    vel_acc = msg.vel_acc / 1000.0 if getattr(msg, "vel_acc", 0) else None
    return GpsFix(
        t=t,
        lat=msg.lat * 1e-7,
        lon=msg.lon * 1e-7,
        h_acc_m=h_acc,
        fix_type=int(msg.fix_type),
        sats=None if msg.satellites_visible == 255 else int(msg.satellites_visible),
        vel_n=vel_n,
        vel_e=vel_e,
        vel_acc=vel_acc,
    )


def imu_sample(msg, t: float) -> Imu:
    """SCALED_IMU / RAW_IMU -> Imu: z gyro (mrad/s) and the accelerometer (mG -> m/s^2)."""
    g = GRAVITY / 1000.0
    return Imu(t=t, rate_rad_s=msg.zgyro / 1000.0, accel=(msg.xacc * g, msg.yacc * g, msg.zacc * g))


def attitude(msg, t: float, sigma_rad: float = ATTITUDE_SIGMA_RAD) -> Heading:
    """ATTITUDE -> Heading with its roll and pitch (they level the accelerometer)."""
    return Heading(t=t, heading_rad=msg.yaw, sigma_rad=sigma_rad, roll_rad=msg.roll,
                   pitch_rad=msg.pitch)  # fmt: skip


def propulsion(msg, t: float) -> Propulsion:
    """An autopilot HEARTBEAT -> Propulsion: driving unless disarmed or in HOLD."""
    armed = bool(msg.base_mode & ARMED_FLAG)
    return Propulsion(t=t, driving=armed and msg.custom_mode != ROVER_HOLD)


def throttle(msg, t: float) -> Throttle:
    """VFR_HUD -> Throttle (percent -> fraction). Rover sends its motors' throttle, -100..100,
    in the message's uint16 field, so reversing arrives wrapped (65529 is -7%)."""
    percent = msg.throttle - 65536 if msg.throttle >= 32768 else msg.throttle
    return Throttle(t=t, fraction=percent / 100.0)
