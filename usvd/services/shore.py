"""The shore's verbs and queries (`usvd.bus.BusHandlers`): sampling points in and out of the
durable queue, checked against the chart first; mission verbs (decided by the helm); a fresh
bottle rack; the queue (with the bottles and battery left) and the samples. Every verb counts
as shore contact."""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from usvd.bus import BusHandlers
from usvd.control.failsafe import Outage
from usvd.geo import LocalFrame
from usvd.grid import FREE, OBSTACLE, UNKNOWN, OccupancyGrid
from usvd.messages import CancelCommand, CommandRejected, SampleCommand, VerbCommand
from usvd.mission.helm import Helm
from usvd.mission.state import MissionState
from usvd.mission.store import StoreError


class ShoreVerbs:
    """The handlers the shore bus calls, on the loop."""

    def __init__(self, frame: LocalFrame, known: OccupancyGrid, helm: Helm, shore: Outage) -> None:
        self.frame, self.known, self.helm, self.shore = frame, known, helm, shore
        self.store = helm.store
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
        )

    def check_point(self, lat: float, lon: float) -> None:
        """Reject a sampling point that is off the chart, on land, or cannot be reached."""
        x, y = self.frame.to_enu(lat, lon)
        r, c = self.known.cell_of(x, y)
        h, w = self.known.shape
        if not (0 <= r < h and 0 <= c < w):
            raise CommandRejected(f"point ({lat:.6f}, {lon:.6f}) is off the chart")
        if self.known.cells[r, c] == OBSTACLE:
            raise CommandRejected(f"point ({lat:.6f}, {lon:.6f}) is on land or an obstacle")
        labels = self._water_labels()
        origin = self.helm.position or self.helm.home
        if origin is None:
            return
        o = self.known.cell_of(*origin)
        if 0 <= o[0] < h and 0 <= o[1] < w and labels[o] and labels[r, c] != labels[o]:
            raise CommandRejected(f"point ({lat:.6f}, {lon:.6f}) cannot be reached by water")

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
            )
        except StoreError as exc:
            raise CommandRejected(str(exc)) from None
        self.helm.event("task", f"task {task_id} {result.value}", task_id=task_id)
        return {"task_id": task_id, "result": result.value}

    async def sample_cancel(self, cmd: CancelCommand) -> dict:
        self.shore.seen(time.monotonic())
        task_id, reason = cmd.task_id, cmd.reason
        try:
            before = await self.helm.stored(self.store.cancel_task, task_id, reason or "cancelled")
        except StoreError as exc:
            raise CommandRejected(str(exc)) from None
        self.helm.cancelled(task_id)
        self.helm.event("task", f"task {task_id} cancelled", task_id=task_id)
        return {"task_id": task_id, "was": before.value}

    async def verb(self, verb: str, cmd: VerbCommand) -> dict:
        self.shore.seen(time.monotonic())
        return await self.helm.verb(verb, cmd.reason or f"{verb} from shore")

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

    async def samples(self) -> dict:
        records = await self.helm.stored(self.store.samples)
        return {"samples": [dataclasses.asdict(r) for r in records]}

    async def tasks(self) -> dict:
        """rpc/tasks: every task in queue order (active first), with its status and note; the
        bottles and the battery left."""
        tasks = await self.helm.stored(self.store.tasks)
        bottles, battery = self.helm.resources.status()
        return {
            "tasks": [{**dataclasses.asdict(t), "status": t.status.value} for t in tasks],
            "bottles": None if bottles is None else bottles.model_dump(),
            "battery": battery.model_dump(),
        }
