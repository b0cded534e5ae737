"""RETURNING: drive home on a planned route, kept up to date like a task's; LOITER there.

rtl puts the autopilot in RTL at once, and this takes over in GUIDED as soon as the route is
planned: Rover's RTL (and the simulator's) drives a straight line home, through any island in
the way.
"""

from __future__ import annotations

import math

from usvd.mission.behaviours.base import Behaviour, Context, Next
from usvd.mission.behaviours.follow import drive, held, start_update, take_job, take_update
from usvd.mission.state import MissionState as S

HOME_CAPTURES = 2.0  # home is reached within this many capture radii


class ReturnHome(Behaviour):
    """Plans home from where the boat is, follows the route; home reached: LOITER, IDLE. No
    way home: LOITER and FAULT (an operator must act)."""

    state = S.RETURNING

    def step(self, ctx: Context) -> Next | None:
        pos, home = ctx.position, ctx.home
        if pos is None or home is None:
            return None
        reach = ctx.cfg.capture_radius_m * HOME_CAPTURES
        if math.hypot(pos[0] - home[0], pos[1] - home[1]) <= reach:
            return Next(S.IDLE, "home")
        done = take_job(ctx)
        if done is not None:
            if done.error is not None:
                ctx.event("plan_failed", f"no way home: {done.error}", severity="error")
                ctx.autopilot.mode("LOITER", "LOITER")
                ctx.fault(f"no way home: {done.error}")
                return None
            if done.of is None:  # the way home
                ctx.adopt(done.result, "rtl", "planned")
            else:
                take_update(ctx, done)
        if ctx.follower is None:
            if ctx.planner.job is None and ctx.ready_to_drive:
                ctx.planner.plan(pos, home)
            return None
        if not ctx.autopilot.driving:
            ctx.autopilot.drive_ready("GUIDED and armed")
            return None
        start_update(ctx)
        if held(ctx):
            return None  # stopped until the planner's answer is in
        g = ctx.follower.update(*pos)
        drive(ctx, g.target, pos)
        return None

    def exit(self, ctx: Context, to: S) -> None:
        """Home (to IDLE): the route is done with; keep station there."""
        if to != S.IDLE:
            return
        ctx.route = ctx.follower = None
        ctx.planner.drop()
        ctx.autopilot.mode("LOITER", "keep station at home (LOITER)")

    def resume(self, ctx: Context) -> Next | None:
        ctx.route = ctx.follower = None  # plan home again from here
        ctx.planner.drop()
        ctx.autopilot.mode("RTL", "RTL")
        return None
