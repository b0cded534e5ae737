"""A simulated ArduPilot Rover (boat frame) that speaks real MAVLink 2 (`usvd sim`).

The package is being split into one module per job; `vehicle` still holds most of it.
"""

from sim.autopilot.modes import GUIDED, HOLD
from sim.autopilot.vehicle import SimAutopilot, SimConfig, main, mavlink

__all__ = ["GUIDED", "HOLD", "SimAutopilot", "SimConfig", "main", "mavlink"]
