"""A GIS chart file becomes the grid the boat plans on: the lake's water cells FREE, its island
and no-go zone OBSTACLE (the zone also named in its own layer), at the file's centre, in any
format and CRS; the daemon and `usvd sim --truth` place the same file cell for cell; the grid
is cached by the file's hash, the resolution and the datum."""

from __future__ import annotations

import pytest

from sim.autopilot.cli import build_parser, make_sim
from tests.charts.lakes import CENTRE, FRAME, NOGO, WATER, write, write_plan
from usvd.charts import SITL_HOME, load_chart
from usvd.charts import cache as chart_cache
from usvd.config import load_config
from usvd.daemon import load_chart as daemon_chart
from usvd.grid import FREE, OBSTACLE

EXAMPLE = "examples/lake.geojson"


def cell(chart, x: float, y: float) -> int:
    """The cell value at local (x, y) metres of the test lake's frame, in `chart`'s frame."""
    lat, lon = FRAME.to_geodetic(x, y)
    return int(chart.grid.cells[chart.grid.cell_of(*chart.frame.to_enu(lat, lon))])


def assert_the_test_lake(chart) -> None:
    assert chart.datum == pytest.approx(CENTRE, abs=1e-6)  # the centre: ~0.1 m
    assert cell(chart, -20, 20) == FREE
    assert cell(chart, 40, 0) == OBSTACLE  # the island
    assert cell(chart, -85, -45) == OBSTACLE  # the no-go zone...
    r, c = chart.grid.cell_of(*chart.frame.to_enu(*FRAME.to_geodetic(-85, -45)))
    assert chart.zone_at(r, c) == "'beach' (feature 1)"  # ...named as one
    r, c = chart.grid.cell_of(*chart.frame.to_enu(*FRAME.to_geodetic(40, 0)))
    assert chart.zone_at(r, c) is None  # the island is land, no zone
    # 2 m cells: the cells the lake's outline or the island cut are not water
    area = WATER.difference(NOGO).area
    water = int((chart.grid.cells == FREE).sum()) * 4.0
    assert 0.9 * area < water < area


@pytest.mark.parametrize("name", ["lake.geojson", "lake.gpkg", "lake.shp"])
def test_geojson_geopackage_and_shapefile_read_the_same_lake(tmp_path, name):
    chart = load_chart(write(tmp_path / name), 2.0)
    assert_the_test_lake(chart)
    assert chart.summary["islands"] == 1 and chart.summary["nogo_zones"] == 1


def test_a_projected_crs_is_read_and_reprojected_to_the_same_cells(tmp_path):
    wgs84 = load_chart(write(tmp_path / "wgs84.gpkg"), 2.0)
    utm = load_chart(write(tmp_path / "utm.shp", crs="EPSG:32632"), 2.0)
    assert "UTM zone 32N" in utm.summary["crs"]
    assert_the_test_lake(utm)
    assert utm.grid.shape == wgs84.grid.shape
    assert (utm.grid.cells != wgs84.grid.cells).sum() == 0


def test_a_qgroundcontrol_plan_geofence_is_a_chart(tmp_path):
    chart = load_chart(write_plan(tmp_path / "fence.plan"), 2.0)
    assert chart.datum == pytest.approx(CENTRE, abs=1e-6)
    assert cell(chart, -20, 20) == FREE
    assert cell(chart, 40, 0) == OBSTACLE  # the exclusion circle
    assert cell(chart, -85, -45) == OBSTACLE  # the exclusion polygon
    assert chart.summary["nogo_zones"] == 2


def test_a_cell_is_water_only_when_it_lies_wholly_in_water(tmp_path):
    chart = load_chart(write(tmp_path / "lake.geojson"), 2.0)
    # the island's edge runs through x = 50 m at y = 0: the cell across it is not water
    assert cell(chart, 50, 0) == OBSTACLE and cell(chart, 52, 0) == FREE
    # the shore at x = 100 m, likewise
    assert cell(chart, 100, 0) == OBSTACLE and cell(chart, 98, 0) == FREE


