"""`usvd sim` (also `python -m sim.autopilot`): its flags, the simulator they describe, and the
loop that serves it until SIGINT / SIGTERM or --duration.

Apart from the vehicle so that the command line is only a way to build and run one; tests and
the demo build `SimAutopilot` directly.
"""

from __future__ import annotations

import argparse
import math
import signal
import sys

import numpy as np

from sim.autopilot.config import SimConfig
from sim.autopilot.params import ROVER_PARAMS
from sim.autopilot.vehicle import SimAutopilot
from sim.boat import BoatParams
from sim.relays import relay_params
from sim.scanner import STAMPS
from usvd import mavsign
from usvd.charts import is_gis, load_chart
from usvd.fence import Fence
from usvd.grid import FREE, ChartError, OccupancyGrid

HOME = (47.0, 8.0)  # the datum of the built-in worlds and picture charts


def _pair(text: str) -> tuple[float, float]:
    try:
        a, b = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected two numbers A,B, got {text!r}") from None
    return a, b


def _outage(text: str) -> tuple[float, float]:
    """AT_S:DURATION_S -> (start, end) simulated seconds."""
    try:
        at, duration = (float(v) for v in text.split(":"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected AT_S:DURATION_S, got {text!r}") from None
    if not (math.isfinite(at) and math.isfinite(duration) and at >= 0 and duration > 0):
        raise argparse.ArgumentTypeError(f"need AT_S >= 0 and DURATION_S > 0, got {text!r}")
    return at, at + duration


def _param(text: str) -> tuple[str, float]:
    name, sep, value = text.partition("=")
    if not sep or name not in ROVER_PARAMS:
        known = ", ".join(ROVER_PARAMS)
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE with NAME one of {known}")
    try:
        return name, float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{name}: {value!r} is not a number") from None


def _relays(text: str) -> tuple[int, ...]:
    try:
        instances = tuple(int(v) for v in text.split(",") if v.strip())
        relay_params(instances)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected relay numbers like 0,2: {exc}") from None
    return instances


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="usvd sim",
        description="Simulated boat + ArduPilot Rover autopilot serving MAVLink 2.",
    )
    src = ap.add_mutually_exclusive_group()
    src.add_argument("--world", default="paper30", help="paper30, paper80 or lake:SIZE:SEED")
    src.add_argument(
        "--truth", metavar="FILE",
        help="truth chart file: GeoJSON, GeoPackage, Shapefile, QGC .plan, or ASCII/.png/.npy/.map",
    )  # fmt: skip
    ap.add_argument("--resolution", type=float, default=1.0, help="cell size of --truth, m")
    ap.add_argument("--cache-dir", metavar="DIR", help="keep a GIS --truth's grid here")
    ap.add_argument("--start", type=_pair, metavar="ROW,COL", help="start cell (with --truth)")
    ap.add_argument("--heading", type=float, help="initial heading, degrees from north")
    ap.add_argument(
        "--home", type=_pair, metavar="LAT,LON",
        help=f"chart datum (default: a GIS --truth's centre, as the daemon's; else {HOME})",
    )  # fmt: skip
    ap.add_argument(
        "--listen", action="append", metavar="URL",
        help="tcp:HOST:PORT (port 0 = any free port), udpin:HOST:PORT or udp:HOST:PORT; "
        "repeat for more links (default tcp:127.0.0.1:5760)",
    )  # fmt: skip
    ap.add_argument("--speedup", type=float, default=1.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--gps-fix-after", type=float, default=10.0, metavar="S")
    ap.add_argument("--ekf-after", type=float, default=40.0, metavar="S")
    ap.add_argument(
        "--gps-outage", type=_outage, action="append", default=[], metavar="AT_S:DURATION_S",
        help="GPS receiver off from AT_S for DURATION_S simulated seconds (repeatable); "
        "as SIM_GPS1_ENABLE=0 on SITL, which --param / PARAM_SET also do",
    )  # fmt: skip
    ap.add_argument("--stream-rate", type=float, default=1.0, metavar="HZ")
    ap.add_argument("--calm", action="store_true", help="no current or wind")
    ap.add_argument("--sensor-range", type=float, default=30.0, metavar="M")
    ap.add_argument(
        "--scanner-stamp", choices=STAMPS, default="unix",
        help="the scanner component's OBSTACLE_DISTANCE.time_usec: UNIX-epoch (default, as "
        "companion lidar drivers do) or its time since boot",
    )  # fmt: skip
    ap.add_argument("--scanner-rate", type=float, default=10.0, metavar="HZ")
    ap.add_argument(
        "--scanner-clock-offset", type=float, default=0.0, metavar="S",
        help="the scanner computer's UNIX clock minus GPS time (unix stamps)",
    )  # fmt: skip
    ap.add_argument("--propulsion", choices=("differential", "rudder"), default="differential")
    ap.add_argument("--fs-gcs-enable", action="store_true", help="FS_GCS_ENABLE=1")
    ap.add_argument("--fs-gcs-sysid", type=int, metavar="ID", help="SYSID_MYGCS (default 255)")
    ap.add_argument(
        "--relays", type=_relays, default=(0,), metavar="N,N",
        help="relay instances that exist (RELAYn_FUNCTION=1; default 0, as Rover SITL; "
        "'' for none); DO_SET_RELAY for any other is FAILED",
    )  # fmt: skip
    ap.add_argument(
        "--fence",
        metavar="FILE",
        help="geofence stored at boot: a QGroundControl .plan (its geoFence) or a geoFence object",
    )
    ap.add_argument(
        "--battery-mah", type=float, metavar="MAH",
        help="battery capacity (BATT_CAPACITY, default 20000 mAh), drained by thrust and time",
    )  # fmt: skip
    ap.add_argument("--param", type=_param, action="append", default=[], metavar="NAME=VALUE")
    ap.add_argument("--duration", type=float, metavar="S", help="stop after S simulated seconds")
    ap.add_argument(
        "--nmea", metavar="udp:HOST:PORT",
        help="a sonde on the boat sending MTW, DPT and XDR (pH, DO, COND) there at 1.5 Hz",
    )  # fmt: skip
    ap.add_argument(
        "--signing-key-file", metavar="FILE",
        help="MAVLink 2 signing: sign what we send, drop and count unsigned/invalid frames",
    )  # fmt: skip
    return ap


def _start_cell(grid: OccupancyGrid) -> tuple[int, int]:
    """The free cell nearest the chart's centre."""
    free = np.argwhere(grid.cells == FREE)
    if free.size == 0:
        raise ValueError("the truth chart has no free cell to start in")
    centre = (np.array(grid.shape) - 1) / 2
    r, c = free[np.argmin(np.hypot(*(free - centre).T))]
    return int(r), int(c)


def make_sim(args: argparse.Namespace) -> SimAutopilot:
    """The simulator `usvd sim` ARGS describe; ValueError naming a flag that makes no sense."""
    for flag, value in (("--heading", args.heading), ("--duration", args.duration)):
        if value is not None and not math.isfinite(value):
            raise ValueError(f"{flag} must be a finite number, got {value}")
    if args.duration is not None and args.duration <= 0:
        raise ValueError(f"--duration must be positive, got {args.duration}")
    params = {**relay_params(args.relays), **dict(args.param)}
    if args.fs_gcs_enable:
        params["FS_GCS_ENABLE"] = 1
    if args.battery_mah is not None:
        params["BATT_CAPACITY"] = args.battery_mah
    if args.fs_gcs_sysid is not None:
        params["SYSID_MYGCS"] = args.fs_gcs_sysid
    config = SimConfig(
        speedup=args.speedup,
        seed=args.seed,
        gps_fix_s=args.gps_fix_after,
        ekf_s=args.ekf_after,
        gps_outages=tuple(args.gps_outage),
        stream_rate_hz=args.stream_rate,
        sensor_range_m=args.sensor_range,
        scanner_stamp=args.scanner_stamp,
        scanner_rate_hz=args.scanner_rate,
        scanner_clock_offset_s=args.scanner_clock_offset,
        disturbances=not args.calm,
        params=params,
        signing_key=mavsign.signing_key(args.signing_key_file) if args.signing_key_file else None,
        fence=Fence.from_plan(args.fence) if args.fence else None,
    )
    boat = BoatParams(propulsion=args.propulsion)
    home = args.home
    if args.truth:
        chart = load_chart(
            args.truth, args.resolution, datum=home or (None if is_gis(args.truth) else HOME),
            cache_dir=args.cache_dir,
        )  # fmt: skip
        truth, home = chart.grid, chart.datum
        cell = tuple(int(v) for v in args.start) if args.start else _start_cell(truth)
        if not (0 <= cell[0] < truth.shape[0] and 0 <= cell[1] < truth.shape[1]):
            raise ValueError(f"start cell {cell} is off the {truth.shape} chart")
        if truth.cells[cell] != FREE:
            raise ValueError(f"start cell {cell} is not free water")
        heading = math.radians(args.heading or 0.0)
        sim = SimAutopilot(truth, truth.cell_to_xy(*cell), heading, home, config, boat)
    else:
        from sim.world import get_world

        world = get_world(args.world)
        sim = SimAutopilot.from_world(world, home or HOME, config, boat_params=boat)
        if args.heading is not None:
            sim.boat.state.heading = math.radians(args.heading) % (2 * math.pi)
    return sim


def main(argv: list[str] | None = None) -> int:
    """`usvd sim`: serve the simulated boat until SIGINT / SIGTERM (or --duration)."""
    args = build_parser().parse_args(argv)
    try:
        sim = make_sim(args)
        for url in args.listen or ["tcp:127.0.0.1:5760"]:
            link = sim.add_link(url)
            verb = "listening on" if not link.url.startswith("udp:") else "sending to"
            print(f"{verb} {link.url}", flush=True)
        if args.nmea:
            sim.attach_sonde(args.nmea)
            print(f"sonde sending NMEA to {args.nmea}", flush=True)
    except ChartError as exc:
        print(f"usvd sim: --truth {exc}", file=sys.stderr)
        return 1
    except (ValueError, OSError) as exc:
        print(f"usvd sim: {exc}", file=sys.stderr)
        return 2
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: sim.stop())
    try:
        sim.run(args.duration)
    finally:
        if sim.config.signing_key is not None:
            dropped = sum(lk.rejected + mavsign.rejected(lk.mav) for lk in sim.links)
            print(f"dropped {dropped} unsigned or badly signed MAVLink frames", flush=True)
        sim.close()
    return 0
