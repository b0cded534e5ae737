"""Table 4 smoothing: endpoints kept, never longer, every line free, safety distance kept; with
a clearance field, no shortcut costs more or cuts closer to obstacles than the path it replaces."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import ndimage

from usvd.grid import OBSTACLE, OccupancyGrid
from usvd.planning.astar import astar, astar_search, path_length
from usvd.planning.clearance import Clearance, line_cost_nb
from usvd.planning.geometry import segment_cells
from usvd.planning.online import InflatedMap
from usvd.planning.smoothing import CLEARANCE_SLACK, segment_is_free, smooth_path


def touches_square(p, q, r, c, pad: float = 0.0) -> bool:
    """Reference: does segment p-q meet the closed square of cell (r, c), grown by `pad`?"""
    t0, t1 = 0.0, 1.0
    d = (q[0] - p[0], q[1] - p[1])
    for axis, centre in ((0, r), (1, c)):
        for sign, bound in ((-1, centre - 0.5 - pad), (1, centre + 0.5 + pad)):
            num = sign * (bound - p[axis])  # distance to the boundary along the inward normal
            den = sign * d[axis]
            if den == 0:
                if num < 0:
                    return False
            elif den > 0:
                t1 = min(t1, num / den)
            else:
                t0 = max(t0, num / den)
    return t0 <= t1


coords = st.floats(-0.4, 12.4, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(coords, coords, coords, coords)
def test_segment_cells_are_exactly_the_cells_the_segment_meets(r0, c0, r1, c1):
    p, q = (r0, c0), (r1, c1)
    got = {tuple(cell) for cell in segment_cells(p, q).tolist()}
    want = {(r, c) for r in range(-1, 15) for c in range(-1, 15) if touches_square(p, q, r, c)}
    # boundary grazes within 1e-9 may be counted as touching (the conservative side) only
    assert want <= got
    assert all(touches_square(p, q, *cell, pad=1e-6) for cell in got - want)
    assert got == {tuple(cell) for cell in segment_cells(q, p).tolist()}


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 2**32 - 1), coords, coords, coords, coords)
def test_segment_is_free_means_every_touched_cell_is_on_the_grid_and_free(seed, r0, c0, r1, c1):
    blocked = np.random.default_rng(seed).random((12, 13)) < 0.05
    cells = segment_cells((r0, c0), (r1, c1))
    on_grid = ((cells >= 0) & (cells < blocked.shape)).all()
    expected = bool(on_grid and not blocked[cells[:, 0], cells[:, 1]].any())
    assert segment_is_free(blocked, (r0, c0), (r1, c1)) == expected


def test_a_line_through_a_corner_touches_all_four_cells():
    assert sorted(map(tuple, segment_cells((0, 0), (1, 1)).tolist())) == [
        (0, 0),
        (0, 1),
        (1, 0),
        (1, 1),
    ]
    blocked = np.zeros((3, 3), dtype=bool)
    blocked[0, 1] = True
    assert not segment_is_free(blocked, (0, 0), (1, 1))  # would cut the obstacle's corner
    assert segment_is_free(blocked, (1, 0), (2, 1))


def test_off_grid_is_not_free():
    blocked = np.zeros((4, 4), dtype=bool)
    assert not segment_is_free(blocked, (0, 0), (-1, 0))
    assert not segment_is_free(blocked, (3, 3), (3, 4))
    assert segment_is_free(blocked, (0, 0), (3, 3))


@st.composite
def planned_paths(draw):
    h, w = draw(st.integers(4, 24)), draw(st.integers(4, 24))
    density = draw(st.sampled_from([0.0, 0.1, 0.25, 0.4]))
    blocked = np.random.default_rng(draw(st.integers(0, 2**32 - 1))).random((h, w)) < density
    start = (draw(st.integers(0, h - 1)), draw(st.integers(0, w - 1)))
    goal = (draw(st.integers(0, h - 1)), draw(st.integers(0, w - 1)))
    blocked[start] = blocked[goal] = False
    return blocked, astar(blocked, start, goal)


@settings(max_examples=200, deadline=None)
@given(planned_paths())
def test_smoothing_keeps_endpoints_never_lengthens_and_every_line_is_free(case):
    blocked, path = case
    if path is None:
        return
    smooth = smooth_path(path, blocked)
    assert smooth.dtype == np.float64 and smooth.shape[1] == 2
    assert tuple(smooth[0]) == path[0] and tuple(smooth[-1]) == path[-1]
    assert path_length(smooth) <= path_length(path) + 1e-9
    assert all(segment_is_free(blocked, p, q) for p, q in zip(smooth, smooth[1:], strict=False))
    # the kept points are points of the path, in order
    index = {cell: i for i, cell in enumerate(path)}
    kept = [index[(int(r), int(c))] for r, c in smooth]
    assert kept == sorted(kept)


def test_open_water_collapses_to_one_line_and_a_corner_is_kept():
    blocked = np.zeros((12, 12), dtype=bool)
    smooth = smooth_path(astar(blocked, (1, 1), (9, 6)), blocked)
    assert smooth.tolist() == [[1.0, 1.0], [9.0, 6.0]]
    # an L-shaped channel: the line must bend once at the inside corner
    blocked[:] = True
    blocked[1, 1:11] = False
    blocked[1:11, 10] = False
    smooth = smooth_path(astar(blocked, (1, 1), (10, 10)), blocked)
    assert smooth.tolist() == [[1.0, 1.0], [1.0, 10.0], [10.0, 10.0]]


def test_fractional_points_as_from_the_apf():
    blocked = np.zeros((6, 6), dtype=bool)
    blocked[2, 2] = True
    pts = np.array([[0.0, 0.0], [0.5, 1.2], [1.1, 2.6], [2.4, 3.6], [3.7, 3.9]])
    smooth = smooth_path(pts, blocked)
    assert np.array_equal(smooth[0], pts[0]) and np.array_equal(smooth[-1], pts[-1])
    assert path_length(smooth) <= path_length(pts)
    assert all(segment_is_free(blocked, p, q) for p, q in zip(smooth, smooth[1:], strict=False))
    assert len(smooth) < len(pts)


def clearance_of_touched_cells(obstacle: np.ndarray, points, resolution: float) -> float:
    """Smallest clearance (cell centre to nearest obstacle cell edge, metres) along the path."""
    dist = ndimage.distance_transform_edt(~obstacle, sampling=resolution) - resolution / 2
    cells = np.concatenate([segment_cells(p, q) for p, q in zip(points, points[1:], strict=False)])
    return float(dist[cells[:, 0], cells[:, 1]].min())


def test_keeps_the_safety_distance_on_the_inflated_grid():
    # an island in open water; the straight line from start to goal grazes it
    cells = np.zeros((30, 40), dtype=np.uint8)
    cells[10:16, 15:22] = OBSTACLE
    truth = OccupancyGrid(cells, resolution=1.0)
    safety = 3.0
    inflated = truth.inflated(safety).cells == OBSTACLE
    start, goal = (16, 2), (18, 37)
    path = astar(inflated, start, goal)
    smooth = smooth_path(path, inflated)
    assert len(smooth) > 2  # it had to bend round the inflated island
    assert clearance_of_touched_cells(truth.cells == OBSTACLE, smooth, 1.0) >= safety
    # the same smoothing against the raw grid cuts much closer: the check above can fail
    raw = smooth_path(path, truth.cells == OBSTACLE)
    assert clearance_of_touched_cells(truth.cells == OBSTACLE, raw, 1.0) < safety


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from([1.0, 2.0, 3.0]))
def test_keeps_the_safety_distance_on_random_lakes(seed, safety):
    rng = np.random.default_rng(seed)
    cells = (rng.random((30, 30)) < 0.015).astype(np.uint8)
    truth = OccupancyGrid(ndimage.binary_dilation(cells).astype(np.uint8), resolution=1.0)
    inflated = truth.inflated(safety).cells == OBSTACLE
    free = np.argwhere(~inflated)
    if len(free) < 2:
        return
    start, goal = (tuple(int(v) for v in free[i]) for i in rng.choice(len(free), 2))
    path = astar(inflated, start, goal)
    if path is None or len(path) < 2:
        return
    smooth = smooth_path(path, inflated)
    obstacle = truth.cells == OBSTACLE
    assert clearance_of_touched_cells(obstacle, smooth, 1.0) >= safety - 1e-9
    assert path_length(smooth) <= path_length(path) + 1e-9


def test_single_point_and_bad_input():
    blocked = np.zeros((3, 3), dtype=bool)
    assert smooth_path([(1, 1)], blocked).tolist() == [[1.0, 1.0]]
    with pytest.raises(ValueError, match=r"\(N, 2\)"):
        smooth_path(np.zeros((3, 3)), blocked)
    with pytest.raises(ValueError, match="finite"):
        smooth_path([(0, 0), (math.nan, 1)], blocked)
    with pytest.raises(ValueError, match="bool array"):
        smooth_path([(0, 0), (1, 1)], blocked.astype(int))
    with pytest.raises(ValueError, match="pair of numbers"):
        segment_is_free(blocked, (0, 0), "x")


def polyline_cost(field, pts) -> tuple[float, float]:
    """(cost A* minimises, least distance to an obstacle) along a polyline, by the field."""
    parts = [
        line_cost_nb(field.dist, field.penalty, *p, *q)
        for p, q in zip(pts[:-1], pts[1:], strict=True)
    ]
    return sum(c for c, _ in parts), min(d for _, d in parts)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from([1.0, 2.0]), st.sampled_from([2.0, 6.0]))
def test_with_clearance_a_shortcut_never_costs_more_or_cuts_closer(seed, resolution, band):
    rng = np.random.default_rng(seed)
    cells = (rng.random((30, 30)) < 0.02).astype(np.uint8)
    truth = OccupancyGrid(ndimage.binary_dilation(cells).astype(np.uint8), resolution)
    ws = InflatedMap(truth, 3.0, Clearance(band, 4.0))
    free = np.argwhere(~ws.blocked)
    if len(free) < 2:
        return
    start, goal = (tuple(int(v) for v in free[i]) for i in rng.choice(len(free), 2))
    path = astar_search(ws.blocked, start, goal, ws.field.penalty).path
    if path is None or len(path) < 2:
        return
    pts = np.asarray(path, dtype=float)
    smooth = smooth_path(pts, ws.blocked, ws.field)
    assert all(
        segment_is_free(ws.blocked, p, q) for p, q in zip(smooth[:-1], smooth[1:], strict=True)
    )
    cost, least = polyline_cost(ws.field, pts)
    smooth_cost, smooth_least = polyline_cost(ws.field, smooth)
    assert smooth_cost <= cost + 1e-6
    assert smooth_least >= least - CLEARANCE_SLACK - 1e-9
    assert path_length(smooth) <= path_length(pts) + 1e-9


def test_with_clearance_smoothing_keeps_the_berth_a_star_gave_an_island():
    cells = np.zeros((40, 60), dtype=np.uint8)
    cells[5:25, 25:35] = OBSTACLE  # an island with open water north of it
    truth = OccupancyGrid(cells, 1.0)
    ws = InflatedMap(truth, 3.0, Clearance(8.0, 4.0))
    path = np.asarray(astar_search(ws.blocked, (22, 2), (22, 57), ws.field.penalty).path, float)
    kept = smooth_path(path, ws.blocked, ws.field)
    paper = smooth_path(path, ws.blocked)  # Table 4 alone, on the same path
    obstacle = truth.cells == OBSTACLE
    assert clearance_of_touched_cells(obstacle, path, 1.0) > 10.0  # A* gave it a wide berth
    assert clearance_of_touched_cells(obstacle, paper, 1.0) < 4.0  # Table 4 cuts back to 3 m
    assert clearance_of_touched_cells(obstacle, kept, 1.0) >= 9.5
    assert len(kept) <= 6  # still a few legs, not A*'s staircase of 56 cells
