"""A* (paper eq. 1-2): optimal on the 8-connected no-corner-cutting grid, valid paths, errors."""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from usvd.grid import FREE, OBSTACLE, UNKNOWN, OccupancyGrid
from usvd.planning import astar as astar_module
from usvd.planning.astar import AStarResult, astar, astar_search, path_length


def grid_graph(blocked: np.ndarray, penalty: np.ndarray | None = None):
    """The reference graph, built independently: 8-connected, 1 / sqrt 2, no corner cutting;
    with a penalty, a step into a cell costs its length times 1 + the cell's penalty."""
    h, w = blocked.shape
    free = ~blocked
    idx = np.arange(h * w).reshape(h, w)
    rows, cols, costs = [], [], []
    for dr, dc in [(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)]:
        for r in range(h):
            for c in range(w):
                nr, nc = r + dr, c + dc
                if not (0 <= nr < h and 0 <= nc < w) or not (free[r, c] and free[nr, nc]):
                    continue
                if dr and dc and not (free[r + dr, c] and free[r, c + dc]):
                    continue
                rows.append(idx[r, c])
                cols.append(idx[nr, nc])
                step = math.sqrt(2) if dr and dc else 1.0
                costs.append(step * (1.0 + (0.0 if penalty is None else penalty[nr, nc])))
    return coo_matrix((costs, (rows, cols)), shape=(h * w, h * w)).tocsr()


def assert_valid(path, blocked, start, goal):
    assert path[0] == start and path[-1] == goal
    for (r0, c0), (r1, c1) in zip(path, path[1:], strict=False):
        assert max(abs(r1 - r0), abs(c1 - c0)) == 1, "steps are to one of the 8 neighbours"
        assert not blocked[r1, c1]
        if r1 != r0 and c1 != c0:
            assert not blocked[r0, c1] and not blocked[r1, c0], "diagonal cuts a corner"


@st.composite
def random_grids(draw):
    h = draw(st.integers(2, 14))
    w = draw(st.integers(2, 14))
    density = draw(st.sampled_from([0.0, 0.15, 0.3, 0.45]))
    seed = draw(st.integers(0, 2**32 - 1))
    blocked = np.random.default_rng(seed).random((h, w)) < density
    cells = [(r, c) for r in range(h) for c in range(w)]
    start = draw(st.sampled_from(cells))
    goal = draw(st.sampled_from(cells))
    blocked[start] = blocked[goal] = False
    return blocked, start, goal


@settings(max_examples=300, deadline=None)
@given(random_grids())
def test_length_equals_dijkstra_on_the_same_graph(case):
    blocked, start, goal = case
    w = blocked.shape[1]
    dist = dijkstra(grid_graph(blocked), indices=start[0] * w + start[1])[goal[0] * w + goal[1]]
    result = astar_search(blocked, start, goal)
    if math.isinf(dist):
        assert result.path is None and math.isinf(result.length)
        assert astar(blocked, start, goal) is None
        return
    assert result.path is not None
    assert result.length == pytest.approx(dist, abs=1e-9)
    assert path_length(result.path) == pytest.approx(dist, abs=1e-9)
    assert_valid(result.path, blocked, start, goal)
    assert result.nodes_expanded >= 1


@settings(max_examples=200, deadline=None)
@given(random_grids(), st.integers(0, 2**32 - 1))
def test_with_a_penalty_the_cost_equals_dijkstra_on_the_weighted_graph(case, seed):
    blocked, start, goal = case
    penalty = np.random.default_rng(seed).random(blocked.shape) * 4.0
    w = blocked.shape[1]
    graph = grid_graph(blocked, penalty)
    dist = dijkstra(graph, indices=start[0] * w + start[1])[goal[0] * w + goal[1]]
    result = astar_search(blocked, start, goal, penalty)
    if math.isinf(dist):
        assert result.path is None
        return
    assert result.length == pytest.approx(dist, abs=1e-9)
    assert_valid(result.path, blocked, start, goal)
    steps = zip(result.path, result.path[1:], strict=False)
    assert sum(graph[a[0] * w + a[1], b[0] * w + b[1]] for a, b in steps) == pytest.approx(dist)


def test_a_zero_penalty_is_the_paper_path_length():
    blocked, start, goal = random_case(5)
    plain = astar_search(blocked, start, goal)
    zero = astar_search(blocked, start, goal, np.zeros(blocked.shape))
    assert zero.path == plain.path and zero.length == plain.length


def test_a_penalty_near_a_wall_moves_the_path_off_it():
    blocked = np.zeros((12, 30), dtype=bool)
    blocked[0:6, 15] = True  # a wall from the south edge, 6 cells long
    penalty = np.zeros(blocked.shape)
    penalty[0:9, 13:18] = 5.0  # costly water round its end
    plain = astar(blocked, (0, 0), (0, 29))
    kept = astar_search(blocked, (0, 0), (0, 29), penalty).path
    assert min(r for r, c in plain if c == 15) == 6  # round the wall's very end
    assert min(r for r, c in kept if c == 15) == 9  # round the costly water


@pytest.mark.parametrize(
    ("penalty", "message"),
    [
        (np.zeros((3, 4)), "shape"),
        (np.full((4, 4), -1.0), ">= 0"),
        (np.full((4, 4), np.nan), ">= 0"),
    ],
)
def test_bad_penalties_are_refused(penalty, message):
    with pytest.raises(ValueError, match=message):
        astar_search(np.zeros((4, 4), dtype=bool), (0, 0), (3, 3), penalty)


