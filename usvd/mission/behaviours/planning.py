"""PLANNING: a fresh route from the boat to the task's point, in the planner's thread."""

from __future__ import annotations

from usvd.mission.behaviours.base import Behaviour, Context, Next
from usvd.mission.behaviours.follow import take_job
from usvd.mission.state import MissionState as S


def can_plan(ctx: Context) -> bool:
    """A task to plan for, and a planner that takes jobs."""
    return ctx.task is not None and ctx.planner.running


def no_way(ctx: Context, error: Exception) -> None:
    """No way to the task's point on the known map: say so and fail the task."""
    ctx.event("plan_failed", str(error), severity="warning", task_id=ctx.task.task_id)
    ctx.fail_task(str(error))


class Planning(Behaviour):
    """Submits a plan (one job at a time, only from a current pose: after a link outage the
    estimate is stale until the autopilot's fixes are in, so it retries every tick), then
    follows it in TRANSIT; no way to the point fails the task."""

    state = S.PLANNING

    def __init__(self) -> None:
        self.reason = ""  # why this plan: task_start, no_progress, resume

    def enter(self, ctx: Context, why: str) -> None:
        if not can_plan(ctx):
            return
        self.reason = why
        self._submit(ctx)

    def _submit(self, ctx: Context) -> None:
        pos = ctx.position
        if ctx.planner.busy or pos is None or not ctx.ready_to_drive:
            return
        ctx.planner.plan(pos, ctx.goal())

    def step(self, ctx: Context) -> Next | None:
        done = take_job(ctx)
        if done is not None and ctx.task is not None:
            if done.error is not None:
                no_way(ctx, done.error)
                return None
            if done.of is None:  # a plan (an update's answer is for a route given up)
                first = self.reason == "task_start"
                ctx.adopt(done.result, self.reason, "planned" if first else "replan")
                return Next(S.TRANSIT, self.reason)
        if ctx.planner.job is None:
            self.enter(ctx, self.reason or "resume")
        return None

    def resume(self, ctx: Context) -> Next | None:
        ctx.planner.drop()
        ctx.autopilot.drive_ready("GUIDED")
        self.enter(ctx, "resume")
        return None
