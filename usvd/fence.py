"""The autopilot's geofence: where the operator says the boat may go, as ArduPilot stores it.

ArduPilot keeps the fence as mission items of mission_type FENCE (`MissionItemProtocol_Fence`):
MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION (5001) / _EXCLUSION (5002), one item per vertex,
param1 the polygon's vertex count (consecutive items of one polygon); CIRCLE_INCLUSION (5003) /
_EXCLUSION (5004), param1 the radius in metres; RETURN_POINT (5000) is not a zone. x / y are
latitude / longitude in 1e-7 degrees. The vehicle must be inside every inclusion zone and
outside every exclusion zone (AC_PolyFence_loader).

`Fence` is that list read into zones; `allowed(frame)` is the water it leaves the boat in local
metres (shapely); `no_go(grid)` the grid cells the boat may not enter (every cell the outside
touches, `usvd.polygons.touched`); `contains` answers for one point. QGroundControl `.plan`
files (`geoFence.polygons[]` / `geoFence.circles[]`) load with `Fence.from_plan`, the format the
simulator's `--fence FILE` takes.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from shapely.geometry import Point, Polygon, box
from shapely.geometry.base import BaseGeometry
from shapely.ops import unary_union

from usvd.geo import LocalFrame
from usvd.grid import OccupancyGrid
from usvd.polygons import touched

RETURN_POINT = 5000
POLYGON_INCLUSION, POLYGON_EXCLUSION = 5001, 5002
CIRCLE_INCLUSION, CIRCLE_EXCLUSION = 5003, 5004
FENCE_COMMANDS = (
    RETURN_POINT,
    POLYGON_INCLUSION,
    POLYGON_EXCLUSION,
    CIRCLE_INCLUSION,
    CIRCLE_EXCLUSION,
)
CIRCLE_SEGMENTS = 16  # shapely quad_segs: a circle drawn with 64 sides


class FenceError(ValueError):
    """A fence that cannot be read: the message says which item and why."""


@dataclass(frozen=True)
class FenceItem:
    """One MISSION_ITEM_INT of mission_type FENCE (degrees, param1 as ArduPilot sends it)."""

    command: int
    lat: float
    lon: float
    param1: float = 0.0


@dataclass(frozen=True)
class Zone:
    """An inclusion or exclusion zone: a polygon ((lat, lon) vertices) or a circle."""

    inclusion: bool
    vertices: tuple[tuple[float, float], ...] = ()
    center: tuple[float, float] | None = None
    radius_m: float = 0.0

    def shape(self, frame: LocalFrame) -> BaseGeometry:
        """The zone in local metres around the frame's datum."""
        if self.center is not None:
            x, y = frame.to_enu(*self.center)
            return Point(x, y).buffer(self.radius_m, quad_segs=CIRCLE_SEGMENTS)
        lat, lon = np.array(self.vertices).T
        x, y = frame.to_enu(lat, lon)
        return Polygon(np.column_stack((x, y))).buffer(0)  # a self-touching ring made valid

    def to_json(self) -> dict:
        if self.center is not None:
            return {
                "inclusion": self.inclusion,
                "circle": {"center": list(self.center), "radius": self.radius_m},
            }
        return {"inclusion": self.inclusion, "polygon": [list(v) for v in self.vertices]}


