"""What the dashboard knows of each boat, built from the boat's own messages.

Plain data: no Zenoh, no HTTP. `Fleet.apply(kind, vessel_id, payload)` takes one message as it
arrived on `usv/<v>/<kind>` and returns the feed messages that every browser gets (JSON-ready
dicts); `Fleet.snapshot()` is what a browser that joins gets first, so every browser ends up
with the same state. A malformed message (not JSON, NaN, fields the shared models refuse, a
vessel id that is not the key's) changes nothing; it is counted with its reason on the vessel,
and the page shows that.

The fleet service's status (`usv/<fleet>/status`, `usvd.fleet.progress`: each boat's stations
in order, the campaigns' progress, the ETA, its last events) is kept beside the boats
(`Fleet.apply_fleet`), for the page's fleet map; its events are kept by their store number, so
each is listed once however many statuses repeat it.

What the bridge must fetch from a boat (its map, task queue, sample list) is left in
`Vessel.wants`: on first sight and after a restart of the boat, when a map delta does not follow
the map we hold (a gap), when a task event or a change in the status's queue says the queue
moved.
"""

from __future__ import annotations

import base64
import math
import time
import zlib
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pydantic import BaseModel, ValidationError

from usvd.dashboard.water import QuantityHistory
from usvd.fence import Fence, FenceError
from usvd.geo import LocalFrame
from usvd.messages import (
    CommandRejected,
    EventMsg,
    FleetStatusMsg,
    MapDelta,
    MapSnapshot,
    PathMsg,
    PoseMsg,
    StatusMsg,
    WaterMsg,
    parse_json,
    validation_reason,
)

TRACK_MAX = 20_000  # points kept per boat (at TRACK_STEP_M: 10 km of track)
TRACK_STEP_M = 0.5  # a pose this far from the last track point extends the track
EVENTS_MAX = 200
FLEET_EVENTS_MAX = 500
MODELS: dict[str, type[BaseModel]] = {
    "status": StatusMsg,
    "pose": PoseMsg,
    "path": PathMsg,
    "events": EventMsg,
    "map/delta": MapDelta,
    "water": WaterMsg,
}
LIVE, STALE, GONE = "live", "stale", "gone"  # the link word: talking, silent, token gone
# event kinds after which the queue (and the sample list) may have moved
QUEUE_EVENTS = {"task": ("tasks",), "resumed_queue": ("tasks",), "fence": ("map",)}
SAMPLE_EVENTS = {"sample_taken": ("tasks", "samples"), "state": ("tasks", "samples")}
EVERYTHING = ("map", "tasks", "samples")


class BadMessage(ValueError):
    """A boat's message the dashboard cannot use; the reason is shown on the page."""


def pack_layers(cells: np.ndarray, revealed: np.ndarray) -> str:
    """The page's chart: cells | revealed << 2, one uint8 per cell, row-major, zlib (the
    browser inflates it), base64."""
    both = cells.astype(np.uint8) | (revealed.astype(np.uint8) << 2)
    return base64.b64encode(zlib.compress(both.tobytes(), 6)).decode("ascii")


GEOMETRY = ("rows", "cols", "resolution_m", "origin_x_m", "origin_y_m", "datum_lat", "datum_lon")


@dataclass
class Chart:
    """The boat's map as the page draws it: cells, the revealed mask and where they sit."""

    geometry: dict[str, Any]  # the snapshot's GEOMETRY fields
    version: int
    cells: np.ndarray
    revealed: np.ndarray
    frame: LocalFrame
    fence: list[dict[str, Any]] = field(default_factory=list)  # zones in local metres

    @classmethod
    def from_snapshot(cls, snap: MapSnapshot) -> Chart:
        try:
            cells, revealed = snap.to_cells(), snap.to_revealed()
            frame = LocalFrame(snap.datum_lat, snap.datum_lon)
        except (ValueError, zlib.error) as e:
            raise BadMessage(f"map: {e}") from None
        geometry = {k: getattr(snap, k) for k in GEOMETRY}
        return cls(geometry, snap.version, cells, revealed, frame, _fence_xy(snap.fence, frame))

    def apply(self, d: MapDelta) -> str:
        """Write a delta's cells (they count as revealed): "applied". "already" when the map
        has it, "gap" when it does not follow our version (fetch the map again)."""
        if d.version <= self.version:
            return "already"
        if d.base_version != self.version:
            return "gap"
        r, c, v = (np.asarray(a, dtype=np.int64) for a in (d.rows, d.cols, d.values))
        if not (len(r) == len(c) == len(v)):
            raise BadMessage("map/delta: rows, cols and values differ in length")
        rows, cols = self.cells.shape
        if len(r) and (r.min() < 0 or c.min() < 0 or r.max() >= rows or c.max() >= cols):
            raise BadMessage(f"map/delta: a cell off the {rows}x{cols} map")
        if len(v) and (v.min() < 0 or v.max() > 255):
            raise BadMessage("map/delta: a cell value outside 0..255")
        self.cells[r, c] = v.astype(np.uint8)
        self.revealed[r, c] = True
        self.version = d.version
        return "applied"

    def header(self) -> dict[str, Any]:
        """Where the map sits, its version (the page fetches the cells on a new one) and the
        autopilot's geofence."""
        return {**self.geometry, "version": self.version, "fence": self.fence}


