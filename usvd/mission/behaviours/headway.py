"""Is the boat making headway along the route it follows? For TRANSIT (a task's point) and
RETURNING (home) alike: held by the autopilot's avoidance, aground, or no progress, and the
back-off that frees a boat that is aground. What to do then (plan again, fail the task, fault)
is the behaviour's."""

from __future__ import annotations

import math
from enum import Enum

import numpy as np

from usvd.grid import OBSTACLE
from usvd.mission.behaviours.base import Context
from usvd.mission.behaviours.follow import held

STUCK_S = 30.0  # mission seconds without getting 1 m closer -> re-plan
STUCK_TRIES = 3
HELD_S = 5.0  # this long without getting closer, stopped, with an obstacle off the bow...
HELD_RANGE_M = 5.0  # ... this near in the autopilot's proximity: its avoidance holds the boat
HELD_SPEED_M_S = 0.3
HELD_TRIES = 5  # re-plans for the autopilot's avoidance per leg, then no_progress as ever
AGROUND_S = 10.0  # this long without getting closer, stopped and not turning while driven...
AGROUND_TURN_DEG_S = 5.0  # ... (turning slower than this: not a pivot): held by something
BACK_OFF_S = 5.0  # then off it this long (mission clock), heading kept...
BACK_OFF_M_S = 0.5  # ... at this speed (astern, or ahead when what it is on is astern)...
CONTACT_M = 3.0  # ... what it is on: the map's nearest obstacle within this, else the bow's
AGROUND_TRIES = 3  # back-offs per leg, then no_progress as ever


class Stall(Enum):
    """Why the boat makes no headway (`Headway.check`)."""

    HELD = "held by the autopilot's avoidance"  # mapped what it sees: plan round it
    AGROUND = "aground"  # backing off has begun (`Headway.back_off`)
    STUCK = "no_progress"  # no closer for STUCK_S: plan again
    GAVE_UP = "no progress"  # STUCK the STUCK_TRIES-th time on this leg: no more re-plans


