"""Path following: line-of-sight along each leg, and corners driven round, not cut.

The autopilot (ArduPilot Rover in GUIDED) drives to a position target with its own pure
pursuit from where it is, slows down for it (WP_ACCEL), "arrives" within WP_RADIUS (2 m) and
then station-keeps there; a skid-steering boat turns on the spot when the target is more than
WP_PIVOT_ANGLE (60 degrees) off its bow. So the follower sends a moving target and picks it so
that what Rover does with it keeps the boat on the route's legs:

- Along a leg: line-of-sight guidance. The target is the point `lookahead` metres along the path
  from the boat's projection onto its leg; a boat pushed off the leg by wind or current aims
  back at the leg, not parallel to it (the cross-track error shrinks with the lookahead).
- Gentle bends (below `corner_deg`): the target flows on round them, cutting them by a few
  centimetres.
- Corners: the target stops there. It goes on along the leg past the corner, by up to
  `overrun` metres where that line is clear (`is_clear`, the inflated map) for a capture
  radius more, the room Rover takes to stop beyond a target it reaches (when the
  daemon stops sending new ones: a task cancelled, a late tick): Rover then drives through the
  corner instead of arriving short of it, and turns (on the spot, for a sharp one) only once
  past it, on the corner's outside. The next leg begins when the boat is past the
  corner (its projection beyond the leg's end). The overrun is two capture radii (the capture
  radius stands for Rover's WP_RADIUS): should Rover stop for that target, it stops at least
  WP_RADIUS past the corner, so an estimate lagging the autopilot's by less still sees the boat
  past it. Where the line past the corner is not clear, the target is the corner itself, taken
  within the capture radius, as a plain waypoint.
- A target whose straight line from the boat is not clear is brought closer (halved) while it
  is not, down to 1.5 capture radii ahead: nearer, Rover would count it reached at once and
  stop there for good.
- The goal is the last target itself, so Rover slows down for it and stops there. (A target
  placed beyond the goal, tried so that Rover's stop WP_RADIUS short of its target would fall
  on the goal, made the boat arrive at speed: the daemon's LOITER on arrival then held where it
  came to a stop, 2.3-2.8 m from the point, in 3 of 4 runs of tests/e2e/test_mission.py.)

The paper (section III-E) ends at the smoothed path; how a boat follows it is ours. Everything is
local ENU metres (x east, y north); the daemon turns the target into lat/lon with `usvd.geo`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

CORNER_DEG = 10.0  # a turn sharper than this between two legs is a corner, not a bend
OVERRUN_CAPTURES = 2.0  # how far past a corner the target may go, in capture radii
MIN_AHEAD_CAPTURES = 1.5  # a target this near (in capture radii) Rover would take as reached


@dataclass(frozen=True)
class Guidance:
    """What to steer for now."""

    target: tuple[float, float]  # local metres
    waypoint: int  # index of the next waypoint not yet captured
    distance_to_goal: float  # along the path from the boat's projection, metres
    cross_track: float  # distance from the current leg, metres
    arrived: bool  # within the capture radius of the last waypoint


class PathFollower:
    """Follows a polyline of waypoints (N x 2, metres) from the boat's position."""

    def __init__(
        self,
        waypoints,
        capture_radius: float,
        lookahead: float,
        is_clear: Callable[[tuple[float, float], tuple[float, float]], bool] | None = None,
        corner_deg: float = CORNER_DEG,
        overrun: float | None = None,
    ) -> None:
        """`overrun`: metres the target may go past a corner (default OVERRUN_CAPTURES
        capture radii: beyond Rover's WP_RADIUS, which the capture radius stands for)."""
        pts = np.asarray(waypoints, dtype=float).reshape(-1, 2)
        if len(pts) == 0 or not np.isfinite(pts).all():
            raise ValueError("a path needs at least one finite waypoint")
        if not (capture_radius > 0 and lookahead > 0):
            raise ValueError("capture radius and lookahead must be positive")
        overrun = OVERRUN_CAPTURES * capture_radius if overrun is None else overrun
        if not (math.isfinite(overrun) and overrun >= 0 and 0 <= corner_deg <= 180):
            raise ValueError("overrun must be >= 0 metres and corner_deg in [0, 180]")
        self.waypoints = pts
        self.capture_radius, self.lookahead = float(capture_radius), float(lookahead)
        self.is_clear = is_clear
        self.overrun = float(overrun)
        self.index = 1 if len(pts) > 1 else 0  # waypoint 0 is where the plan started
        self._legs = np.diff(pts, axis=0)
        self._leg_len = np.hypot(self._legs[:, 0], self._legs[:, 1])
        self._unit = self._legs / np.maximum(self._leg_len, 1e-12)[:, None]
        # corner[k]: the turn at waypoint k (between legs k-1 and k) is sharper than corner_deg
        self.corner = np.zeros(len(pts), dtype=bool)
        if len(pts) > 2:
            a, b = self._unit[:-1], self._unit[1:]
            turn = np.arctan2(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0], (a * b).sum(axis=1))
            self.corner[1:-1] = np.abs(turn) > math.radians(corner_deg)

    @property
    def goal(self) -> tuple[float, float]:
        return float(self.waypoints[-1, 0]), float(self.waypoints[-1, 1])

    def _project(self, p: np.ndarray, leg: int) -> tuple[float, float, float]:
        """(fraction along leg `leg`, the same clipped to [0, 1], distance from the leg)."""
        a, d, n = self.waypoints[leg], self._legs[leg], self._leg_len[leg]
        if n == 0:
            return 1.0, 1.0, float(np.hypot(*(p - a)))
        raw = float(np.dot(p - a, d) / (n * n))
        t = min(max(raw, 0.0), 1.0)
        return raw, t, float(np.hypot(*(p - (a + t * d))))

    def _overrun(self, k: int) -> float:
        """How far the target may go past corner waypoint k along the leg into it (0: none):
        the overrun where the line on from the corner is clear for it and a capture radius
        more. Rover stops beyond a target it reaches (it takes it within WP_RADIUS, at speed,
        then brakes), and a target is left standing whenever the daemon stops sending new
        ones (the task cancelled, a late tick); CI saw the boat aground past an overrun aimed
        at the land the corner turns round. (Not a shorter overrun: Rover could take that as
        reached short of the corner, which is then never passed.)"""
        corner = self.waypoints[k]
        past = corner + (self.overrun + self.capture_radius) * self._unit[k - 1]
        if self.is_clear is None or self.is_clear(tuple(corner), tuple(past)):
            return self.overrun
        return 0.0

    def update(self, x: float, y: float) -> Guidance:
        """Advance past captured waypoints and return the target for position (x, y)."""
        p = np.array([x, y], dtype=float)
        last = len(self.waypoints) - 1
        # capture: past the end of the leg leading to it, or (a bend, or a corner that cannot
        # be driven through) within the capture radius
        while self.index < last:
            k = self.index
            raw, _, _ = self._project(p, k - 1)
            near = np.hypot(*(p - self.waypoints[k])) <= self.capture_radius
            if raw >= 1.0 or (near and (not self.corner[k] or self._overrun(k) == 0.0)):
                self.index += 1
            else:
                break
        goal_dist = float(np.hypot(*(p - self.waypoints[last])))
        if last == 0:
            return Guidance(self.goal, 0, goal_dist, goal_dist, goal_dist <= self.capture_radius)
        leg = self.index - 1
        _, t, cross = self._project(p, leg)
        along = t * self._leg_len[leg]
        # halved while the line to it is not clear, but not below where Rover would take it
        # as reached at once (and stop): then the nearest such point on the path
        ahead = self.lookahead
        target = self._ahead(leg, along, ahead)
        while self.is_clear is not None and not self.is_clear((x, y), target):
            if ahead / 2 < MIN_AHEAD_CAPTURES * self.capture_radius:
                break
            ahead /= 2
            target = self._ahead(leg, along, ahead)
        to_goal = (1 - t) * self._leg_len[leg] + float(self._leg_len[leg + 1 :].sum())
        arrived = self.index == last and goal_dist <= self.capture_radius
        return Guidance((float(target[0]), float(target[1])), self.index, to_goal, cross, arrived)

    def _ahead(self, leg: int, along: float, distance: float) -> np.ndarray:
        """The point `distance` metres along the path from `along` metres into leg `leg`;
        at a corner, on along the leg into it by at most its overrun."""
        last = len(self.waypoints) - 1
        for k in range(leg, last):
            left = self._leg_len[k] - along
            if distance <= left:
                return self.waypoints[k] + (along + distance) * self._unit[k]
            distance -= left
            along = 0.0
            if self.corner[k + 1]:
                return self.waypoints[k + 1] + min(distance, self._overrun(k + 1)) * self._unit[k]
        return self.waypoints[last]
