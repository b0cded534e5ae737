"""`usvd bench chart`: a 5 km x 3 km lake with many vertices and islands, from GeoJSON and from
a GeoPackage (in UTM), loaded at 2 m (3.75 M cells) the first time and from the cache.

The lake is generated (seeded): a shore of `--vertices` points wobbling around a 5 x 3 km
ellipse, `--islands` islands as holes and a few no-go zones, written with pyogrio. Each file is
loaded with `usvd.charts.load_chart` as the daemon does: read + reproject + rasterise + write
the cache (first), then read the cache (cached, median of `--repeats`). Targets: first load
<= 10 s, cached <= 1 s.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pyogrio
import pyproj
import shapely
from shapely.geometry import Point, Polygon

from usvd.charts import load_chart
from usvd.geo import LocalFrame

CENTRE = (46.95, 7.45)  # lat, lon: somewhere on the Swiss plateau (UTM zone 32N)
FIRST_TARGET_S, CACHED_TARGET_S = 10.0, 1.0


def _blob(rng, cx, cy, rx, ry, n, wobble) -> Polygon:
    """A wobbly ellipse of n vertices: a radius that varies with the angle (harmonics up to
    n/4, amplitude falling as k^-1.5), so it is star-shaped and never crosses itself."""
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    k = np.arange(n // 2 + 1)
    spectrum = rng.normal(0, wobble, k.size) * np.exp(1j * rng.uniform(0, 2 * np.pi, k.size))
    spectrum[:2] = 0
    spectrum[2:] /= k[2:] ** 1.5
    spectrum[n // 4 :] = 0
    f = 1 + np.fft.irfft(spectrum, n) * n / 2  # sum of a_k cos(k t + phase_k)
    return Polygon(np.column_stack((cx + rx * f * np.cos(t), cy + ry * f * np.sin(t))))


def make_lake(seed: int, vertices: int, islands: int) -> tuple[Polygon, list[Polygon]]:
    """(water with islands as holes, no-go zones) in local metres around CENTRE."""
    rng = np.random.default_rng(seed)
    shore = _blob(rng, 0, 0, 2480, 1500, vertices, 0.1)
    shapely.prepare(shore)
    holes: list[Polygon] = []
    while len(holes) < islands:
        x, y = rng.uniform(-2000, 2000), rng.uniform(-1100, 1100)
        r = rng.uniform(15, 70)
        island = _blob(rng, x, y, r, r * rng.uniform(0.5, 1), 96, 0.2)
        margin = island.buffer(30, quad_segs=2)
        if shore.contains(margin) and all(not margin.intersects(h) for h in holes):
            holes.append(island)
    water = Polygon(shore.exterior.coords, [h.exterior.coords for h in holes])
    nogo = [Point(x, y).buffer(60) for x, y in ((-1800, 300), (900, -700), (1600, 500))]
    return water, nogo


def write_lake(path: Path, water: Polygon, nogo: list[Polygon], crs: str) -> None:
    """The lake in `path` (driver by suffix) in `crs`, via pyogrio."""
    frame = LocalFrame(*CENTRE)
    to_crs = pyproj.Transformer.from_crs(4326, crs, always_xy=True)

    def project(xy: np.ndarray) -> np.ndarray:
        lat, lon = frame.to_geodetic(xy[:, 0], xy[:, 1])
        return np.column_stack(to_crs.transform(lon, lat))

    geoms = [shapely.transform(g, project) for g in [water, *nogo]]
    roles = [None] + ["nogo"] * len(nogo)
    names = ["lake"] + [f"no-go {i}" for i in range(len(nogo))]
    pyogrio.raw.write(
        path, geometry=shapely.to_wkb(np.array(geoms, dtype=object)),
        field_data=[np.array(roles, dtype=object), np.array(names, dtype=object)],
        fields=["usvd", "name"], geometry_type="Polygon", crs=crs,
    )  # fmt: skip


def bench_file(path: Path, resolution: float, repeats: int, cache_dir: Path) -> dict:
    t0 = time.perf_counter()
    first = load_chart(path, resolution, cache_dir=cache_dir)
    first_s = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        again = load_chart(path, resolution, cache_dir=cache_dir)
        times.append(time.perf_counter() - t0)
    assert (again.grid.cells == first.grid.cells).all()
    return {
        "file": path.name,
        "bytes": path.stat().st_size,
        "crs": first.summary["crs"],
        "rows": first.grid.shape[0],
        "cols": first.grid.shape[1],
        "cells": first.grid.cells.size,
        "water_cells": first.summary["water_cells"],
        "first_s": first_s,
        "cached_s": statistics.median(times),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="usvd bench chart", description=__doc__.split("\n")[0])
    parser.add_argument("--resolution", type=float, default=2.0, help="cell side, m (2)")
    parser.add_argument("--vertices", type=int, default=50_000, help="shore vertices (50000)")
    parser.add_argument("--islands", type=int, default=60, help="islands (60)")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--repeats", type=int, default=5, help="cached loads (median)")
    parser.add_argument("--json", type=Path, help="write the results as JSON here")
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    water, nogo = make_lake(args.seed, args.vertices, args.islands)
    n_vertices = len(water.exterior.coords) + sum(len(i.coords) for i in water.interiors)
    x0, y0, x1, y1 = water.bounds
    print(f"lake {x1 - x0:.0f} m x {y1 - y0:.0f} m, {n_vertices} vertices, "
          f"{len(water.interiors)} islands, {len(nogo)} no-go zones "
          f"(generated in {time.perf_counter() - t0:.1f} s)")  # fmt: skip
    print(f"{'file':<14}{'bytes':>11}  {'crs':<36}{'cells':>14}{'first s':>9}{'cached s':>9}")
    rows = []
    with tempfile.TemporaryDirectory(prefix="usvd-bench-chart-") as tmp:
        tmp = Path(tmp)
        for name, crs in (("lake.geojson", "EPSG:4326"), ("lake.gpkg", "EPSG:32632")):
            path = tmp / name
            write_lake(path, water, nogo, crs)
            row = bench_file(path, args.resolution, args.repeats, tmp / "cache")
            rows.append(row)
            print(f"{name:<14}{row['bytes']:>11,}  {row['crs'][:35]:<36}"
                  f"{row['cols']:>6} x {row['rows']:<5}{row['first_s']:>9.2f}"
                  f"{row['cached_s']:>9.3f}", flush=True)  # fmt: skip
    ok = all(r["first_s"] <= FIRST_TARGET_S and r["cached_s"] <= CACHED_TARGET_S for r in rows)
    print(f"targets: first <= {FIRST_TARGET_S:g} s, cached <= {CACHED_TARGET_S:g} s: "
          f"{'met' if ok else 'NOT met'}")  # fmt: skip
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        result = {"vertices": n_vertices, "islands": len(water.interiors), "files": rows}
        args.json.write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
