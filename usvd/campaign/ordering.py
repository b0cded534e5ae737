"""The order a boat visits its stations in: shortest total distance over water.

Two steps, both on plain arrays (cells, metres), knowing nothing of Zenoh or MAVLink:

- `water_distances`: the distance matrix between points over water, on the map as the planner
  sees it (obstacles inflated by the safety distance, UNKNOWN passable): a Dijkstra from each
  point over the 8-connected grid without corner cutting (A*'s moves, `usvd.planning.astar`),
  stopped once every other point is settled, one point per thread (numba). Where the straight
  line between two points stays clear, it is their distance: the planner's smoothed route
  (line-of-sight shortcutting) sails that line, where a grid path would count up to 8 % more.
  Unreachable pairs are inf.
- `order_stations`: OR-tools' routing solver (guided local search, with a time limit) on that
  matrix, from the boat to an optional end (home), one priority group after another
  (`groups`), with chains of stations that must stay in their given order (`--keep-order`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numba import njit, prange

from usvd.planning.geometry import segment_free_nb

SCALE = 100  # OR-tools wants integer arc costs: centimetres


@njit(cache=True, inline="always")
def _push(heap_node, heap_g, pos, size, node, g):
    i = size
    while i > 0:
        parent = (i - 1) >> 1
        if heap_g[parent] <= g:
            break
        heap_node[i], heap_g[i] = heap_node[parent], heap_g[parent]
        pos[heap_node[i]] = i
        i = parent
    heap_node[i], heap_g[i] = node, g
    pos[node] = i


@njit(cache=True, inline="always")
def _pop(heap_node, heap_g, pos, size):
    """Remove the root of a heap of `size` (>= 1) entries; returns the new size."""
    size -= 1
    if size == 0:
        return 0
    node, g = heap_node[size], heap_g[size]
    i = 0
    while True:
        child = 2 * i + 1
        if child >= size:
            break
        if child + 1 < size and heap_g[child + 1] < heap_g[child]:
            child += 1
        if heap_g[child] >= g:
            break
        heap_node[i], heap_g[i] = heap_node[child], heap_g[child]
        pos[heap_node[i]] = i
        i = child
    heap_node[i], heap_g[i] = node, g
    pos[node] = i
    return size


@njit(cache=True, nogil=True)
def _dijkstra(blocked, width, source, targets, out):
    """Grid distances (cells) from flat cell `source` to each of `targets` into `out`."""
    n = blocked.size
    height = n // width
    g_score = np.full(n, np.inf)
    state = np.zeros(n, dtype=np.uint8)  # 0 untouched, 1 open, 2 closed
    pos = np.empty(n, dtype=np.int32)
    heap_node = np.empty(n, dtype=np.int32)
    heap_g = np.empty(n, dtype=np.float64)
    is_target = np.zeros(n, dtype=np.int32)
    left = 0
    for t in targets:
        if is_target[t] == 0:
            left += 1
        is_target[t] += 1
    drs = (-1, 1, 0, 0, -1, -1, 1, 1)
    dcs = (0, 0, -1, 1, -1, 1, -1, 1)
    free = np.zeros(4, dtype=np.bool_)
    sqrt2 = math.sqrt(2.0)
    g_score[source] = 0.0
    state[source] = 1
    heap_node[0], heap_g[0], pos[source] = source, 0.0, 0
    size = 1
    while size > 0 and left > 0:
        node, g_node = heap_node[0], heap_g[0]
        size = _pop(heap_node, heap_g, pos, size)
        state[node] = 2
        if is_target[node] > 0:
            left -= 1
        r = node // width
        c = node - r * width
        for k in range(8):
            nr, nc = r + drs[k], c + dcs[k]
            if k < 4:
                ok = 0 <= nr < height and 0 <= nc < width and not blocked[nr * width + nc]
                free[k] = ok
                if not ok:
                    continue
                step = 1.0
            else:
                if not (free[0 if k < 6 else 1] and free[2 if k % 2 == 0 else 3]):
                    continue
                if blocked[nr * width + nc]:
                    continue
                step = sqrt2
            nb = nr * width + nc
            if state[nb] == 2:
                continue
            g_new = g_node + step
            if state[nb] == 1:
                if g_new >= g_score[nb]:
                    continue
                g_score[nb] = g_new
                # decrease-key: the entry sifts up from where it is, as a push does
                _push(heap_node, heap_g, pos, pos[nb], nb, g_new)
            else:
                state[nb] = 1
                g_score[nb] = g_new
                _push(heap_node, heap_g, pos, size, nb, g_new)
                size += 1
    for j in range(targets.size):
        out[j] = g_score[targets[j]]


@njit(cache=True, parallel=True)
def _grid_matrix(blocked, flat):
    """Grid distances (cells) between the flat cells `flat`, a Dijkstra from each in turn."""
    k = flat.size
    width = blocked.shape[1]
    cells = blocked.reshape(-1)
    d = np.empty((k, k))
    for i in prange(k):
        _dijkstra(cells, width, flat[i], flat, d[i])
    return d


@njit(cache=True, parallel=True)
def _line_of_sight(blocked, rows, cols, d, coarse):
    """Where the straight line between two points is clear, it is their distance; elsewhere
    it is at least that (a coarse grid's distance can be shorter)."""
    k = rows.size
    for i in prange(k):
        for j in range(i + 1, k):
            e = math.sqrt((rows[i] - rows[j]) ** 2 + (cols[i] - cols[j]) ** 2)
            if segment_free_nb(blocked, rows[i], cols[i], rows[j], cols[j]):
                d[i, j] = d[j, i] = e
            elif coarse:
                d[i, j] = max(d[i, j], e)
                d[j, i] = max(d[j, i], e)


def coarse_factor(shape: tuple[int, int], max_cells: int) -> int:
    """The block size that brings a grid down to at most `max_cells` cells."""
    return max(1, math.ceil(math.sqrt(shape[0] * shape[1] / max_cells)))


def water_distances(
    blocked: np.ndarray, cells: np.ndarray, resolution: float, max_cells: int = 40_000
) -> np.ndarray:
    """The (K, K) matrix of distances in metres between K free (row, col) cells of `blocked`
    (True = keep out), inf where there is no way; symmetric, zero diagonal.

    A grid of more than `max_cells` cells is searched in blocks of f x f cells (`coarse_factor`),
    a block passable when any of its cells is: every way over the fine grid is one over the
    blocks, so no reachable pair comes out unreachable, and a distance is within about two
    blocks of the fine one (a wall thinner than a block may be seen through). Line of sight
    is always checked on the fine grid.
    """
    blocked = np.ascontiguousarray(blocked, dtype=np.bool_)
    cells = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
    h, w = blocked.shape
    if cells.size and not (
        (cells[:, 0] >= 0).all() and (cells[:, 0] < h).all()
        and (cells[:, 1] >= 0).all() and (cells[:, 1] < w).all()
    ):  # fmt: skip
        raise ValueError("every point must lie on the grid")
    if cells.size and blocked[cells[:, 0], cells[:, 1]].any():
        raise ValueError("every point must be on a free cell")
    f = coarse_factor((h, w), max_cells)
    grid, at = blocked, cells
    if f > 1:
        ph, pw = -(-h // f) * f, -(-w // f) * f
        padded = np.ones((ph, pw), dtype=np.bool_)
        padded[:h, :w] = blocked
        grid = np.ascontiguousarray(padded.reshape(ph // f, f, pw // f, f).all(axis=(1, 3)))
        at = cells // f
    d = _grid_matrix(grid, at[:, 0] * grid.shape[1] + at[:, 1]) * f
    rows, cols = cells[:, 0].astype(np.float64), cells[:, 1].astype(np.float64)
    _line_of_sight(blocked, rows, cols, d, f > 1)
    d = np.minimum(d, d.T) * resolution  # the same both ways (ties in the search aside)
    np.fill_diagonal(d, 0.0)
    return d


# --- the order --------------------------------------------------------------------------------
@dataclass(frozen=True)
class Ordering:
    """Stations (node indices of the matrix) in visiting order, and the planned distances."""

    order: list[int]
    legs_m: list[float]  # leg into each station of `order`, then the leg to the end if any
    distance_m: float  # start -> ... -> end


def path_length(dist: np.ndarray, nodes: Sequence[int]) -> float:
    """Metres along `nodes` in the matrix (inf if a leg has no way)."""
    return float(sum(dist[a, b] for a, b in zip(nodes, nodes[1:], strict=False)))


def order_stations(
    dist: np.ndarray,
    groups: Sequence[Sequence[int]],
    start: int = 0,
    end: int | None = None,
    chains: Sequence[Sequence[int]] = (),
    time_limit_s: float = 1.0,
) -> Ordering:
    """The visiting order of every node in `groups` (in group order: each group, e.g. one
    priority, is visited before the next), from `start`, ending at `end` when given, that
    minimises the total distance of `dist`. `chains`: node sequences that must be visited
    consecutively in that order (within one group). `time_limit_s` is shared by the groups.
    """
    sizes = [len(g) for g in groups]
    order: list[int] = []
    here = start
    for i, group in enumerate(groups):
        if not group:
            continue
        last = i == len(groups) - 1 or all(not g for g in groups[i + 1 :])
        share = time_limit_s * len(group) / max(sum(sizes), 1)
        inside = [c for c in chains if c and c[0] in set(group)]
        order += _solve(dist, here, list(group), end if last else None, inside, share)
        here = order[-1]
    nodes = [start, *order] + ([end] if end is not None and order else [])
    legs = [float(dist[a, b]) for a, b in zip(nodes, nodes[1:], strict=False)]
    return Ordering(order, legs, float(sum(legs)))


def _solve(
    dist: np.ndarray,
    start: int,
    group: list[int],
    end: int | None,
    chains: Sequence[Sequence[int]],
    time_limit_s: float,
) -> list[int]:
    """One group's order with OR-tools (a path from `start` through `group` to `end`)."""
    from ortools.constraint_solver import pywrapcp, routing_enums_pb2

    if len(group) == 1:
        return list(group)
    nodes = [start, *group] + ([end] if end is not None else [])
    sub = dist[np.ix_(nodes, nodes)]
    finite = sub[np.isfinite(sub)]
    big = (finite.max() if finite.size else 1.0) * len(nodes) + 1.0
    cost = np.rint(np.where(np.isfinite(sub), sub, big) * SCALE).astype(np.int64)
    n = len(nodes)
    if end is None:  # an open path: a free arc into a dummy end node
        cost = np.pad(cost, ((0, 1), (0, 1)))
        n += 1
    np.fill_diagonal(cost, 0)
    manager = pywrapcp.RoutingIndexManager(n, 1, [0], [n - 1])
    routing = pywrapcp.RoutingModel(manager)
    arc = routing.RegisterTransitMatrix(cost.tolist())
    routing.SetArcCostEvaluatorOfAllVehicles(arc)
    where = {node: k for k, node in enumerate(nodes)}
    for chain in chains:
        for a, b in zip(chain, chain[1:], strict=False):
            ia, ib = manager.NodeToIndex(where[a]), manager.NodeToIndex(where[b])
            routing.solver().Add(routing.NextVar(ia) == ib)
    params = pywrapcp.DefaultRoutingSearchParameters()
    params.first_solution_strategy = routing_enums_pb2.FirstSolutionStrategy.PATH_CHEAPEST_ARC
    params.local_search_metaheuristic = (
        routing_enums_pb2.LocalSearchMetaheuristic.GUIDED_LOCAL_SEARCH
    )
    params.time_limit.FromMilliseconds(max(int(time_limit_s * 1000), 10))
    solution = routing.SolveWithParameters(params)
    if solution is None:  # chains the solver could not honour: their order as given
        return list(group)
    out: list[int] = []
    index = solution.Value(routing.NextVar(routing.Start(0)))
    while not routing.IsEnd(index):
        out.append(nodes[manager.IndexToNode(index)])
        index = solution.Value(routing.NextVar(index))
    return out
