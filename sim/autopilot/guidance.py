"""Where the boat steers in Rover's autopilot modes: waypoint navigation (AR_WPNav-like pure
pursuit along the leg), the pivot turn of a skid-steering boat, ModeLoiter's station keeping and
GUIDED's heading / turn-rate targets.

Kept apart from the vehicle (mode switching, failsafes, links) so that what each mode does
with the boat reads in one place; `sim.autopilot.pilot` turns what it wants into steering and
throttle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sim.autopilot.angles import bearing, wrap_pi
from sim.autopilot.modes import GUIDED, HOLD, INITIALISING, LOITER, MANUAL, RTL
from sim.autopilot.pilot import Pilot

if TYPE_CHECKING:
    from sim.autopilot.vehicle import SimAutopilot


@dataclass
class Target:
    """Where the autopilot is going: a destination (ENU metres) and the leg it is on."""

    x: float
    y: float
    origin: tuple[float, float]
    speed: float


class Guidance:
    """The current mode's navigation state, and the controllers that follow it each step."""

    def __init__(self, vehicle: SimAutopilot, heading: float) -> None:
        self.ap = vehicle
        self.pilot = Pilot(vehicle.params, vehicle.boat.params)
        self.target: Target | None = None  # GUIDED / RTL destination
        self.loiter_point: tuple[float, float] | None = None
        self.sub = "loiter"  # GUIDED's submode: "wp", "loiter", "heading", "rate"
        self._att_target: tuple[float, float, float] = (0.0, 0.0, 0.0)  # yaw/rate, speed, time
        self.desired_yaw = heading
        self.desired_speed = 0.0
        self._pivoting = False
        self._reached_sent = True

    def enter(self, mode: int) -> None:
        """Mode::enter(): boats enter LOITER and GUIDED loitering where they are; RTL heads
        home."""
        ap = self.ap
        self.pilot.reset()
        self.target = None
        self.desired_yaw = ap.boat.state.heading
        if mode in (LOITER, GUIDED):
            self.start_loiter()
        elif mode == RTL:
            px, py = ap.position()
            self.target = Target(*ap.home, (px, py), ap.params["WP_SPEED"])
            self._reached_sent = False

    def start_loiter(self, arrived: Target | None = None) -> None:
        """ModeLoiter::_enter: loiter around the point where the boat would come to a stop.

        On arrival at a destination the stopping point is that of the position controller's
        shaped path, which ends at the destination: it is not placed beyond it.
        """
        ap = self.ap
        px, py = ap.position()
        ve, vn = ap.boat.ground_velocity()
        speed = math.hypot(ve, vn)
        stop = speed * speed / (2 * ap.params["WP_ACCEL"])
        if arrived is not None and stop >= math.hypot(arrived.x - px, arrived.y - py):
            px, py = arrived.x, arrived.y
        elif speed > 0.05:
            px, py = px + ve / speed * stop, py + vn / speed * stop
        self.loiter_point = (px, py) if ap.ekf_ready else None
        self.sub = "loiter"

    def set_destination(self, x: float, y: float, speed: float | None = None) -> None:
        """ModeGuided::set_desired_location: drive to (x, y) ENU metres, then loiter there."""
        px, py = self.ap.position()
        self.target = Target(x, y, (px, py), speed or self.ap.params["WP_SPEED"])
        self.sub = "wp"
        self._reached_sent = False

    def set_attitude_target(self, sub: str, value: float, speed: float) -> None:
        """GUIDED's "heading" (value: yaw, rad) or "rate" (value: turn rate, rad/s) target at
        `speed` m/s, kept for GUID_TIMEOUT unless repeated."""
        self.sub, self._att_target = sub, (value, speed, self.ap.t)

    def destination(self) -> tuple[float, float] | None:
        """Where the current mode is taking the boat (ENU metres), if anywhere."""
        mode, target = self.ap.mode, self.target
        if mode in (RTL, GUIDED) and target is not None and self.sub == "wp":
            return (target.x, target.y)
        if mode == RTL and target is not None:
            return (target.x, target.y)
        if mode in (LOITER, GUIDED) and self.sub == "loiter":
            return self.loiter_point
        return None

    def update(self, dt: float) -> tuple[float, float]:
        """Run the current mode's controllers for one step: (throttle, steering), each -1..1."""
        ap = self.ap
        s = ap.boat.state
        if ap.mode in (MANUAL, HOLD, INITIALISING) or not ap.ekf_ready:
            return 0.0, 0.0  # no RC: MANUAL sits still; HOLD stops motors
        if ap.mode == LOITER or (ap.mode == GUIDED and self.sub == "loiter"):
            return self._loiter(dt)
        if ap.mode == RTL or (ap.mode == GUIDED and self.sub == "wp"):
            driven = self._navigate(dt)
            if driven is not None:
                return driven
            if not self._reached_sent:
                self._reached_sent = True
                if ap.mode == RTL:
                    ap.statustext(mavlink.MAV_SEVERITY_INFO, "Reached destination")
                for link in ap.links:
                    link.send(link.mav.mission_item_reached_encode(0))
                self.start_loiter(self.target)
            return self._loiter(dt)
        if ap.mode == GUIDED and self.sub in ("heading", "rate"):
            value, speed, stamp = self._att_target
            if ap.t - stamp > ap.params["GUID_TIMEOUT"]:
                timeout = ap.params["GUID_TIMEOUT"]
                ap.statustext(
                    mavlink.MAV_SEVERITY_WARNING,
                    f"target not received last {timeout:.1f} secs, stopping",
                )
                self.start_loiter()
                return self._loiter(dt)
            if self.sub == "heading":
                steering = self.pilot.steering_to_heading(value, s.heading, s.r, dt)
            else:
                steering = self.pilot.steering_to_rate(value, s.r, dt)
            return self.pilot.throttle_for_speed(speed, self.forward_speed(), dt), steering
        return 0.0, 0.0

    def forward_speed(self) -> float:
        """Speed over ground along the boat's heading, m/s (negative going astern)."""
        ve, vn = self.ap.boat.ground_velocity()
        h = self.ap.boat.state.heading
        return ve * math.sin(h) + vn * math.cos(h)

    def _drive(self, desired_yaw: float, desired_speed: float, dt: float) -> tuple[float, float]:
        s = self.ap.boat.state
        self.desired_yaw, self.desired_speed = desired_yaw, desired_speed
        steering = self.pilot.steering_to_heading(desired_yaw, s.heading, s.r, dt)
        return self.pilot.throttle_for_speed(desired_speed, self.forward_speed(), dt), steering

    def _loiter(self, dt: float) -> tuple[float, float]:
        """ModeLoiter::update: drift inside LOIT_RADIUS, drive back (or reverse) when outside."""
        if self.loiter_point is None:
            self.start_loiter()
        p = self.ap.params
        heading = self.ap.boat.state.heading
        px, py = self.ap.position()
        lx, ly = self.loiter_point
        dist = math.hypot(lx - px, ly - py)
        radius = p["LOIT_RADIUS"]
        if dist <= radius:
            # slew the speed demand towards zero, keep the heading
            step = p["WP_ACCEL"] * dt
            speed = self.desired_speed
            speed = speed - step if speed > step else speed + step if speed < -step else 0.0
            return self._drive(self.desired_yaw, speed, dt)
        speed = min((dist - radius) * p["LOIT_SPEED_GAIN"], p["WP_SPEED"])
        yaw = bearing(px, py, lx, ly)
        err = wrap_pi(yaw - heading)
        if (abs(err) > math.pi / 2 and p["LOIT_TYPE"] == 0) or p["LOIT_TYPE"] == 2:
            yaw, speed = wrap_pi(yaw + math.pi), -speed  # back towards the point
            err = wrap_pi(yaw - heading)
        speed *= 1.0 - min(abs(err) / (math.pi / 2), 1.0) * 0.5  # 90 deg error -> half speed
        return self._drive(yaw, speed, dt)

    def _navigate(self, dt: float) -> tuple[float, float] | None:
        """AR_WPNav-like: pure pursuit along the leg, slowing to stop at the destination.

        None once within WP_RADIUS of the destination or past it, else (throttle, steering).
        """
        tgt = self.target
        p = self.ap.params
        px, py = self.ap.position()
        ox, oy = tgt.origin
        dx, dy = tgt.x - ox, tgt.y - oy
        leg = math.hypot(dx, dy)
        dist = math.hypot(tgt.x - px, tgt.y - py)
        along = ((px - ox) * dx + (py - oy) * dy) / leg if leg > 1e-6 else leg
        if dist <= p["WP_RADIUS"] or along >= leg:
            return None
        lookahead = max(2.0 * p["WP_RADIUS"], 2.0 * abs(self.forward_speed()))
        carrot = min(leg, max(0.0, along) + lookahead)
        cx, cy = (ox + dx / leg * carrot, oy + dy / leg * carrot) if leg > 1e-6 else (tgt.x, tgt.y)
        yaw = bearing(px, py, cx, cy)
        speed = min(tgt.speed, max(0.3, math.sqrt(2 * p["WP_ACCEL"] * dist)))
        err = wrap_pi(yaw - self.ap.boat.state.heading)
        if self._pivot(err):  # AR_PivotTurn: stop and turn on the spot, then drive on
            return self._drive(yaw, 0.0, dt)
        speed *= 1.0 - min(abs(err) / (math.pi / 2), 1.0) * 0.5
        return self._drive(yaw, self.ap.proximity.limit_speed(speed), dt)

    def _pivot(self, err: float) -> bool:
        """Rover's pivot turn for skid-steering vehicles: begins when the heading error exceeds
        WP_PIVOT_ANGLE (0 = off), ends once it is within 10 degrees."""
        angle = math.radians(self.ap.params["WP_PIVOT_ANGLE"])
        if self.ap.boat.params.propulsion != "differential" or angle <= 0:
            self._pivoting = False
        elif abs(err) > angle:
            self._pivoting = True
        elif abs(err) < math.radians(10.0):
            self._pivoting = False
        return self._pivoting
