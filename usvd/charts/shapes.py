"""A GIS chart file -> its water, land and no-go polygons in WGS84, each feature checked.

Read through GDAL (pyogrio): GeoJSON, GeoPackage, Shapefile, in whatever CRS the file declares
(GeoJSON is WGS84), reprojected to WGS84 longitude/latitude with pyproj. A QGroundControl
`.plan` is JSON (the json module) whose `geoFence` becomes polygons built by shapely: inclusion
polygons and circles are water, exclusion ones no-go zones.

Roles: a polygon is water (its holes are islands) unless its property `usvd` is `"land"` or
`"nogo"`. Every problem is kept with the feature it belongs to (`feature 3`, `layer 'x'
feature 3`, `geoFence polygon 1`), so one pass says everything that is wrong with a file.
"""

from __future__ import annotations

import hashlib
import json
import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyproj
import shapely
from shapely.errors import GEOSException
from shapely.geometry import MultiPolygon, Polygon
from shapely.geometry.base import BaseGeometry

GIS_SUFFIXES = (".geojson", ".json", ".gpkg", ".shp", ".plan")
ROLES = ("water", "land", "nogo")
SHAPEFILE_PARTS = (".shp", ".shx", ".dbf", ".prj", ".cpg")
CIRCLE_VERTICES = 72
WGS84 = pyproj.Geod(ellps="WGS84")


def is_gis(path: str | Path) -> bool:
    """True for a file this module reads (by its suffix)."""
    return Path(path).suffix.lower() in GIS_SUFFIXES


@dataclass
class Feature:
    """One polygon feature: where it is in the file, its role and its shape (lon/lat)."""

    label: str
    role: str
    geom: BaseGeometry
    name: str | None = None


@dataclass
class ChartShapes:
    """What a chart file holds: its CRS, its polygon features, and every problem found."""

    path: str
    crs: list[str] = field(default_factory=list)  # the CRS each layer declares, by name
    features: list[Feature] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)

    def of(self, role: str) -> list[Feature]:
        return [f for f in self.features if f.role == role]