def test_never_cuts_a_corner():
    # the only diagonal shortcut from (0,0) to (1,1) squeezes between two obstacles' corners
    blocked = np.array([[False, True, False], [True, False, False], [False, False, False]])
    assert astar(blocked, (0, 0), (1, 1)) is None
    # with one side open the path goes round that side: two straight steps, length 2
    blocked[0, 1] = False
    path = astar(blocked, (0, 0), (1, 1))
    assert path == [(0, 0), (0, 1), (1, 1)]


def test_diagonal_when_both_sides_free():
    blocked = np.zeros((5, 5), dtype=bool)
    result = astar_search(blocked, (0, 0), (4, 4))
    assert result.path == [(i, i) for i in range(5)]
    assert result.length == pytest.approx(4 * math.sqrt(2))


def test_none_when_walled_off():
    blocked = np.zeros((6, 6), dtype=bool)
    blocked[:, 3] = True
    assert astar(blocked, (2, 0), (2, 5)) is None
    blocked[5, 3] = False  # a gap at the bottom edge
    path = astar(blocked, (2, 0), (2, 5))
    assert path is not None and (5, 3) in path


def test_start_equals_goal():
    result = astar_search(np.zeros((3, 3), dtype=bool), (1, 1), (1, 1))
    assert result.path == [(1, 1)] and result.length == 0.0


def test_occupancy_grid_unknown_is_passable_obstacle_is_not():
    cells = np.full((3, 5), FREE, dtype=np.uint8)
    cells[0:2, 2] = UNKNOWN
    cells[2, 2] = OBSTACLE
    grid = OccupancyGrid(cells)
    path = astar(grid, (2, 0), (2, 4))
    assert path is not None and all(cells[p] != OBSTACLE for p in path)
    assert (1, 2) in path  # straight through the unknown cell above the obstacle
    grid.cells[:, 2] = OBSTACLE
    assert astar(grid, (2, 0), (2, 4)) is None


def test_result_type():
    result = astar_search(np.zeros((2, 2), dtype=bool), (0, 0), (1, 0))
    assert isinstance(result, AStarResult) and result.path == [(0, 0), (1, 0)]


@pytest.mark.parametrize(
    ("start", "goal", "message"),
    [
        ((3, 4), (0, 0), "start (3, 4) is blocked"),
        ((0, 0), (3, 4), "goal (3, 4) is blocked"),
        ((30, 0), (0, 0), "start (30, 0) is off the 30x30 grid"),
        ((0, 0), (-1, 2), "goal (-1, 2) is off the 30x30 grid"),
        ((0.5, 0), (0, 0), "start must be a (row, col) pair of integers"),
        ((0, 0), "ab", "goal must be a (row, col) pair of integers"),
        ((math.inf, 0), (0, 0), "start must be a (row, col) pair of integers"),
        ((0, 0), (0, math.nan), "goal must be a (row, col) pair of integers"),
    ],
)
def test_bad_endpoints_raise_naming_which(start, goal, message):
    blocked = np.zeros((30, 30), dtype=bool)
    blocked[3, 4] = True
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        astar(blocked, start, goal)


def test_bad_grid_raises():
    with pytest.raises(ValueError, match="bool array"):
        astar(np.zeros((3, 3), dtype=np.uint8), (0, 0), (1, 1))
    with pytest.raises(ValueError, match="2-D"):
        astar(np.zeros(5, dtype=bool), (0, 0), (1, 1))


def test_path_length():
    assert path_length([(0, 0), (1, 1), (1, 2)]) == pytest.approx(math.sqrt(2) + 1)
    assert path_length([(0, 0)]) == 0.0
    assert path_length(np.array([[0.0, 0.0], [3.0, 4.0]])) == pytest.approx(5.0)
    assert path_length([]) == 0.0
    with pytest.raises(ValueError, match=r"\(N, 2\)"):
        path_length([(0, 0, 0), (1, 1, 1)])
    with pytest.raises(ValueError, match=r"\(N, 2\)"):
        path_length([(0, 0, 0)])  # one point, but not a (row, col) one


def random_case(seed: int, size: int = 40):
    rng = np.random.default_rng(seed)
    blocked = rng.random((size, size)) < 0.22
    blocked[0, 0] = blocked[-1, -1] = False
    return blocked, (0, 0), (size - 1, size - 1)


def test_reused_buffers_give_the_same_answers_across_grid_sizes_and_stamp_wrap():
    cases = [random_case(seed, size) for seed, size in [(1, 40), (2, 120), (3, 25), (4, 60)]]
    first = [astar_search(*case) for case in cases]
    astar_module._buffers.mark = astar_module._MAX_MARK - 1  # force the stamps to start over
    again = [astar_search(*case) for case in reversed(cases)][::-1]
    assert [r.path for r in first] == [r.path for r in again]
    assert sum(r.path is not None for r in first) >= 2


def test_concurrent_queries_in_threads_agree_with_serial_ones():
    cases = [random_case(seed) for seed in range(16)]
    serial = [astar_search(*case).length for case in cases]
    with ThreadPoolExecutor(max_workers=4) as pool:
        parallel = list(pool.map(lambda case: astar_search(*case).length, cases))
    assert parallel == serial
    assert sum(math.isfinite(x) for x in serial) >= 4
