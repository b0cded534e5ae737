"""Synthetic boats for the dashboard's tests and benchmark: real `ShoreBus` sessions, no daemon.

Each boat publishes pose (10 Hz) and status (2 Hz) of a boat driving a circle on its chart,
reveals a few unknown cells now and then (`map/delta`), answers the `map` queryable and the
rpc verbs (a task list kept in memory: no autopilot, planner or store behind it). It stands in
for a fleet of whole daemons where only the traffic matters: `usvd bench dashboard` runs three.
Given a water store (`usvd.water.store`, a real SQLite file: `survey` fills one), a boat
answers `rpc/water` from it; it publishes `water_values` on `usv/<v>/water` (1 Hz) and
`instruments` in its status, as the daemon does, when a test sets them. It answers the fleet
service's verbs (`usvd.fleet`) as a daemon does: `rpc/distances` in straight lines from where it
is, `rpc/fleet_lease` with the lease's rules (a station granted is taken when it is on none, a
queued one the fleet no longer says it holds is dropped); `finish(task_id)` ends the station it
is on, as a sample would.

    python -m sim.fleet --boats 3 --listen tcp/127.0.0.1:PORT [--size 1000]
        [--water N --water-dir DIR]   # the first boat with a survey of N readings

prints READY once every boat is declared, and stops on SIGTERM.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import hashlib
import math
import signal
import sys
import time
from typing import Any

import numpy as np

from sim.world import random_lake
from usvd.bus import BusHandlers, ShoreBus
from usvd.config import load_config
from usvd.geo import LocalFrame
from usvd.grid import FREE, UNKNOWN
from usvd.messages import (
    CancelCommand,
    CommandRejected,
    DistancesCommand,
    FleetLeaseCommand,
    LinkHealth,
    MapDelta,
    MapSnapshot,
    Pose,
    PoseMsg,
    SampleCommand,
    StatusMsg,
    VerbCommand,
    WaterMsg,
    WaterQuery,
)
from usvd.water.placed import PlacedReading
from usvd.water.store import WaterStore, WaterStoreError

DATUM = (47.0, 8.0)


class SyntheticBoat:
    """One boat on `chart` (uint8 cells, `resolution` m): `await start()`, `run()`, `close()`."""

    def __init__(
        self,
        vessel_id: str,
        chart: np.ndarray,
        resolution: float,
        zenoh: dict[str, Any],
        *,
        pose_hz: float = 10.0,
        status_hz: float = 2.0,
        phase: float = 0.0,
        water: WaterStore | None = None,
    ) -> None:
        self.config = load_config(
            None, {"vessel_id": vessel_id, **{f"zenoh.{k}": v for k, v in zenoh.items()}}
        )
        self.vessel_id = vessel_id
        self.chart = chart.copy()
        self.known = chart.copy()
        self.version = 0
        self.resolution = resolution
        self.frame = LocalFrame(*DATUM)
        self.pose_hz, self.status_hz, self.phase = pose_hz, status_hz, phase
        self.state = "transit"
        self.tasks: dict[str, dict[str, Any]] = {}
        self.water = water
        # what the daemon's instruments would say, as a test or the benchmark sets it
        self.instruments: list[dict[str, Any]] = []  # status.instruments
        self.water_values: list[dict[str, Any]] = []  # usv/<v>/water's latest values
        self.bus = ShoreBus(
            self.config,
            BusHandlers(
                on_sample=self._sample,
                on_cancel=self._cancel,
                on_command=self._verb,
                map_snapshot=self._snapshot,
                samples=lambda: {"samples": []},
                tasks=lambda: {"tasks": list(self.tasks.values())},
                water=self._water_page if water is not None else None,
                fleet_lease=self._lease,
                distances=self._distances,
            ),
        )
        self.published = {"pose": 0, "status": 0}
        self.t0 = time.monotonic()  # the circle's start (run() starts it again)
        self.chart_id = hashlib.sha256(self.chart.tobytes()).hexdigest()
        self.taken: str | None = None  # the fleet station it is on

    async def start(self) -> SyntheticBoat:
        await self.bus.start()
        return self

    async def close(self) -> None:
        await self.bus.close()

    # --- the rpc side -----------------------------------------------------------------------
    def _sample(self, cmd: SampleCommand) -> dict[str, Any]:
        x, y = self.frame.to_enu(cmd.lat, cmd.lon)
        r, c = round(y / self.resolution), round(x / self.resolution)
        if not (0 <= r < self.known.shape[0] and 0 <= c < self.known.shape[1]):
            raise CommandRejected(f"point ({cmd.lat:.6f}, {cmd.lon:.6f}) is off the chart")
        result = "updated" if cmd.task_id in self.tasks else "added"
        self.tasks[cmd.task_id] = {
            "task_id": cmd.task_id,
            "lat": cmd.lat,
            "lon": cmd.lon,
            "hold_s": cmd.hold_s,
            "pump_s": cmd.pump_s,
            "priority": cmd.priority,
            "status": "queued",
            "attempts": 0,
            "note": "",
            "campaign": cmd.campaign,
            "epoch": cmd.epoch,
        }
        self.bus.publish_event("task", f"task {cmd.task_id} {result}", task_id=cmd.task_id)
        return {"result": result}

    def _cancel(self, cmd: CancelCommand) -> dict[str, Any]:
        task = self.tasks.get(cmd.task_id)
        if task is None:
            raise CommandRejected(f"no task {cmd.task_id}")
        was, task["status"] = task["status"], "cancelled"
        self.bus.publish_event("task", f"task {cmd.task_id} cancelled", task_id=cmd.task_id)
        return {"was": was}

    def _verb(self, verb: str, cmd: VerbCommand) -> dict[str, Any]:
        if verb == "resume" and self.state != "paused":
            raise CommandRejected(f"nothing to resume in {self.state}")
        self.state = {"pause": "paused", "hold": "paused", "resume": "transit"}.get(verb, "idle")
        return {"state": self.state}

    def _distances(self, cmd: DistancesCommand) -> dict[str, Any]:
        here = self.pose_at(time.monotonic() - self.t0)
        pts = np.array([(here.x, here.y), *(self.frame.to_enu(p.lat, p.lon) for p in cmd.points)])
        matrix = np.hypot(*(pts[:, None, :] - pts[None, :, :]).transpose(2, 0, 1))
        return {"matrix": matrix.tolist(), "refused": {}, "chart": self.chart_id}

    def _lease(self, cmd: FleetLeaseCommand) -> dict[str, Any]:
        held = {**cmd.held, **cmd.grants}
        fleet = [t for t in self.tasks.values() if t["epoch"] is not None]
        for t in fleet:
            if t["status"] == "queued" and held.get(t["task_id"]) != t["epoch"]:
                t["status"], t["note"] = "cancelled", f"reassigned by the fleet service {cmd.fleet}"
        if self.taken is None:
            nxt = next((t for t in fleet if t["status"] == "queued"
                        and cmd.grants.get(t["task_id"]) == t["epoch"]), None)  # fmt: skip
            if nxt is not None:
                nxt["status"], self.taken = "active", nxt["task_id"]
        pos = self.pose_at(time.monotonic() - self.t0)
        return {
            "tasks": [{k: t[k] for k in ("task_id", "epoch", "status", "note")} for t in fleet],
            "taken": self.taken, "state": self.state, "halted": False,
            "position": [pos.lat, pos.lon], "bottles_left": None, "chart": self.chart_id,
        }  # fmt: skip

    def finish(self, status: str = "done") -> str | None:
        """The fleet station it is on ends (`done`, or `failed`); its id (None: on none)."""
        task_id, self.taken = self.taken, None
        if task_id is not None:
            self.tasks[task_id]["status"] = status
        return task_id

    def _water_page(self, q: WaterQuery) -> dict[str, Any]:
        try:
            rows, cursor = self.water.readings(q.since, q.until, q.quantity, q.limit, q.after)
        except WaterStoreError as e:
            raise CommandRejected(str(e)) from None
        return {"readings": [r.as_dict() for r in rows], "next": cursor}

    def _snapshot(self) -> MapSnapshot:
        return MapSnapshot.from_cells(
            self.known,
            revealed=self.known != self.chart,
            vessel_id=self.vessel_id,
            version=self.version,
            resolution_m=self.resolution,
            origin_x_m=0.0,
            origin_y_m=0.0,
            datum_lat=DATUM[0],
            datum_lon=DATUM[1],
        )

    # --- publishing -------------------------------------------------------------------------
    def pose_at(self, t: float) -> Pose:
        rows, cols = self.known.shape
        cx, cy = cols * self.resolution / 2, rows * self.resolution / 2
        radius = 0.3 * min(cx, cy)
        a = 0.05 * t + self.phase
        x, y = cx + radius * math.cos(a), cy + radius * math.sin(a)
        lat, lon = self.frame.to_geodetic(x, y)
        heading = math.degrees(math.atan2(-math.sin(a), math.cos(a))) % 360  # anticlockwise
        return Pose(
            time=t, lat=lat, lon=lon, x=x, y=y, heading_deg=heading, speed_m_s=0.05 * radius
        )

    def _reveal(self, pose: Pose) -> None:
        """Unknown cells within 10 m of the boat become water."""
        r, c = int(pose.y / self.resolution), int(pose.x / self.resolution)
        k = max(1, int(10 / self.resolution))
        win = self.known[max(r - k, 0) : r + k, max(c - k, 0) : c + k]
        rr, cc = np.nonzero(win == UNKNOWN)
        if len(rr):
            self.change(rr + max(r - k, 0), cc + max(c - k, 0), FREE)

    def change(self, rows: np.ndarray, cols: np.ndarray, value: int) -> None:
        """Set cells of the known map and publish the map delta."""
        self.known[rows, cols] = value
        base, self.version = self.version, self.version + 1
        self.bus.publish_map_delta(
            MapDelta(
                vessel_id=self.vessel_id,
                base_version=base,
                version=self.version,
                rows=np.asarray(rows).tolist(),
                cols=np.asarray(cols).tolist(),
                values=[int(value)] * len(rows),
            )
        )

    def status_msg(self, pose: Pose) -> StatusMsg:
        queued = [t for t in self.tasks.values() if t["status"] in ("queued", "active")]
        return StatusMsg(
            vessel_id=self.vessel_id,
            time=time.time(),
            mission_state=self.state,
            mode="GUIDED",
            armed=True,
            pose=pose,
            battery_v=15.8,
            battery_pct=87.0,
            links=LinkHealth(autopilot=True, autopilot_age_s=0.1, gps_fix=3, satellites=12),
            queue_length=len(queued),
            instruments=self.instruments,
        )

    async def run(self, stop: asyncio.Event) -> None:
        """Publish until `stop`: pose every 1/pose_hz, status every 1/status_hz, a map delta
        each second."""
        self.t0 = time.monotonic()
        next_pose = next_status = next_reveal = self.t0
        while not stop.is_set():
            now = time.monotonic()
            pose = self.pose_at(now - self.t0)
            if now >= next_pose:
                self.bus.publish_pose(PoseMsg(vessel_id=self.vessel_id, **pose.model_dump()))
                self.published["pose"] += 1
                next_pose += 1 / self.pose_hz
            if now >= next_status:
                self.bus.publish_status(self.status_msg(pose))
                self.published["status"] += 1
                next_status += 1 / self.status_hz
            if now >= next_reveal:
                self._reveal(pose)
                if self.water_values:
                    self.bus.publish_water(
                        WaterMsg(vessel_id=self.vessel_id, time=time.time(),
                                 values=self.water_values)
                    )  # fmt: skip
                next_reveal += 1.0
            wait = min(next_pose, next_status, next_reveal) - time.monotonic()
            if wait > 0:
                with contextlib.suppress(asyncio.TimeoutError):
                    await asyncio.wait_for(stop.wait(), wait)


def survey(
    store: WaterStore, chart: np.ndarray, resolution: float, n: int, seed: int = 1
) -> PlacedReading | None:
    """`n` readings of temperature (degC) over the chart's water along lanes 5 cells apart, at
    10 Hz and 1.5 m/s (the legs over land are not stored), of a field that warms to the east
    with a warm plume, noise of 0.05 degC: a survey's data. The last reading stored."""
    rng = np.random.default_rng(seed)
    rows, cols = chart.shape
    w, h = cols * resolution, rows * resolution
    lane_m, span_m = max(w - 2 * resolution, 1.0), max(h - 2 * resolution, 1.0)
    frame = LocalFrame(*DATUM)
    stored, start, last = 0, 0, None
    while stored < n and start < 1000 * n:
        d = 0.15 * np.arange(start, start + 4 * n)
        start += 4 * n
        lane, along = np.divmod(d, lane_m)
        x = resolution + np.where(lane % 2 == 0, along, lane_m - along)
        y = resolution + (lane * 5.0 * resolution) % span_m
        r = np.clip((y / resolution).astype(int), 0, rows - 1)
        c = np.clip((x / resolution).astype(int), 0, cols - 1)
        wet = np.nonzero(chart[r, c] != 1)[0][: n - stored]
        x, y, t = x[wet], y[wet], d[wet] / 1.5
        plume = 3.0 * np.exp(-((x - 0.6 * w) ** 2 + (y - 0.4 * h) ** 2) / (0.02 * w * h))
        value = 12.0 + 4.0 * x / w + plume + rng.normal(0, 0.05, len(x))
        lat, lon = frame.to_geodetic(x, y)
        batch = [
            PlacedReading(float(t[i]), "temperature", float(value[i]), "degC", "sonde",
                          float(x[i]), float(y[i]), float(lat[i]), float(lon[i]), 0.04, 0.0, 0.04)
            for i in range(len(x))
        ]  # fmt: skip
        for i in range(0, len(batch), 50_000):
            store.append(batch[i : i + 50_000])
        stored += len(batch)
        last = batch[-1] if batch else last
    return last


