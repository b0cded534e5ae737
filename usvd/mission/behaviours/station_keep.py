"""STATION_KEEPING: hold still at the point (LOITER), then switch the pump on."""

from __future__ import annotations

from usvd.mission.behaviours.base import Behaviour, Context, Next, distance_to_task
from usvd.mission.state import MissionState as S
from usvd.pump import PumpFailed

DRIFT_CAPTURES = 2.0  # station keeping gives up when the boat drifts this many radii away
PUMP_RETRY_S = 2.0  # after a pump start that failed, try again this much later (wall clock)


class StationKeep(Behaviour):
    """Holds for the task's `hold_s` (or `mission.hold_still_s`); drifting more than
    DRIFT_CAPTURES capture radii off the point goes back to TRANSIT. Then the pump: the sample
    record ('pumping', confirmed_by 'pending') is written before the relay command, so a crash
    in between leaves evidence for recovery; it is confirmed once the pump is known to run
    (`usvd.pump`), and the mission goes to SAMPLING. A start the autopilot refused withdraws
    the record (no pump ran); one that may have run leaves it 'failed'. A failed start is
    tried again PUMP_RETRY_S later, `mission.pump_attempts` times in all."""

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
            here = ctx.estimate or e
            # the record first: a crash from here on leaves a 'pumping' record as evidence
            sample_id = await ctx.stored(
                ctx.store.begin_sample,
                task.task_id,
                lat=here.lat,
                lon=here.lon,
                x=here.x,
                y=here.y,
                cov=here.covariance[:2, :2],
                depth_m=task.depth_m,
                confirmed_by="pending",
            )
            try:
                how = await ctx.pump.switch(True)
            except PumpFailed as exc:
                await ctx.stored(ctx.store.withdraw_sample, sample_id, str(exc), not exc.refused)
                self.pump_failed(ctx, task.task_id, exc)
                return
            if ctx.task is not task or ctx.state != S.STATION_KEEPING:
                await ctx.pump.switch(False)  # cancelled or paused meanwhile
                await ctx.stored(ctx.store.withdraw_sample, sample_id, "stopped while the pump"
                                 f" started ({ctx.state.value})", True)  # fmt: skip
                return
            await ctx.stored(ctx.store.confirm_sample, sample_id, how)
            ctx.visit.sample_id = sample_id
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
        if not exc.refused:  # accepted or unanswered: the relay may be on, switch it off
            ctx.autopilot.relay_off(exc.relay, "pump off")
        if n >= limit:
            ctx.fail_task(f"pump did not start in {n} attempts: {exc}")
        else:
            ctx.autopilot.retry_in(PUMP_RETRY_S)
