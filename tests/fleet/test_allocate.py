"""The allocation: each station to one boat, the fleet's makespan least, constraints kept."""

from __future__ import annotations

import itertools
import math

import numpy as np

from usvd.fleet.allocate import Boat, Station, allocate, route_time


def line_matrix(start: float, xs: list[float]) -> np.ndarray:
    """Distances along a straight shore: the boat at `start`, stations at `xs`."""
    pts = np.array([start, *xs])
    return np.abs(pts[:, None] - pts[None, :])


def brute_makespan(stations, boats) -> float:
    """The best makespan by trying every split and every order (tiny cases only)."""
    n, best = len(stations), math.inf
    for owners in itertools.product(range(len(boats)), repeat=n):
        worst = 0.0
        for v, b in enumerate(boats):
            mine = [i for i in range(n) if owners[i] == v]
            worst = max(worst, min(route_time(b, stations, p) for p in itertools.permutations(mine))
                        if mine else b.busy_s)  # fmt: skip
        best = min(best, worst)
    return best


def test_two_boats_at_either_end_split_the_shore_and_the_makespan_is_the_best():
    xs = [0.0, 10.0, 20.0, 80.0, 90.0, 100.0]
    stations = [Station(f"s{i}", 5.0) for i in range(len(xs))]
    boats = [Boat("a", line_matrix(0.0, xs), 1.0), Boat("b", line_matrix(100.0, xs), 1.0)]
    alloc = allocate(stations, boats, time_limit_s=1.0)
    assert sorted(alloc.routes["a"]) == ["s0", "s1", "s2"]
    assert sorted(alloc.routes["b"]) == ["s3", "s4", "s5"]
    assert alloc.makespan_s == brute_makespan(stations, boats) == 35.0
    assert sorted(itertools.chain(*alloc.routes.values())) == sorted(s.id for s in stations)


def test_random_small_cases_match_the_brute_force_best():
    rng = np.random.default_rng(4)
    for _ in range(5):
        pts = rng.uniform(0, 100, size=(5, 2))
        starts = rng.uniform(0, 100, size=(2, 2))
        stations = [Station(f"s{i}", float(rng.uniform(0, 20))) for i in range(5)]
        boats = []
        for v, s in enumerate(starts):
            allp = np.vstack([s, pts])
            m = np.hypot(*(allp[:, None, :] - allp[None, :, :]).transpose(2, 0, 1))
            boats.append(Boat(f"b{v}", m, 1.5))
        alloc = allocate(stations, boats, time_limit_s=1.0)
        assert alloc.makespan_s <= brute_makespan(stations, boats) + 0.5  # tenths of seconds


def test_a_station_one_boat_cannot_reach_goes_to_another_and_one_nobody_reaches_is_refused():
    xs = [10.0, 20.0, 30.0]
    a, b = line_matrix(0.0, xs), line_matrix(0.0, xs)
    a[0, 1] = a[1, 0] = a[1, 2] = a[2, 1] = a[1, 3] = a[3, 1] = np.inf  # a cannot reach s0
    a[0, 3] = b[0, 3] = np.inf  # nobody reaches s2
    for m in (a, b):
        m[3, :] = m[:, 3] = np.inf
        m[3, 3] = 0.0
    stations = [Station(f"s{i}", 0.0) for i in range(3)]
    alloc = allocate(stations, [Boat("a", a, 1.0), Boat("b", b, 1.0)], time_limit_s=0.5)
    assert "s0" in alloc.routes["b"]
    assert alloc.refused == {"s2": "no boat can reach it over water"}
    assert "s2" not in itertools.chain(*alloc.routes.values())


def test_bottles_cap_a_boat_and_what_no_boat_has_room_for_is_named():
    xs = [1.0, 2.0, 3.0, 4.0]
    stations = [Station(f"s{i}", 0.0) for i in range(4)]
    near = Boat("near", line_matrix(0.0, xs), 1.0, bottles=1)
    far = Boat("far", line_matrix(500.0, xs), 1.0, bottles=2)
    alloc = allocate(stations, [near, far], time_limit_s=0.5)
    assert len(alloc.routes["near"]) == 1 and len(alloc.routes["far"]) == 2
    assert len(alloc.refused) == 1
    assert next(iter(alloc.refused.values())).startswith("no boat has the bottles")


def test_pinned_stations_stay_with_their_boat_and_a_busy_boat_starts_late():
    xs = [0.0, 1.0]
    stations = [Station("s0", 0.0), Station("s1", 0.0)]
    busy = Boat("busy", line_matrix(0.0, xs), 1.0, busy_s=100.0, only=frozenset({"s0"}))
    idle = Boat("idle", line_matrix(50.0, xs), 1.0)
    alloc = allocate(stations, [busy, idle], time_limit_s=0.5)
    assert alloc.routes == {"busy": ["s0"], "idle": ["s1"]}
    assert alloc.finish_s["busy"] == 100.0
    free = allocate(stations, [Boat("busy", busy.matrix, 1.0, busy_s=100.0), idle], 0.5)
    assert free.routes == {"busy": [], "idle": ["s1", "s0"]} and free.makespan_s == 100.0
