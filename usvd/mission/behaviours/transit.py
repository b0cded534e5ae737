"""TRANSIT: follow the route to the task's point, kept up to date with the map."""

from __future__ import annotations

from usvd.mission.behaviours.base import Behaviour, Context, Next
from usvd.mission.behaviours.follow import drive, held, start_update, take_job, take_update
from usvd.mission.behaviours.headway import STUCK_TRIES, Headway, Stall
from usvd.mission.behaviours.planning import can_plan, no_way
from usvd.mission.state import MissionState as S


class Transit(Behaviour):
    """Drives the follower's carrot (GUIDED, armed); hands the planner the map's changes;
    arrives in STATION_KEEPING. Aground (stopped, not turning, no closer for AGROUND_S) it backs
    off what it is on and plans again from there; no progress for STUCK_S re-plans (PLANNING),
    STUCK_TRIES times fails the task; no way to the point any more fails it too."""

    state = S.TRANSIT

    def __init__(self) -> None:
        self.headway = Headway()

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
        if self.headway.backing is not None:
            return self._back_off(ctx, pos)
        g = ctx.follower.update(*pos)
        stall = self.headway.check(ctx, ctx.task.task_id, g.distance_to_goal)
        if stall is Stall.AGROUND:
            return self._back_off(ctx, pos)
        if stall is Stall.GAVE_UP:
            ctx.fail_task(f"no progress after {STUCK_TRIES} re-plans")
            return None
        if stall is not None:  # held by the avoidance (mapped), or no progress: plan again
            return Next(S.PLANNING, stall.value) if can_plan(ctx) else None
        if held(ctx):
            return None  # stopped until the planner's answer is in
        if g.arrived:
            return Next(S.STATION_KEEPING, "arrived")
        drive(ctx, g.target, pos)
        return None

    def _back_off(self, ctx: Context, pos: tuple[float, float]) -> Next | None:
        if self.headway.back_off(ctx, pos):
            return None
        return Next(S.PLANNING, "backed off after running aground") if can_plan(ctx) else None

    def enter(self, ctx: Context, why: str) -> None:
        self.headway.backing = None  # (a task ended in TRANSIT leaves it without an exit)

    def resume(self, ctx: Context) -> Next | None:
        """Plan again from where the boat is now: the map and the boat moved meanwhile."""
        ctx.planner.drop()
        ctx.autopilot.drive_ready("GUIDED")
        return Next(S.PLANNING, "resume") if can_plan(ctx) else None

