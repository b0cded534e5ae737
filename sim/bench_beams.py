"""`usvd bench beams`: how early a wall is mapped by wide and narrow beams, and what a scan costs.

A straight wall across open water (1 m cells, the daemon's default chart resolution); the boat
drives at it at `--speed` (1.5 m/s) head on and at 45 degrees, scanning at `--rate` (5 Hz,
the DISTANCE_SENSOR rate the daemon asks for) with
- `proximity 45`: Rover's proximity sectors (PRX1_TYPE 10 in SITL): eight DISTANCE_SENSOR
  messages (ids 10-17, orientations 0-7), each the distance along its sector's centre ray,
  as real MAVLink 2 bytes through `usvd.scans`;
- `lidar 3`: OBSTACLE_DISTANCE, 30 rays 3 degrees apart over the bow's 90 degrees;
- `proximity 45, no arcs`: the sectors with the arc evidence switched off (the mapper before
  the wide-beam model: a hit only where the beam is at most two cells wide).
Each scan goes through the daemon's cut (`sensor.range_m`, `--range`) and `ScanMapper.apply`
with the true pose. Printed per sensor and approach: the distance from the boat to the first
wall cell mapped as an obstacle (and to the wall), the cells wrongly mapped by then, and at
the end of the run (the boat 1 m from the wall); then the mapper's cost per scan (median and
p99 microseconds: one DISTANCE_SENSOR sector, one OBSTACLE_DISTANCE scan, one full proximity
round of eight sectors from their MAVLink messages, merged into one scan as the daemon does).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time

import numpy as np

from sim.obstacle_sensor import ObstacleSensor
from usvd.autopilot import mavlink, obstacle_rays
from usvd.clocks import SourceClock
from usvd.grid import FREE, OBSTACLE, OccupancyGrid
from usvd.obstacles import ARC, ScanMapper
from usvd.scans import scan_rays
from usvd.services.inputs import limit_rays, merged_rounds

SIZE = 100  # cells a side, 1 m
WALL_ROW = 80
MAX_CM = 20000


def _world() -> OccupancyGrid:
    cells = np.full((SIZE, SIZE), FREE, dtype=np.uint8)
    cells[WALL_ROW, :] = OBSTACLE
    return OccupancyGrid(cells, 1.0, (0.0, 0.0))


def _wire(msg):
    """`msg` through MAVLink 2 bytes, as the daemon receives it."""
    tx = mavlink.MAVLink(None, 1, 1)
    (out,) = mavlink.MAVLink(None).parse_buffer(msg.pack(tx))
    return out


def _proximity(caster: ObstacleSensor, x: float, y: float, heading: float, ms: int) -> list:
    d = caster.cast(x, y, heading + np.arange(8) * math.pi / 4)
    cm = np.where(np.isfinite(d), np.round(d * 100), MAX_CM).astype(int)
    return [
        _wire(
            mavlink.MAVLink_distance_sensor_message(
                ms, 0, MAX_CM, int(cm[i]), mavlink.MAV_DISTANCE_SENSOR_LASER, 10 + i, i, 0
            )
        )
        for i in range(8)
    ]


def _lidar(caster: ObstacleSensor, x: float, y: float, heading: float, ms: int) -> list:
    angles = np.radians(-45.0 + 3.0 * np.arange(30))
    d = caster.cast(x, y, heading + angles)
    max_cm = int(caster.max_range * 100)
    cm = np.where(np.isfinite(d), np.round(d * 100), max_cm + 1).astype(int).tolist()
    cm += [65535] * (72 - len(cm))
    return [
        _wire(
            mavlink.MAVLink_obstacle_distance_message(
                ms * 1000, 0, cm, 3, 10, max_cm, increment_f=3.0, angle_offset=-45.0, frame=12
            )
        )
    ]


SENSORS = {
    "proximity 45": (_proximity, ARC),
    "lidar 3": (_lidar, ARC),
    "proximity 45, no arcs": (_proximity, 0),
}


def approach(
    sensor: str, approach_deg: float, speed: float, range_m: float, rate_hz: float
) -> dict:
    """Drive at the wall; where the first wall cell was mapped from, and what else was."""
    truth = _world()
    known = OccupancyGrid(np.full(truth.shape, FREE, dtype=np.uint8), 1.0, (0.0, 0.0))
    mapper = ScanMapper(known)
    measure, arc = SENSORS[sensor]
    caster = ObstacleSensor(truth, 200.0 if measure is _proximity else 30.0, step=0.1)
    heading = math.radians(approach_deg)
    wall_y = WALL_ROW - 0.5  # the wall's southern edge
    x, y = SIZE / 2 - math.tan(heading) * (wall_y - 20.0), 20.0
    clock = SourceClock()
    first = None
    t = 0.0
    while wall_y - y > 1.0:
        ms = int(t * 1000)
        for msg in measure(caster, x, y, heading, ms):
            rays = limit_rays(scan_rays(msg, clock), range_m, 90.0)
            mapper.apply(known, rays, x, y, math.pi / 2 - heading, arc)
        wall = np.argwhere((known.cells == OBSTACLE) & (truth.cells == OBSTACLE))
        if first is None and len(wall):
            xy = np.array([known.cell_to_xy(r, c) for r, c in wall])
            first = {
                "cell_m": round(float(np.hypot(xy[:, 0] - x, xy[:, 1] - y).min()), 2),
                "wall_m": round(wall_y - y, 2),
                "false_cells": int(((known.cells == OBSTACLE) & (truth.cells != OBSTACLE)).sum()),
            }
        t += 1.0 / rate_hz
        x += speed / rate_hz * math.sin(heading)
        y += speed / rate_hz * math.cos(heading)
    return {
        "sensor": sensor,
        "approach_deg": approach_deg,
        "range_m": range_m,
        "first": first,
        "wall_cells_at_end": int(((known.cells == OBSTACLE) & (truth.cells == OBSTACLE)).sum()),
        "false_cells_at_end": int(((known.cells == OBSTACLE) & (truth.cells != OBSTACLE)).sum()),
    }


def cost(range_m: float, n: int) -> dict:
    """Median and p99 microseconds of ScanMapper.apply per scan kind, wall in range."""
    truth = _world()
    known = OccupancyGrid(np.full(truth.shape, FREE, dtype=np.uint8), 1.0, (0.0, 0.0))
    mapper = ScanMapper(known)
    clock = SourceClock()
    x, y = SIZE / 2, WALL_ROW - range_m / 2
    sector = limit_rays(
        scan_rays(_proximity(ObstacleSensor(truth, 200.0), x, y, 0.0, 0)[0], clock), range_m, 90.0
    )
    lidar = limit_rays(
        obstacle_rays(_lidar(ObstacleSensor(truth, 30.0), x, y, 0.0, 0)[0], clock), range_m, 90.0
    )
    wire = _proximity(ObstacleSensor(truth, 200.0), x, y, 0.0, 0)
    out = {}
    jobs = {
        "distance_sensor_sector": lambda: mapper.apply(known, sector, x, y, math.pi / 2),
        "obstacle_distance_scan": lambda: mapper.apply(known, lidar, x, y, math.pi / 2),
        "proximity_round_8_sectors_from_bytes": lambda: [
            mapper.apply(known, limit_rays(rays, range_m, 90.0), x, y, math.pi / 2)
            for _, rays in merged_rounds([(0.0, scan_rays(m, clock)) for m in wire], {})
        ],
    }
    for name, job in jobs.items():
        job()
        times = []
        for _ in range(n):
            t0 = time.perf_counter()
            job()
            times.append(time.perf_counter() - t0)
        us = np.array(times) * 1e6
        out[name] = {
            "median_us": round(float(np.median(us)), 1),
            "p99_us": round(float(np.percentile(us, 99)), 1),
        }
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="usvd bench beams", description=__doc__.split("\n")[0])
    ap.add_argument("--speed", type=float, default=1.5, help="m/s towards the wall")
    ap.add_argument(
        "--range",
        type=float,
        action="append",
        dest="ranges",
        metavar="M",
        help="the daemon's sensor.range_m (repeatable; default 10 and 30)",
    )
    ap.add_argument("--rate", type=float, default=5.0, help="scans per second (the daemon asks 5)")
    ap.add_argument("--repeats", type=int, default=500, help="scans timed per kind")
    ap.add_argument("--json", metavar="FILE")
    args = ap.parse_args(argv)
    ranges = args.ranges or [10.0, 30.0]
    rows = [
        approach(sensor, angle, args.speed, r, args.rate)
        for r in ranges
        for sensor in SENSORS
        for angle in (0.0, 45.0)
    ]
    stop_m = args.speed**2 / (2 * 0.5)  # Rover's WP_ACCEL 0.5 m/s^2
    print(
        f"wall approach at {args.speed} m/s, scans at {args.rate:g} Hz, 1 m cells "
        f"(stopping distance at WP_ACCEL 0.5: {stop_m:.2f} m)"
    )
    print(
        f"{'sensor':<24}{'range':>6}{'angle':>6}{'first cell m':>13}{'wall m':>8}"
        f"{'false':>6}{'wall cells':>11}{'false end':>10}"
    )
    for r in rows:
        f = r["first"] or {"cell_m": math.nan, "wall_m": math.nan, "false_cells": 0}
        print(
            f"{r['sensor']:<24}{r['range_m']:>6.0f}{r['approach_deg']:>6.0f}"
            f"{f['cell_m']:>13.2f}{f['wall_m']:>8.2f}{f['false_cells']:>6}"
            f"{r['wall_cells_at_end']:>11}{r['false_cells_at_end']:>10}"
        )
    costs = {r: cost(r, args.repeats) for r in ranges}
    print("\nScanMapper cost per scan (microseconds, this machine)")
    for r, c in costs.items():
        for name, v in c.items():
            print(
                f"  range {r:>4.0f} m  {name:<40}median {v['median_us']:>8.1f}  "
                f"p99 {v['p99_us']:>8.1f}"
            )
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"approaches": rows, "cost": costs}, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
