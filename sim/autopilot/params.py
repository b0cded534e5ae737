"""The simulated Rover's parameter table: which ArduPilot parameters it has, their defaults (as
Rover's) and the values each may take.

Its own module because the table is read by the configuration (`--param` overrides), the
controllers and the PARAM_* protocol alike; a value outside its range is refused with a reason.
"""

from __future__ import annotations

import math

from sim.relays import RELAY_PARAM_RANGES, RELAY_PARAMS

# the ArduPilot parameters the simulation uses (names and defaults as Rover's)
ROVER_PARAMS: dict[str, float] = {
    "SYSID_THISMAV": 1,
    "SYSID_MYGCS": 255,  # the GCS failsafe counts heartbeats from this system id only
    "WP_SPEED": 2.0,  # m/s
    "WP_RADIUS": 2.0,  # m
    "WP_ACCEL": 0.5,  # m/s^2, used to slow down for the destination
    "WP_PIVOT_ANGLE": 60.0,  # deg: a skid-steering boat turns on the spot beyond this error
    "LOIT_RADIUS": 2.0,  # m
    "LOIT_SPEED_GAIN": 0.5,
    "LOIT_TYPE": 0,  # 0: forward or reverse to the point, 1: forward only
    "CRUISE_SPEED": 2.0,
    "GUID_TIMEOUT": 3.0,  # s, velocity / heading targets
    "ATC_STR_ANG_P": 2.0,
    "ATC_STR_RAT_MAX": 40.0,  # deg/s
    "ATC_STR_RAT_P": 0.5,
    "ATC_STR_RAT_I": 0.2,
    "ATC_SPEED_P": 0.3,
    "ATC_SPEED_I": 0.3,
    "FS_ACTION": 2,  # Hold (the only action simulated)
    "FS_TIMEOUT": 1.5,  # s
    "FS_GCS_ENABLE": 0,
    "FS_GCS_TIMEOUT": 5.0,  # s
    "FS_EKF_ACTION": 1,  # EKF failsafe: 1 Hold, 0 report only
    "BATT_CAPACITY": 20000,  # mAh
    "BATT_LOW_MAH": 0,  # battery failsafe when this much is left (0: off)
    "BATT_FS_LOW_ACT": 0,  # its action: 0 none, 1 RTL, 2 Hold
    "SIM_GPS1_ENABLE": 1,  # SITL: 0 switches the GPS receiver off (an outage)
    "FENCE_ENABLE": 0,  # 1: the breach action (sim.autopilot.fence)
    "FENCE_ACTION": 1,  # 0 report only, 1 RTL, 2 Hold
    "PRX1_TYPE": 0,  # 10: SITL proximity, eight sectors to obstacles and the fence
    "AVOID_ENABLE": 3,  # bits: 1 stop at the fence, 2 use the proximity sensor
    "AVOID_MARGIN": 2.0,  # m kept from obstacles by simple avoidance
    # the boat's echosounder (sim.autopilot.echosounder): Rover's default is no rangefinder;
    # the simulated boat carries an NMEA one (17) looking down (25), so Rover sends WATER_DEPTH
    "RNGFND1_TYPE": 17,  # 0: none
    "RNGFND1_ORIENT": 25,  # ROTATION_PITCH_270; anything else: no WATER_DEPTH
    "RNGFND1_MIN_CM": 30,
    "RNGFND1_MAX_CM": 5000,
    **RELAY_PARAMS,  # RELAYn_FUNCTION: relay 0 only, as on Rover SITL
}

# the values each parameter may take here: (lowest, highest, whole numbers only); inside
# Rover's documented ranges, narrowed where a value would stall or break the simulation
# (a zero CRUISE_SPEED or BATT_CAPACITY divides by zero; FS_ACTION simulates Hold only)
PARAM_RANGES: dict[str, tuple[float, float, bool]] = {
    "SYSID_THISMAV": (1, 255, True),
    "SYSID_MYGCS": (1, 255, True),
    "WP_SPEED": (0.1, 100.0, False),
    "WP_RADIUS": (0.1, 1000.0, False),
    "WP_ACCEL": (0.1, 100.0, False),
    "WP_PIVOT_ANGLE": (0.0, 360.0, False),
    "LOIT_RADIUS": (0.0, 20.0, False),
    "LOIT_SPEED_GAIN": (0.0, 5.0, False),
    "LOIT_TYPE": (0, 2, True),
    "CRUISE_SPEED": (0.1, 100.0, False),
    "GUID_TIMEOUT": (0.1, 60.0, False),
    "ATC_STR_ANG_P": (0.1, 10.0, False),
    "ATC_STR_RAT_MAX": (1.0, 1000.0, False),
    "ATC_STR_RAT_P": (0.0, 2.0, False),
    "ATC_STR_RAT_I": (0.0, 2.0, False),
    "ATC_SPEED_P": (0.0, 2.0, False),
    "ATC_SPEED_I": (0.0, 2.0, False),
    "FS_ACTION": (2, 2, True),
    "FS_TIMEOUT": (0.1, 60.0, False),
    "FS_GCS_ENABLE": (0, 2, True),
    "FS_GCS_TIMEOUT": (0.1, 120.0, False),
    "FS_EKF_ACTION": (0, 1, True),
    "BATT_CAPACITY": (1, 1_000_000, True),
    "BATT_LOW_MAH": (0, 1_000_000, True),
    "BATT_FS_LOW_ACT": (0, 2, True),
    "SIM_GPS1_ENABLE": (0, 1, True),
    "FENCE_ENABLE": (0, 1, True),
    "FENCE_ACTION": (0, 2, True),
    "PRX1_TYPE": (0, 10, True),
    "AVOID_ENABLE": (0, 7, True),
    "AVOID_MARGIN": (0.0, 10.0, False),
    "RNGFND1_TYPE": (0, 40, True),
    "RNGFND1_ORIENT": (0, 101, True),
    "RNGFND1_MIN_CM": (0, 32767, True),
    "RNGFND1_MAX_CM": (1, 32767, True),
    **RELAY_PARAM_RANGES,
}


def param_error(name: str, value: float) -> str | None:
    """Why `value` cannot be set for parameter `name`, or None when it can."""
    if name not in PARAM_RANGES:
        return f"unknown parameter {name}"
    lo, hi, whole = PARAM_RANGES[name]
    if not (math.isfinite(value) and lo <= value <= hi) or (whole and value != int(value)):
        kind = "a whole number" if whole else "a number"
        return f"{name} must be {kind} in [{lo:g}, {hi:g}], got {value:g}"
    return None