def _fence_xy(fence: dict[str, Any] | None, frame: LocalFrame) -> list[dict[str, Any]]:
    """The snapshot's geofence (QGroundControl geoFence, lat/lon) as the page draws it: each
    zone's `inclusion` and its `ring` [[x, y], ...] or `center` [x, y] and `radius` (metres)."""
    if not fence:
        return []
    try:
        zones = Fence.from_json(fence).zones
    except FenceError as e:
        raise BadMessage(f"map: fence: {e}") from None
    out = []
    for z in zones:
        if z.center is not None:
            x, y = frame.to_enu(*z.center)
            out.append({"inclusion": z.inclusion, "center": [x, y], "radius": z.radius_m})
        else:
            xs, ys = frame.to_enu(*np.array(z.vertices).T)
            out.append({"inclusion": z.inclusion, "ring": np.column_stack((xs, ys)).tolist()})
    return out


@dataclass
class Vessel:
    """One boat as last heard."""

    vessel_id: str
    alive: bool | None = None  # liveliness token: up, down, or not (yet) seen
    last_seen: float | None = None  # Fleet.clock() of the last message
    link: str = STALE
    status: dict[str, Any] | None = None
    pose: dict[str, Any] | None = None
    path: dict[str, Any] | None = None
    tasks: list[dict[str, Any]] = field(default_factory=list)
    samples: list[dict[str, Any]] = field(default_factory=list)
    events: deque = field(default_factory=lambda: deque(maxlen=EVENTS_MAX))
    track: deque = field(default_factory=lambda: deque(maxlen=TRACK_MAX))
    chart: Chart | None = None
    bad: dict[str, dict[str, Any]] = field(default_factory=dict)  # kind -> count, last reason
    wants: set[str] = field(default_factory=lambda: set(EVERYTHING))
    water: dict[str, dict[str, Any]] = field(default_factory=dict)  # instrument/quantity -> latest
    histories: dict[str, QuantityHistory] = field(default_factory=dict)  # the water layers

    def to_page(self, now: float) -> dict[str, Any]:
        return {
            "vessel_id": self.vessel_id,
            "link": self.link,
            "age_s": None if self.last_seen is None else round(now - self.last_seen, 2),
            "status": self.status,
            "pose": self.pose,
            "path": self.path,
            "tasks": self.tasks,
            "samples": self.samples,
            "events": list(self.events),
            "track": [list(p) for p in self.track],
            "chart": None if self.chart is None else self.chart.header(),
            "bad": self.bad,
            "water": list(self.water.values()),
        }


@dataclass
class FleetPlan:
    """The fleet service as last heard: its status (without its events) and its events."""

    name: str
    status: dict[str, Any] | None = None
    last_seen: float | None = None
    events: deque = field(default_factory=lambda: deque(maxlen=FLEET_EVENTS_MAX))
    bad: dict[str, Any] = field(default_factory=lambda: {"count": 0, "last": ""})

    def take(self, data: dict[str, Any]) -> list[dict[str, Any]]:
        """A status: kept; its events not listed yet returned (all of them when the store's
        numbers went back: a new store)."""
        events = data.pop("events", [])
        last = self.events[-1]["seq"] if self.events else 0
        if events and events[-1]["seq"] < last:
            self.events.clear()
            last = 0
        new = [e for e in events if e["seq"] > last]
        self.events.extend(new)
        self.status = data
        return new

    def to_page(self, now: float) -> dict[str, Any]:
        return {
            "name": self.name,
            "age_s": None if self.last_seen is None else round(now - self.last_seen, 2),
            "status": self.status,
            "events": list(self.events),
            "bad": self.bad,
        }


def _msg(type_: str, vessel_id: str, **fields: Any) -> dict[str, Any]:
    """A feed message: what happened (`type`) to which boat."""
    return {"type": type_, "vessel": vessel_id, **fields}


