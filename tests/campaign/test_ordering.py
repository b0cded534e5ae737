"""The order over water: exact on a case small enough to try every order, far better than
arrival order on a lake with islands, and the distances are the water's, not the crow's."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from sim.world import random_lake
from usvd.campaign.ordering import order_stations, path_length, water_distances
from usvd.campaign.queue import Stop, plan_queue
from usvd.grid import FREE, OBSTACLE, OccupancyGrid
from usvd.planning.astar import astar_search


def wall_grid():
    """30 x 30 open water with a wall down the middle, open only at the top."""
    g = np.zeros((30, 30), dtype=bool)
    g[:25, 15] = True
    return g


def test_distances_go_round_the_wall_and_match_astar_where_there_is_no_line_of_sight():
    g = wall_grid()
    cells = np.array([[2, 10], [2, 20], [5, 10]])
    d = water_distances(g, cells, resolution=2.0)
    assert d[0, 2] == pytest.approx(2 * 3.0)  # clear line: the straight distance
    around = astar_search(g, (2, 10), (2, 20)).length
    assert d[0, 1] == pytest.approx(2 * around) and d[0, 1] > 2 * 40
    assert np.allclose(d, d.T) and (np.diag(d) == 0).all()
    island = g.copy()
    island[10:14, 5:9] = True
    island[9, 4:10] = island[14, 4:10] = True
    island[9:15, 4] = island[9:15, 9] = True
    island[10:14, 5:9] = False  # a closed pond
    d = water_distances(island, np.array([[2, 2], [11, 6]]), 1.0)
    assert np.isinf(d[0, 1])


def test_blocks_on_a_big_chart_keep_every_reachable_pair_reachable():
    lake = random_lake(300, 2, resolution=10.0)
    blocked = lake.chart.inflated(lake.safety_m).cells == OBSTACLE
    rng = np.random.default_rng(1)
    from scipy import ndimage

    labels, _ = ndimage.label(~blocked)
    free = np.argwhere(labels == labels[lake.start])
    cells = free[rng.choice(len(free), 12, replace=False)]
    fine = water_distances(blocked, cells, 10.0, max_cells=10**9)
    coarse = water_distances(blocked, cells, 10.0, max_cells=10_000)  # blocks of 3 x 3
    assert np.isfinite(fine).all() and np.isfinite(coarse).all()
    off = np.abs(coarse - fine)[~np.eye(12, dtype=bool)]
    assert np.median(off / fine[~np.eye(12, dtype=bool)]) < 0.05


def brute_force(dist, start, stations, end):
    best = min(
        itertools.permutations(stations),
        key=lambda p: path_length(dist, [start, *p] + ([end] if end is not None else [])),
    )
    return path_length(dist, [start, *best] + ([end] if end is not None else []))


@pytest.mark.parametrize("end", [None, 8])
def test_the_order_is_the_optimum_of_a_case_small_enough_to_try_every_order(end):
    rng = np.random.default_rng(7)
    g = wall_grid()
    free = np.argwhere(~g)
    cells = free[rng.choice(len(free), 9, replace=False)]
    dist = water_distances(g, cells, 1.0)
    stations = list(range(1, 8 if end is not None else 9))
    got = order_stations(dist, [stations], 0, end, time_limit_s=0.5)
    assert sorted(got.order) == stations
    assert got.distance_m == pytest.approx(brute_force(dist, 0, stations, end), rel=1e-6)
    assert got.distance_m == pytest.approx(sum(got.legs_m))


def test_priorities_first_and_kept_chains_stay_in_their_order():
    rng = np.random.default_rng(3)
    pts = rng.uniform(0, 29, (9, 2)).astype(int)
    dist = water_distances(np.zeros((30, 30), dtype=bool), pts, 1.0)
    got = order_stations(dist, [[5, 6], [1, 2, 3, 4, 7, 8]], 0, chains=[[8, 2, 4]])
    assert set(got.order[:2]) == {5, 6}
    k = got.order.index(8)
    assert got.order[k : k + 3] == [8, 2, 4]


def test_on_a_lake_with_islands_the_order_beats_arrival_order():
    lake = random_lake(200, 5, resolution=5.0)
    grid = lake.chart
    blocked = grid.inflated(lake.safety_m).cells == OBSTACLE
    rng = np.random.default_rng(0)
    from scipy import ndimage

    labels, _ = ndimage.label(~blocked)
    free = np.argwhere((labels == labels[lake.start]) & (grid.cells == FREE))
    cells = free[rng.choice(len(free), 30, replace=False)]
    stops = [Stop(f"s{i}", *grid.cell_to_xy(*c)[::1], seq=i) for i, c in enumerate(cells)]
    start = grid.cell_to_xy(*lake.start)
    plan = plan_queue(grid, lake.safety_m, stops, start, previous=[s.task_id for s in stops])
    assert sorted(plan.order) == sorted(s.task_id for s in stops) and not plan.refused
    assert plan.distance_m < 0.5 * plan.previous_m  # arrival order: the file's
    kept = plan_queue(grid, lake.safety_m, stops, start, previous=plan.order, keep_order=True)
    assert kept.order == plan.order and kept.distance_m == pytest.approx(plan.distance_m)


def test_stops_on_land_or_cut_off_from_the_boat_are_refused():
    cells = np.zeros((20, 20), dtype=np.uint8)
    cells[8:13, 8:13] = OBSTACLE
    cells[10, 10] = FREE  # a puddle inside the rock
    grid = OccupancyGrid(cells, 2.0)
    stops = [Stop("rock", *grid.cell_to_xy(9, 9)), Stop("puddle", *grid.cell_to_xy(10, 10)),
             Stop("off", 500.0, 0.0), Stop("ok", *grid.cell_to_xy(2, 2))]  # fmt: skip
    plan = plan_queue(grid, 1.0, stops, grid.cell_to_xy(18, 18))
    assert plan.order == ["ok"]
    assert plan.refused == {
        "rock": "off the chart, on land or in a no-go zone",
        "off": "off the chart, on land or in a no-go zone",
        "puddle": "cannot be reached over water from the boat",
    }
