"""`usvd run`: the onboard daemon. Estimate, map, plan, follow, sample, report - over asyncio.

One event loop runs everything that must be prompt; nothing slow runs on it:

- the MAVLink reader thread (`usvd.autopilot`) hands every message to the loop; estimator inputs
  go through a short reorder buffer (GPS fixes are stamped when the fix was made, a little
  before the IMU samples that arrive with them) into the pose filter in timestamp order;
- the 10 Hz control loop: pose estimate, grid update from the obstacle scans, the mission step
  (plan / follow / station-keep / pump / record), telemetry, the systemd watchdog;
- planning runs in its own one-thread executor, one job at a time, on a snapshot of the grid
  and the cells changed since the route's map (`usvd.control.route`); the SQLite store's writes
  (each an fsync) run in the default executor;
- shore commands arrive from Zenoh callbacks through `ShoreBus`, which hands them to the loop.

Mission clock: the autopilot's own time (`AutopilotLink.clock`), so hold and pump times follow
the boat's clock (a simulator's speed-up included) and stop while the link is down. Other
components' stamps (a scanner's) are mapped onto it by their own clocks (`usvd.clocks`) and
never move it.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import dataclasses
import logging
import math
import os
import signal
import sys
import time
from collections import deque
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from usvd import sdnotify
from usvd.autopilot import AutopilotLink, CommandError, RaySet
from usvd.bus import BusHandlers, ShoreBus
from usvd.claim import VesselIdClash
from usvd.config import Config, ConfigError, add_override_args, load_config, overrides_from_args
from usvd.control.failsafe import Outage
from usvd.control.follower import PathFollower
from usvd.control.route import NoRoute, Route, RoutePlanner, warm_up
from usvd.control.takeover import ModeWatch, warnings_since
from usvd.estimation import FIX_3D, GpsFix
from usvd.estimation.feed import REORDER_S, Reorder
from usvd.estimation.filter import PoseFilter
from usvd.geo import LocalFrame
from usvd.grid import FREE, OBSTACLE, UNKNOWN, OccupancyGrid, load_grid
from usvd.mapstore import MapMemory, chart_identity
from usvd.mavsign import signing_key
from usvd.messages import (
    CancelCommand,
    ClockHealth,
    CommandRejected,
    LinkHealth,
    LoopStats,
    MapDelta,
    MapSnapshot,
    PathMsg,
    Pose,
    PoseMsg,
    SampleCommand,
    StatusMsg,
    VerbCommand,
    Waypoint,
)
from usvd.mission import (
    IllegalTransition,
    Mission,
    MissionState,
    MissionStore,
    StoreError,
    TaskStatus,
    Transition,
)
from usvd.obstacles import ScanMapper
from usvd.planning.apf import ApfParams
from usvd.planning.clearance import Clearance
from usvd.pump import Pump, PumpFailed
from usvd.scans import scan_rays
from usvd.waits import PLANNER, Wait, WaitLog, blocker, in_daemon_thread

log = logging.getLogger("usvd")
S = MissionState

LOOKAHEAD_CAPTURES = 3.0  # carrot distance, in capture radii
DRIFT_CAPTURES = 2.0  # station keeping gives up when the boat drifts this many radii away
STUCK_S = 30.0  # mission seconds without getting 1 m closer -> re-plan
STUCK_TRIES = 3
PLAN_HOLD_AFTER_S = 0.3  # a plan or repair slower than this stops the boat until it is in
TURN_BACK = math.radians(90.0)  # a carrot this far off the bow: stop, then turn round
BRAKE_BELOW_M_S = 0.5  # ... slower than this
LINK_GAP_S = 1.0  # link time jumping this much between two messages: we saw nothing meanwhile
MAX_MAPPING_HEADING_VAR = math.radians(5.0) ** 2  # scans are mapped only with a settled heading
PUMP_RETRY_S = 2.0  # after a pump start that failed, try again this much later (wall clock)


def load_chart(cfg: Config) -> OccupancyGrid:
    """The chart as the daemon's starting map: the file, or open water around the datum."""
    c = cfg.chart
    if c.path is not None:
        return load_grid(c.path, c.resolution_m, (c.origin_x_m, c.origin_y_m))
    n = max(2, int(round(c.open_water_size_m / c.resolution_m)))
    half = (n - 1) * c.resolution_m / 2
    return OccupancyGrid(np.full((n, n), FREE, dtype=np.uint8), c.resolution_m, (-half, -half))


def make_router(cfg: Config, resolution: float) -> RoutePlanner:
    """The configured planner with the config's APF parameters and detection zone.

    The detection zone Z x Z (cells, the paper's Table 6) is taken as the forward sector of the
    same area, radius 2 Z / sqrt(pi) cells, as `usvd.planning.hybrid` reads the paper's zone;
    never deeper than the sensor sees (`sensor.range_m`).
    """
    a = cfg.planner.apf
    params = ApfParams(k_att=a.k_att, k_rep=a.k_rep, m=a.m, d=a.influence_distance, step=a.step)
    zone = 2 * cfg.planner.detection_cells / math.sqrt(math.pi)
    return RoutePlanner(
        cfg.planner.algorithm,
        cfg.chart.safety_distance_m,
        params=params,
        detection_range=min(zone, cfg.sensor.range_m / resolution),
        clearance=Clearance(cfg.planner.clearance_m, cfg.planner.clearance_weight),
    )


def limit_rays(rays: RaySet, range_m: float, fov_deg: float) -> RaySet:
    """A scan cut to the configured sensor: nothing beyond `range_m` (a hit there counts as
    no hit), and, for rays fanned around the bow, nothing outside the `fov_deg` sector."""
    ranges = rays.ranges
    if not rays.earth_frame and fov_deg < 360:
        ranges = np.where(np.abs(rays.angles) <= math.radians(fov_deg) / 2 + 1e-9, ranges, np.nan)
    return dataclasses.replace(rays, ranges=ranges, max_range=min(rays.max_range, range_m))


