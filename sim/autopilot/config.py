"""The simulation's own settings (`SimConfig`): speed-up, seed, boot / GPS / EKF timeline, sensor
noise, GPS outages, pump wiring, scanner clock and signing, checked when made.

Apart from the ArduPilot parameter table (`sim.autopilot.params`, which it may override):
these are facts about the simulated world, not settings a real Rover has.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from sim.autopilot.params import ROVER_PARAMS, param_error
from sim.scanner import STAMPS
from usvd.fence import Fence


@dataclass
class SimConfig:
    """Simulation flags (the ArduPilot parameters live in `SimAutopilot.params`)."""

    speedup: float = 1.0
    seed: int = 0
    dt: float = 0.02  # physics and control step (50 Hz, Rover's loop rate)
    boot_s: float = 1.0  # INITIALISING before MANUAL
    gps_fix_s: float = 10.0
    ekf_s: float = 40.0
    stream_rate_hz: float = 1.0  # initial rate of every stream group (SRx_* defaults)
    sensor_range_m: float = 30.0
    sensor_noise_m: float = 0.0
    disturbances: bool = True  # seeded light current and breeze
    gps_sigma_m: float = 1.0
    gps_bias_sigma_m: float = 0.5
    gps_outages: tuple[tuple[float, float], ...] = ()  # (start, end) s: receiver off
    pump_relay: int = 0
    pump_servo: int = 9
    scanner_stamp: str = "unix"  # the scanner component's time_usec: "unix" or "boot"
    scanner_rate_hz: float = 10.0
    scanner_clock_offset_s: float = 0.0  # its UNIX clock minus the GPS's
    params: dict[str, float] = field(default_factory=dict)  # overrides of ROVER_PARAMS
    signing_key: bytes | None = None  # MAVLink 2 signing on every link (usvd.mavsign)
    fence: Fence | None = None  # the geofence stored at boot (as if uploaded earlier)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.speedup) and self.speedup > 0):
            raise ValueError(f"speedup must be a positive number, got {self.speedup}")
        if not 0 <= self.gps_fix_s <= self.ekf_s:
            raise ValueError("need 0 <= gps_fix_s <= ekf_s")
        if not (math.isfinite(self.stream_rate_hz) and self.stream_rate_hz >= 0):
            raise ValueError(f"stream rate must be >= 0 Hz, got {self.stream_rate_hz}")
        if self.scanner_stamp not in STAMPS:
            raise ValueError(f"scanner stamp must be unix or boot, got {self.scanner_stamp!r}")
        if not (math.isfinite(self.scanner_rate_hz) and self.scanner_rate_hz > 0):
            raise ValueError(f"scanner rate must be > 0 Hz, got {self.scanner_rate_hz}")
        if not math.isfinite(self.scanner_clock_offset_s):
            raise ValueError("the scanner's clock offset must be a finite number")
        unknown = set(self.params) - set(ROVER_PARAMS)
        if unknown:
            raise ValueError(f"unknown parameter(s): {', '.join(sorted(unknown))}")
        for name, value in self.params.items():
            error = param_error(name, float(value))
            if error:
                raise ValueError(error)
