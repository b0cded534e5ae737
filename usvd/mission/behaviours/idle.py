"""IDLE: no task. Start the next queued one once the pose is good enough to drive on."""

from __future__ import annotations

from usvd.mission.behaviours.base import Behaviour, Context, Next
from usvd.mission.state import MissionState as S


class Idle(Behaviour):
    """Takes the queue's next task: GUIDED and armed, the task marked active, then PLANNING.
    Nothing starts while halted (after abort / rtl, until the shore says resume)."""

    state = S.IDLE

    def step(self, ctx: Context) -> Next | None:
        if ctx.halted or not ctx.ready_to_drive:
            return None
        task = ctx.store.next_task()
        if task is None:
            return None

        async def start():
            ctx.autopilot.speed_for(task.cruise_speed_m_s)  # its campaign's, else the default
            await ctx.autopilot.prepare()
            ctx.task = await ctx.stored(ctx.store.mark_active, task.task_id)
            ctx.go(Next(S.PLANNING, "task_start"))

        ctx.autopilot.run(start(), f"start task {task.task_id}")
        return None
