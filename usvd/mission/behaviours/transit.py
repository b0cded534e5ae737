"""TRANSIT: follow the route to the task's point, kept up to date with the map."""

from __future__ import annotations

import math

import numpy as np

from usvd.grid import OBSTACLE
from usvd.mission.behaviours.base import Behaviour, Context, Next
from usvd.mission.behaviours.follow import drive, held, start_update, take_job, take_update
from usvd.mission.behaviours.planning import can_plan, no_way
from usvd.mission.state import MissionState as S

STUCK_S = 30.0  # mission seconds without getting 1 m closer -> re-plan
STUCK_TRIES = 3
HELD_S = 5.0  # this long without getting closer, stopped, with an obstacle off the bow...
HELD_RANGE_M = 5.0  # ... this near in the autopilot's proximity: its avoidance holds the boat
HELD_SPEED_M_S = 0.3
HELD_TRIES = 5  # re-plans for the autopilot's avoidance per task, then no_progress as ever
AGROUND_S = 10.0  # this long without getting closer, stopped and not turning while driven...
AGROUND_TURN_DEG_S = 5.0  # ... (turning slower than this: not a pivot): held by something
BACK_OFF_S = 5.0  # then off it this long (mission clock), heading kept...
BACK_OFF_M_S = 0.5  # ... at this speed (astern, or ahead when what it is on is astern)...
CONTACT_M = 3.0  # ... what it is on: the map's nearest obstacle within this, else the bow's
AGROUND_TRIES = 3  # back-offs per task, then no_progress as ever


class Transit(Behaviour):
    """Drives the follower's carrot (GUIDED, armed); hands the planner the map's changes;
    arrives in STATION_KEEPING. Aground (stopped, not turning, no closer for AGROUND_S) it backs
    off what it is on and plans again from there; no progress for STUCK_S re-plans (PLANNING),
    STUCK_TRIES times fails the task; no way to the point any more fails it too."""

    state = S.TRANSIT

    def __init__(self) -> None:
        self._holds: tuple[str | None, int] = (None, 0)  # (task id, avoidance re-plans)
        self._route: tuple[object, float] = (None, 0.0)  # (the route's follower, since when)
        self._aground: tuple[str | None, int] = (None, 0)  # (task id, back-offs)
        self._backing: tuple[float, float, float] | None = None  # until, speed, heading

    def step(self, ctx: Context) -> Next | None:
        done = take_job(ctx)
        if done is not None and done.error is not None and ctx.task is not None:
            no_way(ctx, done.error)
            return None
        if done is not None and done.error is None and done.of is not None:
            take_update(ctx, done)  # (a fresh plan's answer was for PLANNING, given up)
        start_update(ctx)
        pos = ctx.position
        if pos is None or ctx.follower is None:
            return None
        if not ctx.autopilot.driving:
            # e.g. the autopilot rebooted during a link loss, or a pilot took over
            ctx.autopilot.drive_ready("GUIDED and armed")
            return None
        if self._backing is not None:
            return self._back_off(ctx, pos)
        g = ctx.follower.update(*pos)
        stalled = self._stalled_s(ctx, g.distance_to_goal)
        if self._held_by_avoidance(ctx, g.distance_to_goal, stalled):
            return Next(S.PLANNING, "held by the autopilot's avoidance") if can_plan(ctx) else None
        if self._ran_aground(ctx, stalled):
            return self._back_off(ctx, pos)
        if stalled >= STUCK_S:
            return self._stuck(ctx, g.distance_to_goal)
        if held(ctx):
            return None  # stopped until the planner's answer is in
        if g.arrived:
            return Next(S.STATION_KEEPING, "arrived")
        drive(ctx, g.target, pos)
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
        task_id = ctx.task.task_id
        holds = self._holds[1] if self._holds[0] == task_id else 0
        if holds >= HELD_TRIES:
            return False
        ahead = ctx.map_ahead(HELD_RANGE_M)
        if ahead is None:  # nothing there, or nothing new: look again HELD_S from now
            self._route = (ctx.follower, now)
            return False
        self._holds = (task_id, holds + 1)
        ctx.progress = (to_goal, ctx.now())
        ctx.event("avoidance_hold",
                  f"held by the autopilot's avoidance: obstacle {ahead:.1f} m off the bow, "
                  "mapped; re-planning round it", severity="warning", task_id=task_id,
                  distance_m=round(ahead, 2))  # fmt: skip
        return True

    def _ran_aground(self, ctx: Context, stalled_s: float) -> bool:
        """Stopped and not turning, no closer for AGROUND_S while driven (not held for the
        planner): the boat is on something (a shoal, a rock, the shore its stern swung onto in
        a pivot). Rover pushes on against it for ever, however the route is re-planned from
        there, and a skid-steering boat pivoting there pushes forward too (its motors' reverse
        thrust is the weaker); driving straight off it frees it. AGROUND_TRIES per task."""
        e = ctx.estimate
        if e is None or stalled_s < AGROUND_S or e.speed > HELD_SPEED_M_S or held(ctx):
            return False
        if abs(math.degrees(e.yaw_rate)) > AGROUND_TURN_DEG_S:
            return False  # pivoting
        task_id = ctx.task.task_id
        tries = self._aground[1] if self._aground[0] == task_id else 0
        if tries >= AGROUND_TRIES:
            return False
        self._aground = (task_id, tries + 1)
        ahead = contact_ahead(getattr(ctx.route, "grid", None), (e.x, e.y), e.heading)
        speed = -BACK_OFF_M_S if ahead else BACK_OFF_M_S
        self._backing = (ctx.now() + BACK_OFF_S, speed, e.heading)
        way = "astern" if ahead else "ahead (the map has land astern)"
        ctx.event("aground",
                  f"no headway for {stalled_s:.0f} s, stopped while driven: backing off "
                  f"{BACK_OFF_S * BACK_OFF_M_S:.1f} m {way}, then planning again",
                  severity="warning", task_id=task_id, tries=tries + 1)  # fmt: skip
        return True

    def _back_off(self, ctx: Context, pos: tuple[float, float]) -> Next | None:
        """Off it on the heading it had until BACK_OFF_S is over; then stop there (a target
        where it is) and plan again from there."""
        until, speed, heading = self._backing
        if ctx.now() < until:
            ctx.autopilot.drive_on_heading(speed, heading)
            return None
        self._backing = None
        ctx.autopilot.goto(pos)
        ctx.progress = (math.inf, None)
        return Next(S.PLANNING, "backed off after running aground") if can_plan(ctx) else None

    def enter(self, ctx: Context, why: str) -> None:
        self._backing = None  # (a task ended in TRANSIT leaves it without an exit)

    def _stuck(self, ctx: Context, to_goal: float) -> Next | None:
        ctx.stuck += 1
        ctx.event("no_progress", f"{to_goal:.0f} m to go, no closer for {STUCK_S:.0f} s",
                  severity="warning", task_id=ctx.task.task_id)  # fmt: skip
        if ctx.stuck >= STUCK_TRIES:
            ctx.fail_task(f"no progress after {STUCK_TRIES} re-plans")
            return None
        return Next(S.PLANNING, "no_progress") if can_plan(ctx) else None

    def resume(self, ctx: Context) -> Next | None:
        """Plan again from where the boat is now: the map and the boat moved meanwhile."""
        ctx.planner.drop()
        ctx.autopilot.drive_ready("GUIDED")
        return Next(S.PLANNING, "resume") if can_plan(ctx) else None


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
