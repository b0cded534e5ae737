"""Polygons in local metres -> grid cells: the one rasteriser for charts, no-go zones and fences.

Shapes come in local ENU metres around the chart datum (x east, y north), as shapely
geometries; the grid is an `OccupancyGrid`'s frame (`cells[row, col]`, row 0 the southern
edge, a cell's coordinates those of its centre). GDAL's rasteriser (rasterio.features) does
the work, on a north-up raster flipped into the grid's row order.

Two rules, chosen so that the boat is never told a cell is water when part of it is not:
- `touched` marks every cell the shape touches at all (its boundary included): what land,
  no-go zones and the outside of a fence use;
- `inside` marks only the cells no part of which lies outside the shape: what water uses.
"""

from __future__ import annotations

import numpy as np
from rasterio import features
from rasterio.transform import Affine
from shapely.geometry import box
from shapely.geometry.base import BaseGeometry


def _north_up(shape: tuple[int, int], resolution: float, origin: tuple[float, float]) -> Affine:
    """The affine transform of a north-up raster over the grid's cells (GDAL's convention)."""
    rows, _ = shape
    west = origin[0] - resolution / 2
    north = origin[1] + (rows - 0.5) * resolution
    return Affine(resolution, 0.0, west, 0.0, -resolution, north)


def touched(
    geom: BaseGeometry, shape: tuple[int, int], resolution: float, origin: tuple[float, float]
) -> np.ndarray:
    """Cells (bool, grid row order) that any part of `geom` touches."""
    if geom.is_empty:
        return np.zeros(shape, dtype=bool)
    raster = features.rasterize(
        [(geom, 1)],
        out_shape=shape,
        transform=_north_up(shape, resolution, origin),
        fill=0,
        all_touched=True,
        dtype="uint8",
    )
    return np.flipud(raster).astype(bool)


def inside(
    geom: BaseGeometry, shape: tuple[int, int], resolution: float, origin: tuple[float, float]
) -> np.ndarray:
    """Cells (bool, grid row order) that lie wholly inside `geom`: not touched by its outside."""
    rows, cols = shape
    half = resolution / 2
    extent = box(
        origin[0] - half - resolution,
        origin[1] - half - resolution,
        origin[0] + (cols - 0.5) * resolution + resolution,
        origin[1] + (rows - 0.5) * resolution + resolution,
    )
    return ~touched(extent.difference(geom), shape, resolution, origin)