def file_digest(path: str | Path) -> str:
    """SHA-256 of the file's bytes (a Shapefile's with its sidecar files)."""
    path = Path(path)
    parts = [path]
    if path.suffix.lower() == ".shp":
        parts = [p for s in SHAPEFILE_PARTS if (p := path.with_suffix(s)).is_file()]
    h = hashlib.sha256()
    for p in parts:
        h.update(p.suffix.lower().encode())
        with p.open("rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
    return h.hexdigest()


def read_shapes(path: str | Path) -> ChartShapes:
    """The file's features in WGS84; problems in `.problems`. Raises ChartError when the file
    cannot be read at all (missing, not a GIS file, not JSON)."""
    from usvd.grid import ChartError

    path = Path(path)
    if not path.is_file():
        raise ChartError(path, "no such file")
    if path.suffix.lower() == ".plan":
        return _read_plan(path)
    ogr, unreadable = _ogr()
    try:
        layers = ogr.list_layers(path)
    except unreadable as exc:
        raise ChartError(path, f"not a GIS file GDAL can read ({_first_line(exc)})") from None
    shapes = ChartShapes(str(path))
    spatial = [str(name) for name, gtype in layers if gtype is not None]
    for name in spatial:
        _read_layer(shapes, path, name, len(spatial) > 1)
    if not shapes.features and not shapes.problems:
        shapes.problems.append("no polygon features")
    return shapes


def _ogr():
    """pyogrio and the errors it raises, imported on first use: pyogrio imports pandas, some 15%
    of the start-up imports of every daemon and simulator, most of which read no GIS file."""
    import pyogrio
    from pyogrio.errors import DataLayerError, DataSourceError

    return pyogrio, (DataSourceError, DataLayerError, RuntimeError)


def _first_line(exc: BaseException) -> str:
    return str(exc).split(";")[0].strip()


def _read_layer(shapes: ChartShapes, path: Path, layer: str, several: bool) -> None:
    """Append one layer's features (and problems) to `shapes`."""
    with warnings.catch_warnings():  # GDAL's 'non closed ring' warning: said per feature below
        warnings.simplefilter("ignore", RuntimeWarning)
        ogr, unreadable = _ogr()
        try:
            meta, _, wkbs, values = ogr.raw.read(path, layer=layer)
        except unreadable as exc:
            shapes.problems.append(f"layer {layer!r}: unreadable ({_first_line(exc)})")
            return
    where = f"layer {layer!r} " if several else ""
    fields = {str(n): v for n, v in zip(meta["fields"], values, strict=True)}
    prj = path.with_suffix(".prj") if path.suffix.lower() == ".shp" else None
    to_wgs84, crs_name, crs_problem = _transformer(meta.get("crs"), prj)
    if crs_name not in shapes.crs:
        shapes.crs.append(crs_name)
    if crs_problem:
        shapes.problems.append(f"{where}{crs_problem}".strip())
        return
    none = [None] * len(wkbs)
    roles, names = fields.get("usvd", none), fields.get("name", none)
    for i, (wkb, role, name) in enumerate(zip(wkbs, roles, names, strict=True)):
        label = f"{where}feature {i}"
        geom, problem = _polygon_of(wkb)
        if problem is None:
            role, problem = _role(role)
        if problem is None:
            geom, problem = _to_wgs84(geom, to_wgs84)
        if problem is not None:
            shapes.problems.append(f"{label}: {problem}")
            continue
        shapes.features.append(Feature(label, role, geom, None if name is None else str(name)))


def _transformer(crs_text: str | None, prj: Path | None):
    """(transform to WGS84 lon/lat or None for WGS84 itself, the CRS's name, problem);
    `prj`: where a Shapefile's CRS would be (None for other formats)."""
    if not crs_text and prj is not None and prj.is_file():
        return None, "unknown", f"unknown CRS: GDAL cannot read {prj.name} as a CRS"
    if not crs_text:
        needs = " (a Shapefile needs its .prj)" if prj is not None else ""
        return None, "none declared", f"the file declares no CRS{needs}"
    try:
        crs = pyproj.CRS.from_user_input(crs_text)
    except pyproj.exceptions.CRSError as exc:
        return None, crs_text, f"unknown CRS {crs_text!r} ({exc})"
    name = f"{crs.name} ({crs.to_string()})"
    if crs.equals(pyproj.CRS.from_epsg(4326), ignore_axis_order=True):
        return None, name, None
    try:
        tr = pyproj.Transformer.from_crs(crs, 4326, always_xy=True)
    except pyproj.exceptions.ProjError as exc:
        return None, name, f"CRS {name} cannot be transformed to WGS84 ({exc})"
    return tr, name, None


def _polygon_of(wkb: bytes | None) -> tuple[BaseGeometry | None, str | None]:
    """The feature's polygon(s), or why there is none."""
    if wkb is None:
        return None, "no geometry"
    try:
        geom = shapely.from_wkb(wkb)
    except GEOSException as exc:
        if "closed linestring" in str(exc):
            return None, "a polygon ring does not close (its first and last points differ)"
        return None, f"unreadable geometry ({exc})"
    if geom.geom_type == "GeometryCollection":
        parts = [g for g in geom.geoms if isinstance(g, (Polygon, MultiPolygon))]
        if len(parts) == len(geom.geoms) and parts:
            geom = shapely.union_all(parts)
    if not isinstance(geom, (Polygon, MultiPolygon)):
        return None, f"not a polygon but a {geom.geom_type}"
    if geom.is_empty:
        return None, "an empty polygon"
    if not geom.is_valid:
        return None, f"not a valid polygon: {shapely.is_valid_reason(geom)}"
    return geom, None


def _role(value) -> tuple[str, str | None]:
    if value is None or value == "" or value == "water":
        return "water", None
    if value in ROLES:
        return str(value), None
    return "", f"property usvd = {value!r} (expected 'land', 'nogo' or none for water)"


def _to_wgs84(geom: BaseGeometry, tr) -> tuple[BaseGeometry | None, str | None]:
    """The shape in WGS84 lon/lat, checked to lie on the Earth."""
    if tr is not None:
        geom = shapely.transform(geom, lambda xy: np.column_stack(tr.transform(xy[:, 0], xy[:, 1])))
    lon0, lat0, lon1, lat1 = geom.bounds
    if not all(math.isfinite(v) for v in geom.bounds):
        return None, "coordinates that do not transform to WGS84 (is the declared CRS right?)"
    if not (-180 <= lon0 <= lon1 <= 180 and -90 <= lat0 <= lat1 <= 90):
        return None, (
            f"coordinates outside longitude -180..180 / latitude -90..90 (bounds {geom.bounds}): "
            "a projected file declared as WGS84, or latitude and longitude swapped?"
        )
    return geom, None


# --- QGroundControl .plan -------------------------------------------------------------------
def _read_plan(path: Path) -> ChartShapes:
    from usvd.grid import ChartError

    try:
        plan = json.loads(path.read_bytes())
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ChartError(path, f"not a QGroundControl plan: not JSON ({exc})") from None
    if not isinstance(plan, dict) or plan.get("fileType", "Plan") != "Plan":
        raise ChartError(path, "not a QGroundControl plan (no fileType 'Plan')")
    fence = plan.get("geoFence")
    shapes = ChartShapes(str(path), ["WGS 84 (QGroundControl plan)"])
    if not isinstance(fence, dict):
        shapes.problems.append("no geoFence: the plan draws no water")
        return shapes
    for kind, build in (("polygon", _fence_polygon), ("circle", _fence_circle)):
        items = fence.get(f"{kind}s", [])
        for i, item in enumerate(items if isinstance(items, list) else [items]):
            label = f"geoFence {kind} {i}"
            try:
                geom = build(item)
                inclusion = item.get("inclusion")
                if not isinstance(inclusion, bool):
                    raise ValueError("no boolean 'inclusion'")
            except (ValueError, TypeError, AttributeError, KeyError) as exc:
                shapes.problems.append(f"{label}: {exc}")
                continue
            if not geom.is_valid:
                shapes.problems.append(
                    f"{label}: not a valid polygon: {shapely.is_valid_reason(geom)}"
                )
                continue
            shapes.features.append(Feature(label, "water" if inclusion else "nogo", geom))
    if not shapes.features and not shapes.problems:
        shapes.problems.append("the geoFence has no polygon or circle")
    return shapes


def _lat_lon(pair) -> tuple[float, float]:
    lat, lon = (float(v) for v in pair)
    if not (math.isfinite(lat) and math.isfinite(lon) and -90 <= lat <= 90 and -180 <= lon <= 180):
        raise ValueError(f"point {list(pair)} is not a latitude, longitude")
    return lat, lon


def _fence_polygon(item: dict) -> Polygon:
    points = [_lat_lon(p) for p in item["polygon"]]
    if len(points) < 3:
        raise ValueError(f"a polygon needs 3 or more points, has {len(points)}")
    return Polygon([(lon, lat) for lat, lon in points])


def _fence_circle(item: dict) -> Polygon:
    circle = item["circle"]
    lat, lon = _lat_lon(circle["center"])
    radius = float(circle["radius"])
    if not (math.isfinite(radius) and radius > 0):
        raise ValueError(f"radius {circle['radius']!r} is not a positive number of metres")
    az = np.linspace(0.0, 360.0, CIRCLE_VERTICES, endpoint=False)
    lons, lats, _ = WGS84.fwd(
        np.full_like(az, lon), np.full_like(az, lat), az, np.full_like(az, radius)
    )
    return Polygon(np.column_stack((lons, lats)))
