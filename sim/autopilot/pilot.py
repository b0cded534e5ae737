"""Rover's steering and speed controllers (AR_AttitudeControl): heading P -> turn-rate PI with
feed-forward, and speed PI with cruise-throttle feed-forward.

The innermost loop of the simulated autopilot: guidance says which heading / turn rate and
speed it wants, the pilot turns that into steering and throttle (-1..1) for `sim.boat`.
"""

from __future__ import annotations

import math

from sim.autopilot.angles import wrap_pi
from sim.boat import BoatParams


class Pilot:
    """Steering-to-heading and throttle-to-speed controllers with feed-forward, like Rover's
    AR_AttitudeControl (heading P -> turn-rate PI + FF; speed PI + cruise feed-forward)."""

    def __init__(self, params: dict[str, float], boat: BoatParams) -> None:
        self.params = params
        self.rate_ff = 1.0 / abs(boat.steady_turn(0.6, 1.0)[1])  # steering per rad/s (tuned)
        cruise = params["CRUISE_SPEED"]
        force = boat.d_u1 * cruise + boat.d_u2 * cruise * cruise
        self.cruise_throttle = force / boat.max_thrust  # CRUISE_THROTTLE as if tuned
        self._rate_i = 0.0
        self._speed_i = 0.0

    def reset(self) -> None:
        self._rate_i = self._speed_i = 0.0

    def steering_to_heading(self, desired: float, heading: float, rate: float, dt: float) -> float:
        p = self.params
        rate_max = math.radians(p["ATC_STR_RAT_MAX"])
        rate_des = max(-rate_max, min(rate_max, p["ATC_STR_ANG_P"] * wrap_pi(desired - heading)))
        return self.steering_to_rate(rate_des, rate, dt)

    def steering_to_rate(self, rate_des: float, rate: float, dt: float) -> float:
        p = self.params
        err = rate_des - rate
        self._rate_i = max(-0.3, min(0.3, self._rate_i + p["ATC_STR_RAT_I"] * err * dt))
        out = self.rate_ff * rate_des + p["ATC_STR_RAT_P"] * err + self._rate_i
        return max(-1.0, min(1.0, out))

    def throttle_for_speed(self, desired: float, speed: float, dt: float) -> float:
        p = self.params
        err = desired - speed
        self._speed_i = max(-0.3, min(0.3, self._speed_i + p["ATC_SPEED_I"] * err * dt))
        ff = desired / p["CRUISE_SPEED"] * self.cruise_throttle
        return max(-1.0, min(1.0, ff + p["ATC_SPEED_P"] * err + self._speed_i))
