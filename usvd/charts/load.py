"""Any chart file -> a `Chart`: GIS files rasterised (and cached), picture charts as cells.

The one entry point the daemon, `usvd sim --truth` and `usvd plan` use, so the three place the
same file at the same datum cell for cell: a GIS chart's datum is its centre unless one is
given; a picture chart (`.txt`, `.png`, `.npy`, `.map`) has no place of its own, so its datum
is the one given, else ArduPilot SITL's home, and its cell (0, 0) sits at `origin`.
"""

from __future__ import annotations

import logging
from pathlib import Path

from usvd.charts import cache
from usvd.charts.chart import SITL_HOME, Chart
from usvd.charts.raster import rasterise
from usvd.charts.shapes import file_digest, is_gis, read_shapes
from usvd.grid import ChartError, load_grid

log = logging.getLogger("usvd")


def load_chart(
    path: str | Path,
    resolution: float,
    *,
    datum: tuple[float, float] | None = None,
    origin: tuple[float, float] = (0.0, 0.0),
    cache_dir: str | Path | None = None,
) -> Chart:
    """The chart in `path` at `resolution` metres a cell. ChartError names the file, the
    feature and the reason of every problem (all of them, `; `-separated)."""
    path = Path(path)
    if not is_gis(path):
        return Chart(load_grid(path, resolution, origin), datum or SITL_HOME)
    if not path.is_file():
        raise ChartError(path, "no such file")
    key = cache.cache_key(file_digest(path), resolution, datum) if cache_dir else None
    if key is not None and (hit := cache.load(Path(cache_dir), key)) is not None:
        return hit
    shapes = read_shapes(path)
    chart, problems = rasterise(shapes, resolution, datum) if not shapes.problems else (None, [])
    problems = shapes.problems + problems
    if problems or chart is None:
        raise ChartError(path, "; ".join(problems))
    if key is not None:
        try:
            cache.save(Path(cache_dir), key, chart)
        except OSError as exc:  # a read-only state directory costs time, not the chart
            log.warning("chart cache %s not written: %s", cache_dir, exc)
    return chart
