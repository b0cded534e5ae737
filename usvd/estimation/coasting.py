"""How fast a boat with its motors stopped can still be going through the water.

With the motors stopped (HOLD, disarmed) a boat coasts to rest through the water (the current
still carries it): its speed along the heading is then within
    max(rest_sigma, |speed when they stopped| exp(-t / tau))
of zero. That bounds what an accelerometer's integrated errors (its bias, gravity leaking in
through the attitude's error) can make of the speed in a GPS outage; and with the speed
pinned, the accelerometer's reading at rest shows its bias.
"""

from __future__ import annotations

import math


class Coasting:
    """Follows the autopilot's motor state; `bound` is the speed sigma while stopped."""

    def __init__(self, tau_s: float, rest_sigma: float) -> None:
        self.tau_s, self.rest_sigma = tau_s, rest_sigma
        self._since: float | None = None  # stopped since (None: driving)
        self._speed = 0.0  # the speed estimate when they stopped

    def bound(self, t: float, driving: bool, speed: float) -> float | None:
        """The standard deviation (m/s) of the speed through the water around zero at time
        `t` (s), given the motors' state and the current speed estimate; None when driving."""
        if driving:
            self._since = None
            return None
        if self._since is None:
            self._since, self._speed = t, abs(speed)
        decay = math.exp(-max(t - self._since, 0.0) / self.tau_s)
        return max(self.rest_sigma, self._speed * decay)
