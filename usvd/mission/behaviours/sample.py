"""SAMPLING: the pump runs for the task's time; then it stops and the sample is recorded."""

from __future__ import annotations

import logging

from usvd.mission.behaviours.base import Behaviour, Context, Next, distance_to_task
from usvd.mission.state import MissionState as S

log = logging.getLogger(__name__)


async def sample_water(ctx: Context, record) -> dict[str, dict]:
    """The water over a finished sample's pump time (mean, min, max per quantity), kept with
    its record; {} without water data. A failure here loses the statistics, not the sample."""
    if ctx.water is None or record.started_mission is None or record.ended_mission is None:
        return {}
    t0, t1 = record.started_mission, record.ended_mission
    try:
        stats = await ctx.water.stats(t0, t1)
        if stats:
            await ctx.stored(ctx.store.set_sample_water, record.sample_id, stats)
    except Exception:  # noqa: BLE001 - the sample is taken whatever the water store says
        log.exception("sample %s: water statistics not kept", record.sample_id)
        return {}
    return stats


class Sample(Behaviour):
    """Pumps for the task's `pump_s` (or `mission.pump_s`) on the mission clock; then the
    pump off, the sample finished in the store, `sample_taken`, and the task done. A pause
    stops the pump: after it the point is visited and sampled again. The record keeps the
    water over the pump time (`sample_water`)."""

    state = S.SAMPLING

    def enter(self, ctx: Context, why: str) -> None:
        ctx.visit.pump_since = ctx.now()

    def resume(self, ctx: Context) -> Next | None:
        """A pause stopped the pump (the helm): to the point again and a new sample there (its
        record supersedes the interrupted one)."""
        return Next(S.PLANNING, "resume: the pump stopped in the pause, sampling again")

    def step(self, ctx: Context) -> Next | None:
        task, sample_id = ctx.task, ctx.visit.sample_id
        pump = task.pump_s if task.pump_s is not None else ctx.cfg.pump_s
        since = ctx.visit.pump_since
        if since is None or ctx.now() - since < pump:
            return None
        e = ctx.estimate

        async def finish():
            await ctx.pump.switch(False)
            record = await ctx.stored(
                ctx.store.finish_sample,
                sample_id,
                ok=True,
                pump_result=f"relay {ctx.cfg.pump_relay} on for {pump:.0f} s",
            )
            water = await sample_water(ctx, record)
            ctx.samples_taken += 1
            err = distance_to_task(ctx)
            ctx.event(
                "sample_taken",
                f"sample {sample_id} at {err:.1f} m from the point",
                task_id=task.task_id,
                sample_id=sample_id,
                lat=e.lat,
                lon=e.lon,
                error_m=err,
                water={q: round(st["mean"], 4) for q, st in water.items()},
            )
            ctx.end_task("sample taken")

        ctx.autopilot.run(finish(), "stop pump")
        return None
