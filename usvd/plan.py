"""`usvd plan CHART --start X,Y --goal X,Y [--png FILE]`: plan a route offline and show it.

The same route the daemon plans at the start of a task (`usvd.control.route.RoutePlanner`: the
global step of the configured planner, A* on the chart inflated by the safety distance and kept
clear of obstacles beyond it where the water allows (`--clearance 0`: the paper's shortest
path), then line-of-sight smoothing), printed as waypoints in local metres, or drawn over the
chart.
"""

from __future__ import annotations

import argparse
import json
import sys

from usvd.charts import load_chart
from usvd.control.route import ALGORITHMS, DEFAULT_CLEARANCE, NoRoute, RoutePlanner
from usvd.grid import ChartError, OccupancyGrid
from usvd.planning.clearance import Clearance


def _point(text: str) -> tuple[float, float]:
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected X,Y in metres, got {text!r}") from None
    return x, y


def draw(grid: OccupancyGrid, waypoints, path: str) -> None:
    """The chart (white water, black obstacles, grey unknown) with the route, to a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    h, w = grid.shape
    r, (ox, oy) = grid.resolution, grid.origin
    extent = (ox - r / 2, ox + (w - 0.5) * r, oy - r / 2, oy + (h - 0.5) * r)
    shade = np.choose(grid.cells, [1.0, 0.0, 0.6])
    fig, ax = plt.subplots(figsize=(7, 7 * h / w + 0.5))
    ax.imshow(shade, cmap="gray", vmin=0, vmax=1, origin="lower", extent=extent)
    pts = np.asarray(waypoints)
    ax.plot(pts[:, 0], pts[:, 1], "-o", color="tab:blue", ms=3, lw=1.5)
    ax.plot(*pts[0], "s", color="tab:green", ms=8, label="start")
    ax.plot(*pts[-1], "*", color="tab:red", ms=12, label="goal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.legend(loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="usvd plan", description=__doc__.splitlines()[0])
    parser.add_argument(
        "chart", help="chart: GeoJSON, GeoPackage, Shapefile, QGC .plan, .txt, .map, .png, .npy"
    )
    parser.add_argument("--start", type=_point, required=True, help="X,Y metres (east, north)")
    parser.add_argument("--goal", type=_point, required=True, help="X,Y metres (east, north)")
    parser.add_argument("--resolution", type=float, default=1.0, help="metres per cell")
    parser.add_argument("--safety", type=float, default=3.0, help="safety distance, metres")
    parser.add_argument(
        "--clearance", type=float, default=DEFAULT_CLEARANCE.band_m, metavar="M",
        help="prefer water this much beyond the safety distance (0: the paper's shortest path)",
    )  # fmt: skip
    parser.add_argument(
        "--clearance-weight", type=float, default=DEFAULT_CLEARANCE.weight, metavar="W",
        help="cost of a metre at the safety margin, in metres of open water, minus 1",
    )  # fmt: skip
    parser.add_argument("--planner", choices=ALGORITHMS, default="hybrid")
    parser.add_argument(
        "--datum", type=_point, metavar="LAT,LON", help="a GIS chart's datum (default: its centre)"
    )
    parser.add_argument("--cache-dir", metavar="DIR", help="keep a GIS chart's grid here")
    parser.add_argument("--png", metavar="FILE", help="draw the chart and route to FILE")
    parser.add_argument("--json", action="store_true", help="print the route as JSON")
    args = parser.parse_args(argv)
    try:
        chart = load_chart(args.chart, args.resolution, datum=args.datum, cache_dir=args.cache_dir)
        grid = chart.grid
        clearance = Clearance(args.clearance, args.clearance_weight)
        route = RoutePlanner(args.planner, args.safety, clearance=clearance).plan(
            grid, args.start, args.goal
        )
    except (ChartError, NoRoute, ValueError) as exc:
        print(f"usvd plan: {exc}", file=sys.stderr)
        return 1
    if args.json:
        out = {
            "planner": route.planner,
            "reason": route.reason,
            "counts": route.counts,
            "length_m": route.length_m,
            "planning_ms": route.planning_time_s * 1000,
            "nodes_expanded": route.nodes_expanded,
            "waypoints": route.waypoints.tolist(),
        }
        print(json.dumps(out))
    else:
        print(
            f"{route.planner} ({route.reason}): {len(route.waypoints)} waypoints, "
            f"{route.length_m:.1f} m, "
            f"planned in {route.planning_time_s * 1000:.1f} ms "
            f"({route.nodes_expanded} cells expanded)"
        )
        for x, y in route.waypoints:
            print(f"  {x:10.2f} {y:10.2f}")
    if args.png:
        draw(grid, route.waypoints, args.png)
        print(f"wrote {args.png}")
    return 0