async def run_fleet(
    n: int, size: int, listen: str, seed: int, ready, water: int = 0, water_dir: str = ""
) -> None:
    """`n` boats on one lake (`size` cells of 1 m), the first listening on `listen`, the
    others connected to it; until SIGTERM. With `water`, the first boat has a store of a
    survey of that many readings in `water_dir`."""
    chart = random_lake(size, seed, resolution=1.0).chart.cells
    store = last = None
    if water:
        store = WaterStore.open(water_dir)
        last = survey(store, chart, 1.0, water)
    boats = []
    for i in range(n):
        zenoh: dict[str, Any] = {"multicast_scouting": False}
        if i == 0:
            zenoh["listen"] = [listen]
        else:  # connected to the first, and reachable on loopback (an empty list: port 7447)
            zenoh |= {"connect": [listen], "listen": ["tcp/127.0.0.1:0"]}
        boats.append(
            await SyntheticBoat(
                f"boat{i + 1}", chart, 1.0, zenoh, phase=2.0 * i, water=store if i == 0 else None
            ).start()
        )
    if last is not None:  # the first boat's sonde says its last reading
        value = {"instrument": last.instrument, "quantity": last.quantity, "value": last.value,
                 "unit": last.unit, "time": last.time}  # fmt: skip
        boats[0].water_values = [value]
        boats[0].instruments = [{"name": last.instrument, "readings": water, "latest": [value],
                                 "stale": False, "age_s": 0.5}]  # fmt: skip
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(sig, stop.set)
    ready()
    try:
        await asyncio.gather(*(b.run(stop) for b in boats))
    finally:
        for b in boats:
            await b.close()
        if store is not None:
            store.close()


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="python -m sim.fleet", description=__doc__.splitlines()[0])
    p.add_argument("--boats", type=int, default=3)
    p.add_argument("--size", type=int, default=200, help="lake cells a side (1 m cells)")
    p.add_argument("--listen", required=True, help="Zenoh endpoint, e.g. tcp/127.0.0.1:7447")
    p.add_argument("--seed", type=int, default=3)
    p.add_argument("--water", type=int, default=0, help="readings of the first boat's survey")
    p.add_argument("--water-dir", default="", help="where its water store is written")
    args = p.parse_args(argv)
    if args.water and not args.water_dir:
        p.error("--water needs --water-dir DIR")
    ready = lambda: print("READY", flush=True)  # noqa: E731
    asyncio.run(
        run_fleet(args.boats, args.size, args.listen, args.seed, ready, args.water, args.water_dir)
    )
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
