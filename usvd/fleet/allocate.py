"""Which boat samples which station, in what order: the fleet's makespan, least.

OR-tools' vehicle routing with one vehicle per boat, each starting where it is and ending
anywhere (a free arc to a shared end node), its own distance matrix (its planner's, over water
on its own map: `rpc/distances`), its own speed, and a "time" dimension (driving at the cruise
speed plus each station's hold and pump time) whose global span cost makes the solver minimise
the latest finish - the makespan - while the arc cost (the total time) breaks ties. Bottles are
a capacity per boat (one a station). The battery is an "energy" dimension whose capacity is
what the boat says it has left for stations (`usvd.mission.battery.Budget`: charge left minus
its reserve), each arc costing what the boat's own check counts (mAh per metre planned, per
second on station, margins in), and the free arc to the end costing the way home from the last
station: the route must end with the reserve at home, as the boat checks before each station.
A station a boat cannot reach is not allowed to that boat; one no boat can reach is refused
before the solve (`refused`); one the capacities leave out is `unallocated`, with the reason (no
boat's battery holds it even alone, no bottle, or what is left is taken by the others): unlike
a way over water, a battery or a rack can be fresh at the next try.

Why a central solver rather than an auction (`rpc/bid`): the makespan couples every boat's
route, which a sequential auction of marginal costs (CBBA-style) only approximates; the boats'
planners still give the costs (their distance matrices), and the solve runs on the shore,
where a boat's link going down mid-auction cannot leave a station half-awarded.

Plain data: knows nothing of Zenoh or SQLite.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from usvd.mission.battery import Budget

SCALE = 10  # OR-tools wants integers: tenths of seconds
DROP_PENALTY = 10**9  # per station left out: worse than any makespan
MAH_SCALE = 100  # the energy dimension in hundredths of a mAh
NO_WAY = 10**12  # an arc's energy where there is no way: more than any battery
LEFT_OVER = "no boat has the bottles or the battery left for it"


@dataclass(frozen=True)
class Station:
    """A station to allocate: its id and the time spent on it (hold + pump), seconds."""

    id: str
    service_s: float


@dataclass(frozen=True)
class Boat:
    """A boat as the solver sees it. `matrix`: metres over water, index 0 = the boat, 1..K
    the stations in the order given to `allocate` (inf: no way). `busy_s`: time until it is
    free (the station it is on). `bottles`, `energy`: what it has left (None: no limit).
    `home_m`: metres home from the boat (0) and each station (1..K); None: no home, the
    battery counts no way home (as the boat's own check)."""

    name: str
    matrix: np.ndarray
    speed_m_s: float
    busy_s: float = 0.0
    bottles: int | None = None
    energy: Budget | None = None
    home_m: np.ndarray | None = None
    only: frozenset[str] = frozenset()  # stations that must stay with this boat


@dataclass
class Allocation:
    """Each boat's stations in visiting order, the makespan and each boat's finish (seconds),
    the mAh each boat's route needs (home included; 0 without a battery figure); the stations
    no boat can reach (`refused`) and those the bottles and batteries leave out
    (`unallocated`), each with the reason."""

    routes: dict[str, list[str]]
    makespan_s: float
    finish_s: dict[str, float]
    refused: dict[str, str] = field(default_factory=dict)
    need_mah: dict[str, float] = field(default_factory=dict)
    unallocated: dict[str, str] = field(default_factory=dict)


def route_time(boat: Boat, stations: Sequence[Station], order: Sequence[int]) -> float:
    """Seconds for `boat` to visit the station indices `order` (0-based) from where it is."""
    t, here = boat.busy_s, 0
    for i in order:
        t += boat.matrix[here, i + 1] / boat.speed_m_s + stations[i].service_s
        here = i + 1
    return float(t)


def route_need_mah(boat: Boat, stations: Sequence[Station], order: Sequence[int]) -> float:
    """mAh `boat` needs for the station indices `order` and the way home after the last (0
    without an `energy`): what the energy dimension counts."""
    e = boat.energy
    if e is None or not order:
        return 0.0
    metres, seconds, here = 0.0, boat.busy_s, 0
    for i in order:
        metres += boat.matrix[here, i + 1]
        seconds += stations[i].service_s
        here = i + 1
    return e.need(metres + _home(boat, here), seconds)


def allocate(
    stations: Sequence[Station], boats: Sequence[Boat], time_limit_s: float = 5.0
) -> Allocation:
    """Stations to boats, minimising the makespan (see the module docstring)."""
    from ortools.constraint_solver import pywrapcp, routing_enums_pb2

    n, m = len(stations), len(boats)
    refused: dict[str, str] = {}
    allowed: list[list[int]] = []
    for i, st in enumerate(stations):
        ok = [v for v, b in enumerate(boats) if math.isfinite(b.matrix[0, i + 1])]
        pinned = [v for v, b in enumerate(boats) if st.id in b.only]
        ok = [v for v in ok if v in pinned] if pinned else ok
        if not ok:
            refused[st.id] = "no boat can reach it over water"
        allowed.append(ok)
    todo = [i for i in range(n) if allowed[i]]
    if not todo or not boats:
        if not boats:
            refused = {st.id: "no boat to sample it" for st in stations}
        return Allocation({b.name: [] for b in boats}, 0.0, {b.name: 0.0 for b in boats}, refused)
    k = len(todo)
    # nodes: 0..k-1 the stations to do, k..k+m-1 the boats, k+m the end
    manager = pywrapcp.RoutingIndexManager(k + m + 1, m, list(range(k, k + m)), [k + m] * m)
    routing = pywrapcp.RoutingModel(manager)
    finite = [b.matrix[np.isfinite(b.matrix)] for b in boats]
    worst = max(float(f.max()) if f.size else 0.0 for f in finite)
    big = int((worst / min(b.speed_m_s for b in boats) + 1) * SCALE * (k + 1))

    def matrix_index(node: int, v: int) -> int | None:
        if node < k:
            return todo[node] + 1
        if node == k + v:
            return 0
        return None  # another boat's start, or the end

    def time_row(v: int) -> list[list[int]]:
        b = boats[v]
        out = [[0] * (k + m + 1) for _ in range(k + m + 1)]
        for a in range(k + m + 1):
            ia = matrix_index(a, v)
            for c in range(k + m + 1):
                ic = matrix_index(c, v)
                if a == c or c >= k or ia is None:
                    continue  # into a start or the end: nothing to drive
                if ic is None:
                    out[a][c] = big
                    continue
                d = b.matrix[ia, ic]
                # out of its start: after the station it is on (so an unused boat adds nothing)
                serve = stations[todo[c]].service_s + (b.busy_s if a == k + v else 0.0)
                out[a][c] = big if not math.isfinite(d) else int(
                    round((d / b.speed_m_s + serve) * SCALE))  # fmt: skip
        return out

    def energy_row(v: int) -> list[list[int]]:
        """Hundredths of a mAh per arc: to a station, driving there and its time on station
        (and the station the boat is on, out of its start); to the end, the way home."""
        b = boats[v]
        e = b.energy
        out = [[0] * (k + m + 1) for _ in range(k + m + 1)]
        if e is None:
            return out
        for a in range(k):
            out[a][k + m] = _mah(e.need(_home(b, todo[a] + 1), 0.0))
        for a in (*range(k), k + v):
            ia = matrix_index(a, v)
            for c in range(k):
                busy = b.busy_s if a == k + v else 0.0
                out[a][c] = _mah(e.need(b.matrix[ia, todo[c] + 1], stations[todo[c]].service_s
                                        + busy))  # fmt: skip
        return out

    def transit(rows: list[list[int]]) -> int:
        return routing.RegisterTransitCallback(
            lambda i, j: rows[manager.IndexToNode(i)][manager.IndexToNode(j)]
        )

    time_cbs = [transit(time_row(v)) for v in range(m)]
    for v, cb in enumerate(time_cbs):
        routing.SetArcCostEvaluatorOfVehicle(cb, v)
    busiest = max(b.busy_s for b in boats)
    routing.AddDimensionWithVehicleTransits(
        time_cbs, 0, big * 2 + int(busiest * SCALE), True, "time"
    )
    routing.GetDimensionOrDie("time").SetGlobalSpanCostCoefficient(100)
    if any(b.bottles is not None for b in boats):
        demand = routing.RegisterUnaryTransitCallback(
            lambda i: 1 if manager.IndexToNode(i) < k else 0
        )
        caps = [k if b.bottles is None else max(0, b.bottles) for b in boats]
        routing.AddDimensionWithVehicleCapacity(demand, 0, caps, True, "bottles")
    if any(b.energy is not None for b in boats):
        energy_cbs = [transit(energy_row(v)) for v in range(m)]
        caps = [NO_WAY if b.energy is None else max(0, int(b.energy.usable_mah * MAH_SCALE))
                for b in boats]  # fmt: skip
        routing.AddDimensionWithVehicleTransitAndCapacity(energy_cbs, 0, caps, True, "energy")
    for node in range(k):
        index = manager.NodeToIndex(node)
        routing.VehicleVar(index).SetValues([-1, *allowed[todo[node]]])  # -1: dropped
        routing.AddDisjunction([index], DROP_PENALTY)
    params = pywrapcp.DefaultRoutingSearchParameters()
    params.first_solution_strategy = (
        routing_enums_pb2.FirstSolutionStrategy.PARALLEL_CHEAPEST_INSERTION
    )
    params.local_search_metaheuristic = (
        routing_enums_pb2.LocalSearchMetaheuristic.GUIDED_LOCAL_SEARCH
    )
    params.time_limit.FromMilliseconds(max(int(time_limit_s * 1000), 10))
    solution = routing.SolveWithParameters(params)
    routes: dict[str, list[str]] = {b.name: [] for b in boats}
    finish: dict[str, float] = {}
    need: dict[str, float] = {}
    done: set[int] = set()
    left: dict[str, str] = {}
    for v, b in enumerate(boats):
        order: list[int] = []
        if solution is not None:
            index = solution.Value(routing.NextVar(routing.Start(v)))
            while not routing.IsEnd(index):
                order.append(todo[manager.IndexToNode(index)])
                index = solution.Value(routing.NextVar(index))
        routes[b.name] = [stations[i].id for i in order]
        finish[b.name] = route_time(b, stations, order)
        need[b.name] = route_need_mah(b, stations, order)
        done.update(order)
    for i in todo:
        if i not in done:
            left[stations[i].id] = _left_out(stations, i, [boats[v] for v in allowed[i]])
    return Allocation(routes, max(finish.values(), default=0.0), finish, refused, need, left)


def _mah(need: float) -> int:
    return int(math.ceil(need * MAH_SCALE)) if math.isfinite(need) else NO_WAY


def _home(boat: Boat, index: int) -> float:
    """Metres home from matrix index `index` (0: the boat); 0 with no home known."""
    return 0.0 if boat.home_m is None else float(boat.home_m[index])


def _left_out(stations: Sequence[Station], i: int, boats: Sequence[Boat]) -> str:
    """Why station `i`, which the solve left out, fits no boat that can reach it."""
    needs = [(route_need_mah(b, stations, [i]), b) for b in boats]
    if all(b.energy is not None and need > b.energy.usable_mah for need, b in needs):
        need, b = min(needs, key=lambda nb: nb[0] - nb[1].energy.usable_mah)
        return (f"no boat's battery has room for it: {b.name} needs {need:.0f} mAh to get there,"
                f" sample it and get home, with {b.energy.usable_mah:.0f} mAh usable above its"
                " reserve")  # fmt: skip
    if all(b.bottles is not None and b.bottles <= 0 for b in boats):
        return "no boat has a bottle left for it"
    return f"{LEFT_OVER}: the other stations take them"
