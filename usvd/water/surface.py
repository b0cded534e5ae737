"""An interpolated surface of one quantity over the chart's water, and its GeoTIFF.

How: the readings are first averaged per output cell (a boat at 10 Hz puts dozens of readings
in each cell it crosses: the mean is the cell's best value and the noise averages out), then
the cells between the track's lines are interpolated linearly on the Delaunay triangulation of
those cell means (`matplotlib.tri`: qhull's triangulation, as `scipy.interpolate.griddata`, but
a trapezoid-map point locator: measured 6x faster than griddata on a survey's lanes, whose
triangles are long and thin), and water cells outside the triangulation take the nearest cell
mean. Water cells farther than `max_distance_m` from any reading, and every land cell of the
chart, are nodata: a surface says nothing where nothing was measured. Why linear and not an RBF
or kriging: it is exact at the measured cells, has no parameter to tune (a kriging variogram
fitted to a survey's lines is mostly a guess), never overshoots beyond the measured range (an
RBF does, between dense lines), and costs one triangulation of the measured cells, seconds for
a day's survey.

Where: the GeoTIFF's grid is the chart's extent in the chart's local frame (metres east and
north of its datum; `usvd.geo.LocalFrame`), at `resolution` metres a pixel, written with
rasterio in that frame's CRS: the orthographic projection on WGS84 centred on the datum, which
is the local frame (to 1e-9 m: the tangent plane and the ellipsoid point below it), so GIS
tools place it on the lake.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from usvd.charts.chart import Chart
from usvd.grid import OBSTACLE

NODATA = -9999.0


class SurfaceError(ValueError):
    """No surface can be made (too few readings, a bad resolution): the message says why."""


@dataclass(frozen=True)
class Surface:
    """`values[row, col]` (float32, NaN = nodata) with row 0 the northern edge; `west`,
    `north` the outer corner in the chart's local metres; `crs` a PROJ string."""

    values: np.ndarray
    west: float
    north: float
    resolution: float
    crs: str
    readings: int
    cells_measured: int

    def centres(self) -> tuple[np.ndarray, np.ndarray]:
        """x, y (local metres) of every pixel's centre, each shaped like `values`."""
        h, w = self.values.shape
        xs = self.west + (np.arange(w) + 0.5) * self.resolution
        ys = self.north - (np.arange(h) + 0.5) * self.resolution
        return np.meshgrid(xs, ys)


def local_crs(datum: tuple[float, float]) -> str:
    """The chart's local frame as a CRS: orthographic on WGS84 at the datum, in metres."""
    lat, lon = datum
    return f"+proj=ortho +lat_0={lat!r} +lon_0={lon!r} +x_0=0 +y_0=0 +datum=WGS84 +units=m +no_defs"


def water_mask(chart: Chart, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """True where (x, y) is on the chart and not land (no-go zones are water)."""
    g = chart.grid
    rows = np.rint((y - g.origin[1]) / g.resolution).astype(np.int64)
    cols = np.rint((x - g.origin[0]) / g.resolution).astype(np.int64)
    h, w = g.shape
    on = (rows >= 0) & (rows < h) & (cols >= 0) & (cols < w)
    r, c = np.clip(rows, 0, h - 1), np.clip(cols, 0, w - 1)
    land = g.cells[r, c] == OBSTACLE
    if chart.nogo is not None:
        land &= chart.nogo[r, c] == 0
    return on & ~land


def interpolate(
    chart: Chart,
    x: np.ndarray,
    y: np.ndarray,
    values: np.ndarray,
    resolution: float,
    max_distance_m: float = 100.0,
) -> Surface:
    """The surface of the readings at (x, y) over the chart's water (see the module)."""
    for name, v in (("resolution", resolution), ("max distance", max_distance_m)):
        if not (math.isfinite(v) and v > 0):
            raise SurfaceError(f"{name} must be a positive number of metres, got {v}")
    g = chart.grid
    h, w = g.shape
    west, south = g.origin[0] - g.resolution / 2, g.origin[1] - g.resolution / 2
    east, north = west + w * g.resolution, south + h * g.resolution
    cols, rows = math.ceil((east - west) / resolution), math.ceil((north - south) / resolution)
    if cols * rows > 100_000_000:
        raise SurfaceError(
            f"{cols} x {rows} pixels at {resolution:g} m: too many (at most 1e8); use a coarser "
            "--resolution"
        )
    keep = np.isfinite(x) & np.isfinite(y) & np.isfinite(values)
    keep &= (x >= west) & (x < west + cols * resolution)
    keep &= (y <= north) & (y > north - rows * resolution)
    x, y, values = x[keep], y[keep], values[keep]
    # the mean of the readings in each pixel
    c = ((x - west) // resolution).astype(np.int64)
    r = ((north - y) // resolution).astype(np.int64)
    flat = r * cols + c
    cells, inverse = np.unique(flat, return_inverse=True)
    if len(cells) < 1:
        raise SurfaceError("no placed reading of this quantity on the chart")
    means = np.bincount(inverse, weights=values) / np.bincount(inverse)
    out = Surface(
        np.full((rows, cols), np.nan, dtype=np.float32), west, north, resolution,
        local_crs(chart.datum), int(len(values)), int(len(cells)),
    )  # fmt: skip
    px, py = out.centres()
    water = water_mask(chart, px, py)
    pts = np.column_stack((px[water], py[water]))
    known = np.column_stack(_centres(cells, cols, west, north, resolution))
    dist, nearest = cKDTree(known).query(pts, distance_upper_bound=max_distance_m)
    near = np.isfinite(dist)
    vals = np.full(len(pts), np.nan)
    vals[near] = means[nearest[near]]
    if len(cells) >= 3:
        vals[near] = _linear_inside(known, means, pts[near], vals[near])
    out.values[water] = vals
    return out


def _linear_inside(
    known: np.ndarray, means: np.ndarray, pts: np.ndarray, fill: np.ndarray
) -> np.ndarray:
    """`fill` with the points inside the triangulation of `known` interpolated linearly."""
    import matplotlib.tri as mtri

    try:
        tri = mtri.Triangulation(known[:, 0], known[:, 1])
    except (ValueError, RuntimeError):  # every measured cell on one line: nearest only
        return fill
    lin = np.ma.filled(mtri.LinearTriInterpolator(tri, means)(pts[:, 0], pts[:, 1]), np.nan)
    return np.where(np.isfinite(lin), lin, fill)


def _centres(
    cells: np.ndarray, cols: int, west: float, north: float, resolution: float
) -> tuple[np.ndarray, np.ndarray]:
    """x, y of the centres of the flat pixel indices `cells` (row * cols + col)."""
    r, c = np.divmod(cells, cols)
    return west + (c + 0.5) * resolution, north - (r + 0.5) * resolution


def write_geotiff(surface: Surface, path: str | Path, quantity: str, unit: str) -> None:
    """The surface as a one-band float32 GeoTIFF (nodata NODATA) in its CRS and transform."""
    import rasterio
    from affine import Affine

    h, w = surface.values.shape
    res = surface.resolution
    with rasterio.open(
        path, "w", driver="GTiff", height=h, width=w, count=1, dtype="float32",
        crs=surface.crs, nodata=NODATA, compress="deflate",
        transform=Affine(res, 0, surface.west, 0, -res, surface.north),
    ) as dst:  # fmt: skip
        dst.write(np.where(np.isnan(surface.values), NODATA, surface.values), 1)
        dst.update_tags(quantity=quantity, unit=unit, readings=surface.readings)
        dst.set_band_description(1, f"{quantity} ({unit})")
