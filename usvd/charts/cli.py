"""`usvd chart check FILE` and `usvd chart show FILE --png OUT`: what a chart file holds, as
the boat will see it.

`check` reads and rasterises the file as the daemon does and prints its CRS, water area,
cells, islands and no-go zones, then every problem with its feature (exit 1 when there is
one). `show` draws the rasterised chart with latitude / longitude axes and a scale bar.
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from usvd.charts.chart import Chart
from usvd.charts.load import load_chart
from usvd.charts.raster import rasterise
from usvd.charts.shapes import is_gis, read_shapes
from usvd.grid import FREE, ChartError


def _datum(text: str) -> tuple[float, float]:
    try:
        lat, lon = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected LAT,LON in degrees, got {text!r}") from None
    return lat, lon


def check(path: str, resolution: float, datum: tuple[float, float] | None) -> tuple[dict, list]:
    """The chart's summary and its problems (each naming its feature)."""
    if not is_gis(path):
        chart = load_chart(path, resolution, datum=datum)
        g = chart.grid
        summary = {"format": "picture", "rows": g.shape[0], "cols": g.shape[1],
                   "resolution_m": g.resolution, "water_cells": int((g.cells == FREE).sum()),
                   "datum": list(chart.datum)}  # fmt: skip
        return summary, [] if summary["water_cells"] else ["no water: no free cell"]
    shapes = read_shapes(path)
    chart, problems = rasterise(shapes, resolution, datum) if shapes.features else (None, [])
    summary = dict(chart.summary) if chart is not None else {"crs": ", ".join(shapes.crs)}
    summary["features"] = len(shapes.features) + len(shapes.problems)
    if chart is not None:
        summary["zones"] = list(chart.zones)
    problems = shapes.problems + problems
    if chart is None and not problems:
        problems.append("no water")
    return summary, problems


def _print_summary(path: str, s: dict, explicit_datum: bool) -> None:
    print(f"{path}:")
    rows = [("CRS", s.get("crs", "(a picture: none)"))]
    if "datum" in s:
        lat, lon = s["datum"]
        how = "given" if explicit_datum else ("the chart's centre" if "crs" in s else "default")
        rows.append(("datum", f"{lat:.6f}, {lon:.6f} ({how})"))
    if "water_area_m2" in s:
        a = s["water_area_m2"]
        rows.append(("water", f"{a:,.0f} m² ({a / 1e6:.3f} km²), {s['water_polygons']} polygon(s)"))
    if "rows" in s:
        rows.append(("cells", f"{s['cols']} x {s['rows']} of {s['resolution_m']:g} m, "
                     f"{s['water_cells']:,} wholly in water"))  # fmt: skip
    if "islands" in s:
        rows.append(("islands", str(s["islands"])))
        zones = s.get("zones", [])
        rows.append(("no-go zones", f"{len(zones)}" + (": " + ", ".join(zones) if zones else "")))
    for k, v in rows:
        print(f"  {k:<12} {v}")


def _degree_ticks(ax, frame, extent) -> None:
    """Ticks at round longitudes (x) and latitudes (y) through the datum, labelled in degrees."""
    from matplotlib.ticker import FixedLocator, FuncFormatter, MaxNLocator

    lat0, lon0 = frame.lat0, frame.lon0
    lons = [frame.to_geodetic(x, 0.0)[1] for x in extent[:2]]
    lats = [frame.to_geodetic(0.0, y)[0] for y in extent[2:]]
    tick_lons = [v for v in MaxNLocator(6).tick_values(*lons) if lons[0] <= v <= lons[1]]
    tick_lats = [v for v in MaxNLocator(6).tick_values(*lats) if lats[0] <= v <= lats[1]]
    xs = {frame.to_enu(lat0, v)[0]: v for v in tick_lons}
    ys = {frame.to_enu(v, lon0)[1]: v for v in tick_lats}
    ax.xaxis.set_major_locator(FixedLocator(list(xs)))
    ax.yaxis.set_major_locator(FixedLocator(list(ys)))
    ax.xaxis.set_major_formatter(FuncFormatter(lambda x, _: f"{frame.to_geodetic(x, 0.0)[1]:.4f}°"))
    ax.yaxis.set_major_formatter(FuncFormatter(lambda y, _: f"{frame.to_geodetic(0.0, y)[0]:.4f}°"))


