"""The shore's verbs and queries (`usvd.bus.BusHandlers`): sampling points and campaigns in and
out of the durable queue, checked against the chart first and kept in visiting order
(`usvd.services.ordering`); mission verbs (decided by the helm); a fresh bottle rack; the
queue (with the bottles and battery left), the samples and the water readings. Every verb
counts as shore contact."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable

import numpy as np

from usvd.bus import BusHandlers
from usvd.campaign.queue import Stop, distance_matrix
from usvd.control.failsafe import Outage
from usvd.geo import LocalFrame
from usvd.grid import FREE, OBSTACLE, UNKNOWN, OccupancyGrid
from usvd.messages import (
    CampaignCommand,
    CampaignStation,
    CancelCommand,
    CommandRejected,
    DistancesCommand,
    FleetLeaseCommand,
    SampleCommand,
    VerbCommand,
    WaterQuery,
)
from usvd.mission.helm import Helm
from usvd.mission.lease import FleetLease
from usvd.mission.state import MissionState
from usvd.mission.store import (
    TASK_FIELDS,
    CampaignRecord,
    PutResult,
    SampleTask,
    StoreError,
    TaskStatus,
)
from usvd.services.ordering import QueueOrder
from usvd.services.storage import StorageWatch
from usvd.services.water import WaterService

CHANGED = (PutResult.ADDED, PutResult.UPDATED, PutResult.REQUEUED)


def _stays(task: SampleTask | None, st: CampaignStation) -> bool:
    """A station loaded before whose task is active, done, cancelled or failed with the same
    fields: loading the campaign again leaves it as it is."""
    if task is None or task.status == TaskStatus.QUEUED:
        return False
    return all(getattr(task, f) == getattr(st, f) for f in TASK_FIELDS)


class ShoreVerbs:
    """The handlers the shore bus calls, on the loop."""

    def __init__(
        self,
        frame: LocalFrame,
        known: OccupancyGrid,
        helm: Helm,
        shore: Outage,
        order: QueueOrder | None = None,
        zone_at: Callable[[int, int], str | None] = lambda r, c: None,
        inside_fence: Callable[[float, float], bool] = lambda lat, lon: True,
        lease: FleetLease | None = None,
        chart_id: str = "",
        water: WaterService | None = None,
        storage: StorageWatch | None = None,
    ) -> None:
        """`zone_at(row, col)`: the chart's no-go zone at a cell, if any (`Chart.zone_at`).
        `lease`: the fleet service's lease (`rpc/fleet_lease`); `chart_id`: the chart's hash
        (`usvd.mapstore.chart_identity`), told to the fleet service with the distances;
        `storage`: refuses new work while the state directory is full."""
        self.lease, self.chart_id = lease, chart_id
        self.frame, self.known, self.helm, self.shore = frame, known, helm, shore
        self.zone_at = zone_at
        self.inside_fence = inside_fence  # (lat, lon) -> where the autopilot's fence allows
        self.storage = storage
        self.store = helm.store
        self.order = order
        self.water = water
        self._labels: tuple[int, np.ndarray] | None = None

    def handlers(self, map_snapshot) -> BusHandlers:
        """These verbs for `ShoreBus`; `map_snapshot()` answers the map query."""
        return BusHandlers(
            on_sample=self.sample_put,
            on_cancel=self.sample_cancel,
            on_command=self.verb,
            map_snapshot=map_snapshot,
            samples=self.samples,
            tasks=self.tasks,
            bottles_reset=self.bottles_reset,
            on_campaign=self.campaign_load,
            fleet_lease=self.fleet_lease,
            distances=self.distances,
            water=self.water_readings if self.water is not None else None,
        )

    def check_point(self, lat: float, lon: float) -> None:
        """Reject a sampling point that is off the chart, outside the autopilot's geofence,
        on land, or cannot be reached."""
        x, y = self.frame.to_enu(lat, lon)
        r, c = self.known.cell_of(x, y)
        h, w = self.known.shape
        if not (0 <= r < h and 0 <= c < w):
            raise CommandRejected(
                f"point ({lat:.6f}, {lon:.6f}) is off the chart{self._swapped(lat, lon)}"
            )
        if (zone := self.zone_at(r, c)) is not None:
            raise CommandRejected(f"point ({lat:.6f}, {lon:.6f}) is in no-go zone {zone}")
        if not self.inside_fence(lat, lon):
            raise CommandRejected(
                f"point ({lat:.6f}, {lon:.6f}) is outside the autopilot's geofence"
            )
        if self.known.cells[r, c] == OBSTACLE:
            raise CommandRejected(
                f"point ({lat:.6f}, {lon:.6f}) is on land, an obstacle or a no-go zone"
                f"{self._swapped(lat, lon)}"
            )
        labels = self._water_labels()
        origin = self.helm.position or self.helm.home
        if origin is None:
            return
        o = self.known.cell_of(*origin)
        if 0 <= o[0] < h and 0 <= o[1] < w and labels[o] and labels[r, c] != labels[o]:
            raise CommandRejected(f"point ({lat:.6f}, {lon:.6f}) cannot be reached by water")

    def _swapped(self, lat: float, lon: float) -> str:
        """A hint when the point read the other way round (lat <-> lon) lies on the water."""
        if not (-90 <= lon <= 90):
            return ""
        r, c = self.known.cell_of(*self.frame.to_enu(lon, lat))
        h, w = self.known.shape
        if 0 <= r < h and 0 <= c < w and self.known.cells[r, c] != OBSTACLE:
            return f" (lat and lon swapped? ({lon:.6f}, {lat:.6f}) is on the water)"
        return ""

    def _water_labels(self) -> np.ndarray:
        """Connected water (FREE or UNKNOWN, 4-connected) of the known map, cached per version."""
        from scipy import ndimage

        if self._labels is None or self._labels[0] != self.known.version:
            water = np.isin(self.known.cells, (FREE, UNKNOWN))
            self._labels = (self.known.version, ndimage.label(water)[0])
        return self._labels[1]

    async def sample_put(self, cmd: SampleCommand) -> dict:
        """Add or update a sampling point; durable when this returns."""
        self.shore.seen(time.monotonic())
        task_id = cmd.task_id
        self._room_for_work()
        self.check_point(cmd.lat, cmd.lon)
        try:
            result = await self.helm.stored(
                self.store.put_task,
                task_id,
                cmd.lat,
                cmd.lon,
                depth_m=cmd.depth_m,
                hold_s=cmd.hold_s,
                pump_s=cmd.pump_s,
                priority=cmd.priority,
                campaign=cmd.campaign or "",
                epoch=cmd.epoch,
            )
        except StoreError as exc:
            raise CommandRejected(str(exc)) from None
        self.helm.event("task", f"task {task_id} {result.value}", task_id=task_id)
        if result in CHANGED:
            self._reorder("task_added")
        return {"task_id": task_id, "result": result.value}

    def _room_for_work(self) -> None:
        """New work only while the state directory has room (CommandRejected with the bytes
        free otherwise)."""
        if self.storage is not None:
            self.storage.refuse_if_low()

    def _reorder(self, reason: str) -> None:
        if self.order is not None:
            self.order.request(reason)

    async def campaign_load(self, cmd: CampaignCommand) -> dict:
        """A campaign: every station checked (off the chart, on land or in a no-go zone,
        unreachable over water from the boat) and all committed in one transaction in visiting
        order, or none (the refusal names each refused station, where it is in the file and
        why). Loading it again changes nothing."""
        self.shore.seen(time.monotonic())
        if self.order is None:
            raise CommandRejected("campaigns are not handled by this daemon")
        self._room_for_work()
        ids = [st.task_id for st in cmd.stations]
        twice = sorted({t for t in ids if ids.count(t) > 1})
        if twice:
            raise CommandRejected(f"station ids given more than once: {', '.join(twice)}")
        known = {t.task_id: t for t in await self.helm.stored(self.store.tasks)}
        refused: dict[str, str] = {}
        stops = []
        for i, st in enumerate(cmd.stations):
            if _stays(known.get(st.task_id), st):
                continue  # loaded before and no longer queued: left as it is, not ordered
            try:
                self.check_point(st.lat, st.lon)
            except CommandRejected as exc:
                refused[st.task_id] = exc.reason
                continue
            x, y = self.frame.to_enu(st.lat, st.lon)
            chain = cmd.name if cmd.keep_order else None
            # after every queued task in arrival order (seq), in the file's order
            stops.append(Stop(st.task_id, x, y, st.priority, 2**62 + i, False, chain))
        plan, generation = await self.order.plan_with(stops, cmd.keep_order, cmd.return_home)
        refused.update(
            {t: why for t, why in plan.refused.items() if t in {s.task_id for s in stops}}
        )
        if refused:
            where = {st.task_id: st.where for st in cmd.stations}
            rows = [{"task_id": t, "where": where[t], "reason": why} for t, why in refused.items()]
            text = "; ".join(
                f"{r['where'] or r['task_id']} ({r['task_id']}): {r['reason']}" for r in rows
            )
            raise CommandRejected(
                f"{len(rows)} of {len(cmd.stations)} stations refused, nothing loaded: {text}",
                refused=rows,
            )
        tasks = [
            st.model_dump(exclude={"schema_version", "where", "campaign", "epoch"})
            for st in cmd.stations
        ]
        record = CampaignRecord(
            cmd.name, cmd.cruise_speed_m_s, cmd.return_home, cmd.keep_order, len(tasks)
        )
        try:
            results = await self.helm.stored(self.store.put_tasks, tasks, record, plan.order)
        except StoreError as exc:
            raise CommandRejected(f"nothing loaded: {exc}") from None
        counts = {r.value: sum(1 for x in results if x == r) for r in PutResult}
        if not self.order.adopt(plan, f"campaign {cmd.name} loaded", generation):
            self._reorder("queue changed while the campaign was planned")
        self.helm.event(
            "campaign",
            f"campaign {cmd.name}: {len(tasks)} stations ("
            + ", ".join(f"{n} {k}" for k, n in counts.items() if n)
            + f"), {plan.distance_m:.0f} m planned",
            campaign=cmd.name,
            **counts,
        )
        return {
            "campaign": cmd.name,
            "stations": len(tasks),
            **counts,
            "order": plan.order,
            "planned_distance_m": plan.distance_m,
            "previous_distance_m": plan.previous_m,
        }

    async def sample_cancel(self, cmd: CancelCommand) -> dict:
        self.shore.seen(time.monotonic())
        task_id, reason = cmd.task_id, cmd.reason
        try:
            before = await self.helm.stored(self.store.cancel_task, task_id, reason or "cancelled")
        except StoreError as exc:
            raise CommandRejected(str(exc)) from None
        self.helm.cancelled(task_id)
        self.helm.event("task", f"task {task_id} cancelled", task_id=task_id)
        self._reorder("task_cancelled")
        return {"task_id": task_id, "was": before.value}

    async def verb(self, verb: str, cmd: VerbCommand) -> dict:
        self.shore.seen(time.monotonic())
        out = await self.helm.verb(verb, cmd.reason or f"{verb} from shore")
        if verb == "resume":
            self._reorder("resume")
        return out

    async def bottles_reset(self, cmd: VerbCommand) -> dict:
        """A fresh rack is on the boat: no bottle used. Not while sampling into the old one."""
        self.shore.seen(time.monotonic())
        if self.helm.resources.rack().bottles == 0:
            raise CommandRejected("no rack: mission.bottles is 0")
        if self.helm.state in (MissionState.STATION_KEEPING, MissionState.SAMPLING):
            raise CommandRejected(f"the boat is {self.helm.state.value}: reset the rack at home")
        rack = await self.helm.stored(self.store.reset_rack)
        self.helm.event("bottles_reset", f"rack {rack.rack} put on: {rack.bottles} bottles",
                        rack=rack.rack, bottles=rack.bottles, reason=cmd.reason)  # fmt: skip
        return {"rack": rack.rack, "bottles": rack.bottles, "used": rack.used}

    async def fleet_lease(self, cmd: FleetLeaseCommand) -> dict:
        """The fleet service's renewal (`usvd.mission.lease`): kept, queued fleet stations it no
        longer holds here dropped (cancelled, `fleet_dropped`); the reply is what the fleet
        needs to know of this boat: its fleet stations, state, position, bottles, battery
        (`energy`: what it has left for stations, `usvd.mission.battery.Budget`)."""
        self.shore.seen(time.monotonic())
        if self.lease is None:
            raise CommandRejected("fleet leases are not handled by this daemon")
        self.lease.renew(cmd.fleet, cmd.grants, cmd.held)
        for task_id in self.lease.dropped(await self.helm.stored(self.store.fleet_queued)):
            why = f"reassigned by the fleet service {cmd.fleet}"
            await self.helm.stored(self.store.cancel_task, task_id, why)
            self.helm.event("fleet_dropped", f"fleet station {task_id} dropped: {why}",
                            task_id=task_id)  # fmt: skip
            self._reorder("task_cancelled")
        tasks = await self.helm.stored(self.store.fleet_tasks)
        status = {t.task_id: t.status for t in tasks}
        head = await self.helm.stored(self.store.next_task)
        busy = head is not None and head.status == TaskStatus.ACTIVE
        taken = self.lease.taken
        busy |= taken is not None and status.get(taken[0]) == TaskStatus.QUEUED
        fleet_head = None if head is None or head.epoch is None else (head.task_id, head.epoch)
        taken = self.lease.commit(fleet_head, busy or self.helm.halted)
        bottles, battery = self.helm.resources.status()
        pos = self.helm.position
        return {
            "tasks": [
                {"task_id": t.task_id, "epoch": t.epoch, "status": t.status.value, "note": t.note}
                for t in tasks
            ],
            "taken": None if taken is None else taken[0],
            "state": self.helm.state.value,
            "halted": self.helm.halted,
            "position": None if pos is None else [float(v) for v in self.frame.to_geodetic(*pos)],
            "bottles_left": None if bottles is None else bottles.left,
            "battery_pct": battery.remaining_pct,
            "energy": None if (b := self.helm.resources.budget()) is None else b.figures(),
            "chart": self.chart_id,
        }

    async def distances(self, cmd: DistancesCommand) -> dict:
        """rpc/distances: metres over water on this boat's map from where it is (index 0) to
        each point and between them (null: no way), the points it cannot reach and why, its
        chart's hash (the fleet service compares the boats' charts) and `home_m`, the metres
        home from where it is and from each point (null: no home known), which the fleet's
        battery constraint counts as the boat's own check does."""
        if self.order is None:
            raise CommandRejected("distances are not measured by this daemon")
        start = self.helm.position or self.helm.home
        if start is None:
            raise CommandRejected("the boat does not know where it is yet")
        pts = [self.frame.to_enu(p.lat, p.lon) for p in cmd.points]
        home = self.helm.home
        dist, refused = await self.order.run(
            distance_matrix, self.known.copy(), self.order.cfg.chart.safety_distance_m, start,
            pts + ([home] if home is not None else []), self.order.cfg.campaign.matrix_cells,
        )  # fmt: skip
        n = len(pts)
        return {
            "chart": self.chart_id,
            "from": [float(v) for v in self.frame.to_geodetic(*start)],
            "matrix": dist[: n + 1, : n + 1].tolist(),
            "refused": {cmd.points[i].id: why for i, why in refused.items() if i < n},
            "home_m": None if home is None else self._home_m(dist[: n + 1, n + 1], [start, *pts]),
        }

    def _home_m(self, over_water: np.ndarray, froms: list) -> list[float]:
        """Metres home from the boat and from each point, as the boat's battery check counts
        them: over the water, else the straight line x `mission.battery_distance_factor`."""
        factor, home = self.helm.cfg.battery_distance_factor, self.helm.home
        return [float(d) if np.isfinite(d) else factor * float(np.hypot(x - home[0], y - home[1]))
                for d, (x, y) in zip(over_water, froms, strict=True)]  # fmt: skip

    async def samples(self) -> dict:
        records = await self.helm.stored(self.store.samples)
        return {"samples": [dataclasses.asdict(r) for r in records]}

    async def water_readings(self, query: WaterQuery) -> dict:
        """rpc/water: a page of the stored readings (`usvd.messages.WaterQuery`)."""
        assert self.water is not None
        q = query
        return await self.water.page(q.since, q.until, q.quantity, q.limit, q.after)

    async def tasks(self) -> dict:
        """rpc/tasks: every task in queue order, which is the visiting order (active first),
        with its status, note and planned leg (`leg_m`, metres over water into it); `plan`:
        the distance and time left (`usvd.messages.QueuePlanMsg`); the bottles and the
        battery left (`usvd.messages.BottlesStatus`, `BatteryState`)."""
        tasks = await self.helm.stored(self.store.tasks)
        legs, plan = self.order.left(tasks) if self.order is not None else ({}, None)
        rows = [
            {**dataclasses.asdict(t), "status": t.status.value, "leg_m": legs.get(t.task_id)}
            for t in tasks
        ]
        bottles, battery = self.helm.resources.status()
        return {
            "tasks": rows,
            "plan": None if plan is None else plan.model_dump(),
            "bottles": None if bottles is None else bottles.model_dump(),
            "battery": battery.model_dump(),
        }
