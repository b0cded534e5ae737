"""Which boat samples which station, in what order: the fleet's makespan, least.

OR-tools' vehicle routing with one vehicle per boat, each starting where it is and ending
anywhere (a free arc to a shared end node), its own distance matrix (its planner's, over water
on its own map: `rpc/distances`), its own speed, and a "time" dimension (driving at the cruise
speed plus each station's hold and pump time) whose global span cost makes the solver minimise
the latest finish - the makespan - while the arc cost (the total time) breaks ties. Bottles are
a capacity per boat (one a station), battery a distance capacity (metres it can still drive,
when known). A station a boat cannot reach is not allowed to that boat; one no boat can reach
is refused before the solve; one the capacities leave out is dropped (named).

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

SCALE = 10  # OR-tools wants integers: tenths of seconds
DROP_PENALTY = 10**9  # per station left out: worse than any makespan


@dataclass(frozen=True)
class Station:
    """A station to allocate: its id and the time spent on it (hold + pump), seconds."""

    id: str
    service_s: float


@dataclass(frozen=True)
class Boat:
    """A boat as the solver sees it. `matrix`: metres over water, index 0 = the boat, 1..K
    the stations in the order given to `allocate` (inf: no way). `busy_s`: time until it is
    free (the station it is on). `bottles`, `range_m`: what it has left (None: no limit)."""

    name: str
    matrix: np.ndarray
    speed_m_s: float
    busy_s: float = 0.0
    bottles: int | None = None
    range_m: float | None = None
    only: frozenset[str] = frozenset()  # stations that must stay with this boat


@dataclass
class Allocation:
    """Each boat's stations in visiting order, the makespan and each boat's finish (seconds),
    and the stations left out with the reason."""

    routes: dict[str, list[str]]
    makespan_s: float
    finish_s: dict[str, float]
    refused: dict[str, str] = field(default_factory=dict)


def route_time(boat: Boat, stations: Sequence[Station], order: Sequence[int]) -> float:
    """Seconds for `boat` to visit the station indices `order` (0-based) from where it is."""
    t, here = boat.busy_s, 0
    for i in order:
        t += boat.matrix[here, i + 1] / boat.speed_m_s + stations[i].service_s
        here = i + 1
    return float(t)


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

    time_cbs = []
    for v in range(m):
        rows = time_row(v)
        cb = routing.RegisterTransitCallback(
            lambda i, j, rows=rows: rows[manager.IndexToNode(i)][manager.IndexToNode(j)]
        )
        time_cbs.append(cb)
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
    if any(b.range_m is not None for b in boats):
        dist_cbs = []
        for v, b in enumerate(boats):

            def metres(i, j, v=v, b=b):
                ia = matrix_index(manager.IndexToNode(i), v)
                ic = matrix_index(manager.IndexToNode(j), v)
                if ia is None or ic is None:
                    return 0
                d = b.matrix[ia, ic]
                return int(round(d)) if math.isfinite(d) else 10**9

            dist_cbs.append(routing.RegisterTransitCallback(metres))
        caps = [10**9 if b.range_m is None else max(0, int(b.range_m)) for b in boats]
        routing.AddDimensionWithVehicleTransitAndCapacity(dist_cbs, 0, caps, True, "metres")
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
    done: set[int] = set()
    for v, b in enumerate(boats):
        order: list[int] = []
        if solution is not None:
            index = solution.Value(routing.NextVar(routing.Start(v)))
            while not routing.IsEnd(index):
                order.append(todo[manager.IndexToNode(index)])
                index = solution.Value(routing.NextVar(index))
        routes[b.name] = [stations[i].id for i in order]
        finish[b.name] = route_time(b, stations, order)
        done.update(order)
    for i in todo:
        if i not in done:
            refused[stations[i].id] = "no boat has the bottles or the battery left for it"
    return Allocation(routes, max(finish.values(), default=0.0), finish, refused)