def test_a_datum_given_places_the_chart_around_it(tmp_path):
    datum = FRAME.to_geodetic(500.0, -300.0)  # 500 m east, 300 m south of the lake
    chart = load_chart(write(tmp_path / "lake.geojson"), 2.0, datum=datum)
    assert chart.datum == datum
    x0, y0 = chart.grid.origin  # the lake's south-west corner, one cell out
    assert x0 == pytest.approx(-602, abs=2) and y0 == pytest.approx(238, abs=2)
    assert cell(chart, -20, 20) == FREE and cell(chart, 40, 0) == OBSTACLE


def test_picture_charts_keep_their_origin_and_the_sitl_datum(tmp_path):
    path = tmp_path / "pond.txt"
    path.write_text("...\n.#.\n...\n")
    chart = load_chart(path, 2.0, origin=(10.0, 20.0))
    assert chart.datum == SITL_HOME and chart.nogo is None
    assert chart.grid.origin == (10.0, 20.0) and chart.grid.cells[1, 1] == OBSTACLE


def test_the_daemon_and_the_simulator_place_the_example_lake_cell_for_cell(tmp_path):
    cfg = load_config(None, {"chart.file": EXAMPLE, "chart.resolution_m": 2.0,
                             "state_dir": str(tmp_path)})  # fmt: skip
    daemon = daemon_chart(cfg)
    sim = make_sim(build_parser().parse_args(["--truth", EXAMPLE, "--resolution", "2"]))
    assert (sim.truth.cells == daemon.grid.cells).all()
    assert sim.truth.origin == daemon.grid.origin
    assert (sim.frame.lat0, sim.frame.lon0) == daemon.datum
    assert daemon.summary["islands"] == 3 and daemon.summary["nogo_zones"] == 1
    assert list((tmp_path / "charts").glob("chart-*.npz"))  # the daemon cached it


def test_the_cache_is_read_when_the_file_resolution_and_datum_match(tmp_path):
    lake = write(tmp_path / "lake.gpkg")
    cache_dir = tmp_path / "cache"
    first = load_chart(lake, 2.0, cache_dir=cache_dir)
    (cached,) = cache_dir.glob("chart-*.npz")
    # what is read the second time is the cache file: mark a cell in it and see it come back
    key = cached.stem.removeprefix("chart-")
    first.grid.cells[0, 0] = FREE
    chart_cache.save(cache_dir, key, first)
    again = load_chart(lake, 2.0, cache_dir=cache_dir)
    assert again.grid.cells[0, 0] == FREE and again.zones == first.zones
    assert (again.nogo == first.nogo).all() and again.datum == first.datum
    # another resolution or datum is another key: rasterised afresh
    assert load_chart(lake, 4.0, cache_dir=cache_dir).grid.cells[0, 0] == OBSTACLE
    load_chart(lake, 2.0, datum=CENTRE, cache_dir=cache_dir)
    assert len(list(cache_dir.glob("chart-*.npz"))) == 3


def test_an_edited_file_or_a_broken_cache_file_is_rasterised_again(tmp_path):
    lake = write(tmp_path / "lake.geojson")
    cache_dir = tmp_path / "cache"
    load_chart(lake, 2.0, cache_dir=cache_dir)
    (cached,) = cache_dir.glob("chart-*.npz")
    cached.write_bytes(b"not a zip file")
    assert cell(load_chart(lake, 2.0, cache_dir=cache_dir), -20, 20) == FREE
    lake.write_text(lake.read_text().replace('"beach"', '"bathing beach"'))
    edited = load_chart(lake, 2.0, cache_dir=cache_dir)
    assert edited.zones == ("'bathing beach' (feature 1)",)
    assert len(list(cache_dir.glob("chart-*.npz"))) == 2


def test_the_off_chart_distance_is_measured_along_the_earth(tmp_path):
    chart = load_chart(write(tmp_path / "lake.geojson"), 2.0)
    assert chart.distance_off_m(*FRAME.to_geodetic(0.0, 0.0)) == 0.0
    # the grid has one cell of land beyond the shore: 2 m cells to y = 63 m
    assert chart.distance_off_m(*FRAME.to_geodetic(0.0, 1063.0)) == pytest.approx(1000, abs=0.5)
    # ArduPilot SITL's home from a Swiss lake: 16 557 km along the ellipsoid
    assert chart.distance_off_m(*SITL_HOME) == pytest.approx(16_556_700, rel=1e-3)