class Fleet:
    """Every boat seen; each change returns the feed messages for the browsers."""

    def __init__(
        self,
        stale_after_s: float = 3.0,
        clock: Callable[[], float] = time.monotonic,
        fleet_name: str = "fleet",
    ) -> None:
        self.stale_after_s = stale_after_s
        self.clock = clock
        self.vessels: dict[str, Vessel] = {}
        self.plan = FleetPlan(fleet_name)

    def vessel(self, vessel_id: str) -> Vessel:
        v = self.vessels.get(vessel_id)
        if v is None:
            v = self.vessels[vessel_id] = Vessel(vessel_id)
        return v

    # --- what the boats said ---------------------------------------------------------------
    def apply(self, kind: str, vessel_id: str, payload: bytes) -> list[dict[str, Any]]:
        """One message from `usv/<vessel_id>/<kind>`; the feed messages it makes."""
        v = self.vessel(vessel_id)
        try:
            data, obj = self._parse(kind, vessel_id, payload)
            out = self._take(v, kind, data, obj)
        except BadMessage as e:
            return self._bad(v, kind, str(e))
        v.last_seen = self.clock()
        if v.alive is False:
            v.alive = None  # we hear it: the token will follow
        return [*self._presence(v), *out]

    @staticmethod
    def _parse(kind: str, vessel_id: str, payload: bytes) -> tuple[dict[str, Any], BaseModel]:
        """The payload as a dict (what browsers get) and as the shared model (checked)."""
        model = MODELS.get(kind)
        if model is None:
            raise BadMessage(f"no such message: {kind}")
        try:
            data = parse_json(payload)
            obj = model.model_validate(data)
        except CommandRejected as e:
            raise BadMessage(e.reason) from None
        except ValidationError as e:
            raise BadMessage(validation_reason(e)) from None
        if data.get("vessel_id") != vessel_id:
            raise BadMessage(f"vessel_id {data.get('vessel_id')!r} on usv/{vessel_id}/{kind}")
        return data, obj

    def _take(
        self, v: Vessel, kind: str, data: dict[str, Any], obj: BaseModel
    ) -> list[dict[str, Any]]:
        vid = v.vessel_id
        if kind == "status":
            old = v.status or {}
            v.status = data
            moved = [k for k in ("current_task", "queue_length") if old.get(k) != data.get(k)]
            if moved:
                v.wants.add("tasks")
            if old.get("samples_taken") != data.get("samples_taken"):
                v.wants.update(("tasks", "samples"))
            return [_msg("status", vid, data=data)]
        if kind == "pose":
            v.pose = data
            x, y = obj.x, obj.y
            track = None
            last = v.track[-1] if v.track else None
            if last is None or math.hypot(x - last[0], y - last[1]) >= TRACK_STEP_M:
                track = (round(x, 2), round(y, 2))
                v.track.append(track)
            return [_msg("pose", vid, data=data, track=track)]
        if kind == "path":
            v.path = data
            return [_msg("path", vid, data=data)]
        if kind == "water":
            for value in data.get("values", []):
                v.water[f"{value['instrument']}/{value['quantity']}"] = value
            return [_msg("water", vid, data=data.get("values", []))]
        if kind == "events":
            v.events.append(data)
            ek = data.get("kind")
            v.wants.update(QUEUE_EVENTS.get(ek, ()) + SAMPLE_EVENTS.get(ek, ()))
            return [_msg("event", vid, data=data)]
        # map/delta
        if v.chart is None:
            v.wants.add("map")
            return []
        delta = obj
        done = v.chart.apply(delta)
        if done != "applied":
            if done == "gap":
                v.wants.add("map")
            return []
        return [
            _msg(
                "chart_delta",
                vid,
                version=delta.version,
                rows=delta.rows,
                cols=delta.cols,
                values=delta.values,
            )
        ]

    def _bad(self, v: Vessel, kind: str, reason: str) -> list[dict[str, Any]]:
        b = v.bad.setdefault(kind, {"count": 0, "last": ""})
        b["count"] += 1
        b["last"] = reason
        return [_msg("bad", v.vessel_id, kind=kind, count=b["count"], reason=reason)]

    def apply_fleet(self, payload: bytes) -> list[dict[str, Any]]:
        """The fleet service's status (`usv/<fleet>/status`): a `fleet_events` feed message
        with the events not listed yet (if any), then a `fleet` one with the rest. A malformed
        one changes nothing (`fleet_bad`, counted)."""
        p = self.plan
        try:
            data = parse_json(payload)
            FleetStatusMsg.model_validate(data)
            if data.get("fleet") != p.name:
                raise BadMessage(f"fleet {data.get('fleet')!r} on usv/{p.name}/status")
        except (CommandRejected, ValidationError, BadMessage) as e:
            reason = e.reason if isinstance(e, CommandRejected) else (
                validation_reason(e) if isinstance(e, ValidationError) else str(e))  # fmt: skip
            p.bad["count"] += 1
            p.bad["last"] = reason
            return [{"type": "fleet_bad", "count": p.bad["count"], "reason": reason}]
        p.last_seen = self.clock()
        new = p.take(data)
        events = [{"type": "fleet_events", "data": new}] if new else []
        return [*events, {"type": "fleet", "data": p.status}]

    def set_alive(self, vessel_id: str, alive: bool) -> list[dict[str, Any]]:
        """The boat's liveliness token came (a start or a restart: fetch everything) or went."""
        v = self.vessel(vessel_id)
        if alive and v.alive is not True:
            v.wants.update(EVERYTHING)
        v.alive = alive
        if alive:
            v.last_seen = self.clock()
        return self._presence(v, force=True)

    def set_chart(self, vessel_id: str, snap: MapSnapshot) -> list[dict[str, Any]]:
        """The boat's map (the `map` queryable's reply)."""
        v = self.vessel(vessel_id)
        try:
            if snap.vessel_id != vessel_id:
                raise BadMessage(f"map of {snap.vessel_id!r} from usv/{vessel_id}/map")
            v.chart = Chart.from_snapshot(snap)
        except BadMessage as e:
            return self._bad(v, "map", str(e))
        v.wants.discard("map")
        out = [_msg("chart", vessel_id, chart=v.chart.header())]
        if v.tasks:
            out += self.set_tasks(vessel_id, v.tasks)  # now with chart coordinates
        return out

    def set_tasks(self, vessel_id: str, tasks: list[dict[str, Any]]) -> list[dict[str, Any]]:
        """The boat's task queue (rpc/tasks), each task also in chart metres when we can."""
        v = self.vessel(vessel_id)
        rows = [dict(t) for t in tasks if isinstance(t, dict)]
        if v.chart is not None and rows:
            try:
                lat = np.array([float(t.get("lat")) for t in rows])
                lon = np.array([float(t.get("lon")) for t in rows])
                x, y = v.chart.frame.to_enu(lat, lon)
                for t, xi, yi in zip(rows, np.atleast_1d(x), np.atleast_1d(y), strict=True):
                    t["x"], t["y"] = round(float(xi), 2), round(float(yi), 2)
            except (TypeError, ValueError):
                return self._bad(v, "tasks", "a task without a numeric lat/lon")
        v.tasks = rows
        return [_msg("tasks", vessel_id, data=rows)]

    def set_samples(self, vessel_id: str, samples: list[dict[str, Any]]) -> list[dict[str, Any]]:
        """The boat's sample records (rpc/samples)."""
        v = self.vessel(vessel_id)
        v.samples = [s for s in samples if isinstance(s, dict)]
        return [_msg("samples", vessel_id, data=v.samples)]

    def action(
        self, vessel_id: str, verb: str, payload: dict[str, Any], reply: dict[str, Any]
    ) -> list[dict[str, Any]]:
        """An action a browser sent and the boat's reply, so that every browser shows it."""
        return [_msg("action", vessel_id, verb=verb, payload=payload, reply=reply)]

    # --- time ------------------------------------------------------------------------------
    def _presence(self, v: Vessel, force: bool = False) -> list[dict[str, Any]]:
        now = self.clock()
        if v.alive is False:
            link = GONE
        elif v.last_seen is None or now - v.last_seen > self.stale_after_s:
            link = STALE
        else:
            link = LIVE
        if link == v.link and not force:
            return []
        v.link = link
        age = None if v.last_seen is None else round(now - v.last_seen, 2)
        return [_msg("presence", v.vessel_id, link=link, age_s=age)]

    def tick(self) -> list[dict[str, Any]]:
        """Presence changes since the last call (a boat that fell silent turns stale)."""
        return [m for v in self.vessels.values() for m in self._presence(v)]

    def snapshot(self) -> dict[str, Any]:
        """Everything, for a browser that joins."""
        now = self.clock()
        return {
            "type": "snapshot",
            "stale_after_s": self.stale_after_s,
            "vessels": [v.to_page(now) for v in self.vessels.values()],
            "fleet": self.plan.to_page(now),
        }
