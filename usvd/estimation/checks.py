"""Sanity checks of single measurements, before they go near the filter state.

Each check returns None for a usable measurement, or the reason it is refused (a short word the
filter counts and reports). They look at one message only; the filter adds the checks that
need its state (time order, distance from the estimate, the chi-square gate).
"""

from __future__ import annotations

import math
import numbers

from usvd.estimation.inputs import GpsFix, Heading, Imu, Propulsion, Throttle

# Beyond these a value is not a measurement (and its square could overflow the arithmetic).
MAX_H_ACC_M = 1000.0
MAX_SPEED_M_S = 100.0
MAX_SIGMA_RAD = 2.0 * math.pi


def _numbers(*values: object, optional: bool = False) -> bool:
    """All values are real numbers (not bools; None allowed when `optional`)."""
    for v in values:
        if type(v) is float or type(v) is int:  # the common case, without the ABC check
            continue
        if (optional and v is None) or (isinstance(v, numbers.Real) and not isinstance(v, bool)):
            continue
        return False
    return True


def _finite(*values: float | None) -> bool:
    return all(v is None or math.isfinite(v) for v in values)


def check_gps(fix: GpsFix, min_fix_type: int) -> str | None:
    """Why a fix is unusable on its own ("no_fix", "not_finite", "invalid"), or None."""
    if not isinstance(fix.fix_type, numbers.Integral) or isinstance(fix.fix_type, bool):
        return "invalid"
    if fix.fix_type < min_fix_type:
        return "no_fix"
    optional = (fix.h_acc_m, fix.vel_n, fix.vel_e, fix.vel_acc)
    if not (_numbers(fix.lat, fix.lon) and _numbers(*optional, optional=True)):
        return "invalid"
    if not _finite(fix.lat, fix.lon, *optional):
        return "not_finite"
    if not (-90.0 <= fix.lat <= 90.0 and -180.0 <= fix.lon <= 180.0):
        return "invalid"
    if fix.h_acc_m is not None and not 0.0 < fix.h_acc_m <= MAX_H_ACC_M:
        return "invalid"
    if fix.vel_acc is not None and not 0.0 < fix.vel_acc <= MAX_SPEED_M_S:
        return "invalid"
    if (fix.vel_n is None) != (fix.vel_e is None):
        return "invalid"
    if fix.vel_n is not None and math.hypot(fix.vel_n, fix.vel_e) > MAX_SPEED_M_S:
        return "invalid"
    return None


def check_imu(imu: Imu, max_rate_rad_s: float, max_accel_m_s2: float) -> str | None:
    """Why an IMU sample is unusable ("invalid", "not_finite", "out_of_range"), or None."""
    accel = imu.accel if imu.accel is not None else ()
    if not isinstance(accel, tuple) or len(accel) not in (0, 3):
        return "invalid"
    if not _numbers(imu.rate_rad_s, *accel):
        return "invalid"
    if not _finite(imu.rate_rad_s, *accel):
        return "not_finite"
    if abs(imu.rate_rad_s) > max_rate_rad_s or any(abs(a) > max_accel_m_s2 for a in accel):
        return "out_of_range"
    return None


def check_heading(heading: Heading) -> str | None:
    """Why a heading is unusable ("invalid", "not_finite"), or None."""
    tilt = (heading.roll_rad, heading.pitch_rad)
    if not (_numbers(heading.heading_rad, heading.sigma_rad) and _numbers(*tilt, optional=True)):
        return "invalid"
    if not _finite(heading.heading_rad, heading.sigma_rad, *tilt):
        return "not_finite"
    if not 0.0 < heading.sigma_rad <= MAX_SIGMA_RAD:
        return "invalid"
    if (tilt[0] is None) != (tilt[1] is None) or any(
        v is not None and abs(v) > math.pi for v in tilt
    ):
        return "invalid"
    return None


def check_propulsion(propulsion: Propulsion) -> str | None:
    """Why a propulsion state is unusable ("invalid"), or None."""
    return None if isinstance(propulsion.driving, bool) else "invalid"


def check_throttle(throttle: Throttle) -> str | None:
    """Why a throttle reading is unusable ("invalid": not a number in [-1, 1]), or None."""
    if not _numbers(throttle.fraction) or not -1.0 <= float(throttle.fraction) <= 1.0:
        return "invalid"
    return None
