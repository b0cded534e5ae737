"""Polygons in local metres become grid cells: touched for land, wholly inside for water."""

import numpy as np
from shapely.geometry import Point, Polygon, box

from usvd.polygons import inside, touched

SHAPE, RES, ORIGIN = (10, 20), 2.0, (0.0, 0.0)  # cell centres at x = 0, 2, ... 38; y = 0 ... 18


def test_a_square_covers_exactly_the_cells_whose_centres_it_holds_in_grid_row_order():
    # cells 2..4 east, 1..2 north (row 0 = south): edges at x 3..9, y 1..5
    sq = box(3.0, 1.0, 9.0, 5.0)
    want = np.zeros(SHAPE, dtype=bool)
    want[1:3, 2:5] = True
    assert (inside(sq, SHAPE, RES, ORIGIN) == want).all()
    assert (touched(sq, SHAPE, RES, ORIGIN) == want).all()


def test_a_cell_cut_by_the_shore_is_touched_but_not_inside():
    sq = box(3.5, 1.0, 9.0, 5.0)  # half of column 2 is outside
    assert not inside(sq, SHAPE, RES, ORIGIN)[1:3, 2].any()
    assert touched(sq, SHAPE, RES, ORIGIN)[1:3, 2].all()
    assert inside(sq, SHAPE, RES, ORIGIN)[1:3, 3:5].all()


def test_a_hole_is_not_inside_and_the_origin_shifts_the_cells():
    lake = Polygon(box(-1, -1, 39, 19).exterior.coords, [Point(20, 10).buffer(3).exterior.coords])
    water = inside(lake, SHAPE, RES, ORIGIN)
    assert not water[5, 10]  # the island's centre (20, 10)
    assert water[0, 0] and water[9, 19]
    shifted = inside(lake, SHAPE, RES, (-4.0, 0.0))  # now x = 20 is column 12
    assert not shifted[5, 12] and shifted[5, 6]


def test_an_empty_shape_marks_nothing():
    assert not touched(Polygon(), SHAPE, RES, ORIGIN).any()
