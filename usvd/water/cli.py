"""`usvd data export`: the water readings of a state directory as CSV, GeoJSON and a GeoTIFF
surface of one quantity over the chart's water.

Reads `water.sqlite3` while the daemon may be writing it (WAL: nothing waits). Times are the
mission clock's seconds (`--since`, `--until`, the `time_mission_s` column). The GeoTIFF is
placed on the chart the daemon ran with: the chart section it kept in the state directory
(`usvd.mapstore.stored_chart_config`), or `--config FILE`'s, loaded as the daemon loads it.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

from usvd.charts.chart import Chart
from usvd.config import ChartConfig, Config, ConfigError, load_config
from usvd.grid import ChartError
from usvd.mapstore import stored_chart_config
from usvd.water.export import write_csv, write_geojson
from usvd.water.store import WATER_DB_NAME, WaterStore, WaterStoreError
from usvd.water.surface import SurfaceError, interpolate, write_geotiff


class ExportError(Exception):
    """What stops the export, said to the user (exit 1)."""


def _seconds(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        v = math.nan
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"expected mission-clock seconds, got {text!r}")
    return v


def _metres(text: str) -> float:
    v = _seconds(text) if text else math.nan
    if not v > 0:
        raise argparse.ArgumentTypeError(f"expected a positive number of metres, got {text!r}")
    return v


def chart_of(state_dir: Path, config: Config | None) -> Chart:
    """The chart the daemon used: `config`'s, else the one it kept in `state_dir`."""
    from usvd.daemon import load_chart  # the daemon's own loading (and its chart cache)

    if config is None:
        kept = stored_chart_config(state_dir)
        if kept is None:
            raise ExportError(
                f"no chart recorded in {state_dir} (the daemon keeps it from its first run "
                "with this version): give --config FILE, the daemon's config"
            )
        try:
            config = Config(state_dir=str(state_dir), chart=ChartConfig(**kept))
        except ValueError as exc:
            raise ExportError(f"the chart recorded in {state_dir} cannot be used: {exc}") from None
    try:
        return load_chart(config)
    except (ChartError, OSError) as exc:
        raise ExportError(f"chart: {exc}") from None


def export(args: argparse.Namespace, state_dir: Path, config: Config | None) -> list[str]:
    """Write what `args` asks; returns one line per file written."""
    done = []
    with WaterStore(state_dir / WATER_DB_NAME) as store:
        units = store.quantities()
        if args.quantity is not None and args.quantity not in units:
            known = ", ".join(units) or "none"
            raise ExportError(f"no readings of {args.quantity!r} in {state_dir} (stored: {known})")
        span = (args.since, args.until, args.quantity)
        if args.csv:
            t = time.perf_counter()
            n = write_csv(store, span, args.csv)
            done.append(f"{n} reading(s) -> {args.csv} ({time.perf_counter() - t:.1f} s)")
        if args.geojson:
            t = time.perf_counter()
            n, unplaced = write_geojson(store, span, args.geojson)
            done.append(
                f"{n} placed reading(s) -> {args.geojson} ({unplaced} unplaced left out, "
                f"{time.perf_counter() - t:.1f} s)"
            )
        if args.geotiff:
            t = time.perf_counter()
            chart = chart_of(state_dir, config)
            x, y, v = store.placed(*span)
            res = args.resolution or chart.grid.resolution
            surface = interpolate(chart, x, y, v, res, args.max_distance)
            write_geotiff(surface, args.geotiff, args.quantity, units[args.quantity])
            h, w = surface.values.shape
            done.append(
                f"{args.quantity} surface {w} x {h} at {res:g} m from {surface.readings} "
                f"reading(s) in {surface.cells_measured} cell(s) -> {args.geotiff} "
                f"({time.perf_counter() - t:.1f} s)"
            )
    return done


def main(argv: list[str]) -> int:
    """`usvd data export [--state-dir DIR | --config FILE] [--csv F] [--geojson F]
    [--geotiff F --quantity Q [--resolution M]] [--since T] [--until T]`."""
    parser = argparse.ArgumentParser(prog="usvd data", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="action", required=True)
    exp = sub.add_parser("export", help="write CSV, GeoJSON and/or a GeoTIFF surface")
    exp.add_argument("--state-dir", type=Path, help="state directory (default: the config's)")
    exp.add_argument("--config", help="the daemon's config file: its state_dir and chart")
    exp.add_argument("--csv", type=Path, help="CSV file of the readings")
    exp.add_argument("--geojson", type=Path, help="GeoJSON file of the placed readings")
    exp.add_argument("--geotiff", type=Path, help="GeoTIFF of --quantity's surface")
    exp.add_argument("--quantity", help="only this quantity (needed for --geotiff)")
    exp.add_argument("--since", type=_seconds, help="from this mission-clock time (s)")
    exp.add_argument("--until", type=_seconds, help="to this mission-clock time (s)")
    exp.add_argument("--resolution", type=_metres, help="GeoTIFF pixel, m (default: the chart's)")
    exp.add_argument(
        "--max-distance", type=_metres, default=100.0,
        help="GeoTIFF: nodata farther than this from any reading, m (default 100)",
    )  # fmt: skip
    args = parser.parse_args(argv)
    if not (args.csv or args.geojson or args.geotiff):
        parser.error("export needs --csv FILE, --geojson FILE and/or --geotiff FILE")
    if args.geotiff and not args.quantity:
        parser.error("--geotiff needs --quantity Q")
    try:
        config = load_config(args.config) if args.config else None
        state_dir = args.state_dir or (config or load_config()).state_path()
        if not (state_dir / WATER_DB_NAME).is_file():
            raise ExportError(f"no water readings in {state_dir} (no {WATER_DB_NAME})")
        lines = export(args, state_dir, config)
    except ConfigError as exc:
        print(exc, file=sys.stderr)
        return 1
    except (ExportError, SurfaceError, WaterStoreError) as exc:
        print(f"usvd data export: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:
        print(f"usvd data export: cannot write {exc.filename}: {exc.strerror}", file=sys.stderr)
        return 1
    for line in lines:
        print(line)
    return 0
