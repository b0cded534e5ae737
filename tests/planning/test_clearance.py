"""The clearance cost (not in the paper): a penalty that decays with distance from obstacles
beyond the safety distance, kept up to date as obstacles are revealed."""

import math

import numpy as np
import pytest
from scipy import ndimage

from usvd.grid import FREE, OBSTACLE, UNKNOWN, OccupancyGrid
from usvd.planning.clearance import Clearance, ClearanceField, line_cost_nb
from usvd.planning.online import InflatedMap


def test_penalty_is_the_weight_at_the_margin_decays_and_is_zero_beyond_the_band():
    obstacle = np.zeros((1, 40), dtype=bool)
    obstacle[0, 0] = True
    # 1 m cells, 3 m safety, 10 m band: k = 0.3 / m
    field = ClearanceField(obstacle, 1.0, 3.0, Clearance(band_m=10.0, weight=4.0))
    d = np.arange(40) - 0.5  # each cell's centre distance to the obstacle cell's edge
    assert field.dist[0, :13] == pytest.approx(d[:13])
    assert (field.dist[0, 14:] == 13.0).all()  # capped at the band's outer edge
    assert field.penalty[0, 1:4] == pytest.approx([4.0, 4.0, 4.0])  # inside the margin
    assert field.penalty[0, 4] == pytest.approx(4.0 * math.exp(-0.3 * 0.5))
    assert field.penalty[0, 8] == pytest.approx(4.0 * math.exp(-0.3 * 4.5))
    assert (field.penalty[0, 14:] == 0.0).all()


def test_metres_scale_with_the_resolution():
    obstacle = np.zeros((1, 20), dtype=bool)
    obstacle[0, 0] = True
    field = ClearanceField(obstacle, 2.0, 3.0, Clearance(band_m=6.0, weight=2.0))
    # cell 3: centre 6 m from the obstacle's centre, 5 m from its edge: 2 m into the 6 m band
    assert field.dist[0, 3] == pytest.approx(2.5)  # cells
    assert field.penalty[0, 3] == pytest.approx(2.0 * math.exp(-3.0 / 6.0 * 2.0))


def test_inactive_clearance_gives_no_field():
    known = OccupancyGrid(np.zeros((5, 5), np.uint8))
    assert InflatedMap(known, 1.0).field is None
    assert InflatedMap(known, 1.0, Clearance(0.0, 4.0)).field is None
    assert InflatedMap(known, 1.0, Clearance(5.0, 0.0)).field is None
    assert InflatedMap(known, 1.0, Clearance(5.0, 4.0)).field is not None


@pytest.mark.parametrize("bad", [(-1.0, 1.0), (1.0, math.nan), (math.inf, 1.0)])
def test_bad_parameters_are_refused(bad):
    with pytest.raises(ValueError, match="non-negative"):
        Clearance(*bad)


def _edt_field(obstacle, resolution, safety_m, clearance):
    """The field by its definition: scipy's exact EDT over the whole grid, capped."""
    safety, band = safety_m / resolution, clearance.band_m / resolution
    cap = safety + band
    d = ndimage.distance_transform_edt(~obstacle) - 0.5 if obstacle.any() else np.inf
    dist = np.minimum(d, cap) * np.ones(obstacle.shape)
    inside = np.maximum(dist - safety, 0.0)
    penalty = np.where(dist < cap, clearance.weight * np.exp(-3.0 / band * inside), 0.0)
    return dist, penalty


