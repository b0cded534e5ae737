"""STATION_KEEPING: hold still at the point (LOITER), then switch the pump on."""

from __future__ import annotations

import time

from usvd.mission.behaviours.base import Behaviour, Context, Next, distance_to_task
from usvd.mission.state import MissionState as S
from usvd.pump import PumpFailed

DRIFT_CAPTURES = 2.0  # station keeping gives up when the boat drifts this many radii away
PUMP_RETRY_S = 2.0  # after a pump start that failed, try again this much later (wall clock)


class StationKeep(Behaviour):
    """Holds for the task's `hold_s` (or `mission.hold_still_s`); drifting more than
    DRIFT_CAPTURES capture radii off the point goes back to TRANSIT. Then the pump: a sample
    exists only once the pump is known to run (`usvd.pump`), and it goes to SAMPLING. A pump
    start that fails is tried again PUMP_RETRY_S later, `mission.pump_attempts` times in all."""

    state = S.STATION_KEEPING

    def __init__(self) -> None:
        self._pump_failures: tuple[str | None, int] = (None, 0)  # (task id, failed starts)

    def enter(self, ctx: Context, why: str) -> None:
        ctx.visit.hold_since = ctx.now()
        ctx.autopilot.mode("LOITER", "station keeping (LOITER)")

    def resume(self, ctx: Context) -> Next | None:
        ctx.visit.hold_since = ctx.now()  # hold still from the start again
        ctx.autopilot.mode("LOITER", "LOITER")
        return None

    def step(self, ctx: Context) -> Next | None:
        task = ctx.task
        if distance_to_task(ctx) > DRIFT_CAPTURES * ctx.cfg.capture_radius_m:
            ctx.event("drifted", "left the point while holding", task_id=task.task_id)
            ctx.autopilot.mode("GUIDED", "GUIDED")
            return Next(S.TRANSIT, "drifted off the point")
        hold = task.hold_s if task.hold_s is not None else ctx.cfg.hold_still_s
        if ctx.visit.hold_since is None:
            ctx.visit.hold_since = ctx.now()
        if ctx.now() - ctx.visit.hold_since < hold:
            return None
        e = ctx.estimate

        async def begin():
            try:
                how = await ctx.pump.switch(True)
            except PumpFailed as exc:
                self.pump_failed(ctx, task.task_id, exc)
                return
            if ctx.task is not task or ctx.state != S.STATION_KEEPING:
                await ctx.pump.switch(False)  # cancelled or paused meanwhile
                return
            here = ctx.estimate or e
            ctx.visit.sample_id = await ctx.stored(
                ctx.store.begin_sample,
                task.task_id,
                lat=here.lat,
                lon=here.lon,
                x=here.x,
                y=here.y,
                cov=here.covariance[:2, :2],
                depth_m=task.depth_m,
                started=time.time(),
                confirmed_by=how,
            )
            ctx.go(Next(S.SAMPLING, f"held still, pump on ({how})"))

        ctx.autopilot.run(begin(), "start pump")
        return None

    def pump_failed(self, ctx: Context, task_id: str, exc: PumpFailed) -> None:
        """A pump start that failed ends the attempt with an event naming the autopilot's
        answer; after `mission.pump_attempts` of them the task fails with it."""
        last_task, n = self._pump_failures
        n = n + 1 if last_task == task_id else 1
        self._pump_failures = (task_id, n)
        limit = ctx.cfg.pump_attempts
        ctx.event("pump_failed", f"pump start {n}/{limit}: {exc}", severity="warning",
                  task_id=task_id, relay=exc.relay, answer=exc.answer, attempt=n)  # fmt: skip
        if exc.answer.startswith("accepted"):  # the relay may be on: switch it off
            ctx.autopilot.relay_off(exc.relay, "pump off")
        if n >= limit:
            ctx.fail_task(f"pump did not start in {n} attempts: {exc}")
        else:
            ctx.autopilot.retry_in(PUMP_RETRY_S)
