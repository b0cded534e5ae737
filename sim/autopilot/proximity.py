"""The simulated Rover's proximity sensor (PRX1_TYPE 10, Rover SITL's) and its simple avoidance.

Proximity, as AP_Proximity_SITL and GCS_MAVLINK::send_proximity: eight 45 degree sectors, each
the distance along the sector's centre ray (body frame, clockwise from the bow) to the nearest
truth obstacle or the fence's edge, up to MAX_M; streamed as DISTANCE_SENSOR ids 10-17 with
orientation 0-7 (min 0, max 20000 cm, covariance and horizontal_fov 0), plus id 19 looking up
(orientation 24), in the EXTRA3 group or at the rate SET_MESSAGE_INTERVAL 132 asks.

Simple avoidance, as AC_Avoid::adjust_speed in Rover's GUIDED, RTL and AUTO: with AVOID_ENABLE
bit 2 (use proximity) each sector's obstacle limits the speed towards it so the boat can stop
AVOID_MARGIN short of it at WP_ACCEL; bit 1 (stop at fence) does the same for the fence when
FENCE_ENABLE is 1. The boat is held short of a wall however the companion steers it.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sim.obstacle_sensor import ObstacleSensor

if TYPE_CHECKING:
    from sim.autopilot.vehicle import SimAutopilot

SECTORS = 8
SECTOR_RAD = 2 * math.pi / SECTORS
MAX_M = 200.0
ID_START = 10  # PROXIMITY_SENSOR_ID_START
UPWARD_ID, UPWARD_ORIENTATION = 19, 24  # MAV_SENSOR_ROTATION_PITCH_90
UPDATE_S = 0.1  # AP_Proximity_SITL measures at 10 Hz
STOP_AT_FENCE, USE_PROXIMITY = 1, 2  # AVOID_ENABLE bits


class Proximity:
    """The proximity sectors of `vehicle` (when PRX1_TYPE is 10) and the avoidance limit."""

    def __init__(self, vehicle: SimAutopilot) -> None:
        self.ap = vehicle
        self.caster = ObstacleSensor(
            vehicle.truth, MAX_M, step=max(0.25, vehicle.truth.resolution / 4)
        )
        self._at = -math.inf
        self._sectors = np.full(SECTORS, math.inf)
        self._fence = np.full(SECTORS, math.inf)

    @property
    def enabled(self) -> bool:
        return self.ap.params["PRX1_TYPE"] == 10

    def _measure(self) -> None:
        ap = self.ap
        if ap.t - self._at < UPDATE_S:
            return
        self._at = ap.t
        s = ap.boat.state
        bearings = s.heading + SECTOR_RAD * np.arange(SECTORS)
        fence = ap.fence
        self._fence = np.array([fence.distance(s.x, s.y, b, MAX_M) for b in bearings])
        self._sectors = np.minimum(self.caster.cast(s.x, s.y, bearings), self._fence)

    def sectors(self) -> np.ndarray:
        """Metres per sector (0 the bow, clockwise), inf where nothing within MAX_M."""
        self._measure()
        return self._sectors

    def distance_sensors(self) -> list:
        """The DISTANCE_SENSOR messages of one send_proximity (none without the sensor)."""
        if not self.enabled:
            return []
        ap = self.ap
        cm = np.where(np.isfinite(self.sectors()), np.round(self._sectors * 100), MAX_M * 100)
        max_cm = int(MAX_M * 100)
        out = [
            mavlink.MAVLink_distance_sensor_message(
                ap.time_boot_ms,
                0,
                max_cm,
                int(min(cm[i], max_cm)),
                mavlink.MAV_DISTANCE_SENSOR_LASER,
                ID_START + i,
                i,
                0,
            )
            for i in range(SECTORS)
        ]
        out.append(
            mavlink.MAVLink_distance_sensor_message(
                ap.time_boot_ms,
                0,
                max_cm,
                max_cm,
                mavlink.MAV_DISTANCE_SENSOR_LASER,
                UPWARD_ID,
                UPWARD_ORIENTATION,
                0,
            )
        )
        return out

    def limit_speed(self, speed: float) -> float:
        """AC_Avoid::adjust_speed: the forward `speed` (m/s) the obstacles allow."""
        p = self.ap.params
        bits = int(p["AVOID_ENABLE"])
        if speed <= 0 or not bits:
            return speed
        d = np.full(SECTORS, math.inf)
        if bits & USE_PROXIMITY and self.enabled:
            d = np.minimum(d, self.sectors())
        if bits & STOP_AT_FENCE and p["FENCE_ENABLE"]:
            self._measure()
            d = np.minimum(d, self._fence)
        cos = np.cos(SECTOR_RAD * np.arange(SECTORS))
        ahead = (cos > 1e-6) & np.isfinite(d)
        if not ahead.any():
            return speed
        room = np.maximum(d[ahead] - p["AVOID_MARGIN"], 0.0)
        allowed = np.sqrt(2 * p["WP_ACCEL"] * room) / cos[ahead]
        return float(min(speed, allowed.min()))
