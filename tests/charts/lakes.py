"""Chart files for the tests, written by pyogrio and shapely: a lake with an island and a no-go
zone, in metres around a known point, in whatever format and CRS a test asks for."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyogrio
import pyproj
import shapely
from shapely.geometry import Point, Polygon, box

from usvd.geo import LocalFrame

CENTRE = (47.0, 8.0)  # where the test lake lies (lat, lon)
FRAME = LocalFrame(*CENTRE)
# in metres around CENTRE: a 200 x 120 m lake, a 20 m island, a 30 m no-go square on the shore
LAKE = box(-100, -60, 100, 60)
ISLAND = Point(40, 0).buffer(10)
NOGO = box(-100, -60, -70, -30)
WATER = Polygon(LAKE.exterior.coords, [ISLAND.exterior.coords])


def to_wgs84(geom):
    """A shape in local metres around CENTRE -> WGS84 lon/lat."""

    def fn(xy):
        lat, lon = FRAME.to_geodetic(xy[:, 0], xy[:, 1])
        return np.column_stack((lon, lat))

    return shapely.transform(geom, fn)


def write(path: Path, crs: str = "EPSG:4326", layer: str | None = None, **kw) -> Path:
    """The test lake (water with the island as a hole, and the no-go zone) in `path`'s format
    (pyogrio picks the driver by suffix), in `crs`."""
    geoms = [to_wgs84(WATER), to_wgs84(NOGO)]
    if crs != "EPSG:4326":
        tr = pyproj.Transformer.from_crs(4326, crs, always_xy=True)
        geoms = [
            shapely.transform(g, lambda xy: np.column_stack(tr.transform(*xy.T))) for g in geoms
        ]
    pyogrio.raw.write(
        path,
        geometry=shapely.to_wkb(np.array(geoms, dtype=object)),
        field_data=[
            np.array([None, "nogo"], dtype=object),
            np.array(["lake", "beach"], dtype=object),
        ],
        fields=["usvd", "name"],
        geometry_type="Polygon",
        crs=crs,
        layer=layer,
        **kw,
    )
    return path


def write_plan(path: Path) -> Path:
    """The test lake as a QGroundControl plan's geofence: the lake an inclusion polygon, the
    no-go square an exclusion polygon, the island an exclusion circle."""

    def ring(geom):
        lon, lat = np.asarray(to_wgs84(geom).exterior.coords)[:-1].T
        return [[float(a), float(b)] for a, b in zip(lat, lon, strict=True)]

    lat, lon = FRAME.to_geodetic(40.0, 0.0)
    plan = {
        "fileType": "Plan",
        "version": 1,
        "groundStation": "QGroundControl",
        "mission": {"items": [], "version": 2},
        "rallyPoints": {"points": [], "version": 2},
        "geoFence": {
            "version": 2,
            "polygons": [
                {"inclusion": True, "polygon": ring(LAKE), "version": 1},
                {"inclusion": False, "polygon": ring(NOGO), "version": 1},
            ],
            "circles": [
                {"circle": {"center": [lat, lon], "radius": 10.0}, "inclusion": False, "version": 1}
            ],
        },
    }
    path.write_text(json.dumps(plan, indent=2))
    return path
