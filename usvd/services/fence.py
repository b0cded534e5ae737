"""The fence service: the autopilot's geofence read, kept on the map, remembered.

What Rover gives to notice a change: the MISSION_ACK of an upload goes to the uploading
station only, FENCE_STATUS (while FENCE_ENABLE is 1) counts breaches, not uploads, and the
pymavlink the project pins decodes MISSION_CURRENT without its fence_id extension. So the
fence is read (`AutopilotLink.download`, mission_type FENCE) when the link comes up,
every `fence.reread_s` seconds of the mission clock, and at once when the autopilot's
STATUSTEXT speaks of its fence. One read at a time, awaited off the tick; the rasterising runs
in an executor. A fence that differs from the one in force becomes the map's no-go cells
(`ScanMapper.set_no_go`), is published with the map and written to STATE_DIR/fence.json, from
which the next start takes it until the autopilot has been read again.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import os
from collections.abc import Callable
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from usvd.autopilot import AutopilotLink, CommandError
from usvd.config import Config
from usvd.fence import Fence, FenceError, FenceItem
from usvd.geo import LocalFrame
from usvd.grid import OccupancyGrid
from usvd.obstacles import ScanMapper

log = logging.getLogger(__name__)

FENCE_FILE = "fence.json"


class FenceService:
    """The fence in force (`fence`), its reads, and its no-go cells on `known`.

    `map_changed(cells)` gets the cells a new fence changed; `event(kind, message, **kw)` says
    what happened; `points()` lists the tasks to do as (task_id, lat, lon), so that a new
    fence names those it leaves outside (their turn will fail: their point is no-go);
    `changed()` is called once a new fence read from the autopilot is on the map."""

    def __init__(
        self,
        cfg: Config,
        frame: LocalFrame,
        link: AutopilotLink,
        known: OccupancyGrid,
        mapper: ScanMapper,
        map_changed: Callable[[np.ndarray], None],
        event: Callable[..., None],
        points: Callable[[], list[tuple[str, float, float]]] = list,
        changed: Callable[[], None] = lambda: None,
    ) -> None:
        self.cfg, self.frame, self.link, self.known, self.mapper = cfg, frame, link, known, mapper
        self.map_changed, self.event, self.points = map_changed, event, points
        self.changed = changed
        self.path = cfg.state_path() / FENCE_FILE
        self.fence = Fence()
        self.reads = 0  # completed reads of the autopilot's fence
        self._job: asyncio.Task | None = None
        self._next_read = 0.0  # mission clock
        self._was_connected = False

    def restore(self) -> None:
        """Apply the fence last read (STATE_DIR/fence.json), if any; a bad file is ignored
        with a log line (the autopilot is read again anyway). Not with `fence.read` off."""
        if not self.cfg.fence.read:
            return
        try:
            data = json.loads(self.path.read_text())
            fence = Fence.from_json(data)
        except FileNotFoundError:
            return
        except (OSError, ValueError) as exc:
            log.warning("fence in %s not used: %s", self.path, exc)
            return
        self._apply(fence, fence.no_go(self.frame, self.known))
        log.info("fence restored from %s: %d zones", self.path, len(fence.zones))

    def contains(self, lat: float, lon: float) -> bool:
        return self.fence.contains(self.frame, lat, lon)

    def on_mavlink(self, msg) -> None:
        """The autopilot speaking of its fence: read it again at the next tick."""
        if msg.get_type() == "STATUSTEXT":
            text = msg.text if isinstance(msg.text, str) else msg.text.decode(errors="replace")
            if "fence" in text.lower():
                self._next_read = 0.0

    def tick(self) -> None:
        """Start a read when one is due (on the loop, once per control tick)."""
        link = self.link
        if not self.cfg.fence.read:
            return
        if link.connected and not self._was_connected:
            self._next_read = 0.0  # a (re)connected autopilot may have another fence
        self._was_connected = link.connected
        if not link.connected or (self._job is not None and not self._job.done()):
            return
        now = link.clock.now()
        if now < self._next_read:
            return
        self._next_read = now + self.cfg.fence.reread_s
        self._job = asyncio.ensure_future(self._read())

    async def _read(self) -> None:
        try:
            msgs = await self.link.download(mavlink.MAV_MISSION_TYPE_FENCE)
            items = [FenceItem(m.command, m.x * 1e-7, m.y * 1e-7, m.param1) for m in msgs]
            fence = Fence.from_items(items)
        except (CommandError, FenceError) as exc:
            log.info("fence not read: %s", exc)
            self._next_read = min(self._next_read, self.link.clock.now() + 2.0)
            return
        self.reads += 1
        if fence == self.fence:
            return
        loop = asyncio.get_running_loop()
        no_go = await loop.run_in_executor(None, fence.no_go, self.frame, self.known)
        await loop.run_in_executor(None, self._save, fence)
        cells = self._apply(fence, no_go)
        outside = [tid for tid, lat, lon in self.points() if not self.contains(lat, lon)]
        self.event(
            "fence",
            f"autopilot fence: {len(fence.zones)} zones, {int(no_go.sum())} no-go cells"
            + (f"; tasks outside it: {', '.join(outside)}" if outside else ""),
            severity="warning" if outside else "info",
            zones=len(fence.zones),
            no_go_cells=int(no_go.sum()),
            changed=len(cells),
            tasks_outside=outside,
        )
        self.changed()

    def _apply(self, fence: Fence, no_go: np.ndarray) -> np.ndarray:
        self.fence = fence
        cells = self.mapper.set_no_go(self.known, no_go)
        if len(cells):
            self.map_changed(cells)
        return cells

    def _save(self, fence: Fence) -> None:
        """fence.json, written whole (a temporary file renamed over it)."""
        tmp = Path(f"{self.path}.tmp")
        try:
            tmp.write_text(json.dumps(fence.to_json()))
            os.replace(tmp, self.path)
        except OSError as exc:
            log.error("fence not saved to %s: %s", self.path, exc)

    async def close(self) -> None:
        if self._job is not None:
            self._job.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await self._job
