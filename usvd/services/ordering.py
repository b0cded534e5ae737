"""The queue's visiting order, kept on the boat (`usvd.campaign.queue`): the store's queue
order IS the order the boat visits its stations in (the idle behaviour takes the head).

Ordered from where the boat is going (the active task's point, else the boat, else home) to
home when a loaded campaign says to come home. Re-ordered when stations are added or
cancelled, on resume, and when revealed obstacles changed the map (at most every
`campaign.reorder_interval_s`); a changed order is a `queue_reordered` event with the old and
new planned distance. The work runs in its own one-thread executor on a copy of the map, never
on the loop; one job at a time, a request during a job runs once after it, and a job whose
queue changed meanwhile (a campaign loaded) is dropped.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import time
from concurrent.futures import ThreadPoolExecutor

from usvd.campaign.queue import QueuePlan, Stop, plan_queue
from usvd.config import Config
from usvd.geo import LocalFrame
from usvd.grid import OccupancyGrid
from usvd.messages import QueuePlanMsg
from usvd.mission.store import MissionStore, SampleTask, TaskStatus

MIN_ORDER_S = 0.1
MAX_ORDER_FACTOR = 5.0  # a queue of hundreds of stations is ordered in at most 5 x order_time_s


class QueueOrder:
    """Plans and keeps the queue's order; `plan` is the latest (None before the first)."""

    def __init__(
        self, cfg: Config, frame: LocalFrame, known: OccupancyGrid, store: MissionStore, helm
    ) -> None:
        self.cfg, self.frame, self.known, self.store, self.helm = cfg, frame, known, store, helm
        self._executor = ThreadPoolExecutor(1, thread_name_prefix="usvd-order")
        self.plan: QueuePlan | None = None
        self.planned_at: float | None = None
        self.reason: str | None = None
        self._generation = 0  # counts committed orders: a job planned on an older one is dropped
        self._job: asyncio.Task | None = None
        self._again: str | None = None
        self._map_seen = known.version
        self._map_ordered_at = -math.inf

    # --- what is ordered ----------------------------------------------------------------------
    def stop(self, task: SampleTask, chained: set[str]) -> Stop:
        """A queued task as a stop (chained when its campaign keeps its order)."""
        x, y = self.frame.to_enu(task.lat, task.lon)
        chain = task.campaign if task.campaign in chained else None
        return Stop(task.task_id, x, y, task.priority, task.seq, task.front, chain)

    def start_xy(self) -> tuple[float, float] | None:
        """Where the queue starts: the active task's point, else the boat, else home."""
        h = self.helm
        if h.task is not None:
            return self.frame.to_enu(h.task.lat, h.task.lon)
        return h.position or h.home

    def end_xy(self, return_home: bool) -> tuple[float, float] | None:
        """Where the queue ends: home when the boat will go home after it."""
        return self.helm.home if return_home else None

    def _campaigns(self) -> tuple[set[str], bool]:
        """The keep-order campaigns, and whether any says come home."""
        cs = self.store.campaigns()
        return {c.name for c in cs if c.keep_order}, any(c.return_home for c in cs)

    def _time_limit(self, n: int) -> float:
        """The solver's time: `order_time_s` per 100 stations, within [0.1 s, 5 x that]."""
        t = self.cfg.campaign.order_time_s
        return min(max(MIN_ORDER_S, t * n / 100), MAX_ORDER_FACTOR * t)

    async def run(self, fn, *args, **kwargs):
        """`fn` in the ordering thread."""
        loop = asyncio.get_running_loop()
        return await loop.run_in_executor(self._executor, lambda: fn(*args, **kwargs))

    async def plan_with(
        self, new: list[Stop], keep_order: bool, return_home: bool
    ) -> tuple[QueuePlan, int]:
        """The queue with `new` stops (replacing queued ones with their ids) planned, without
        committing it; and the generation it was planned on (for `adopt`)."""
        generation = self._generation
        queued, (chained, home) = await self.run(
            lambda: (self.store.tasks(TaskStatus.QUEUED), self._campaigns())
        )
        ids = {s.task_id for s in new}
        stops = [self.stop(t, chained) for t in queued if t.task_id not in ids] + new
        plan = await self.run(
            plan_queue,
            self.known.copy(),
            self.cfg.chart.safety_distance_m,
            stops,
            self.start_xy(),
            self.end_xy(home or return_home),
            previous=[t.task_id for t in queued],
            keep_order=keep_order and not queued,
            time_limit_s=self._time_limit(len(stops)),
            max_cells=self.cfg.campaign.matrix_cells,
        )
        return plan, generation

    def adopt(self, plan: QueuePlan, reason: str, generation: int) -> bool:
        """`plan`'s order is committed: keep it, and say so when it changed the order. False
        when another order was committed since it was planned (on `generation`)."""
        current = generation == self._generation
        self._generation += 1
        old = self.plan
        self.plan, self.planned_at, self.reason = plan, time.time(), reason
        if old is None or old.order != plan.order:
            self.helm.event(
                "queue_reordered",
                f"queue ordered ({reason}): {plan.previous_m:.0f} m -> {plan.distance_m:.0f} m "
                f"over {len(plan.order)} stations",
                reason=reason,
                old_distance_m=plan.previous_m,
                new_distance_m=plan.distance_m,
                order=plan.order,
            )
        return current

    # --- re-ordering --------------------------------------------------------------------------
    def request(self, reason: str) -> None:
        """Re-order soon (from the loop): now, or once the running job is done."""
        if self._job is not None and not self._job.done():
            self._again = reason
            return
        self._job = asyncio.get_running_loop().create_task(self._reorder(reason))

    def map_changed(self, now: float) -> None:
        """The known map changed (revealed obstacles): re-order, rate-limited."""
        if self.known.version == self._map_seen:
            return
        if now - self._map_ordered_at < self.cfg.campaign.reorder_interval_s:
            return
        self._map_seen, self._map_ordered_at = self.known.version, now
        self.request("map_changed")

    async def _reorder(self, reason: str) -> None:
        while reason is not None:
            try:
                plan, generation = await self.plan_with([], False, False)
                if generation == self._generation:
                    await self.run(self.store.set_order, plan.order)
                    self.adopt(plan, reason, generation)
            except Exception as exc:  # noqa: BLE001 - the queue keeps its order; say why
                self.helm.event("order_failed", f"queue not re-ordered: {exc}", severity="warning")
            reason, self._again = self._again, None

    # --- what is left -------------------------------------------------------------------------
    def left(self, tasks: list[SampleTask]) -> tuple[dict[str, float], QueuePlanMsg]:
        """The legs of the tasks still to do (queued and active) and the plan of what is left:
        distance over water and time (at each one's cruise speed, with holds and pumping)."""
        m, h = self.cfg.mission, self.helm
        plan = self.plan
        legs: dict[str, float] = {}
        todo = [t for t in tasks if t.status in (TaskStatus.QUEUED, TaskStatus.ACTIVE)]
        for t in todo:
            if t.status == TaskStatus.ACTIVE and h.position is not None:
                x, y = self.frame.to_enu(t.lat, t.lon)
                legs[t.task_id] = math.hypot(x - h.position[0], y - h.position[1])
            elif plan is not None and t.task_id in plan.legs_m:
                legs[t.task_id] = plan.legs_m[t.task_id]
        known = len(legs) == len(todo)
        distance = sum(legs.values()) if known else None
        driving = sum(legs.get(t.task_id, 0.0) / (t.cruise_speed_m_s or m.cruise_speed_m_s)
                      for t in todo)  # fmt: skip
        stays = sum((t.hold_s or m.hold_still_s) + (t.pump_s or m.pump_s) for t in todo)
        msg = QueuePlanMsg(
            distance_m=distance,
            time_s=None if distance is None else driving + stays,
            planned_at=self.planned_at,
            reason=self.reason,
        )
        return legs, msg

    def close(self) -> None:
        if self._job is not None:
            self._job.cancel()
        with contextlib.suppress(Exception):
            self._executor.shutdown(wait=False, cancel_futures=True)
