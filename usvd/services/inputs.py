"""The input pipeline: MAVLink messages in, a pose estimate and map changes out.

Every message from the autopilot's reader thread comes here on the loop. Estimator inputs and
obstacle scans go through a short reorder buffer (GPS fixes are stamped when the fix was made,
a little before the IMU samples that arrive with them; each component's stamps are mapped onto
the autopilot's clock by its own clock, `usvd.clocks`) into the pose filter in timestamp order;
a scan is mapped with the pose at its own time, cut to the configured sensor.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np

from usvd.autopilot import AutopilotLink, RaySet
from usvd.config import Config
from usvd.control.failsafe import Outage
from usvd.estimation import FIX_3D, GpsFix
from usvd.estimation.feed import REORDER_S, Reorder
from usvd.estimation.filter import PoseFilter
from usvd.geo import LocalFrame
from usvd.grid import OBSTACLE, OccupancyGrid
from usvd.obstacles import ScanMapper
from usvd.scans import scan_rays

LINK_GAP_S = 1.0  # link time jumping this much between two messages: we saw nothing meanwhile
MAX_MAPPING_HEADING_VAR = math.radians(5.0) ** 2  # scans are mapped only with a settled heading
SECTOR_RAD = math.pi / 4  # DISTANCE_SENSOR orientations 0-7
AHEAD_SECTORS = (7, 0, 1)  # port bow, bow, starboard bow
FRESH_S = 1.5  # a sector reading older than this says nothing about now
HOLD_KEEP_S = 600.0  # what the autopilot's avoidance stopped the boat for stays mapped this long


def limit_rays(rays: RaySet, range_m: float, fov_deg: float) -> RaySet:
    """A scan cut to the configured sensor: nothing beyond `range_m` (a hit there counts as
    no hit), and, for the forward scanner's rays around the bow, nothing outside the
    `fov_deg` sector (proximity sectors and rangefinders look where they are mounted)."""
    ranges = rays.ranges
    if rays.forward and not rays.earth_frame and fov_deg < 360:
        ranges = np.where(np.abs(rays.angles) <= math.radians(fov_deg) / 2 + 1e-9, ranges, np.nan)
    return dataclasses.replace(rays, ranges=ranges, max_range=min(rays.max_range, range_m))


def merged_rounds(inputs: list, sectors: dict[int, tuple[float, RaySet]]) -> list:
    """`inputs` ((time, measurement or scan), in time order) with each run of DISTANCE_SENSOR
    scans of one time and one kind (a proximity sensor's round of eight sectors) merged into
    one scan: the mapper's cost is mostly per call, so a round costs about one sector's.
    Each sector's scan is also kept in `sectors` (by orientation) for `map_ahead`."""
    out: list = []
    for t, m in inputs:
        if isinstance(m, RaySet) and not m.forward:
            sectors[round(float(np.median(m.angles)) / SECTOR_RAD) % 8] = (t, m)
            prev = out[-1][1] if out else None
            if (
                isinstance(prev, RaySet)
                and not prev.forward
                and out[-1][0] == t
                and _same_kind(prev, m)
            ):
                out[-1] = (
                    t,
                    dataclasses.replace(
                        prev,
                        angles=np.concatenate((prev.angles, m.angles)),
                        ranges=np.concatenate((prev.ranges, m.ranges)),
                        arc=None
                        if prev.arc is None or m.arc is None
                        else np.concatenate((prev.arc, m.arc)),
                    ),
                )
                continue
        out.append((t, m))
    return out


def _same_kind(a: RaySet, b: RaySet) -> bool:
    return (a.min_range, a.max_range, a.beam_rad, a.range_sigma, a.earth_frame) == (
        b.min_range,
        b.max_range,
        b.beam_rad,
        b.range_sigma,
        b.earth_frame,
    )


class InputPipeline:
    """Messages to the filter and the map; the estimate, the position and home.

    `gps`: the GPS outage timer (fixes are reported to it); `event(kind, message, **kw)`: says
    what happened (autopilot warnings, estimator re-anchors)."""

    def __init__(
        self,
        cfg: Config,
        frame: LocalFrame,
        link: AutopilotLink,
        known: OccupancyGrid,
        mapper: ScanMapper,
        gps: Outage,
        event: Callable[..., None],
    ) -> None:
        self.cfg, self.frame, self.link = cfg, frame, link
        self.known, self.mapper, self.gps, self.event = known, mapper, gps, event
        self.filter = PoseFilter(frame)
        self.estimate = None
        self.home: tuple[float, float] | None = None
        self._inputs: Reorder = Reorder()  # measurements and scans awaiting the reorder window
        self._link_seen = 0.0
        self._sectors: dict[int, tuple[float, RaySet]] = {}  # latest DISTANCE_SENSOR per sector
        self._insisted: list[np.ndarray] = []  # cells map_ahead changed, for the next update
        self._held_at: float | None = None  # when map_ahead last held cells
        self._held_range_m = 0.0  # ... and how far it looked

    def now(self) -> float:
        """Mission clock: the autopilot's time (stops while the link is down)."""
        return self.link.clock.now()

    def on_mavlink(self, msg) -> None:
        """One message from the autopilot (on the loop)."""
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
            self.home = self.frame.to_enu(msg.latitude * 1e-7, msg.longitude * 1e-7)
        elif mtype == "STATUSTEXT" and msg.severity <= 4:  # warning and worse
            text = msg.text if isinstance(msg.text, str) else msg.text.decode(errors="replace")
            self.event("autopilot", text.rstrip("\x00"), severity="warning")

    def _feed(self) -> list[np.ndarray]:
        """Feed inputs older than the reorder window in timestamp order: measurements to the
        filter, scans to the map with the pose at the scan's own time. Returns changed cells."""
        changed = []
        for t, m in merged_rounds(self._inputs.pop_until(self.now() - REORDER_S), self._sectors):
            if isinstance(m, RaySet):
                cells = self.map_scan(self._cut(m), t)
                if len(cells):
                    changed.append(cells)
                continue
            verdict = self.filter.update(m)
            if isinstance(m, GpsFix) and self.home is None and verdict.accepted:
                self.home = self.frame.to_enu(m.lat, m.lon)
            if verdict.event in ("reanchor", "clock_reset"):
                self.event("estimator", f"{verdict.kind}: {verdict.event}", severity="warning")
        return changed

    def _cut(self, rays: RaySet) -> RaySet:
        """The scan cut to the configured sensor: the forward scanner's range and field of
        view, or the range DISTANCE_SENSOR scans are mapped to; since the autopilot's
        avoidance held the boat (for HOLD_KEEP_S), at least as far as `map_ahead` looked:
        the avoidance acts on the proximity there, so the route must keep clear of what it
        sees (else each hold maps a few cells of a long wall and the next route runs into
        the wall beside them: 5 holds, then no progress, on the notch of an e2e fence)."""
        s = self.cfg.sensor
        if rays.forward:
            return limit_rays(rays, s.range_m, s.fov_deg)
        held = self._held_range_m if self._held_at is not None else 0.0
        return limit_rays(rays, max(s.distance_sensor_range_m, held), s.fov_deg)

    def map_ahead(self, within_m: float) -> float | None:
        """Map what the DISTANCE_SENSOR sectors (the autopilot's proximity) see within
        `within_m` now as obstacles at once, held for HOLD_KEEP_S whatever the scans say
        (`ScanMapper.hold`), and however short the range scans are otherwise mapped to
        (`sensor.distance_sensor_range_m`): the autopilot's avoidance stopped the boat for
        it, which no stray reading does. Returns the nearest such distance off the bow
        (AHEAD_SECTORS); None when those see nothing there (nothing is mapped then), or when
        it was all on the map as obstacles already: a re-plan would give the route the boat
        has (its cells stay held all the same)."""
        now, nearest, seen = self.now(), None, []
        for sector, (t, rays) in self._sectors.items():
            d = rays.ranges[np.isfinite(rays.ranges)]
            if now - t > FRESH_S + REORDER_S or not len(d) or d.min() > within_m:
                continue
            seen.append((t, rays))
            if sector in AHEAD_SECTORS:
                nearest = float(d.min()) if nearest is None else min(nearest, float(d.min()))
        if nearest is None:
            return None
        new = 0
        for t, rays in seen:
            pose = self._mapping_pose(t)
            if pose is not None:
                cut = limit_rays(rays, within_m, 360.0)
                changed = self.mapper.hold(self.known, cut, *pose)
                self._insisted.append(changed)
                new += int(np.count_nonzero(self.known.cells[tuple(changed.T)] == OBSTACLE))
        self._held_at, self._held_range_m = now, within_m
        return nearest if new else None

    def map_scan(self, rays: RaySet, t: float) -> np.ndarray:
        """Apply one scan with the pose the filter gives for its time (not the pose now: at
        a turn the boat swings tens of degrees within a second)."""
        pose = self._mapping_pose(t)
        if pose is None:
            return np.empty((0, 2), dtype=np.intp)
        return self.mapper.apply(self.known, rays, *pose)

    def _mapping_pose(self, t: float) -> tuple[float, float, float] | None:
        """(x, y, ENU yaw) at time `t`, only from a healthy pose: a dead-reckoned one (no GPS)
        would write obstacles into the wrong cells, and the learned map is kept across
        restarts; nor with an unsettled heading (rays would land in the wrong cells)."""
        f = self.filter
        if f.time is None or not f.anchored:
            return None
        e = f.estimate(max(t, f.time))
        if e.health != "ok" or e.covariance[2, 2] > MAX_MAPPING_HEADING_VAR:
            return None
        return e.x, e.y, math.pi / 2 - e.heading

    def update(self) -> np.ndarray | None:
        """Feed what is due, refresh the estimate; the cells the scans changed (or None)."""
        changed = self._feed() + self._insisted
        self._insisted = []
        if self._held_at is not None and self.now() - self._held_at > HOLD_KEEP_S:
            changed.append(self.mapper.release(self.known))
            self._held_at = None
        f = self.filter
        if f.time is None or not f.anchored:
            self.estimate = None
        else:
            self.estimate = f.estimate(max(self.now(), f.time))
        if changed:
            return np.unique(np.concatenate(changed), axis=0)
        return None

    @property
    def position(self) -> tuple[float, float] | None:
        e = self.estimate
        if e is None or e.health == "lost":
            return None
        return (e.x, e.y)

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
