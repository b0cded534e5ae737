"""How fast a boat without thrust can still be going through the water.

With the motors stopped (HOLD, disarmed) a hull coasts to rest through the water (the current
still carries it, and the wind pushes it at a leeway of its own that nothing before the stop
shows: `rest_sigma`). At next to no throttle (Rover's LOITER holding a station bow into the
current at 0-6%: the breeze and that little thrust hold it there) it coasts to the speed it was
seen to make there, the filter's lw state, learned from the GPS (0.33 m/s through the water on
the station-hold track's seed 2; in HOLD the same hull settles at 0.12). Either way its speed
along the heading is within
    max(rest_sigma, |speed beyond it when the thrust went| exp(-t / tau))
of that. It bounds what an accelerometer's integrated errors (its bias, gravity leaking in
through the attitude's error) can make of the speed in a GPS outage: at 1% throttle the
station-hold track's speed ran 1.4 m/s astern in 30 s, 24.5 m off, with the accelerometer
alone. With the speed pinned, the accelerometer's reading at rest shows its bias.
"""

from __future__ import annotations

import math


class Coasting:
    """Follows whether the hull has thrust; `bound` is the sigma of its speed beyond what it
    settles at while it has none. Thrust for less than `tau_s` does not end a coast: a boat
    holding a station at 0-6% throttle (Rover's LOITER chasing the waves) gains nothing from
    it, and the bound would otherwise start afresh from the estimate's own error each time."""

    def __init__(self, tau_s: float, rest_sigma: float) -> None:
        self.tau_s, self.rest_sigma = tau_s, rest_sigma
        self._since: float | None = None  # unpowered since (None: driving)
        self._powered: float | None = None  # thrust since (None: none)
        self._excess = 0.0  # the speed beyond its rest when the thrust went

    def restart(self) -> None:
        """The hull coasts to another speed from now on (stopped, or idle): a new coast."""
        self._since = self._powered = None

    def bound(self, t: float, powered: bool, excess: float) -> float | None:
        """The standard deviation (m/s) of the speed through the water around what the hull
        settles at, at time `t` (s), given whether the hull has thrust and the current
        estimate of its speed beyond that; None when it has thrust."""
        if powered:
            self._powered = t if self._powered is None else self._powered
            if t - self._powered >= self.tau_s:
                self._since = None
            return None
        self._powered = None
        if self._since is None:
            self._since, self._excess = t, abs(excess)
        decay = math.exp(-max(t - self._since, 0.0) / self.tau_s)
        return max(self.rest_sigma, self._excess * decay)
