"""Chart polygons (WGS84) -> a grid in local metres around the datum, with its no-go layer.

Projection: the datum's exact WGS84 east-north-up frame (`usvd.geo.LocalFrame`), the one the
daemon's estimator uses, so a cell here is the cell the boat computes from its GPS. The datum
is the centre of the file's extent unless given.

Cells, by `usvd.polygons`: a cell is water (FREE) only when it lies wholly in water - inside a
water polygon and touching no hole, land feature or no-go zone; every other cell is OBSTACLE.
The grid covers the water's extent with one cell of land around it.
"""

from __future__ import annotations

import math

import numpy as np
import pyproj
import shapely
import shapely.ops
from shapely.geometry.base import BaseGeometry

from usvd.charts.chart import Chart
from usvd.charts.shapes import ChartShapes
from usvd.geo import LocalFrame
from usvd.grid import FREE, OBSTACLE, OccupancyGrid
from usvd.polygons import inside, touched

MAX_DATUM_KM = 20.0  # a datum farther from the water is for another lake
_GEOD = pyproj.Geod(ellps="WGS84")


def centre(shapes: ChartShapes) -> tuple[float, float]:
    """(lat, lon) of the centre of the extent of every feature."""
    lon0, lat0, lon1, lat1 = shapely.union_all([f.geom for f in shapes.features]).bounds
    return ((lat0 + lat1) / 2, (lon0 + lon1) / 2)


def _local(geom: BaseGeometry, frame: LocalFrame) -> BaseGeometry:
    return shapely.transform(geom, lambda xy: np.column_stack(frame.to_enu(xy[:, 1], xy[:, 0])))


def _km_to(point: tuple[float, float], water: BaseGeometry) -> float:
    """Kilometres along the Earth from (lat, lon) to the nearest water (nearest in degrees:
    a figure for a message, not a measurement)."""
    near = shapely.ops.nearest_points(shapely.Point(point[1], point[0]), water)[1]
    return _GEOD.inv(point[1], point[0], near.x, near.y)[2] / 1000


def rasterise(
    shapes: ChartShapes, resolution: float, datum: tuple[float, float] | None = None
) -> tuple[Chart | None, list[str]]:
    """The chart of the file's features, and the problems found on the way (no water, a land
    or no-go feature off the water, a datum far away). None when there is no chart at all."""
    water = shapes.of("water")
    if not water:
        return None, ["no water: no polygon without usvd = 'land' / 'nogo'"]
    datum = centre(shapes) if datum is None else datum
    frame = LocalFrame(*datum)
    water_m = shapely.union_all([_local(f.geom, frame) for f in water])
    problems = []
    off = _km_to(datum, shapely.union_all([f.geom for f in water]))
    if off > MAX_DATUM_KM:
        problems.append(
            f"the datum ({datum[0]:.6f}, {datum[1]:.6f}) lies {off:.1f} km from the water "
            "(chart.datum_lat/lon for another lake?)"
        )
    blocked = []
    nogo_m = []
    for f in shapes.features:
        if f.role == "water":
            continue
        g = _local(f.geom, frame)
        if not g.intersects(water_m):
            problems.append(f"{f.label}: {f.role} outside the water (empty intersection)")
        blocked.append(g)
        if f.role == "nogo":
            nogo_m.append((f, g))
    net = water_m.difference(shapely.union_all(blocked)) if blocked else water_m
    # to the millimetre: an edge on a cell boundary gives one grid whatever the CRS's rounding
    x0, y0, x1, y1 = (round(v, 3) for v in water_m.bounds)
    r = float(resolution)
    origin = ((math.floor(x0 / r + 0.5) - 1) * r, (math.floor(y0 / r + 0.5) - 1) * r)
    shape = (
        math.floor((y1 - origin[1]) / r + 0.5) + 2,
        math.floor((x1 - origin[0]) / r + 0.5) + 2,
    )
    free = inside(net, shape, r, origin) if not net.is_empty else np.zeros(shape, dtype=bool)
    if not free.any():
        problems.append(f"no water: no {r:g} m cell lies wholly in water")
    cells = np.where(free, FREE, OBSTACLE).astype(np.uint8)
    nogo = np.zeros(shape, dtype=np.uint16)
    zones = []
    for k, (f, g) in enumerate(nogo_m, start=1):
        nogo[touched(g, shape, r, origin) & (nogo == 0)] = k
        zones.append(f"{f.name!r} ({f.label})" if f.name else f.label)
    polygons = list(getattr(water_m, "geoms", [water_m]))
    summary = {
        "crs": ", ".join(shapes.crs),
        "datum": list(datum),
        "resolution_m": r,
        "water_area_m2": float(net.area),
        "rows": shape[0],
        "cols": shape[1],
        "water_cells": int(free.sum()),
        "water_polygons": len(polygons),
        "islands": sum(len(p.interiors) for p in polygons) + len(shapes.of("land")),
        "nogo_zones": len(zones),
    }
    grid = OccupancyGrid(cells, r, origin)
    return Chart(grid, (float(datum[0]), float(datum[1])), nogo, tuple(zones), summary), problems
