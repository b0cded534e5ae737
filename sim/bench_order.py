"""`usvd bench order`: the queue's visiting order over water on random lakes with islands.

For 30 and 100 random stations (reachable charted water) on lake:200 and a 1000 x 1000 lake
(10 m cells, the chart inflated by the safety distance as the planner sees it), from the lake's
start: the time to build the distance matrix (`usvd.campaign.ordering.water_distances`, wall
and CPU), the time to order with the boat's time limit (`campaign.order_time_s` scaled by the
count), the boat's whole `plan_queue` call (checks, matrix and order), and the planned total
against the solver's best in `--best-s` seconds (the same matrix) and against arrival order.
Targets (issue 14): <= 1.03 x the 30 s best, <= 2 s on the boat for 100 stations on 1000 x 1000.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
from scipy import ndimage

from sim.world import random_lake
from usvd.campaign.ordering import order_stations, path_length, water_distances
from usvd.campaign.queue import Stop, plan_queue
from usvd.config import CampaignConfig
from usvd.grid import FREE, OBSTACLE

CASES = ((200, 30), (200, 100), (1000, 30), (1000, 100))


def timed(fn, *args, **kwargs):
    w, c = time.perf_counter(), time.process_time()
    out = fn(*args, **kwargs)
    return out, time.perf_counter() - w, time.process_time() - c


def bench_case(size: int, n: int, seed: int, best_s: float, cfg: CampaignConfig) -> dict:
    lake = random_lake(size, seed)
    grid = lake.chart
    blocked = grid.inflated(lake.safety_m).cells == OBSTACLE
    labels, _ = ndimage.label(~blocked)
    free = np.argwhere((labels == labels[lake.start]) & (grid.cells == FREE))
    rng = np.random.default_rng(seed)
    cells = np.vstack([lake.start, free[rng.choice(len(free), n, replace=False)]])
    water_distances(blocked, cells[:3], grid.resolution, cfg.matrix_cells)  # warm-up (numba)
    dist, matrix_s, matrix_cpu = timed(water_distances, blocked, cells, grid.resolution,
                                       cfg.matrix_cells)  # fmt: skip
    stations = list(range(1, n + 1))
    limit = max(0.1, cfg.order_time_s * n / 100)
    fast, order_s, _ = timed(order_stations, dist, [stations], 0, None, time_limit_s=limit)
    best = order_stations(dist, [stations], 0, None, time_limit_s=best_s)
    arrival = path_length(dist, [0, *stations])
    stops = [Stop(f"s{i}", *grid.cell_to_xy(*c), seq=i) for i, c in enumerate(cells[1:], 1)]
    start = grid.cell_to_xy(*lake.start)
    plan, boat_s, boat_cpu = timed(plan_queue, grid, lake.safety_m, stops, start,
                                   time_limit_s=limit, max_cells=cfg.matrix_cells)  # fmt: skip
    return {
        "lake": lake.name,
        "cells": int(grid.cells.size),
        "stations": n,
        "matrix_s": matrix_s,
        "matrix_cpu_s": matrix_cpu,
        "order_limit_s": limit,
        "order_s": order_s,
        "boat_s": boat_s,
        "boat_cpu_s": boat_cpu,
        "planned_m": fast.distance_m,
        "best_m": best.distance_m,
        "best_s": best_s,
        "arrival_m": arrival,
        "vs_best": fast.distance_m / best.distance_m,
        "vs_arrival": fast.distance_m / arrival,
        "boat_planned_m": plan.distance_m,
        "refused": len(plan.refused),
    }


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="usvd bench order", description=__doc__.splitlines()[0])
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--best-s", type=float, default=30.0, help="the solver's long run, seconds")
    p.add_argument("--sizes", default="200,1000", help="lake sizes, cells a side")
    p.add_argument("--counts", default="30,100", help="numbers of stations")
    p.add_argument("--json", type=Path, help="write the figures here")
    a = p.parse_args(argv)
    cfg = CampaignConfig()
    rows = []
    print(
        f"{'lake':<14} {'n':>4} {'matrix s':>9} {'(cpu)':>6} {'order s':>8} {'boat s':>7} "
        f"{'planned m':>10} {'best m':>9} {'x best':>7} {'arrival m':>10} {'x arrival':>9}"
    )
    for size in (int(s) for s in a.sizes.split(",")):
        for n in (int(c) for c in a.counts.split(",")):
            r = bench_case(size, n, a.seed, a.best_s, cfg)
            rows.append(r)
            print(
                f"{r['lake']:<14} {n:>4} {r['matrix_s']:>9.2f} {r['matrix_cpu_s']:>6.2f} "
                f"{r['order_s']:>8.2f} {r['boat_s']:>7.2f} {r['planned_m']:>10.0f} "
                f"{r['best_m']:>9.0f} {r['vs_best']:>7.3f} {r['arrival_m']:>10.0f} "
                f"{r['vs_arrival']:>9.3f}",
                flush=True,
            )
    if a.json:
        a.json.write_text(json.dumps(rows, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
