"""What the daemon publishes, and when: events, pose and status at their rates, the latest water
values at 1 Hz, map deltas, paths, the map snapshot; loop timing; what the daemon waits for
(`usvd.waits`)."""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from collections import deque

import numpy as np

from usvd.autopilot import AutopilotLink
from usvd.bus import ShoreBus
from usvd.charts.chart import distance_off_m
from usvd.config import Config
from usvd.control.route import Route
from usvd.estimation import FIX_2D
from usvd.geo import LocalFrame
from usvd.grid import OBSTACLE, OccupancyGrid
from usvd.messages import (
    ClockHealth,
    InstrumentStatus,
    LinkHealth,
    LoopStats,
    MapDelta,
    MapSnapshot,
    PathMsg,
    Pose,
    PoseMsg,
    StatusMsg,
    WaterMsg,
    WaterValue,
    Waypoint,
)
from usvd.mission import MissionState, Transition
from usvd.pump import Pump
from usvd.waits import OffChart, WaitLog, blocker

log = logging.getLogger("usvd")

WATER_PERIOD_S = 1.0  # usv/<v>/water: the latest values once a second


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


def pose_of(e) -> Pose | None:
    """The estimate as the shore's `Pose` (compass degrees, standard deviations)."""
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


class Telemetry:
    """Events to the log and the shore; pose and status at their configured rates; the map's
    changed cells; paths. `bus` is None until the shore link is up (events are logged)."""

    def __init__(
        self,
        cfg: Config,
        frame: LocalFrame,
        chart: OccupancyGrid,
        known: OccupancyGrid,
        link: AutopilotLink,
        pump: Pump,
        waits: WaitLog,
    ) -> None:
        self.cfg, self.frame, self.chart, self.known = cfg, frame, chart, known
        self.link, self.pump, self.waits = link, pump, waits
        self.timer = LoopTimer(1.0 / cfg.loop.rate_hz)
        self.bus: ShoreBus | None = None
        self.fence = None  # usvd.services.fence.FenceService, once the daemon has one
        self.water = None  # usvd.services.water.WaterService, once the daemon has one
        self._next_water = 0.0
        self.storage = None  # usvd.services.storage.StorageWatch, once the daemon has one
        self._delta: list[np.ndarray] = []
        self._delta_base = known.version
        self._next_status = 0.0
        self._next_pose = 0.0
        self._next_wait_check = 0.0
        self._snapshot: MapSnapshot | None = None  # the last map query's answer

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

    def on_transition(self, t: Transition) -> None:
        fields = t.as_dict()
        del fields["task_id"]
        self.event(
            "state",
            f"{t.previous.value} -> {t.state.value}: {t.reason}",
            task_id=t.task_id,
            **fields,
        )

    # --- the map ------------------------------------------------------------------------------
    def map_changed(self, cells: np.ndarray) -> None:
        """Keep the changed cells for the next delta; say when the sensor found obstacles."""
        self._delta.append(cells)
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
        """The map queryable's answer, made once per map version (shore reads repeat)."""
        if self._snapshot is not None and self._snapshot.version == self.known.version:
            return self._snapshot
        self._snapshot = MapSnapshot.from_cells(
            self.known.cells,
            revealed=self.known.cells != self.chart.cells,
            vessel_id=self.cfg.vessel_id,
            version=self.known.version,
            resolution_m=self.known.resolution,
            origin_x_m=self.known.origin[0],
            origin_y_m=self.known.origin[1],
            datum_lat=self.frame.lat0,
            datum_lon=self.frame.lon0,
            fence=self.fence.fence.to_json() if self.fence and self.fence.fence.zones else None,
        )
        return self._snapshot

    # --- pose, status, path -------------------------------------------------------------------
    def status(self, helm, estimate) -> StatusMsg:
        """The status message: mission (`helm`: state, task, samples, bottles, battery), links,
        pose, loop."""
        link = self.link
        gps = link.latest.get("GPS_RAW_INT")
        age = link.heartbeat_age
        mission = helm.mission
        bottles, battery = helm.resources.status()
        return StatusMsg(
            vessel_id=self.cfg.vessel_id,
            mission_state=mission.state.value,
            resume_to=mission.resume_to.value if mission.resume_to else None,
            mode=link.mode,
            armed=link.armed,
            pose=pose_of(estimate),
            battery_v=battery.voltage_v,
            battery_pct=battery.remaining_pct,
            links=LinkHealth(
                autopilot=link.connected,
                autopilot_age_s=age if math.isfinite(age) else None,
                gps_fix=None if gps is None else int(gps.fix_type),
                satellites=None if gps is None else int(gps.satellites_visible),
                autopilot_rejected=link.rejected_messages if link.signing_key else None,
                shore=None if self.bus is None else self.bus.shore_present > 0,
                shore_reads_refused=None if self.bus is None else self.bus.reads_refused,
            ),
            current_task=helm.task.task_id if helm.task else None,
            queue_length=helm.store.queue_length(),
            samples_taken=helm.samples_taken,
            loop=self.timer.stats(),
            clocks=[ClockHealth(**c) for c in link.clocks.health()],
            waiting_for=self.waits.text,
            pump=self.pump.status(),
            bottles=bottles,
            battery=battery,
            instruments=[]
            if self.water is None
            else [InstrumentStatus(**s) for s in self.water.status(self.link.clock.now())],
            storage=self.storage.status() if self.storage is not None else None,
        )

    def publish(self, t: float, helm, estimate) -> None:
        """Once a tick: the map delta; pose and status when their periods are up."""
        if self.bus is None:
            return
        self._publish_delta()
        slack = 0.5 / self.cfg.loop.rate_hz  # a tick a hair early still counts
        if t >= self._next_pose - slack:
            self._next_pose = max(self._next_pose + 1.0 / self.cfg.loop.pose_hz, t - slack)
            pose = pose_of(estimate)
            if pose is not None:
                self.bus.publish_pose(PoseMsg(vessel_id=self.cfg.vessel_id, **pose.model_dump()))
        if t >= self._next_status - slack:
            self._next_status = max(self._next_status + 1.0 / self.cfg.loop.status_hz, t - slack)
            self.bus.publish_status(self.status(helm, estimate))
        if self.water is not None and t >= self._next_water - slack:
            self._next_water = max(self._next_water + WATER_PERIOD_S, t - slack)
            values = [WaterValue(**v) for v in self.water.values()]
            self.bus.publish_water(WaterMsg(vessel_id=self.cfg.vessel_id, values=values))

    def publish_path(self, route: Route, reason: str, task_id: str | None) -> None:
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
                task_id=task_id,
                reason=reason,
                planner=route.planner,
                planner_reason=route.reason,
                counts=route.counts,
                planning_ms=route.planning_time_s * 1000,
                length_m=route.length_m,
                waypoints=wps,
            )
        )

    # --- what the daemon waits for ------------------------------------------------------------
    def _off_chart(self, gps) -> OffChart | None:
        """How far off the chart the autopilot's GPS fix (GPS_RAW_INT) puts the boat, if it
        does (a datum or chart for another lake)."""
        if gps is None or gps.fix_type < FIX_2D or (gps.lat == 0 and gps.lon == 0):
            return None
        lat, lon = gps.lat * 1e-7, gps.lon * 1e-7
        d = distance_off_m(self.chart, self.frame, lat, lon)
        if d <= 0:
            return None
        chart = self.cfg.chart.file or "open water"
        return OffChart(d, lat, lon, chart, (self.frame.lat0, self.frame.lon0))

    def say_waits(self, helm, ready_to_drive: bool) -> None:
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
        idle = helm.mission.state in (MissionState.IDLE, MissionState.HOME) and not helm.halted
        if idle and link.connected and link.ekf_ok:
            waiting = helm.store.next_task()
        before = self.waits.current
        off_chart = self._off_chart(gps)
        self.waits.update(
            blocker(
                url=link.url,
                connected=link.connected,
                ekf_ok=link.ekf_ok,
                ekf_flags=None if ekf is None else int(ekf.flags),
                gps_fix=None if gps is None else int(gps.fix_type),
                task_id=None if waiting is None else waiting.task_id,
                pose_ok=ready_to_drive,
                armed=link.armed,
                arm_text=next((x for _, _, x in reversed(link.statustexts) if "Arm" in x), None),
                off_chart=off_chart,
            )
        )
        if off_chart is not None and (before is None or before.key != "off_chart"):
            self.event(
                "off_chart", off_chart.text, severity="error",
                distance_m=round(off_chart.distance_m, 1), lat=off_chart.lat, lon=off_chart.lon,
                keys=["chart.datum_lat", "chart.datum_lon", "chart.file"],
            )  # fmt: skip
        said = self.pump.check(link.connected)
        if said is not None:
            fine, text = said
            self.event("pump_relay", text, severity="info" if fine else "warning",
                       relay=self.pump.relay, present=self.pump.present)  # fmt: skip
