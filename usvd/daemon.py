"""`usvd run`: the onboard daemon. Estimate, map, plan, follow, sample, report - over asyncio.

This module only wires the parts: it builds the services from the config, runs the loop and
shuts them down in order. One event loop runs everything that must be prompt; nothing slow
runs on it:

- the MAVLink reader thread (`usvd.autopilot`) hands every message to the loop, into the input
  pipeline (`usvd.services.inputs`: reorder, estimator, scan mapping);
- the 10 Hz control loop: pose estimate and map changes, the failsafe watch
  (`usvd.services.watch`), what the daemon waits for, the mission step (`usvd.mission.helm`
  steps the behaviour of the mission's state, `usvd.mission.behaviours`), telemetry
  (`usvd.services.telemetry`), the map's memory, the systemd watchdog;
- planning runs in its own one-thread executor, one job at a time (`usvd.services.planner`);
  the SQLite store's writes (each an fsync) run in the default executor; autopilot commands
  are awaited off the tick (`usvd.services.commands`);
- shore commands arrive from Zenoh callbacks through `ShoreBus`, which hands them to the loop
  (`usvd.services.shore`).

Mission clock: the autopilot's own time (`AutopilotLink.clock`), so hold and pump times follow
the boat's clock (a simulator's speed-up included) and stop while the link is down. Other
components' stamps (a scanner's) are mapped onto it by their own clocks (`usvd.clocks`) and
never move it.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import logging
import os
import signal
import sys
import time

import numpy as np

from usvd import sdnotify
from usvd.autopilot import AutopilotLink
from usvd.bus import ShoreBus
from usvd.claim import VesselIdClash
from usvd.config import (
    Config,
    ConfigError,
    ConfigIssue,
    add_override_args,
    load_config,
    overrides_from_args,
)
from usvd.control.failsafe import Outage
from usvd.control.route import warm_up
from usvd.geo import LocalFrame
from usvd.grid import FREE, OBSTACLE, OccupancyGrid, load_grid
from usvd.mapstore import MapMemory, chart_identity
from usvd.mavsign import signing_key
from usvd.mission import MissionStore, TaskStatus
from usvd.mission.helm import Helm
from usvd.obstacles import ScanMapper
from usvd.pump import Pump
from usvd.services.commands import AutopilotCommands
from usvd.services.inputs import InputPipeline
from usvd.services.ordering import QueueOrder
from usvd.services.planner import PlannerService, make_router
from usvd.services.resources import Resources
from usvd.services.shore import ShoreVerbs
from usvd.services.telemetry import Telemetry
from usvd.services.watch import FailsafeWatch
from usvd.waits import PLANNER, Wait, WaitLog, in_daemon_thread

log = logging.getLogger("usvd")


def load_chart(cfg: Config) -> OccupancyGrid:
    """The chart as the daemon's starting map: the file, or open water around the datum."""
    c = cfg.chart
    if c.path is not None:
        return load_grid(c.path, c.resolution_m, (c.origin_x_m, c.origin_y_m))
    n = max(2, int(round(c.open_water_size_m / c.resolution_m)))
    half = (n - 1) * c.resolution_m / 2
    return OccupancyGrid(np.full((n, n), FREE, dtype=np.uint8), c.resolution_m, (-half, -half))


def check_home(cfg: Config, frame: LocalFrame, chart: OccupancyGrid) -> None:
    """A configured home (`mission.home_lat/lon`) must be water on the chart: the boat could
    never get there otherwise. ConfigError naming the keys."""
    home = cfg.mission.home
    if home is None:
        return
    r, c = chart.cell_of(*frame.to_enu(*home))
    h, w = chart.shape
    where = f"home ({home[0]:.6f}, {home[1]:.6f})"
    if not (0 <= r < h and 0 <= c < w):
        why = f"{where} is off the chart"
    elif chart.cells[r, c] == OBSTACLE:
        why = f"{where} is on land or an obstacle of the chart"
    else:
        return
    raise ConfigError("mission", [ConfigIssue("mission.home_lat, mission.home_lon", why)])


