"""Helpers every online planner shares: the goal test and the incrementally inflated map."""

import numpy as np
import pytest

from usvd.grid import FREE, OBSTACLE, UNKNOWN, OccupancyGrid
from usvd.planning.online import InflatedMap, RunStats, at_goal


def test_at_goal_means_within_half_a_cell():
    assert at_goal((3.4, 5.0), (3, 5)) and not at_goal((3.6, 5.0), (3, 5))


@pytest.mark.parametrize(
    ("resolution", "safety"), [(10.0, 3.0), (2.0, 3.0), (1.0, 2.5), (0.7, 3.0), (3.3, 2.0)]
)
def test_inflated_map_tracks_full_inflation_as_cells_are_revealed(resolution, safety):
    rng = np.random.default_rng(1)
    truth = np.where(rng.random((40, 40)) < 0.1, OBSTACLE, FREE).astype(np.uint8)
    known = OccupancyGrid(truth.copy(), resolution)
    known.cells[rng.random((40, 40)) < 0.5] = UNKNOWN
    inflated = InflatedMap(known, safety)
    for _ in range(20):
        cells = rng.integers(0, 40, size=(30, 2))
        before = inflated.blocked.copy()
        known.cells[cells[:, 0], cells[:, 1]] = truth[cells[:, 0], cells[:, 1]]
        new = inflated.apply(known, cells)
        full = known.inflated(safety).cells == OBSTACLE
        assert np.array_equal(inflated.blocked, full)
        assert {tuple(c) for c in new} == {tuple(c) for c in np.argwhere(full & ~before)}


def test_inflated_map_starts_over_when_an_obstacle_is_cleared():
    known = OccupancyGrid(np.zeros((9, 9), np.uint8), 1.0)
    known.cells[4, 4] = OBSTACLE
    inflated = InflatedMap(known, 1.0)
    assert inflated.blocked[4, 5]
    known.cells[4, 4] = FREE
    inflated.apply(known, np.array([[4, 4]]))
    assert not inflated.blocked.any()


def test_run_stats_add_up_effort_counts():
    a, b = RunStats(astar_calls=1, escapes=2), RunStats(astar_calls=3, escape_points=[(1.0, 2.0)])
    a.count(b)
    assert a.astar_calls == 4 and a.escapes == 2 and a.escape_points == [(1.0, 2.0)]
