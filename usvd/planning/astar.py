"""Optimal A* on the 8-connected grid (paper section II-B, eq. 1-2).

f(n) = g(n) + h(n) (eq. 1) with the Euclidean heuristic h (eq. 2). Steps cost 1 (straight)
or sqrt(2) (diagonal); a diagonal step is allowed only when both orthogonal neighbours it passes
are free, so the path never cuts an obstacle's corner. UNKNOWN cells are passable (the paper's
rule): an `OccupancyGrid` blocks only its OBSTACLE cells.

The search runs in numba on flat cell indices with an indexed binary heap (decrease-key), so
each cell is in the open list at most once. Per-thread work buffers are reused between calls
and invalidated by a call stamp, so a query costs time in the cells it touches, not in the
grid size. Ties on f go to the larger g (deeper node), which keeps the search optimal while
expanding fewer cells on open water.

Not in the paper: an optional per-cell `penalty` multiplies the cost of each step into a cell by
1 + penalty (the clearance cost of `usvd.planning.clearance`, so the route keeps clear of
obstacles where the water allows). Steps still cost at least their length, so the Euclidean
heuristic stays admissible and the search optimal for that cost. Without it (the default, and
what the paper benchmarks run) the cost is the pure path length.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numba import njit

from usvd.grid import OBSTACLE, OccupancyGrid

Cell = tuple[int, int]


@dataclass(frozen=True)
class AStarResult:
    """Outcome of one query: the cell path (None when unreachable), its length and effort."""

    path: list[Cell] | None
    length: float  # cells; inf when unreachable
    nodes_expanded: int


# --- the numba core ------------------------------------------------------------------------
@njit(cache=True, inline="always")
def _before(fa, ga, fb, gb):
    # heap order: lower f first; on equal f the larger g (eq. 1 tie-break toward the goal)
    return fa < fb or (fa == fb and ga > gb)


@njit(cache=True, inline="always")
def _sift_up(heap_node, heap_f, heap_g, pos, i):
    node, f, g = heap_node[i], heap_f[i], heap_g[i]
    while i > 0:
        parent = (i - 1) >> 1
        if not _before(f, g, heap_f[parent], heap_g[parent]):
            break
        heap_node[i], heap_f[i], heap_g[i] = heap_node[parent], heap_f[parent], heap_g[parent]
        pos[heap_node[i]] = i
        i = parent
    heap_node[i], heap_f[i], heap_g[i] = node, f, g
    pos[node] = i


@njit(cache=True, inline="always")
def _sift_down(heap_node, heap_f, heap_g, pos, size, i):
    node, f, g = heap_node[i], heap_f[i], heap_g[i]
    while True:
        child = 2 * i + 1
        if child >= size:
            break
        right = child + 1
        if right < size and _before(heap_f[right], heap_g[right], heap_f[child], heap_g[child]):
            child = right
        if not _before(heap_f[child], heap_g[child], f, g):
            break
        heap_node[i], heap_f[i], heap_g[i] = heap_node[child], heap_f[child], heap_g[child]
        pos[heap_node[i]] = i
        i = child
    heap_node[i], heap_f[i], heap_g[i] = node, f, g
    pos[node] = i


@njit(cache=True, nogil=True)
def _search(
    blocked,
    penalty,
    weighted,
    width,
    start,
    goal,
    open_mark,
    stamp,
    g_score,
    parent,
    pos,
    heap_node,
    heap_f,
    heap_g,
):
    """A* from flat index `start` to `goal`; returns (goal g or -1, nodes expanded).

    `stamp[n] == open_mark` means n is open (or was opened), `open_mark + 1` that it is closed;
    any other value means untouched in this call. When `weighted`, a step into cell n costs
    its length times 1 + penalty[n] (`usvd.planning.clearance`); else `penalty` is not read.
    """
    closed_mark = open_mark + 1
    n_cells = blocked.size
    height = n_cells // width
    gr, gc = goal // width, goal - (goal // width) * width
    sr, sc = start // width, start - (start // width) * width

    g_score[start] = 0.0
    parent[start] = start
    stamp[start] = open_mark
    heap_node[0], heap_f[0], heap_g[0] = start, math.sqrt((sr - gr) ** 2 + (sc - gc) ** 2), 0.0
    pos[start] = 0
    size = 1
    expanded = 0
    sqrt2 = math.sqrt(2.0)
    # neighbour offsets: N, S, W, E, then the diagonals NW, NE, SW, SE
    drs = (-1, 1, 0, 0, -1, -1, 1, 1)
    dcs = (0, 0, -1, 1, -1, 1, -1, 1)
    free = np.zeros(4, dtype=np.bool_)

    while size > 0:
        node, g_node = heap_node[0], heap_g[0]
        size -= 1
        if size > 0:
            heap_node[0], heap_f[0], heap_g[0] = heap_node[size], heap_f[size], heap_g[size]
            pos[heap_node[0]] = 0
            _sift_down(heap_node, heap_f, heap_g, pos, size, 0)
        stamp[node] = closed_mark
        expanded += 1
        if node == goal:
            return g_node, expanded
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
                # no corner cutting: both orthogonal neighbours must be free
                if not (free[0 if k < 6 else 1] and free[2 if k % 2 == 0 else 3]):
                    continue
                if blocked[nr * width + nc]:
                    continue
                step = sqrt2
            nb = nr * width + nc
            s = stamp[nb]
            if s == closed_mark:
                continue
            if weighted:
                step *= 1.0 + penalty[nb]
            g_new = g_node + step
            if s == open_mark:
                if g_new >= g_score[nb]:
                    continue
                g_score[nb] = g_new
                parent[nb] = node
                i = pos[nb]
                heap_f[i] = g_new + math.sqrt((nr - gr) ** 2 + (nc - gc) ** 2)
                heap_g[i] = g_new
                _sift_up(heap_node, heap_f, heap_g, pos, i)
            else:
                stamp[nb] = open_mark
                g_score[nb] = g_new
                parent[nb] = node
                heap_node[size] = nb
                heap_f[size] = g_new + math.sqrt((nr - gr) ** 2 + (nc - gc) ** 2)
                heap_g[size] = g_new
                _sift_up(heap_node, heap_f, heap_g, pos, size)
                size += 1
    return -1.0, expanded


@njit(cache=True, nogil=True)
def _trace(parent, start, goal, width):
    """Rows and columns of the cells start..goal, following parent links back from the goal."""
    n = 1
    node = goal
    while node != start:
        node = parent[node]
        n += 1
    rows = np.empty(n, dtype=np.int64)
    cols = np.empty(n, dtype=np.int64)
    node = goal
    for i in range(n - 1, -1, -1):
        rows[i] = node // width
        cols[i] = node - rows[i] * width
        node = parent[node]
    return rows, cols


# --- per-thread work buffers -----------------------------------------------------------------
_MAX_MARK = 2**31 - 4


class _Buffers(threading.local):
    """Work arrays sized for the largest grid seen by this thread, reused across calls."""

    def __init__(self) -> None:
        self.capacity = 0
        self.mark = 0

    def take(self, n_cells: int) -> tuple[int, tuple[np.ndarray, ...]]:
        if n_cells > self.capacity:
            self.capacity = n_cells
            self.mark = 0
            self.stamp = np.zeros(n_cells, dtype=np.int32)
            self.g_score = np.empty(n_cells, dtype=np.float64)
            self.parent = np.empty(n_cells, dtype=np.int32)
            self.pos = np.empty(n_cells, dtype=np.int32)
            self.heap_node = np.empty(n_cells, dtype=np.int32)
            self.heap_f = np.empty(n_cells, dtype=np.float64)
            self.heap_g = np.empty(n_cells, dtype=np.float64)
        if self.mark >= _MAX_MARK:  # int32 stamps: start over before they wrap
            self.stamp[:] = 0
            self.mark = 0
        self.mark += 2  # new open mark; +1 is this call's closed mark
        arrays = (
            self.stamp,
            self.g_score,
            self.parent,
            self.pos,
            self.heap_node,
            self.heap_f,
            self.heap_g,
        )
        return self.mark, arrays


_buffers = _Buffers()


# --- public API ------------------------------------------------------------------------------
def _as_blocked(grid: np.ndarray | OccupancyGrid) -> np.ndarray:
    if isinstance(grid, OccupancyGrid):
        return grid.cells == OBSTACLE
    blocked = np.asarray(grid)
    if blocked.dtype != np.bool_:
        raise ValueError(
            f"grid must be a bool array (True = blocked) or an OccupancyGrid, got dtype "
            f"{blocked.dtype}"
        )
    if blocked.ndim != 2 or blocked.size == 0:
        raise ValueError(f"grid must be a non-empty 2-D array, got shape {blocked.shape}")
    return blocked


def _check_cell(blocked: np.ndarray, cell: Cell, name: str) -> Cell:
    try:
        r, c = cell
        if int(r) != r or int(c) != c:
            raise TypeError
        r, c = int(r), int(c)
    except (TypeError, ValueError, OverflowError):  # OverflowError: int(inf)
        raise ValueError(f"{name} must be a (row, col) pair of integers, got {cell!r}") from None
    h, w = blocked.shape
    if not (0 <= r < h and 0 <= c < w):
        raise ValueError(f"{name} ({r}, {c}) is off the {h}x{w} grid")
    if blocked[r, c]:
        raise ValueError(f"{name} ({r}, {c}) is blocked")
    return r, c


_NO_PENALTY = np.zeros(1)


def astar_search(
    blocked: np.ndarray | OccupancyGrid,
    start: Cell,
    goal: Cell,
    penalty: np.ndarray | None = None,
) -> AStarResult:
    """Optimal 8-connected A* without corner cutting; the path, its length and effort.

    `penalty` (float array of the grid's shape, >= 0, or None): a step into cell n costs its
    length times 1 + penalty[n], so the path keeps clear of costly cells where a detour is
    cheaper (`usvd.planning.clearance`; not in the paper). `length` is then that cost, still
    in cells. None: the paper's pure path length (eq. 1-2).
    """
    blocked = _as_blocked(blocked)
    (sr, sc), (gr, gc) = _check_cell(blocked, start, "start"), _check_cell(blocked, goal, "goal")
    h, w = blocked.shape
    flat = np.ascontiguousarray(blocked).reshape(-1)
    if penalty is not None:
        penalty = np.asarray(penalty, dtype=np.float64)
        if penalty.shape != blocked.shape:
            raise ValueError(f"penalty shape {penalty.shape} differs from the grid {blocked.shape}")
        if not (penalty >= 0).all() or not np.isfinite(penalty).all():
            raise ValueError("penalty must be finite and >= 0 (else the heuristic overestimates)")
        penalty = np.ascontiguousarray(penalty).reshape(-1)
    mark, arrays = _buffers.take(flat.size)
    s, g = sr * w + sc, gr * w + gc
    weighted = penalty is not None
    cost = penalty if weighted else _NO_PENALTY
    length, expanded = _search(flat, cost, weighted, w, s, g, mark, *arrays)
    if length < 0:
        return AStarResult(None, math.inf, int(expanded))
    rows, cols = _trace(arrays[2], s, g, w)
    path = list(zip(rows.tolist(), cols.tolist(), strict=True))
    return AStarResult(path, float(length), int(expanded))


def astar(grid: np.ndarray | OccupancyGrid, start: Cell, goal: Cell) -> list[Cell] | None:
    """The optimal cell path start..goal (inclusive), or None when the goal is unreachable.

    `grid` is a bool array (True = blocked) or an OccupancyGrid (only OBSTACLE blocks).
    Raises ValueError when start or goal is off the grid or blocked.
    """
    return astar_search(grid, start, goal).path


def path_length(path: Sequence[Sequence[float]] | np.ndarray) -> float:
    """Length in cells of a polyline of (row, col) points (cell paths or smoothed paths)."""
    pts = np.asarray(path, dtype=np.float64)
    if pts.size == 0:
        return 0.0
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise ValueError(f"path must be an (N, 2) sequence of (row, col), got shape {pts.shape}")
    return float(np.hypot(*np.diff(pts, axis=0).T).sum())
