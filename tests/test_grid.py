"""OccupancyGrid: coordinates, inflation, sensor reveals and chart files."""

import math

import numpy as np
import pytest

from usvd.grid import (
    FREE,
    OBSTACLE,
    UNKNOWN,
    ChartError,
    OccupancyGrid,
    load_grid,
    read_cells,
    save_grid,
)

PICTURE = """
#...
.?..
....
"""


def test_ascii_is_north_up():
    grid = OccupancyGrid.from_ascii(PICTURE, resolution=10.0)
    assert grid.shape == (3, 4)
    # the first line is the northern edge, i.e. the highest row
    assert grid.cells[2, 0] == OBSTACLE
    assert grid.cells[1, 1] == UNKNOWN
    assert grid.cells[0, 0] == FREE
    assert grid.to_ascii() == PICTURE.strip()


def test_cell_and_metre_coordinates_round_trip():
    grid = OccupancyGrid(np.zeros((5, 7), np.uint8), resolution=2.5, origin=(100.0, -20.0))
    assert grid.cell_to_xy(2, 3) == (107.5, -15.0)
    assert grid.xy_to_cell(107.5, -15.0) == (2.0, 3.0)
    assert grid.cell_of(109.0, -13.8) == (2, 4)
    assert grid.in_bounds(4.4, 6.4) and not grid.in_bounds(4.6, 0)


def test_inflation_keeps_clearance_to_obstacle_edges():
    cells = np.zeros((21, 21), np.uint8)
    cells[10, 10] = OBSTACLE
    grid = OccupancyGrid(cells, resolution=1.0)
    inflated = grid.inflated(3.0)
    blocked = inflated.cells == OBSTACLE
    rr, cc = np.nonzero(~blocked)
    # every free cell centre is at least 3 m from the obstacle cell's edge
    assert (np.hypot(rr - 10, cc - 10) - 0.5 >= 3.0 - 1e-9).all()
    assert blocked[10, 13] and not blocked[10, 14]
    # with the paper's 10 m cells and 3 m safety distance, nothing grows
    coarse = OccupancyGrid(cells, resolution=10.0).inflated(3.0)
    assert np.count_nonzero(coarse.cells == OBSTACLE) == 1
    # unknown cells are not turned into obstacles, and the source grid is untouched
    assert np.count_nonzero(grid.cells == OBSTACLE) == 1


def test_sector_sees_forward_not_behind():
    grid = OccupancyGrid(np.full((11, 11), UNKNOWN, np.uint8))
    mask = grid.sector_mask(5, 5, heading=0.0, radius_cells=3)  # looking toward +col
    assert mask[5, 5] and mask[5, 8] and mask[7, 7]
    assert not mask[5, 2] and not mask[8, 5] and not mask[5, 9]


@pytest.mark.parametrize("suffix", [".npy", ".png", ".txt"])
def test_save_and_load_round_trip(tmp_path, suffix):
    grid = OccupancyGrid.from_ascii("#.?.\n..#?\n?...")
    path = tmp_path / f"chart{suffix}"
    save_grid(grid, path)
    assert (load_grid(path).cells == grid.cells).all()


def test_movingai_map(tmp_path):
    path = tmp_path / "m.map"
    path.write_text("type octile\r\nheight 2\r\nwidth 3\r\nmap\r\n.@G\r\nT..\r\n")
    cells = read_cells(path)
    assert cells.tolist() == [[FREE, OBSTACLE, FREE], [OBSTACLE, FREE, FREE]]


@pytest.mark.parametrize(
    ("text", "line", "problem"),
    [("..\n.x\n", 2, "unexpected character 'x'"), ("...\n..\n", 2, "row has 2 cells, expected 3")],
)
def test_malformed_ascii_names_file_and_line(tmp_path, text, line, problem):
    path = tmp_path / "bad.txt"
    path.write_text(text)
    with pytest.raises(ChartError) as err:
        load_grid(path)
    assert err.value.line == line and problem in str(err.value) and "bad.txt" in str(err.value)


def test_malformed_movingai_and_png(tmp_path):
    short = tmp_path / "short.map"
    short.write_text("type octile\nheight 3\nwidth 2\nmap\n..\n..\n")
    with pytest.raises(ChartError, match="expected 3 map rows"):
        read_cells(short)
    png = tmp_path / "noise.png"
    png.write_bytes(b"not a png")
    with pytest.raises(ChartError, match="noise.png: not a readable image"):
        read_cells(png)


def test_bad_grid_values_rejected():
    with pytest.raises(ValueError, match="FREE=0"):
        OccupancyGrid(np.array([[0, 7]]))
    with pytest.raises(ValueError, match="resolution"):
        OccupancyGrid(np.zeros((2, 2), np.uint8), resolution=math.nan)