@pytest.mark.parametrize(
    ("resolution", "safety"), [(2.0, 3.0), (1.0, 2.5), (10.0, 3.0), (0.7, 3.0), (3.3, 2.0)]
)
def test_the_field_equals_the_exact_distance_transform_as_cells_are_revealed(resolution, safety):
    rng = np.random.default_rng(3)
    truth = np.where(rng.random((40, 40)) < 0.05, OBSTACLE, FREE).astype(np.uint8)
    known = OccupancyGrid(truth.copy(), resolution)
    known.cells[rng.random((40, 40)) < 0.5] = UNKNOWN
    clearance = Clearance(band_m=6.0, weight=3.0)
    ws = InflatedMap(known, safety, clearance)
    for step in range(15):
        cells = rng.integers(0, 40, size=(30, 2))
        if step == 10:  # a charted obstacle turns out not to be there: start over
            r, c = np.argwhere(known.cells == OBSTACLE)[0]
            truth[r, c] = FREE
            cells[0] = (r, c)
        known.cells[cells[:, 0], cells[:, 1]] = truth[cells[:, 0], cells[:, 1]]
        ws.apply(known, cells)
        dist, penalty = _edt_field(known.cells == OBSTACLE, resolution, safety, clearance)
        # to the last bit: the planner's paths must not move when the field is made faster
        assert np.array_equal(ws.field.dist, dist)
        assert np.array_equal(ws.field.penalty, penalty)
        fresh = ClearanceField(known.cells == OBSTACLE, resolution, safety, clearance)
        assert np.array_equal(fresh.dist, dist) and np.array_equal(fresh.penalty, penalty)


def test_a_field_without_obstacles_is_capped_and_costs_nothing():
    field = ClearanceField(np.zeros((4, 6), dtype=bool), 1.0, 2.0, Clearance(3.0, 4.0))
    assert (field.dist == 5.0).all() and (field.penalty == 0.0).all()


def test_line_cost_is_the_length_in_open_water_and_grows_near_obstacles():
    obstacle = np.zeros((20, 20), dtype=bool)
    far = ClearanceField(obstacle, 1.0, 1.0, Clearance(5.0, 4.0))
    cost, least = line_cost_nb(far.dist, far.penalty, 2.0, 2.0, 14.0, 7.0)
    assert cost == pytest.approx(13.0) and least == pytest.approx(far.cap)
    obstacle[10, 0] = True
    near = ClearanceField(obstacle, 1.0, 1.0, Clearance(5.0, 4.0))
    cost, least = line_cost_nb(near.dist, near.penalty, 0.0, 3.0, 19.0, 3.0)
    edt = ndimage.distance_transform_edt(~obstacle) - 0.5
    assert least == pytest.approx(edt[10, 3])  # closest where it passes the obstacle
    assert cost > 19.0


def test_a_wide_field_matches_the_distance_transform_far_from_a_lone_obstacle():
    # 0.25 m cells and a 15 m cap: 60 cells, where sqrt and hypot of the offsets part by a bit
    obstacle = np.zeros((64, 64), dtype=bool)
    obstacle[2, 3] = True
    clearance = Clearance(band_m=12.0, weight=4.0)
    field = ClearanceField(obstacle, 0.25, 3.0, clearance)
    dist, penalty = _edt_field(obstacle, 0.25, 3.0, clearance)
    assert np.array_equal(field.dist, dist) and np.array_equal(field.penalty, penalty)


def test_solid_land_gives_the_distance_transform_from_its_edges():
    # a solid island, a bay and land along the border: interior cells are not stamped
    yy, xx = np.mgrid[0:70, 0:90]
    obstacle = (np.hypot(yy - 35, xx - 45) < 18) | (xx < 6) | ((yy > 60) & (xx > 70))
    obstacle[30:40, 40:50] = False  # a lake inside the island
    for resolution in (0.5, 1.0, 2.0):
        clearance = Clearance(band_m=5.0, weight=4.0)
        field = ClearanceField(obstacle, resolution, 3.0, clearance)
        dist, penalty = _edt_field(obstacle, resolution, 3.0, clearance)
        assert np.array_equal(field.dist, dist) and np.array_equal(field.penalty, penalty)
        known = OccupancyGrid(np.where(obstacle, OBSTACLE, FREE).astype(np.uint8), resolution)
        full = known.inflated(3.0).cells == OBSTACLE
        assert np.array_equal(InflatedMap(known, 3.0).blocked, full)
