"""Angle helpers shared by the autopilot's controllers, guidance and telemetry.

Compass convention throughout: radians clockwise from north, positions in ENU metres.
"""

import math


def wrap_pi(a: float) -> float:
    """`a` wrapped to [-pi, pi]."""
    return math.remainder(a, 2 * math.pi)


def bearing(x0: float, y0: float, x1: float, y1: float) -> float:
    """Compass bearing (radians, clockwise from north) from (x0, y0) to (x1, y1), ENU metres."""
    return math.atan2(x1 - x0, y1 - y0)