@dataclasses.dataclass
class LoopTimer:
    """Loop period and jitter over the last few hundred ticks; planning times."""

    nominal_s: float
    periods: deque = dataclasses.field(default_factory=lambda: deque(maxlen=600))
    last: float | None = None
    loops: int = 0
    plan_ms_last: float | None = None
    plan_ms_max: float | None = None

    def tick(self, now: float) -> None:
        if self.last is not None:
            self.periods.append(now - self.last)
        self.last = now
        self.loops += 1

    def planned(self, seconds: float) -> None:
        self.plan_ms_last = seconds * 1000
        self.plan_ms_max = max(self.plan_ms_max or 0.0, self.plan_ms_last)

    def stats(self) -> LoopStats:
        if not self.periods:
            return LoopStats(loops=self.loops, plan_ms_last=self.plan_ms_last)
        p = np.asarray(self.periods) * 1000
        return LoopStats(
            period_ms_mean=float(p.mean()),
            period_ms_p99=float(np.percentile(p, 99)),
            jitter_ms=float(np.abs(p - self.nominal_s * 1000).max()),
            plan_ms_last=self.plan_ms_last,
            plan_ms_max=self.plan_ms_max,
            loops=self.loops,
        )


class Daemon:
    """The wiring: autopilot link, pose filter, grid, planner, mission, store and shore bus."""

    def __init__(self, cfg: Config) -> None:
        self.cfg = cfg
        self.frame = LocalFrame(cfg.chart.datum_lat, cfg.chart.datum_lon)
        self.chart = load_chart(cfg)
        self.known = self.chart.copy()
        self.mapper = ScanMapper(self.chart)
        self.router = make_router(cfg, self.chart.resolution)
        self._planner = ThreadPoolExecutor(1, thread_name_prefix="usvd-planner")
        self.store = MissionStore.open(cfg.state_path())
        chart_id = chart_identity(self.chart, (cfg.chart.datum_lat, cfg.chart.datum_lon))
        self.memory = MapMemory.open(
            cfg.state_path(), self.known, self.mapper, chart_id, cfg.chart.file
        )
        self.restored = self.memory.restore()
        self.filter = PoseFilter(self.frame)
        self.link = AutopilotLink(
            cfg.mavlink.url,
            source_system=cfg.mavlink.source_system,
            source_component=cfg.mavlink.source_component,
            baud=cfg.mavlink.baud,
            heartbeat_timeout=cfg.mavlink.heartbeat_timeout_s,
            signing_key=signing_key(cfg.mavlink.signing_key_file)
            if cfg.mavlink.signing_key_file
            else None,
        )
        self.mission = Mission(on_transition=self._on_transition, clock=time.time)
        self.pump = Pump(self.link, cfg.mission.pump_relay)
        self._pump_failures: tuple[str | None, int] = (None, 0)  # (task id, failed starts)
        self.bus: ShoreBus | None = None
        self.notifier = sdnotify.Notifier()
        self.waits = WaitLog(log, on_change=self._wait_changed)
        self._next_wait_check = 0.0
        self.timer = LoopTimer(1.0 / cfg.loop.rate_hz)
        self.estimate = None
        self.route: Route | None = None
        self.follower: PathFollower | None = None
        self.task = None  # the active SampleTask
        self.halted = False  # after abort / rtl: start no task until `resume`
        self.samples_taken = 0
        self._inputs: Reorder = Reorder()  # measurements and scans awaiting the reorder window
        self._delta: list[np.ndarray] = []
        self._delta_base = self.known.version
        self._job: asyncio.Future | None = None  # the planner's one job: a plan or an update
        self._job_route: Route | None = None  # the route an update job works on (None: a plan)
        self._job_started = 0.0
        self._job_held = False
        self._plan_reason = ""
        self._unplanned: list[np.ndarray] = []  # cells changed since the route's map snapshot
        self._action: asyncio.Task | None = None
        self._action_failures = 0
        self._retry_at = 0.0
        self._hold_since: float | None = None
        self._pump_since: float | None = None
        self._sample_id: str | None = None
        self._home: tuple[float, float] | None = None
        self._paused_by: str | None = None  # the failsafe that paused, to resume when it clears
        self._mode_on_link: str | None = None  # a failsafe's mode, sent when the link is back
        self.gps = Outage(cfg.failsafe.gps_lost_timeout_s)
        self._link_seen = 0.0
        self.shore = Outage(cfg.failsafe.shore_link_timeout_s)
        self.modes = ModeWatch()
        self._progress: tuple[float, float | None] = (math.inf, None)
        self._stuck = 0
        self._first_link = True
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop: asyncio.Event | None = None
        self._next_status = 0.0
        self._next_pose = 0.0
        self._labels: tuple[int, np.ndarray] | None = None

    # --- time and pose ------------------------------------------------------------------------
    def now(self) -> float:
        """Mission clock: the autopilot's time (see the module docstring)."""
        return self.link.clock.now()

    def _on_mavlink(self, msg) -> None:
        now = self.link.clock.now()
        if now - self._link_seen > LINK_GAP_S:  # nothing came for a while (link down)...
            self.gps.skip(now - self._link_seen)  # ...which is no GPS outage
        self._link_seen = max(self._link_seen, now)
        m = self.link.measurement(msg)
        if isinstance(m, GpsFix) and m.fix_type >= FIX_3D:
            self.gps.seen(m.t)
        mtype = msg.get_type()
        if m is None:
            m = scan_rays(msg, self.link.clocks.of(msg))
        if m is not None:
            self._inputs.push(m.time if isinstance(m, RaySet) else m.t, m)
        elif mtype == "HOME_POSITION":
            self._home = self.frame.to_enu(msg.latitude * 1e-7, msg.longitude * 1e-7)
        elif mtype == "STATUSTEXT" and msg.severity <= 4:  # warning and worse
            text = msg.text if isinstance(msg.text, str) else msg.text.decode(errors="replace")
            self.event("autopilot", text.rstrip("\x00"), severity="warning")

    def _feed(self) -> list[np.ndarray]:
        """Feed inputs older than the reorder window in timestamp order: measurements to the
        filter, scans to the map with the pose at the scan's own time. Returns changed cells."""
        changed = []
        for t, m in self._inputs.pop_until(self.now() - REORDER_S):
            if isinstance(m, RaySet):
                cells = self._map_scan(
                    limit_rays(m, self.cfg.sensor.range_m, self.cfg.sensor.fov_deg), t
                )
                if len(cells):
                    changed.append(cells)
                continue
            verdict = self.filter.update(m)
            if isinstance(m, GpsFix) and self._home is None and verdict.accepted:
                self._home = self.frame.to_enu(m.lat, m.lon)
            if verdict.event in ("reanchor", "clock_reset"):
                self.event("estimator", f"{verdict.kind}: {verdict.event}", severity="warning")
        return changed

    def _map_scan(self, rays: RaySet, t: float) -> np.ndarray:
        """Apply one scan with the pose the filter gives for its time (not the pose now: at
        a turn the boat swings tens of degrees within a second). Only with a healthy pose: a
        dead-reckoned one (no GPS) would write obstacles into the wrong cells, and the learned
        map is kept across restarts."""
        if self.filter.time is None or not self.filter.anchored:
            return np.empty((0, 2), dtype=np.intp)
        e = self.filter.estimate(max(t, self.filter.time))
        if e.health != "ok" or e.covariance[2, 2] > MAX_MAPPING_HEADING_VAR:
            return np.empty((0, 2), dtype=np.intp)  # rays would land in the wrong cells
        return self.mapper.apply(self.known, rays, e.x, e.y, math.pi / 2 - e.heading)

    def _update_estimate(self) -> None:
        changed = self._feed()
        if self.filter.time is None or not self.filter.anchored:
            self.estimate = None
        else:
            self.estimate = self.filter.estimate(max(self.now(), self.filter.time))
        if changed:
            self._map_changed(np.unique(np.concatenate(changed), axis=0))

    @property
    def position(self) -> tuple[float, float] | None:
        e = self.estimate
        if e is None or e.health == "lost":
            return None
        return (e.x, e.y)

    # --- map ---------------------------------------------------------------------------------
    def _map_changed(self, cells: np.ndarray) -> None:
        """Publish the changed cells; keep them for the planner's next update of the route."""
        self._delta.append(cells)
        if self.route is not None or self._job is not None:
            self._unplanned.append(cells)
        found = cells[self.known.cells[cells[:, 0], cells[:, 1]] == OBSTACLE]
        if len(found):
            self.event("obstacle_found", f"{len(found)} obstacle cells", cells=len(found))

    def _publish_delta(self) -> None:
        if not self._delta or self.bus is None:
            return
        cells = np.unique(np.concatenate(self._delta), axis=0)
        self._delta = []
        values = self.known.cells[cells[:, 0], cells[:, 1]]
        self.bus.publish_map_delta(
            MapDelta(
                vessel_id=self.cfg.vessel_id,
                base_version=self._delta_base,
                version=self.known.version,
                rows=cells[:, 0].tolist(),
                cols=cells[:, 1].tolist(),
                values=values.tolist(),
            )
        )
        self._delta_base = self.known.version

    def map_snapshot(self) -> MapSnapshot:
        c = self.cfg.chart
        return MapSnapshot.from_cells(
            self.known.cells,
            revealed=self.known.cells != self.chart.cells,
            vessel_id=self.cfg.vessel_id,
            version=self.known.version,
            resolution_m=self.known.resolution,
            origin_x_m=self.known.origin[0],
            origin_y_m=self.known.origin[1],
            datum_lat=c.datum_lat,
            datum_lon=c.datum_lon,
        )

    # --- events and telemetry ---------------------------------------------------------------
    def event(
        self,
        kind: str,
        message: str = "",
        severity: str = "info",
        task_id: str | None = None,
        **data,
    ) -> None:
        log.log(logging.WARNING if severity != "info" else logging.INFO, "%s: %s", kind, message)
        if self.bus is not None:
            self.bus.publish_event(kind, message, severity=severity, task_id=task_id, **data)

    def _on_transition(self, t: Transition) -> None:
        fields = t.as_dict()
        del fields["task_id"]
        self.event(
            "state",
            f"{t.previous.value} -> {t.state.value}: {t.reason}",
            task_id=t.task_id,
            **fields,
        )

    def _pose(self) -> Pose | None:
        e = self.estimate
        if e is None:
            return None
        return Pose(
            time=e.t,
            lat=e.lat,
            lon=e.lon,
            x=e.x,
            y=e.y,
            heading_deg=math.degrees(e.heading) % 360.0,
            speed_m_s=e.speed,
            yaw_rate_deg_s=math.degrees(e.yaw_rate),
            cov_xy=e.covariance[:2, :2].tolist(),
            heading_std_deg=math.degrees(math.sqrt(max(e.covariance[2, 2], 0.0))),
        )

    def status(self) -> StatusMsg:
        gps = self.link.latest.get("GPS_RAW_INT")
        sys_status = self.link.latest.get("SYS_STATUS")
        battery_v = battery_pct = None
        if sys_status is not None:
            if sys_status.voltage_battery not in (0, 65535):
                battery_v = sys_status.voltage_battery / 1000.0
            if sys_status.battery_remaining >= 0:
                battery_pct = float(sys_status.battery_remaining)
        age = self.link.heartbeat_age
        return StatusMsg(
            vessel_id=self.cfg.vessel_id,
            mission_state=self.mission.state.value,
            resume_to=self.mission.resume_to.value if self.mission.resume_to else None,
            mode=self.link.mode,
            armed=self.link.armed,
            pose=self._pose(),
            battery_v=battery_v,
            battery_pct=battery_pct,
            links=LinkHealth(
                autopilot=self.link.connected,
                autopilot_age_s=age if math.isfinite(age) else None,
                gps_fix=None if gps is None else int(gps.fix_type),
                satellites=None if gps is None else int(gps.satellites_visible),
                autopilot_rejected=self.link.rejected_messages if self.link.signing_key else None,
                shore=None if self.bus is None else self.bus.shore_present > 0,
            ),
            current_task=self.task.task_id if self.task else None,
            queue_length=self.store.queue_length(),
            samples_taken=self.samples_taken,
            loop=self.timer.stats(),
            clocks=[ClockHealth(**c) for c in self.link.clocks.health()],
            waiting_for=self.waits.text,
            pump=self.pump.status(),
        )

    def _publish(self, t: float) -> None:
        if self.bus is None:
            return
        self._publish_delta()
        slack = 0.5 / self.cfg.loop.rate_hz  # a tick a hair early still counts
        if t >= self._next_pose - slack:
            self._next_pose = max(self._next_pose + 1.0 / self.cfg.loop.pose_hz, t - slack)
            pose = self._pose()
            if pose is not None:
                self.bus.publish_pose(PoseMsg(vessel_id=self.cfg.vessel_id, **pose.model_dump()))
        if t >= self._next_status - slack:
            self._next_status = max(self._next_status + 1.0 / self.cfg.loop.status_hz, t - slack)
            self.bus.publish_status(self.status())

    def _publish_path(self, route: Route, reason: str) -> None:
        if self.bus is None:
            return
        lat, lon = self.frame.to_geodetic(route.waypoints[:, 0], route.waypoints[:, 1])
        wps = [
            Waypoint(lat=float(a), lon=float(o), x=float(x), y=float(y))
            for a, o, (x, y) in zip(lat, lon, route.waypoints, strict=True)
        ]
        self.bus.publish_path(
            PathMsg(
                vessel_id=self.cfg.vessel_id,
                task_id=self.task.task_id if self.task else None,
                reason=reason,
                planner=route.planner,
                planner_reason=route.reason,
                counts=route.counts,
                planning_ms=route.planning_time_s * 1000,
                length_m=route.length_m,
                waypoints=wps,
            )
        )

    # --- planning (one job at a time in the planner's thread) -------------------------------
    @property
    def _planning(self) -> bool:
        return self._job is not None and not self._job.done()

    def _submit(self, route: Route | None, fn, *args) -> None:
        """Run `fn(*args)` in the planner's thread; `route`: the route an update works on."""
        self._unplanned = []  # the snapshot in `args` holds them
        self._job_route = route
        self._job_started = self.now()
        self._job_held = False
        self._job = self._loop.run_in_executor(self._planner, fn, *args)

    def _drop_job(self) -> None:
        """Forget the running job (its result is never looked at) and the route's changes."""
        self._job = self._job_route = None
        self._unplanned = []

    def _start_plan(self, reason: str) -> None:
        """A fresh plan from the boat to the task (state PLANNING); the loop takes it up."""
        if self.task is None or self._loop is None:
            return
        if self.mission.state != S.PLANNING:
            self.mission.transition(S.PLANNING, reason, self.task.task_id)
        self._plan_reason = reason
        pos = self.position
        if self._planning or pos is None or not self.ready_to_drive:
            # one job at a time, and only from a pose that is current (after a link outage
            # the estimate is stale until the autopilot's fixes are in): PLANNING retries
            return
        goal = self.frame.to_enu(self.task.lat, self.task.lon)
        self._submit(None, self.router.plan, self.known.copy(), pos, goal)

    def _start_update(self) -> None:
        """Hand the planner the cells changed since the route's map, and where the boat is now
        (Fig. 2: it keeps, repairs or re-plans the route)."""
        route, pos = self.route, self.position
        if route is None or pos is None or self._planning or self.follower is None:
            return
        if not self.ready_to_drive:
            return
        if self._unplanned:
            cells = np.unique(np.concatenate(self._unplanned), axis=0)
            known = self.known.copy()  # the planner never sees the grid the loop writes
        elif route.pending:  # an obstruction ahead, not yet within reach: look again from here
            cells, known = np.empty((0, 2), dtype=np.intp), route.grid
        else:
            return
        leg = self.follower.index - 1
        self._submit(route, self.router.update, known, pos, route, cells, leg)

    def _take_job(self) -> None:
        """Adopt the planner's finished job, stop the boat while a slow one runs."""
        fut = self._job
        if fut is None:
            return
        if not fut.done():
            pos = self.position
            slow = self.now() - self._job_started > PLAN_HOLD_AFTER_S
            if slow and not self._job_held and pos is not None:
                self.link.goto(*self.frame.to_geodetic(*pos))  # stop here until it is in
                self._job_held = True
            return
        route_before = self._job_route
        self._job = self._job_route = None
        try:
            result = fut.result()
        except NoRoute as exc:
            if self.task is not None and self.mission.state in (S.PLANNING, S.TRANSIT):
                self.event("plan_failed", str(exc), severity="warning", task_id=self.task.task_id)
                self._fail_task(str(exc))
            elif self.mission.state == S.RETURNING:
                self.event("plan_failed", f"no way home: {exc}", severity="error")
                self._run_action(self.link.set_mode("LOITER"), "LOITER")
                self.mission.fault(f"no way home: {exc}")
            return
        if route_before is None and self.mission.state == S.RETURNING:  # the way home
            self._adopt(result, "rtl", "planned")
            return
        if route_before is None:  # a plan
            if self.mission.state != S.PLANNING or self.task is None:
                return
            first = self._plan_reason == "task_start"
            self._adopt(result, self._plan_reason, "planned" if first else "replan")
            self.mission.transition(S.TRANSIT, self._plan_reason, self.task.task_id)
            return
        route, replanned = result
        if route_before is not self.route or self.mission.state not in (S.TRANSIT, S.RETURNING):
            return  # the route was replaced, or the boat stopped following it, meanwhile
        if replanned:
            self._adopt(route, "map_changed", "replan")
        else:  # still good: keep following it, against the refreshed map
            self.route = route
            self.follower.is_clear = route.is_clear

    def _adopt(self, route: Route, reason: str, kind: str) -> None:
        self.timer.planned(route.planning_time_s)
        self._progress = (math.inf, None)
        self.route = route
        r = self.cfg.mission.capture_radius_m
        self.follower = PathFollower(route.waypoints, r, LOOKAHEAD_CAPTURES * r, route.is_clear)
        self._publish_path(route, reason)
        self.event(
            kind,
            f"{route.planner} {route.reason}: {route.length_m:.0f} m "
            f"in {route.planning_time_s * 1000:.0f} ms",
            task_id=self.task.task_id if self.task else None,
            reason=reason,
            planner=route.planner,
            planner_reason=route.reason,
            waypoints=len(route.waypoints),
            **route.counts,
        )

    # --- actions on the autopilot (awaited off the tick) -----------------------------------
    def _run_action(self, coro, what: str) -> None:
        async def wrapped():
            try:
                await coro
                self._action_failures = 0
            except (CommandError, PumpFailed) as exc:
                self._action_failures += 1
                self._retry_at = time.monotonic() + min(2.0 * self._action_failures, 10.0)
                self.event("command_refused", f"{what}: {exc}", severity="warning")
            except (TimeoutError, asyncio.TimeoutError):
                self._retry_at = time.monotonic() + 2.0
                self.event("command_refused", f"{what}: timed out", severity="warning")

        self._action = asyncio.ensure_future(wrapped())

    @property
    def _busy(self) -> bool:
        return self._action is not None and not self._action.done()

    async def _prepare(self) -> None:
        """GUIDED, armed, cruise speed: ready to drive."""
        if self.link.mode != "GUIDED":
            await self.link.set_mode("GUIDED")
        if not self.link.armed:
            await self.link.wait_ekf_position(timeout=60.0)
            await self.link.arm()
        with contextlib.suppress(CommandError):
            await self.link.set_speed(self.cfg.mission.cruise_speed_m_s)

    async def _store(self, fn, *args, **kwargs):
        assert self._loop is not None
        return await self._loop.run_in_executor(None, lambda: fn(*args, **kwargs))

    # --- the mission step ------------------------------------------------------------------
    def _step(self) -> None:
        state = self.mission.state
        if state == S.PAUSED or self._busy or time.monotonic() < self._retry_at:
            return
        if state == S.IDLE:
            self._maybe_start_task()
        elif state == S.PLANNING:
            self._take_job()
            if self._job is None and self.mission.state == S.PLANNING:
                self._start_plan(self._plan_reason or "resume")
        elif state == S.TRANSIT:
            self._take_job()
            if self.mission.state == S.TRANSIT:
                self._start_update()
                self._transit()
        elif state == S.STATION_KEEPING:
            self._station_keep()
        elif state == S.SAMPLING:
            self._sampling()
        elif state == S.RETURNING:
            self._returning()

    @property
    def ready_to_drive(self) -> bool:
        """The pose is good enough to map and drive on: healthy filter, settled heading."""
        e = self.estimate
        return (
            e is not None
            and e.health == "ok"
            and e.covariance[2, 2] <= MAX_MAPPING_HEADING_VAR
            and self.link.connected
        )

    def _maybe_start_task(self) -> None:
        if self.halted or not self.ready_to_drive:
            return
        task = self.store.next_task()
        if task is None:
            return

        async def start():
            await self._prepare()
            self.task = await self._store(self.store.mark_active, task.task_id)
            self.mission.transition(S.PLANNING, "task_start", task.task_id)
            self._start_plan("task_start")

        self._run_action(start(), f"start task {task.task_id}")

    def _transit(self) -> None:
        pos = self.position
        if pos is None or self.follower is None:
            return
        if not (self.link.armed and self.link.mode == "GUIDED"):
            # e.g. the autopilot rebooted during a link loss, or a pilot took over
            self._run_action(self._prepare(), "GUIDED and armed")
            return
        g = self.follower.update(*pos)
        if self._no_progress(g.distance_to_goal) or self.mission.state != S.TRANSIT:
            return
        if self._job_held and self._planning:
            return  # stopped until the planner's answer is in
        if g.arrived:
            self._hold_since = self.now()
            self.mission.transition(S.STATION_KEEPING, "arrived", self.task.task_id)
            self._run_action(self.link.set_mode("LOITER"), "station keeping (LOITER)")
            return
        if self._turning_back(g.target):
            self.link.goto(*self.frame.to_geodetic(*pos))  # brake first, then turn slowly
            return
        self.link.goto(*self.frame.to_geodetic(*g.target))

    def _turning_back(self, target: tuple[float, float]) -> bool:
        """True when the carrot lies more than TURN_BACK off the bow and the boat is moving:
        a boat that turns round at speed sweeps a wide arc (a re-planned route that starts
        behind it, an overshot corner), so it stops first and turns round slowly."""
        e = self.estimate
        if e is None or e.speed <= BRAKE_BELOW_M_S:
            return False
        bearing = math.atan2(target[0] - e.x, target[1] - e.y)  # compass, like e.heading
        return abs(math.remainder(bearing - e.heading, 2 * math.pi)) > TURN_BACK

    def _no_progress(self, to_goal: float) -> bool:
        """Re-plan when the boat has not come 1 m closer for STUCK_S (against something the
        sensor does not see, or a current it cannot beat); fail the task after STUCK_TRIES."""
        now = self.now()
        best, since = self._progress
        if to_goal < best - 1.0 or since is None:
            self._progress = (to_goal, now)
            return False
        if now - since < STUCK_S:
            return False
        self._stuck += 1
        self.event("no_progress", f"{to_goal:.0f} m to go, no closer for {STUCK_S:.0f} s",
                   severity="warning", task_id=self.task.task_id)  # fmt: skip
        if self._stuck >= STUCK_TRIES:
            self._fail_task(f"no progress after {STUCK_TRIES} re-plans")
        else:
            self._start_plan("no_progress")
        return True

    def _distance_to_task(self) -> float:
        goal = self.frame.to_enu(self.task.lat, self.task.lon)
        pos = self.position
        return math.inf if pos is None else math.hypot(pos[0] - goal[0], pos[1] - goal[1])

    def _station_keep(self) -> None:
        r = self.cfg.mission.capture_radius_m
        if self._distance_to_task() > DRIFT_CAPTURES * r:
            self.event("drifted", "left the point while holding", task_id=self.task.task_id)
            self._run_action(self.link.set_mode("GUIDED"), "GUIDED")
            self.mission.transition(S.TRANSIT, "drifted off the point", self.task.task_id)
            return
        hold = self.task.hold_s if self.task.hold_s is not None else self.cfg.mission.hold_still_s
        if self._hold_since is None:
            self._hold_since = self.now()
        if self.now() - self._hold_since < hold:
            return
        e = self.estimate
        task = self.task

        async def begin():
            # a sample exists only once the pump is known to run (usvd.pump)
            try:
                how = await self.pump.switch(True)
            except PumpFailed as exc:
                self._pump_failed(task.task_id, exc)
                return
            if self.task is not task or self.mission.state != S.STATION_KEEPING:
                await self.pump.switch(False)  # cancelled or paused meanwhile
                return
            here = self.estimate or e
            self._sample_id = await self._store(
                self.store.begin_sample,
                task.task_id,
                lat=here.lat,
                lon=here.lon,
                x=here.x,
                y=here.y,
                cov=here.covariance[:2, :2],
                depth_m=task.depth_m,
                started=time.time(),
                confirmed_by=how,
            )
            self._pump_since = self.now()
            self.mission.transition(S.SAMPLING, f"held still, pump on ({how})", task.task_id)

        self._run_action(begin(), "start pump")

    def _pump_failed(self, task_id: str, exc: PumpFailed) -> None:
        """A pump start that failed ends the attempt with an event naming the autopilot's
        answer; after `mission.pump_attempts` of them the task fails with it."""
        last_task, n = self._pump_failures
        n = n + 1 if last_task == task_id else 1
        self._pump_failures = (task_id, n)
        limit = self.cfg.mission.pump_attempts
        self.event("pump_failed", f"pump start {n}/{limit}: {exc}", severity="warning",
                   task_id=task_id, relay=exc.relay, answer=exc.answer, attempt=n)  # fmt: skip
        if exc.answer.startswith("accepted"):  # the relay may be on: switch it off
            self._run_action(self.link.set_relay(exc.relay, False), "pump off")
        if n >= limit:
            self._fail_task(f"pump did not start in {n} attempts: {exc}")
        else:
            self._retry_at = time.monotonic() + PUMP_RETRY_S

    def _sampling(self) -> None:
        pump = self.task.pump_s if self.task.pump_s is not None else self.cfg.mission.pump_s
        if self._pump_since is None or self.now() - self._pump_since < pump:
            return
        task, sample_id = self.task, self._sample_id
        e = self.estimate

        async def finish():
            await self.pump.switch(False)
            await self._store(
                self.store.finish_sample,
                sample_id,
                ok=True,
                pump_result=f"relay {self.cfg.mission.pump_relay} on for {pump:.0f} s",
                ended=time.time(),
            )
            self.samples_taken += 1
            err = self._distance_to_task()
            self.event(
                "sample_taken",
                f"sample {sample_id} at {err:.1f} m from the point",
                task_id=task.task_id,
                sample_id=sample_id,
                lat=e.lat,
                lon=e.lon,
                error_m=err,
            )
            self._end_task("sample taken")

        self._run_action(finish(), "stop pump")

    def _end_task(self, reason: str) -> None:
        self.task = None
        self._stuck = 0
        self.route = self.follower = None
        self._drop_job()
        self._hold_since = self._pump_since = self._sample_id = None
        self.mission.transition(S.IDLE, reason)
        if self.link.mode != "GUIDED":
            self._run_action(self.link.set_mode("GUIDED"), "GUIDED")

    def _fail_task(self, reason: str) -> None:
        task = self.task
        self.event("task_failed", reason, severity="warning", task_id=task.task_id)
        with contextlib.suppress(StoreError):
            self.store.mark_failed(task.task_id, reason)
        self._end_task(f"task {task.task_id} failed: {reason}")

    def _returning(self) -> None:
        """Drive home on a planned route, kept up to date like a task's; LOITER there.

        rtl puts the autopilot in RTL at once, and this takes over in GUIDED as soon as the
        route is planned: Rover's RTL (and the simulator's) drives a straight line home,
        through any island in the way.
        """
        pos, home = self.position, self._home
        if pos is None or home is None:
            return
        if math.hypot(pos[0] - home[0], pos[1] - home[1]) <= self.cfg.mission.capture_radius_m * 2:
            self.route = self.follower = None
            self._drop_job()
            self._run_action(self.link.set_mode("LOITER"), "keep station at home (LOITER)")
            self.mission.transition(S.IDLE, "home")
            return
        self._take_job()
        if self.mission.state != S.RETURNING:
            return  # no way home: fault
        if self.follower is None:
            if self._job is None and self.ready_to_drive:
                self._submit(None, self.router.plan, self.known.copy(), pos, home)
            return
        if not (self.link.armed and self.link.mode == "GUIDED"):
            self._run_action(self._prepare(), "GUIDED and armed")
            return
        self._start_update()
        if self._job_held and self._planning:
            return  # stopped until the planner's answer is in
        g = self.follower.update(*pos)
        if self._turning_back(g.target):
            self.link.goto(*self.frame.to_geodetic(*pos))
            return
        self.link.goto(*self.frame.to_geodetic(*g.target))

    # --- failsafes ----------------------------------------------------------------------------
    def _on_link(self, up: bool) -> None:
        if not up:
            action = self.cfg.failsafe.on_autopilot_link_loss
            self.event("autopilot_link", f"autopilot heartbeat lost: {action}", severity="warning")
            self._failsafe("autopilot_link", action, "autopilot link lost")
            return
        self.event("autopilot_link", "autopilot heartbeat back")
        first, self._first_link = self._first_link, False
        if first and self.link.armed and self.link.mode == "GUIDED":
            # still driving to a target of a previous run (a crash and restart): keep station
            # until the pose, the map and the plan are ours again
            self._run_action(self.link.set_mode("LOITER"), "stop a previous run's drive")
        if self._mode_on_link is not None:
            mode, self._mode_on_link = self._mode_on_link, None
            self._run_action(self.link.set_mode(mode), f"failsafe {mode}")
        self._failsafe_cleared("autopilot_link", "autopilot link back")

    def _check_failsafes(self) -> None:
        """GPS fix and shore contact timeouts (`[failsafe]`), once per tick."""
        f = self.cfg.failsafe
        if self.link.connected:
            change = self.gps.check(self.now())
            if change == "lost":
                why = f"no GPS fix for {f.gps_lost_timeout_s:g} s"
                self._failsafe("gps", f.on_gps_lost, why)
            elif change == "back":
                self._failsafe_cleared("gps", "GPS fix back")
        if self.bus is not None:
            t = time.monotonic()
            if self.bus.shore_present:
                self.shore.seen(t)
            change = self.shore.check(t)
            if change == "lost":
                why = f"no shore contact for {f.shore_link_timeout_s:g} s"
                self._failsafe("shore_link", f.on_shore_link_loss, why)
            elif change == "back":
                self._failsafe_cleared("shore_link", "shore contact back")
        self._check_autopilot_mode()

    def _check_autopilot_mode(self) -> None:
        """The autopilot changing its mode by itself (`usvd.control.takeover`): say so, and stop
        driving; after its EKF failsafe go on once the EKF has a position, else on resume."""
        link = self.link
        requested_at = link.mode_requests.get(link.mode)
        change = self.modes.update(link.mode, requested_at, link.connected, time.monotonic())
        if change is None:
            if self._paused_by == "autopilot_ekf" and link.ekf_ok:
                self._failsafe_cleared("autopilot_ekf", "autopilot EKF has a position again")
            return
        previous, mode = change.previous, change.mode
        why = "; ".join(warnings_since(link.statustexts, change.since))
        self.event(
            "autopilot_mode",
            f"autopilot switched itself {previous} -> {mode}" + (f" ({why})" if why else ""),
            severity="warning",
            previous=previous,
            mode=mode,
            ekf_position=link.ekf_ok,
        )
        if self.mission.state in (S.IDLE, S.PAUSED, S.FAULT):
            return
        self.mission.pause(f"autopilot switched itself to {mode}")
        self._paused_by = None if link.ekf_ok else "autopilot_ekf"

    def _failsafe(self, source: str, action: str, why: str) -> None:
        """Do what `failsafe.on_<source>` says, with an event: continue; pause (LOITER, resumes
        when the cause clears); hold (HOLD, until the shore says resume); rtl; abort."""
        self.event("failsafe", f"{why}: {action}", severity="warning", source=source, action=action)
        state = self.mission.state
        if action == "continue" or state == S.FAULT:
            return
        if action in ("pause", "hold"):
            if state == S.PAUSED:
                return
            self.mission.pause(why)
            self._paused_by = source if action == "pause" else None
            if action == "pause" and not self.link.connected:
                return  # the autopilot's own failsafe acts meanwhile; resume when it is back
            self._failsafe_mode("LOITER" if action == "pause" else "HOLD")
            return
        self._requeue_current(why)
        self.halted = True  # start no task until the shore says resume
        if self.mission.state == S.PAUSED:
            self.mission.resume(why)
        if action == "rtl":
            if self.mission.state != S.RETURNING:
                self.mission.transition(S.RETURNING, why)
            self._failsafe_mode("RTL")
        else:  # abort
            if self.mission.state != S.IDLE:
                self.mission.transition(S.IDLE, why)
            self._failsafe_mode("HOLD")

    def _failsafe_mode(self, mode: str) -> None:
        """Switch the autopilot to `mode` now, or as soon as the link is back."""
        if self.link.connected:
            self._run_action(self.link.set_mode(mode), f"failsafe {mode}")
        else:
            self._mode_on_link = mode

    def _failsafe_cleared(self, source: str, why: str) -> None:
        """The cause went away: resume the mission if that failsafe paused it."""
        if source != "autopilot_link":
            self.event("failsafe", why, source=source, action="cleared")
        if self._paused_by == source and self.mission.state == S.PAUSED:
            self._paused_by = None
            self._resume(why)

    def _resume(self, reason: str) -> None:
        state = self.mission.resume(reason).state
        if state in (S.TRANSIT, S.PLANNING):
            self._drop_job()
            self._run_action(self._prepare(), "GUIDED")
            self._start_plan("resume")
        elif state == S.STATION_KEEPING:
            self._hold_since = self.now()
            self._run_action(self.link.set_mode("LOITER"), "LOITER")
        elif state == S.RETURNING:
            self.route = self.follower = None  # plan home again from here
            self._drop_job()
            self._run_action(self.link.set_mode("RTL"), "RTL")

    # --- shore commands (on the loop) -------------------------------------------------------
    def _check_point(self, lat: float, lon: float) -> None:
        """Reject a sampling point that is off the chart, on land, or cannot be reached."""
        x, y = self.frame.to_enu(lat, lon)
        r, c = self.known.cell_of(x, y)
        h, w = self.known.shape
        if not (0 <= r < h and 0 <= c < w):
            raise CommandRejected(f"point ({lat:.6f}, {lon:.6f}) is off the chart")
        if self.known.cells[r, c] == OBSTACLE:
            raise CommandRejected(f"point ({lat:.6f}, {lon:.6f}) is on land or an obstacle")
        labels = self._water_labels()
        origin = self.position or self._home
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
        self._check_point(cmd.lat, cmd.lon)
        try:
            result = await self._store(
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
        self.event("task", f"task {task_id} {result.value}", task_id=task_id)
        return {"task_id": task_id, "result": result.value}

    async def sample_cancel(self, cmd: CancelCommand) -> dict:
        self.shore.seen(time.monotonic())
        task_id, reason = cmd.task_id, cmd.reason
        try:
            before = await self._store(self.store.cancel_task, task_id, reason or "cancelled")
        except StoreError as exc:
            raise CommandRejected(str(exc)) from None
        if self.task is not None and self.task.task_id == task_id:
            if self.mission.state == S.SAMPLING:
                self._run_action(self.link.set_relay(self.cfg.mission.pump_relay, False), "pump")
            self._drop_job()
            if self.mission.state == S.PAUSED:
                self.mission.resume("task cancelled")
            self._end_task(f"task {task_id} cancelled")
        self.event("task", f"task {task_id} cancelled", task_id=task_id)
        return {"task_id": task_id, "was": before.value}

    async def verb(self, verb: str, cmd: VerbCommand) -> dict:
        self.shore.seen(time.monotonic())
        why = cmd.reason or f"{verb} from shore"
        state = self.mission.state
        try:
            if verb in ("pause", "hold"):
                self.mission.pause(why)
                self._paused_by = None
                if self.link.connected:
                    await self.link.set_mode("LOITER" if verb == "pause" else "HOLD")
            elif verb == "resume":
                if state == S.PAUSED:
                    self._resume(why)
                elif self.halted:
                    pass
                else:
                    raise CommandRejected(f"nothing to resume in {state.value}")
                self.halted = False
            elif verb == "rtl":
                if state != S.PAUSED and not self.mission.can(S.RETURNING):
                    raise CommandRejected(f"cannot return home in {state.value}")
                await self.link.set_mode("RTL")
                self._requeue_current(why)
                self.halted = True
                if self.mission.state == S.PAUSED:
                    self.mission.resume(why)
                self.mission.transition(S.RETURNING, why)
            elif verb == "abort":
                self._requeue_current(why)
                self.halted = True
                if self.link.connected:
                    await self.link.set_mode("HOLD")
                if self.mission.state == S.PAUSED:
                    self.mission.resume(why)
                if self.mission.state != S.IDLE:
                    self.mission.transition(S.IDLE, why)
            else:
                raise CommandRejected(f"unknown command {verb!r}")
        except IllegalTransition as exc:
            raise CommandRejected(str(exc)) from None
        except CommandError as exc:
            raise CommandRejected(f"autopilot refused: {exc}") from None
        return {"state": self.mission.state.value}

    async def samples(self) -> dict:
        records = await self._store(self.store.samples)
        return {"samples": [dataclasses.asdict(r) for r in records]}

    async def tasks(self) -> dict:
        """rpc/tasks: every task in queue order (active first), with its status and note."""
        tasks = await self._store(self.store.tasks)
        return {"tasks": [{**dataclasses.asdict(t), "status": t.status.value} for t in tasks]}

    def _requeue_current(self, reason: str) -> None:
        task = self.task
        if task is None:
            return
        if self.mission.state == S.SAMPLING or self.mission.resume_to == S.SAMPLING:
            self._run_action(self.link.set_relay(self.cfg.mission.pump_relay, False), "pump")
        with contextlib.suppress(StoreError):
            self.store.requeue(task.task_id, reason)
        self.task = None
        self.route = self.follower = None
        self._drop_job()
        self._hold_since = self._pump_since = self._sample_id = None

    # --- main loop ---------------------------------------------------------------------------
    async def run(self, stop: asyncio.Event) -> None:
        self._loop = asyncio.get_running_loop()
        self._stop = stop
        # load the planner's compiled code before the loop ticks (a first call holds the GIL
        # for a while, seconds when numba compiles)
        if not await self._unless_stopped(in_daemon_thread(warm_up), stop, PLANNER):
            await self.close()
            return
        self.link.subscribe(self._on_mavlink)
        self.link.on_link(self._on_link)
        await self.link.start()
        self.bus = ShoreBus(
            self.cfg,
            BusHandlers(
                on_sample=self.sample_put,
                on_cancel=self.sample_cancel,
                on_command=self.verb,
                map_snapshot=self.map_snapshot,
                samples=self.samples,
                tasks=self.tasks,
            ),
        )
        if not await self._unless_stopped(self.bus.start(), stop):  # e.g. a vessel-id claim
            await self.close()
            return
        recovered = self.store.tasks(TaskStatus.QUEUED, TaskStatus.ACTIVE)
        if recovered:
            self.event("resumed_queue", f"{len(recovered)} tasks in the queue after start")
        self.event("map", self.restored.message, cells=self.restored.cells)
        # ready: serving the shore; what it still waits for (the autopilot, its EKF, ...)
        # is said in the log, the status and STATUS= (usvd.waits)
        self.notifier.ready("shore link up")
        self.shore.arm(time.monotonic())
        period = 1.0 / self.cfg.loop.rate_hz
        next_tick = time.monotonic()
        try:
            while not stop.is_set():
                t = time.monotonic()
                self.timer.tick(t)
                self._update_estimate()
                self._check_failsafes()
                self._watch_waits()
                self._step()
                self._publish(t)
                self.memory.flush(self._loop, t)
                self.notifier.watchdog()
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

    # --- start-up and what the daemon waits for -----------------------------------------------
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

    def _watch_waits(self) -> None:
        """Say what the daemon waits for (looked up once a second), and what is known of the
        pump relay."""
        t = time.monotonic()
        if t < self._next_wait_check:
            self.waits.update(self.waits.current)  # said again on time
            return
        self._next_wait_check = t + 1.0
        link = self.link
        ekf, gps = link.latest.get("EKF_STATUS_REPORT"), link.latest.get("GPS_RAW_INT")
        waiting = None
        if self.mission.state == S.IDLE and not self.halted and link.connected and link.ekf_ok:
            waiting = self.store.next_task()
        self.waits.update(
            blocker(
                url=link.url,
                connected=link.connected,
                ekf_ok=link.ekf_ok,
                ekf_flags=None if ekf is None else int(ekf.flags),
                gps_fix=None if gps is None else int(gps.fix_type),
                task_id=None if waiting is None else waiting.task_id,
                pose_ok=self.ready_to_drive,
                armed=link.armed,
                arm_text=next((x for _, _, x in reversed(link.statustexts) if "Arm" in x), None),
            )
        )
        said = self.pump.check(link.connected)
        if said is not None:
            fine, text = said
            self.event("pump_relay", text, severity="info" if fine else "warning",
                       relay=self.pump.relay, present=self.pump.present)  # fmt: skip

    def _wait_changed(self, text: str | None) -> None:
        self.notifier.status(f"waiting for {text}" if text else "running")

    async def close(self) -> None:
        if self._action is not None and not self._action.done():
            self._action.cancel()
        if self.bus is not None:
            await self.bus.close()
        await self.link.close()
        self._planner.shutdown(wait=False, cancel_futures=True)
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
    daemon = Daemon(cfg)
    try:
        await daemon.run(stop)
    except VesselIdClash as exc:  # raised before the mission starts
        await daemon.close()
        print(f"usvd run: {exc}", file=sys.stderr)
        return 3
    return 0
