"""The allocation: each station to one boat, the fleet's makespan least, constraints kept."""

from __future__ import annotations

import itertools
import math

import numpy as np

from usvd.fleet.allocate import Boat, Station, allocate, route_need_mah, route_time
from usvd.mission.battery import Budget


def line_matrix(start: float, xs: list[float]) -> np.ndarray:
    """Distances along a straight shore: the boat at `start`, stations at `xs`."""
    pts = np.array([start, *xs])
    return np.abs(pts[:, None] - pts[None, :])


def brute_makespan(stations, boats) -> float:
    """The best makespan by trying every split and every order that keeps each boat's battery
    (tiny cases only)."""
    n, best = len(stations), math.inf
    for owners in itertools.product(range(len(boats)), repeat=n):
        worst = 0.0
        for v, b in enumerate(boats):
            mine = [i for i in range(n) if owners[i] == v]
            times = [route_time(b, stations, p) for p in itertools.permutations(mine)
                     if b.energy is None or route_need_mah(b, stations, p) <= b.energy.usable_mah]
            worst = max(worst, min(times, default=math.inf))  # fmt: skip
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
    assert len(alloc.unallocated) == 1 and alloc.refused == {}
    assert next(iter(alloc.unallocated.values())).startswith("no boat has the bottles")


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


def battery(usable_mah: float, per_m_mah: float = 1.0, per_s_mah: float = 0.0) -> Budget:
    """A battery with `usable_mah` above its reserve, 1 mAh a metre, holding free."""
    return Budget(usable_mah, per_m_mah, per_s_mah, capacity_mah=10 * usable_mah)


def home_at(x: float, start: float, xs: list[float]) -> np.ndarray:
    """Metres home (at `x`) from the boat (at `start`) and from each station."""
    return np.abs(np.array([start, *xs]) - x)


def test_a_boat_with_a_small_battery_gets_the_near_stations_and_the_makespan_is_still_the_best():
    xs = [10.0, 20.0, 30.0, 40.0, 50.0, 60.0]
    stations = [Station(f"s{i}", 5.0) for i in range(len(xs))]
    free = [Boat(n, line_matrix(0.0, xs), 1.0, home_m=home_at(0.0, 0.0, xs)) for n in "ab"]
    unlimited = allocate(stations, free, time_limit_s=1.0)
    small = Boat("small", free[0].matrix, 1.0, energy=battery(45.0), home_m=free[0].home_m)
    boats = [small, free[1]]
    alloc = allocate(stations, boats, time_limit_s=1.0)
    # there and back home: 45 mAh reaches 20 m out at most
    assert alloc.routes["small"] and all(xs[int(s[1:])] <= 20.0 for s in alloc.routes["small"])
    assert sorted(itertools.chain(*alloc.routes.values())) == [s.id for s in stations]
    assert alloc.refused == {} and alloc.unallocated == {}
    assert alloc.need_mah["small"] <= 45.0 and alloc.need_mah["b"] == 0.0
    assert alloc.makespan_s == brute_makespan(stations, boats)
    assert alloc.makespan_s > unlimited.makespan_s == brute_makespan(stations, free)


def test_the_way_home_counts_against_the_battery():
    xs = [30.0]
    stations = [Station("s0", 0.0)]
    back = Boat("a", line_matrix(0.0, xs), 1.0, energy=battery(45.0), home_m=home_at(0.0, 0, xs))
    assert allocate(stations, [back], 0.5).routes == {"a": []}  # 30 m there + 30 m home
    there = Boat("a", back.matrix, 1.0, energy=battery(45.0), home_m=home_at(30.0, 0, xs))
    assert allocate(stations, [there], 0.5).routes == {"a": ["s0"]}  # home is the station


def test_time_on_station_costs_battery_too():
    xs = [10.0]
    stations = [Station("s0", 100.0)]
    boat = Boat("a", line_matrix(0.0, xs), 1.0, energy=battery(45.0, per_s_mah=0.3),
                home_m=home_at(0.0, 0.0, xs))  # fmt: skip
    alloc = allocate(stations, [boat], 0.5)  # 20 m + 100 s x 0.3 = 50 mAh
    assert alloc.routes == {"a": []} and "50 mAh" in alloc.unallocated["s0"]


def test_a_station_no_battery_holds_stays_unallocated_naming_the_battery_the_rest_allocated():
    xs = [10.0, 20.0, 200.0]
    stations = [Station(f"s{i}", 0.0) for i in range(3)]
    boats = [Boat(n, line_matrix(0.0, xs), 1.0, energy=battery(u), home_m=home_at(0.0, 0.0, xs))
             for n, u in (("a", 100.0), ("b", 300.0))]  # fmt: skip
    alloc = allocate(stations, boats, time_limit_s=0.5)
    assert set(alloc.unallocated) == {"s2"} and alloc.refused == {}
    assert alloc.unallocated["s2"] == (
        "no boat's battery has room for it: b needs 400 mAh to get there, sample it and get"
        " home, with 300 mAh usable above its reserve"
    )
    assert sorted(itertools.chain(*alloc.routes.values())) == ["s0", "s1"]
    # either side of the boat: each fits alone (20 mAh), not both (40): the generic reason
    sides = [10.0, -10.0]
    tight = Boat("a", line_matrix(0.0, sides), 1.0, energy=battery(30.0),
                 home_m=home_at(0.0, 0.0, sides))  # fmt: skip
    two = allocate(stations[:2], [tight], time_limit_s=0.5)
    assert len(two.routes["a"]) == 1 and len(two.unallocated) == 1
    (why,) = two.unallocated.values()
    assert why.startswith("no boat has the bottles or the battery left for it")