def show(chart: Chart, out: str, title: str) -> None:
    """The chart to a PNG: water, land, no-go zones, unknown; lat/lon axes, a scale bar."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap
    from mpl_toolkits.axes_grid1.anchored_artists import AnchoredSizeBar

    g, frame = chart.grid, chart.frame
    h, w = g.shape
    r, (ox, oy) = g.resolution, g.origin
    extent = (ox - r / 2, ox + (w - 0.5) * r, oy - r / 2, oy + (h - 0.5) * r)
    shade = np.choose(g.cells, [0, 1, 2]).astype(np.uint8)
    if chart.nogo is not None:
        shade[chart.nogo > 0] = 3
    cmap = ListedColormap(["#cfe8ff", "#c8b58a", "#9a9a9a", "#e04040"])
    fig, ax = plt.subplots(figsize=(8, max(3.0, 8 * h / w) + 0.6))
    ax.imshow(shade, cmap=cmap, vmin=0, vmax=3, origin="lower", extent=extent,
              interpolation="nearest")  # fmt: skip
    _degree_ticks(ax, frame, extent)
    ax.set_xlabel("longitude (east)")
    ax.set_ylabel("latitude (north)")
    span = (extent[1] - extent[0]) / 5
    bar = float(10 ** np.floor(np.log10(span)))
    bar = next(b * bar for b in (5, 2, 1) if b * bar <= span)
    label = f"{bar / 1000:g} km" if bar >= 1000 else f"{bar:g} m"
    ax.add_artist(AnchoredSizeBar(ax.transData, bar, label, "lower right", pad=0.6,
                                  frameon=True, size_vertical=max(r, span / 40)))  # fmt: skip
    legend = [("water", 0), ("land", 1), ("unknown", 2), ("no-go", 3)]
    present = set(np.unique(shade).tolist())
    for name, v in legend:
        if v in present:
            ax.plot([], [], "s", color=cmap(v), ms=10, label=name)
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="usvd chart", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="action", required=True)
    for name, help_ in (("check", "summary and every problem; exit 1 on problems"),
                        ("show", "draw the rasterised chart to a PNG")):  # fmt: skip
        p = sub.add_parser(name, help=help_)
        p.add_argument("file", help="GeoJSON, GeoPackage, Shapefile, QGC .plan (or a picture)")
        p.add_argument("--resolution", type=float, default=1.0, metavar="M", help="cell side")
        p.add_argument("--datum", type=_datum, metavar="LAT,LON", help="default: the centre")
    sub.choices["check"].add_argument("--json", action="store_true", help="print JSON")
    sub.choices["show"].add_argument("--png", required=True, metavar="OUT")
    sub.choices["show"].add_argument("--cache-dir", metavar="DIR", help="keep the grid here")
    args = parser.parse_args(argv)
    if not args.resolution > 0:
        print(f"usvd chart: --resolution must be positive, got {args.resolution}", file=sys.stderr)
        return 2
    try:
        if args.action == "check":
            summary, problems = check(args.file, args.resolution, args.datum)
            if args.json:
                print(json.dumps({"file": args.file, **summary, "problems": problems}))
            else:
                _print_summary(args.file, summary, args.datum is not None)
            for p in problems:
                print(f"{args.file}: {p}", file=sys.stderr)
            if not args.json:
                print(f"{len(problems)} problem(s)" if problems else "OK")
            return 1 if problems else 0
        chart = load_chart(args.file, args.resolution, datum=args.datum, cache_dir=args.cache_dir)
    except (ChartError, ValueError) as exc:
        print(f"usvd chart: {exc}", file=sys.stderr)
        return 1
    show(chart, args.png, f"{args.file} at {chart.grid.resolution:g} m")
    print(f"wrote {args.png}")
    return 0
