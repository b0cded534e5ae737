"""SAMPLING: the pump runs for the task's time with the boat held on the point; then it stops
and the sample is recorded where its water came from."""

from __future__ import annotations

import logging
import math

from usvd.mission.behaviours.base import Behaviour, Context, Next, PumpTrack, distance_to_task
from usvd.mission.behaviours.station_keep import keep_on_station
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
    """Pumps for the task's `pump_s` (or `mission.pump_s`) on the mission clock, holding the
    point (`keep_on_station`, no detour down-drift) and keeping every tick's estimate: the
    record's position is their mean, its covariance the mean of theirs, and it says how far
    the boat strayed from the station. A boat pushed out of `mission.sample_radius_m` while
    pumping is driven back (by Rover's loiter, and the target sent again when far off:
    `keep_on_station`) and the sample marked (a `strayed` event, its `stray_m`): the pump
    runs on, since every restart of the relay is one more chance for it not to stop or not to
    start. Then the pump off, the sample finished in the store, `sample_taken`, and the task
    done. A pause stops the pump: after it the point is visited and sampled again. The record
    keeps the water over the pump time (`sample_water`)."""

    state = S.SAMPLING

    def enter(self, ctx: Context, why: str) -> None:
        ctx.visit.pump_since = ctx.now()
        ctx.visit.pumped, ctx.visit.strayed = PumpTrack(), False

    def holds_point(self) -> bool:
        return True

    def resume(self, ctx: Context) -> Next | None:
        """A pause stopped the pump (the helm): to the point again and a new sample there (its
        record supersedes the interrupted one)."""
        return Next(S.PLANNING, "resume: the pump stopped in the pause, sampling again")

    def step(self, ctx: Context) -> Next | None:
        task, v = ctx.task, ctx.visit
        if ctx.estimate is None:
            off = distance_to_task(ctx)
        else:
            off = v.pumped.add(ctx.estimate, ctx.goal(), ctx.now())
        radius = ctx.cfg.sample_radius_m
        if off is not None and off > radius and not v.strayed:
            v.strayed = True
            ctx.event("strayed", f"{off:.2f} m from the station while pumping (more than "
                      f"{radius:g} m): the sample is marked", severity="warning",
                      task_id=task.task_id, sample_id=v.sample_id, off_m=off)  # fmt: skip
        keep_on_station(ctx, approach=False)
        pump = task.pump_s if task.pump_s is not None else ctx.cfg.pump_s
        since = v.pump_since
        if since is None or ctx.now() - since < pump:
            return None
        where = v.pumped.position()

        async def finish():
            await ctx.pump.switch(False)
            result = f"relay {ctx.cfg.pump_relay} on for {pump:.0f} s"
            if where is not None and where.stray_m > radius:
                result += f"; strayed {where.stray_m:.2f} m from the station"
            record = await ctx.stored(ctx.store.finish_sample, v.sample_id, ok=True,
                                      pump_result=result, where=where)  # fmt: skip
            water = await sample_water(ctx, record)
            ctx.samples_taken += 1
            at, goal = where or ctx.estimate, ctx.goal()
            err = math.inf if at is None else math.hypot(at.x - goal[0], at.y - goal[1])
            ctx.event(
                "sample_taken",
                f"sample {v.sample_id} at {err:.2f} m from the point",
                task_id=task.task_id,
                sample_id=v.sample_id,
                lat=None if at is None else at.lat,
                lon=None if at is None else at.lon,
                error_m=err,
                water={q: round(st["mean"], 4) for q, st in water.items()},
                stray_m=None if where is None else where.stray_m,
            )
            ctx.end_task("sample taken")

        ctx.autopilot.run(finish(), "stop pump")
        return None