class Daemon:
    """The wiring: autopilot link, input pipeline, map, planner, helm, store and shore bus."""

    def __init__(self, cfg: Config) -> None:
        self.cfg = cfg
        self.frame = LocalFrame(cfg.chart.datum_lat, cfg.chart.datum_lon)
        self.chart = load_chart(cfg)
        check_home(cfg, self.frame, self.chart)
        self.known = self.chart.copy()
        self.mapper = ScanMapper(self.chart)
        self.store = MissionStore.open(cfg.state_path())
        chart_id = chart_identity(self.chart, (cfg.chart.datum_lat, cfg.chart.datum_lon))
        self.memory = MapMemory.open(
            cfg.state_path(), self.known, self.mapper, chart_id, cfg.chart.file
        )
        self.restored = self.memory.restore()
        m = cfg.mavlink
        self.link = AutopilotLink(
            m.url,
            source_system=m.source_system,
            source_component=m.source_component,
            baud=m.baud,
            heartbeat_timeout=m.heartbeat_timeout_s,
            signing_key=signing_key(m.signing_key_file) if m.signing_key_file else None,
        )
        self.pump = Pump(self.link, cfg.mission.pump_relay)
        self.notifier = sdnotify.Notifier()
        self.waits = WaitLog(log, on_change=self._wait_changed)
        self.telemetry = Telemetry(
            cfg, self.frame, self.chart, self.known, self.link, self.pump, self.waits
        )
        event = self.telemetry.event
        gps = Outage(cfg.failsafe.gps_lost_timeout_s)
        self.inputs = InputPipeline(cfg, self.frame, self.link, self.known, self.mapper, gps, event)
        router = make_router(cfg, self.chart.resolution)
        self.planner = PlannerService(router, self.known, self.inputs.now)
        self.commands = AutopilotCommands(
            self.link, self.frame, cfg.mission.cruise_speed_m_s, event
        )
        self.resources = Resources(cfg.mission, self.link, self.store)
        self.helm = Helm(
            cfg.mission, self.frame, self.inputs, self.planner, self.commands,
            self.telemetry, self.store, self.pump, self.link, self.resources,
        )  # fmt: skip
        self.watch = FailsafeWatch(cfg.failsafe, self.link, self.helm, gps)
        self.order = QueueOrder(cfg, self.frame, self.known, self.store, self.helm)
        self.shore = ShoreVerbs(self.frame, self.known, self.helm, self.watch.shore, self.order)
        self.bus: ShoreBus | None = None

    def _map_changed(self, cells: np.ndarray) -> None:
        """Changed cells to the shore's next delta, and to the planner's next update."""
        self.telemetry.map_changed(cells)
        self.planner.map_changed(cells, following=self.helm.route is not None)

    def _tick(self, t: float) -> None:
        """One control-loop tick (monotonic time `t`)."""
        self.telemetry.timer.tick(t)
        cells = self.inputs.update()
        if cells is not None:
            self._map_changed(cells)
        self.watch.check()
        self.resources.observe(self.inputs.now(), self.helm.state, self.inputs.position)
        self.telemetry.say_waits(self.helm, self.inputs.ready_to_drive)
        self.helm.step()
        self.order.map_changed(t)  # revealed obstacles: re-order, rate-limited
        self.telemetry.publish(t, self.helm, self.inputs.estimate)
        self.memory.flush(self._loop, t)
        self.notifier.watchdog()

    async def run(self, stop: asyncio.Event) -> None:
        self._loop = asyncio.get_running_loop()
        # load the planner's compiled code before the loop ticks (a first call holds the GIL
        # for a while, seconds when numba compiles)
        if not await self._unless_stopped(in_daemon_thread(warm_up), stop, PLANNER):
            await self.close()
            return
        self.planner.loop = self._loop
        self.link.subscribe(self.inputs.on_mavlink)
        self.link.on_link(self.watch.on_link)
        await self.link.start()
        self.bus = ShoreBus(self.cfg, self.shore.handlers(self.telemetry.map_snapshot))
        if not await self._unless_stopped(self.bus.start(), stop):  # e.g. a vessel-id claim
            await self.close()
            return
        self.telemetry.bus = self.watch.bus = self.bus
        event = self.telemetry.event
        recovered = self.store.tasks(TaskStatus.QUEUED, TaskStatus.ACTIVE)
        if recovered:
            event("resumed_queue", f"{len(recovered)} tasks in the queue after start")
            self.order.request("restart")
        event("map", self.restored.message, cells=self.restored.cells)
        # ready: serving the shore; what it still waits for (the autopilot, its EKF, ...)
        # is said in the log, the status and STATUS= (usvd.waits)
        self.notifier.ready("shore link up")
        self.watch.shore.arm(time.monotonic())
        period = 1.0 / self.cfg.loop.rate_hz
        next_tick = time.monotonic()
        try:
            while not stop.is_set():
                self._tick(time.monotonic())
                next_tick += period
                delay = next_tick - time.monotonic()
                if delay < -period:  # fell far behind: do not try to catch up with a burst
                    next_tick = time.monotonic()
                    delay = 0
                with contextlib.suppress(asyncio.TimeoutError):
                    await asyncio.wait_for(stop.wait(), max(delay, 0))
        finally:
            self.notifier.stopping("shutting down")
            await self.close()

    async def _unless_stopped(self, aw, stop: asyncio.Event, wait: Wait | None = None) -> bool:
        """Await `aw` (saying `wait` meanwhile) unless `stop` comes first: then it is cancelled
        and False returned. What `aw` raises is raised."""
        job = asyncio.ensure_future(aw)
        stopped = asyncio.ensure_future(stop.wait())
        try:
            while not (job.done() or stop.is_set()):
                if wait is not None:
                    self.waits.update(wait)
                await asyncio.wait({job, stopped}, timeout=0.25)
        finally:
            stopped.cancel()
        if stop.is_set():
            job.cancel()
            return False
        job.result()
        if wait is not None:
            self.waits.update(None)
        return True

    def _wait_changed(self, text: str | None) -> None:
        self.notifier.status(f"waiting for {text}" if text else "running")

    async def close(self) -> None:
        """Shut down in order: commands, shore, autopilot link, planner, map memory, store."""
        self.commands.cancel()
        if self.bus is not None:
            await self.bus.close()
        await self.link.close()
        self.planner.close()
        self.order.close()
        await self.memory.close()
        self.store.close()
        self.notifier.close()


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="usvd run", description="run the onboard daemon")
    parser.add_argument("--config", metavar="FILE", help="usvd.toml (default: embedded defaults)")
    parser.add_argument("--log-level", default="INFO")
    add_override_args(parser)
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=args.log_level.upper(), format="%(asctime)s %(name)s %(levelname)s %(message)s"
    )
    try:
        cfg = load_config(args.config, overrides_from_args(args))
    except ConfigError as exc:
        print(exc, file=sys.stderr)
        return 2
    code = asyncio.run(_serve(cfg))
    # Everything is closed and on disk now. The interpreter's own teardown of numba's and
    # scipy's modules would take 1-2 s more (longer on a loaded CPU): leave without it, so a
    # SIGTERM is honoured within 2 s.
    logging.shutdown()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


async def _serve(cfg: Config) -> int:
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(sig, stop.set)
    try:
        daemon = Daemon(cfg)
    except ConfigError as exc:
        print(exc, file=sys.stderr)
        return 2
    try:
        await daemon.run(stop)
    except VesselIdClash as exc:  # raised before the mission starts
        await daemon.close()
        print(f"usvd run: {exc}", file=sys.stderr)
        return 3
    return 0
