"""What the autopilot's throttle says of the boat's speed through the water.

A displacement hull's drag grows with the square of its speed and its thrust with the
throttle, so at a steady throttle T (0..1) it settles near s = k sqrt(T) through the water.
The gain k (the filter's K state) is learned from the boat's own GPS: at the start, on turns
and at each change of throttle the GPS velocity separates the speed through the water from
the current, and k with it (in the simulator's breezy tracks s = 2.37 sqrt(T) within 0.05 to
0.07 m/s once the throttle is smoothed over the hull's 1 s lag; ArduPilot's SITL motorboat
does 5 m/s at 25%, k = 10).

Why it matters in a GPS outage: without it only the accelerometer says how fast the boat goes
through the water, and on a straight leg the GPS cannot tell that speed from the current along
the heading, so the two drift apart (0.5 m/s on the windy transit). The boat then keeps its
ground velocity while it drives on, but once Rover's failsafe stops the motors the speed goes
to zero and the wrong current is what it drifts with: metres in 20 s. With the throttle, the
speed is pinned while driving and the current is what is left of the GPS velocity.

The relation holds at a steady throttle: the hull follows a change within about a second at
speed, so the throttle goes through that lag; at low throttle ahead (the SITL motorboat's
pivots below 20%) it takes seconds and is another relation (the hull's linear drag, the
wind), so the gain at cruise is learned only from `FilterConfig.min_throttle` up (at 10% the
shipped log's outage ended 3.4 m off, at 20% 2.7 m) and below it a gain of its own, kl (the
filter's KL state), is learned where the boat creeps ahead for minutes: holding a station
bow into the current at 2-3% throttle. Below cruise (ahead or astern) the throttle is used
only `FilterConfig.low_settle_s` (30 s) after the last reading at cruise: the SITL motorboat
spends 10-20 s below 20% slowing for and pivoting into each leg, where neither gain holds
(with 10 s the shipped log's outage variant ended 3.3 m off, with 30 s 2.66 m as without).

Astern is another relation with its own gain (the filter's KR state, s = -kr sqrt(-T)): a
propeller pushes less in reverse, and at the low speeds a boat reverses at the wind along the
heading weighs more. It matters where a boat holds a station in LOITER: pointing downstream,
it reverses into the current at 3-20% throttle for minutes, never above 20% ahead, so without
it only the accelerometer carried the speed through an outage (its bias and the AHRS's tilt
error ran it 0.8 m/s off in 30 s: 24.7 m on the station-hold track, 3.7 m with it). Reverse
throttle while the filter has the boat going ahead is braking (Rover slows so for a pivot),
not this relation, and is not used (nor throttle ahead below cruise while going astern); nor
is either below `FilterConfig.min_low_throttle`. Ahead and astern go through their own lags,
so braking decays the one ahead as a cut would.
What the gain astern cannot do: at a fixed heading the GPS still cannot tell the speed
through the water from the current along the heading but by the throttle's variations, which
Rover's speed controller makes (it chases the waves and gusts) rather than follows, so kr is
learned low (0.9-1.0 against the track's own 1.1-1.4) and the current's share with it.

Waves move both sides: the speed (the accelerometer feels their orbital velocity) and the
throttle (Rover's speed controller chases it), against each other. Compared sample by sample,
that anti-correlation drags k down on a straight leg (8.8 m off at the end of the windy
transit's stopped outage, 3.4 m without waves), so both are compared smoothed the same way
over a few wave periods: the filter's sl state and this throttle, which still carry the start
and every change of speed. What is left (the wind along the heading, the current changing) is
learned from the innovations (`matching.InnovationExcess`).
"""

from __future__ import annotations

import math


class ThrottleSpeed:
    """The square root of the throttle ahead, and of the reverse throttle astern, each as the
    hull follows it (a first-order lag of `lag_s`), then smoothed over `smooth_s` as the filter
    smooths its speed (motion.py's sl)."""

    def __init__(
        self, lag_s: float, smooth_s: float, min_throttle: float, min_low: float, settle_s: float
    ) -> None:
        self.lag_s, self.smooth_s, self.settle_s = lag_s, smooth_s, settle_s
        self.min_throttle, self.min_low = min_throttle, min_low
        self._t: float | None = None
        self._cruised = -math.inf  # the last reading at cruise throttle
        # (lagged, smoothed) roots of the throttle ahead and astern: braking for a pivot
        # (reverse throttle while going ahead) does not drag the one ahead down
        self._ahead = [0.0, 0.0]
        self._astern = [0.0, 0.0]
        self._thrust = [0.0, 0.0]  # the throttle itself (signed), lagged and smoothed

    @property
    def thrust(self) -> float:
        """The throttle (signed, -1..1) as the hull feels it: through its lag and the
        smoothing. Near zero the hull has no thrust on average, whatever a station-keeping
        controller's throttle does from reading to reading (coasting.py)."""
        return self._thrust[1]

    def feature(self, t: float, throttle: float) -> tuple[float, str] | None:
        """(the smoothed square root of the throttle, negative astern; its regime) after a
        reading at `t` (s). Regimes: "cruise" ahead from `min_throttle`, "low" ahead below it,
        "astern"; None below `min_low` either way (near rest the hull takes seconds to
        follow), while the hull is still crossing from one regime to another, and below cruise
        for `settle_s` after the last reading at cruise (slowing down, pivoting)."""
        dt = 0.0 if self._t is None else max(t - self._t, 0.0)
        self._t = t
        lag, smooth = -math.expm1(-dt / self.lag_s), -math.expm1(-dt / self.smooth_s)
        for chain, f in (
            (self._ahead, math.sqrt(max(throttle, 0.0))),
            (self._astern, math.sqrt(max(-throttle, 0.0))),
            (self._thrust, throttle),
        ):
            chain[1] += smooth * (chain[0] - chain[1])
            chain[0] += lag * (f - chain[0])
        ahead, astern = self._ahead[1], self._astern[1]
        cruise, low = self.min_throttle, self.min_low
        if throttle >= cruise:
            self._cruised = t
            return (ahead, "cruise") if ahead * ahead >= cruise else None
        if t - self._cruised < self.settle_s:  # slowing from cruise, pivoting: no relation
            return None
        if low <= throttle < cruise and low <= ahead * ahead < cruise:
            return ahead, "low"
        if throttle <= -low and astern * astern >= low:
            return -astern, "astern"
        return None
