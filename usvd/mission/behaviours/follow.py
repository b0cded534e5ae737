"""Following a planned route, for `transit` and `return_home`: the planner's jobs on it, the
stop while a slow one runs, and driving to the follower's carrot without sweeping wide turns."""

from __future__ import annotations

import math

from usvd.mission.behaviours.base import Context
from usvd.mission.state import MissionState as S
from usvd.services.planner import Done

TURN_BACK = math.radians(90.0)  # a carrot this far off the bow: stop, then turn round
BRAKE_BELOW_M_S = 0.5  # ... slower than this


def take_job(ctx: Context) -> Done | None:
    """The planner's finished job, if any; while a slow one runs the boat stops where it is
    (once per job) until it is in."""
    planner = ctx.planner
    if planner.job is None:
        return None
    if planner.busy:
        pos = ctx.position
        if planner.slow and not planner.held and pos is not None:
            ctx.autopilot.goto(pos)  # stop here until it is in
            planner.held = True
        return None
    return planner.take()


def held(ctx: Context) -> bool:
    """Stopped until the planner's answer is in."""
    return ctx.planner.held and ctx.planner.busy


def take_update(ctx: Context, done: Done) -> None:
    """An update of the followed route: adopt a re-planned one, or keep following it against
    the refreshed map. Ignored if the route was replaced or the boat stopped following it.

    A re-plan for a map change is no progress: the time of the last progress stands, measured
    on the new route from here. Else a boat that the map keeps changing around while it stands
    still (held at a wall, its sensor mapping a cell now and then) never counts as held or stuck:
    CI saw one re-plan round a wall for 400 s, never an avoidance hold."""
    route, replanned = done.result
    if done.of is not ctx.route or ctx.state not in (S.TRANSIT, S.RETURNING):
        return
    if replanned:
        since = ctx.progress[1]
        ctx.adopt(route, "map_changed", "replan")
        ctx.progress = (route.length_m, since)
    else:  # still good: keep following it, against the refreshed map
        ctx.route = route
        ctx.follower.is_clear = route.is_clear


def start_update(ctx: Context) -> None:
    """Hand the planner the map's changes and where the boat is now (Fig. 2), one job at a
    time, from a pose good enough to drive on."""
    route, pos = ctx.route, ctx.position
    if route is None or pos is None or ctx.planner.busy or ctx.follower is None:
        return
    if not ctx.ready_to_drive:
        return
    ctx.planner.update(route, pos, ctx.follower.index - 1)


def turning_back(ctx: Context, target: tuple[float, float]) -> bool:
    """True when the carrot lies more than TURN_BACK off the bow and the boat is moving:
    a boat that turns round at speed sweeps a wide arc (a re-planned route that starts
    behind it, an overshot corner), so it stops first and turns round slowly."""
    e = ctx.estimate
    if e is None or e.speed <= BRAKE_BELOW_M_S:
        return False
    bearing = math.atan2(target[0] - e.x, target[1] - e.y)  # compass, like e.heading
    return abs(math.remainder(bearing - e.heading, 2 * math.pi)) > TURN_BACK


def drive(ctx: Context, target: tuple[float, float], pos: tuple[float, float]) -> None:
    """Steer to the carrot `target`, or brake where the boat is before turning round."""
    if turning_back(ctx, target):
        ctx.autopilot.goto(pos)  # brake first, then turn slowly
        return
    ctx.autopilot.goto(target)