@dataclass(frozen=True)
class Fence:
    """The zones of a geofence (empty: no fence)."""

    zones: tuple[Zone, ...] = ()

    # --- from and to the mission protocol ------------------------------------------------------
    @classmethod
    def from_items(cls, items: list[FenceItem]) -> Fence:
        """The zones of ArduPilot's fence items, in order; FenceError names a bad item."""
        zones: list[Zone] = []
        i = 0
        while i < len(items):
            it = items[i]
            if it.command not in FENCE_COMMANDS:
                raise FenceError(f"fence item {i}: command {it.command} is not a fence item")
            if not (
                math.isfinite(it.lat)
                and math.isfinite(it.lon)
                and abs(it.lat) <= 90
                and abs(it.lon) <= 180
            ):
                raise FenceError(f"fence item {i}: position ({it.lat}, {it.lon}) is not on Earth")
            if it.command == RETURN_POINT:
                i += 1
                continue
            if it.command in (CIRCLE_INCLUSION, CIRCLE_EXCLUSION):
                if not (math.isfinite(it.param1) and it.param1 > 0):
                    raise FenceError(f"fence item {i}: circle radius {it.param1} m")
                zones.append(
                    Zone(
                        it.command == CIRCLE_INCLUSION,
                        center=(it.lat, it.lon),
                        radius_m=float(it.param1),
                    )
                )
                i += 1
                continue
            n = int(it.param1) if math.isfinite(it.param1) else 0
            run = items[i : i + n]
            if n < 3 or len(run) < n or any(v.command != it.command for v in run):
                raise FenceError(
                    f"fence item {i}: polygon of {it.param1:g} vertices, "
                    f"{sum(v.command == it.command for v in run)} found"
                )
            zones.append(Zone(it.command == POLYGON_INCLUSION, tuple((v.lat, v.lon) for v in run)))
            i += n
        return cls(tuple(zones))

    def items(self) -> list[FenceItem]:
        """The fence as ArduPilot's mission items (what an upload sends)."""
        out: list[FenceItem] = []
        for z in self.zones:
            if z.center is not None:
                cmd = CIRCLE_INCLUSION if z.inclusion else CIRCLE_EXCLUSION
                out.append(FenceItem(cmd, *z.center, z.radius_m))
            else:
                cmd = POLYGON_INCLUSION if z.inclusion else POLYGON_EXCLUSION
                out += [FenceItem(cmd, lat, lon, len(z.vertices)) for lat, lon in z.vertices]
        return out

    # --- files ----------------------------------------------------------------------------------
    @classmethod
    def from_json(cls, data: dict) -> Fence:
        """QGroundControl's `geoFence` object ({"polygons": [...], "circles": [...]})."""
        try:
            zones = [
                Zone(
                    bool(p.get("inclusion", True)),
                    tuple((float(a), float(b)) for a, b in p["polygon"]),
                )
                for p in data.get("polygons", [])
            ]
            zones += [
                Zone(
                    bool(c.get("inclusion", True)),
                    center=(float(c["circle"]["center"][0]), float(c["circle"]["center"][1])),
                    radius_m=float(c["circle"]["radius"]),
                )
                for c in data.get("circles", [])
            ]
        except (KeyError, TypeError, ValueError) as exc:
            raise FenceError(f"geoFence: {exc!r}") from None
        return cls.from_items(cls(tuple(zones)).items())  # the same checks as a download

    def to_json(self) -> dict:
        return {
            "polygons": [z.to_json() for z in self.zones if z.center is None],
            "circles": [z.to_json() for z in self.zones if z.center is not None],
        }

    @classmethod
    def from_plan(cls, path: str | Path) -> Fence:
        """The geofence of a QGroundControl `.plan` file (or a bare `geoFence` object)."""
        try:
            data = json.loads(Path(path).read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise FenceError(f"{path}: {exc}") from None
        if not isinstance(data, dict):
            raise FenceError(f"{path}: not a JSON object")
        try:
            return cls.from_json(data.get("geoFence", data))
        except FenceError as exc:
            raise FenceError(f"{path}: {exc}") from None

    # --- geometry -------------------------------------------------------------------------------
    def allowed(self, frame: LocalFrame, extent: BaseGeometry) -> BaseGeometry:
        """Where the boat may be, within `extent` (local metres): inside every inclusion zone,
        outside every exclusion zone."""
        inside = extent
        for z in self.zones:
            if z.inclusion:
                inside = inside.intersection(z.shape(frame))
        exclusions = [z.shape(frame) for z in self.zones if not z.inclusion]
        return inside.difference(unary_union(exclusions)) if exclusions else inside

    def no_go(self, frame: LocalFrame, grid: OccupancyGrid) -> np.ndarray:
        """Cells (bool, grid order) that any part of the fence's outside touches."""
        if not self.zones:
            return np.zeros(grid.shape, dtype=bool)
        extent = grid_extent(grid)
        outside = extent.difference(self.allowed(frame, extent))
        return touched(outside, grid.shape, grid.resolution, grid.origin)

    def contains(self, frame: LocalFrame, lat: float, lon: float) -> bool:
        """The point lies where the fence lets the boat go (True without a fence)."""
        x, y = frame.to_enu(lat, lon)
        p = Point(x, y)
        return all(z.shape(frame).contains(p) == z.inclusion for z in self.zones)


def grid_extent(grid: OccupancyGrid, margin_cells: int = 1) -> BaseGeometry:
    """The grid's area in local metres, a cell or more beyond its edge cells."""
    rows, cols = grid.shape
    half = grid.resolution * (0.5 + margin_cells)
    x0, y0 = grid.origin
    return box(
        x0 - half,
        y0 - half,
        x0 + (cols - 1) * grid.resolution + half,
        y0 + (rows - 1) * grid.resolution + half,
    )
