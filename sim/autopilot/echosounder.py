"""The simulated boat's echosounder, as Rover reports it: WATER_DEPTH (ardupilotmega 11038).

As `GCS_MAVLINK_Rover::send_water_depth`: only for a boat, only for a rangefinder facing down
(RNGFND1_ORIENT 25, ROTATION_PITCH_270) that has data; one message per sensor instance (here
one, id 0), in the EXTRA3 group or at the rate SET_MESSAGE_INTERVAL 11038 asks. `time_boot_ms`
is the send time (AP_HAL::millis()), lat/lng the AHRS position (0 before it has one), roll,
pitch and yaw the AHRS attitude, `distance` the rangefinder's, along the beam (not corrected
for tilt), `temperature` the water temperature the NMEA sounder gives (MTW), `healthy` its
status is Good: a bottom beyond RNGFND1_MAX_CM or nearer than RNGFND1_MIN_CM is out of range
(healthy 0, the distance clamped), and now and then there is no bottom echo at all (weed, a
wake's bubbles: healthy 0 at the maximum).

The depth is the lake's (`sim.water.LakeFields`) under the boat's true position, with the
rangefinder's noise (2 cm + 0.5 %); the temperature the lake's with 0.05 degC.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sim.water import LakeFields

if TYPE_CHECKING:
    from sim.autopilot.vehicle import SimAutopilot

PITCH_270 = 25
NO_ECHO_CHANCE = 0.02  # per measurement: no bottom echo (healthy 0)


class Echosounder:
    """The downward rangefinder of `vehicle` on the lake `fields`."""

    def __init__(self, vehicle: SimAutopilot, fields: LakeFields, seed: int) -> None:
        self.ap, self.fields = vehicle, fields
        self._rng = np.random.default_rng(seed)
        self.sent = 0
        self.unhealthy = 0

    @property
    def enabled(self) -> bool:
        p = self.ap.params
        return p["RNGFND1_TYPE"] != 0 and p["RNGFND1_ORIENT"] == PITCH_270

    def water_depth(self):
        """The WATER_DEPTH message now, or None (no downward rangefinder)."""
        if not self.enabled:
            return None
        ap, f = self.ap, self.fields
        s = ap.boat.state
        roll, pitch = ap.boat.attitude
        depth = f.depth(s.x, s.y)
        beam = depth / max(math.cos(roll) * math.cos(pitch), 0.5)
        beam += self._rng.normal(0.0, f.noise("depth", depth))
        lo, hi = ap.params["RNGFND1_MIN_CM"] / 100.0, ap.params["RNGFND1_MAX_CM"] / 100.0
        healthy = lo <= beam <= hi and self._rng.random() >= NO_ECHO_CHANCE
        distance = min(max(beam, lo), hi) if healthy else (lo if beam < lo else hi)
        temperature = f.value("temperature", s.x, s.y) + self._rng.normal(0.0, 0.05)
        lat = lon = 0
        if ap.ekf_ready:
            la, lo_ = ap.frame.to_geodetic(*ap.position())
            lat, lon = int(round(la * 1e7)), int(round(lo_ * 1e7))
        self.sent += 1
        self.unhealthy += not healthy
        yaw = math.atan2(math.sin(s.heading), math.cos(s.heading))
        return mavlink.MAVLink_water_depth_message(
            ap.time_boot_ms, 0, int(healthy), lat, lon, 0.0, roll, pitch, yaw,
            float(distance), float(temperature),
        )  # fmt: skip