class Headway:
    """Watches one leg at a time (`leg`: the task's id, or one trip home) for a boat that
    makes no headway; counts, per leg, the re-plans for avoidance holds, the back-offs and the
    re-plans for no progress."""

    def __init__(self) -> None:
        self._leg: str | None = None
        self._holds = self._groundings = self._stuck = 0  # on this leg
        self._route: tuple[object, float] = (None, 0.0)  # (the route's follower, since when)
        self.backing: tuple[float, float, float] | None = None  # until, speed, heading

    def check(self, ctx: Context, leg: str, to_goal: float) -> Stall | None:
        """Whether the boat, `to_goal` metres from the leg's end along its route, is stalled,
        each said as an event (avoidance_hold, aground, no_progress); AGROUND starts the
        back-off, GAVE_UP is the last no_progress this leg has."""
        if leg != self._leg:
            self._leg, self._holds, self._groundings, self._stuck = leg, 0, 0, 0
        stalled = self._stalled_s(ctx, to_goal)
        if self._held_by_avoidance(ctx, to_goal, stalled):
            return Stall.HELD
        if self._ran_aground(ctx, stalled):
            return Stall.AGROUND
        if stalled >= STUCK_S:
            self._stuck += 1
            ctx.event("no_progress", f"{to_goal:.0f} m to go, no closer for {STUCK_S:.0f} s",
                      severity="warning", task_id=_task_id(ctx))  # fmt: skip
            return Stall.GAVE_UP if self._stuck >= STUCK_TRIES else Stall.STUCK
        return None

    def _stalled_s(self, ctx: Context, to_goal: float) -> float:
        """Seconds since the boat last came 1 m closer along its route (0 when it just did).
        STUCK_S of it is no progress: against something the sensor does not see, or a
        current it cannot beat."""
        now = ctx.now()
        best, since = ctx.progress
        if to_goal < best - 1.0 or since is None:
            ctx.progress = (to_goal, now)
            return 0.0
        return now - since

    def _held_by_avoidance(self, ctx: Context, to_goal: float, stalled_s: float) -> bool:
        """Rover's own avoidance (AVOID_ENABLE) stops the boat short of what its proximity
        sees, however it is driven: stopped, no closer for HELD_S, an obstacle within
        HELD_RANGE_M off the bow. Map it and re-plan round it (before any no_progress).
        HELD_S on the route it follows, too: a boat that slowed on the route before does not
        drive the new one into what the proximity sees until it has turned onto it. What the
        map has as obstacles already is no hold: the re-plan would keep the route (the boat
        turning round at a wall it knows, its bow to it)."""
        now, e = ctx.now(), ctx.estimate
        if self._route[0] is not ctx.follower:  # a new route adopted
            self._route = (ctx.follower, now)
        on_route_s = now - self._route[1]
        if e is None or min(stalled_s, on_route_s) < HELD_S or e.speed > HELD_SPEED_M_S:
            return False
        if self._holds >= HELD_TRIES:
            return False
        ahead = ctx.map_ahead(HELD_RANGE_M)
        if ahead is None:  # nothing there, or nothing new: look again HELD_S from now
            self._route = (ctx.follower, now)
            return False
        self._holds += 1
        ctx.progress = (to_goal, ctx.now())
        ctx.event("avoidance_hold",
                  f"held by the autopilot's avoidance: obstacle {ahead:.1f} m off the bow, "
                  "mapped; re-planning round it", severity="warning", task_id=_task_id(ctx),
                  distance_m=round(ahead, 2))  # fmt: skip
        return True

    def _ran_aground(self, ctx: Context, stalled_s: float) -> bool:
        """Stopped and not turning, no closer for AGROUND_S while driven (not held for the
        planner): the boat is on something (a shoal, a rock, the shore its stern swung onto in
        a pivot). Rover pushes on against it for ever, however the route is re-planned from
        there, and a skid-steering boat pivoting there pushes forward too (its motors' reverse
        thrust is the weaker); driving straight off it frees it. AGROUND_TRIES per leg."""
        e = ctx.estimate
        if e is None or stalled_s < AGROUND_S or e.speed > HELD_SPEED_M_S or held(ctx):
            return False
        if abs(math.degrees(e.yaw_rate)) > AGROUND_TURN_DEG_S:
            return False  # pivoting
        if self._groundings >= AGROUND_TRIES:
            return False
        self._groundings += 1
        ahead = contact_ahead(getattr(ctx.route, "grid", None), (e.x, e.y), e.heading)
        speed = -BACK_OFF_M_S if ahead else BACK_OFF_M_S
        self.backing = (ctx.now() + BACK_OFF_S, speed, e.heading)
        way = "astern" if ahead else "ahead (the map has land astern)"
        ctx.event("aground",
                  f"no headway for {stalled_s:.0f} s, stopped while driven: backing off "
                  f"{BACK_OFF_S * BACK_OFF_M_S:.1f} m {way}, then planning again",
                  severity="warning", task_id=_task_id(ctx), tries=self._groundings)  # fmt: skip
        return True

    def back_off(self, ctx: Context, pos: tuple[float, float]) -> bool:
        """Off what it is on, on the heading it had, until BACK_OFF_S is over (True); then a
        stop there (a target where it is), to plan again from there (False)."""
        until, speed, heading = self.backing
        if ctx.now() < until:
            ctx.autopilot.drive_on_heading(speed, heading)
            return True
        self.backing = None
        ctx.autopilot.goto(pos)
        ctx.progress = (math.inf, None)
        return False


def _task_id(ctx: Context) -> str | None:
    return ctx.task.task_id if ctx.task is not None else None


def contact_ahead(grid, xy: tuple[float, float], heading: float) -> bool:
    """Is what a boat at `xy` on `heading` (compass radians) is on ahead of it? The map's
    nearest obstacle cell within CONTACT_M, ahead or astern of its beam; ahead (the bow is
    what touches first) when the map has none there (`grid` None: no map)."""
    if grid is None:
        return True
    near = grid.square_mask(*grid.cell_of(*xy), int(math.ceil(CONTACT_M / grid.resolution)))
    cells = np.argwhere(near & (grid.cells == OBSTACLE))
    if not len(cells):
        return True
    xs, ys = grid.cell_to_xy(cells[:, 0], cells[:, 1])
    dx, dy = xs - xy[0], ys - xy[1]
    i = int(np.argmin(np.hypot(dx, dy)))
    if math.hypot(dx[i], dy[i]) > CONTACT_M + grid.resolution / 2:
        return True
    return bool(dx[i] * math.sin(heading) + dy[i] * math.cos(heading) >= 0.0)
