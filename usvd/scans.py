"""MAVLink range messages -> `RaySet` scan evidence: OBSTACLE_DISTANCE and DISTANCE_SENSOR.

OBSTACLE_DISTANCE (a lidar or depth camera: up to 72 rays) is read by
`usvd.autopilot.obstacle_rays`. DISTANCE_SENSOR is what ArduPilot streams for its own
rangefinders and for its proximity library (one message per orientation; the proximity
library's are the closest distance in each 45 degree sector, ids from 10). Each becomes a
fan of rays across the sensor's horizontal field of view, all with the one reading: the
water in front of the reading is free across the whole beam; where along the arc the echo
came from the sensor does not say, so the beam width travels with the rays (`beam_rad`) and
the mapper weighs a wide beam's end as an arc (`usvd.obstacles`).

Only the eight horizontal orientations (MAV_SENSOR_ROTATION_NONE .. YAW_315, i.e. 0-7, 45
degrees apart clockwise from the bow) are obstacle evidence; upward and downward sensors (a
depth sounder) are not. Angles are body frame, wrapped to (-180, 180] degrees: orientation 7
looks 45 degrees to port, not 315 to starboard. A DISTANCE_SENSOR scan is no forward scanner
(`RaySet.forward` False): the forward sensor's field-of-view cut does not apply to it.
`covariance` (cm^2; 0 and 255 = unknown) gives the range's sigma.
"""

from __future__ import annotations

import math

import numpy as np

from usvd.autopilot import RaySet, obstacle_rays
from usvd.clocks import SourceClock

HORIZONTAL_ORIENTATIONS = range(8)  # MAV_SENSOR_ROTATION_NONE .. MAV_SENSOR_ROTATION_YAW_315
PROXIMITY_IDS = range(10, 18)  # ArduPilot's PROXIMITY_SENSOR_ID_START + sector
PROXIMITY_SECTOR_RAD = math.radians(45.0)
RAY_SPACING_RAD = math.radians(1.0)  # rays across a wide beam, for its water evidence
UNKNOWN_COVARIANCE = (0, 255)
ARC_MIDDLE = 0.5  # the middle half of a wide beam's arc carries its evidence (usvd.obstacles)


def distance_sensor_rays(msg, clock: SourceClock) -> RaySet | None:
    """DISTANCE_SENSOR -> RaySet, or None for a sensor not looking horizontally.

    current_distance >= max_distance: nothing within range; below min_distance or UINT16_MAX:
    no reading. A beam with no horizontal_fov is narrow, except the proximity library's
    sector summaries (45 degrees).
    """
    if msg.orientation not in HORIZONTAL_ORIENTATIONS or msg.max_distance <= 0:
        return None
    fov = float(getattr(msg, "horizontal_fov", 0.0) or 0.0)
    if not (math.isfinite(fov) and 0.0 < fov < 2 * math.pi):
        fov = PROXIMITY_SECTOR_RAD if msg.id in PROXIMITY_IDS else 0.0
    n = max(1, math.ceil(fov / RAY_SPACING_RAD))
    centre = math.remainder(msg.orientation * math.pi / 4, 2 * math.pi)
    offset = fov * ((np.arange(n) + 0.5) / n - 0.5)
    angles = (centre + offset + math.pi) % (2 * math.pi) - math.pi
    d = msg.current_distance
    if d == 65535 or d < msg.min_distance:
        reading = math.nan
    elif d >= msg.max_distance:
        reading = math.inf
    else:
        reading = d / 100.0
    cov = int(getattr(msg, "covariance", 0))
    return RaySet(
        time=clock.ms(msg.time_boot_ms),
        angles=angles,
        ranges=np.full(n, reading),
        min_range=msg.min_distance / 100.0,
        max_range=msg.max_distance / 100.0,
        beam_rad=fov,
        range_sigma=0.0 if cov in UNKNOWN_COVARIANCE else math.sqrt(cov) / 100.0,
        forward=False,
        arc=np.abs(offset) <= fov * ARC_MIDDLE / 2,
    )


def scan_rays(msg, clock: SourceClock) -> RaySet | None:
    """The scan in an OBSTACLE_DISTANCE or DISTANCE_SENSOR message (None for other messages),
    timed by the sending component's `clock`."""
    mtype = msg.get_type()
    if mtype == "OBSTACLE_DISTANCE":
        return obstacle_rays(msg, clock)
    if mtype == "DISTANCE_SENSOR":
        return distance_sensor_rays(msg, clock)
    return None
