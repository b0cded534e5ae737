"""`usvd data export`: CSV, GeoJSON and a GeoTIFF surface from a real store on a real chart,
placed on the chart the daemon kept in the state directory."""

from __future__ import annotations

import csv
import json

import numpy as np
import pyproj
import pytest
import rasterio

from tests.charts import lakes
from usvd.config import ChartConfig, Config
from usvd.daemon import load_chart
from usvd.mapstore import MapMemory, chart_identity
from usvd.obstacles import ScanMapper
from usvd.water import cli
from usvd.water.placed import PlacedReading
from usvd.water.store import WaterStore
from usvd.water.surface import NODATA, local_crs


def export(state_dir, *args: str) -> int:
    """`usvd data export --state-dir STATE_DIR ARGS...`"""
    return cli.main(["export", "--state-dir", str(state_dir), *args])


def field(x, y):
    """A temperature that rises east and north: linear, so the surface can match it."""
    return 10.0 + 0.02 * x + 0.01 * y


@pytest.fixture
def state(tmp_path):
    """A state directory as the daemon leaves it: a chart kept beside the learned map, and a
    survey's readings (lanes 10 m apart over the lake, some unplaced, two quantities)."""
    chart_file = lakes.write(tmp_path / "lake.geojson")
    cfg = Config(
        state_dir=str(tmp_path / "state"), chart=ChartConfig(file=str(chart_file), resolution_m=2.0)
    )
    chart = load_chart(cfg)
    grid = chart.grid
    MapMemory.open(
        cfg.state_path(),
        grid.copy(),
        ScanMapper(grid),
        chart_identity(grid, chart.datum),
        str(chart_file),
        chart_config=cfg.chart.portable(),
    ).restore()
    frame = chart.frame
    readings, t = [], 0.0
    for y in np.arange(-55.0, 56.0, 10.0):
        for x in np.arange(-95.0, 96.0, 1.0):
            if np.hypot(x - 40, y) < 11:  # the island
                continue
            lat, lon = frame.to_geodetic(x, y)
            t += 0.1
            for q, unit, v in (("temperature", "degC", field(x, y)), ("ph", "pH", 7.5)):
                readings.append(
                    PlacedReading(t, q, v, unit, "sonde", x, y, lat, lon, 0.04, 0.0, 0.04)
                )
    readings.append(
        PlacedReading(
            t + 1, "temperature", 11.0, "degC", "sonde", None, None, None, None, None, None, None
        )
    )
    with WaterStore.open(cfg.state_path()) as s:
        s.append(readings)
    return cfg.state_path(), chart, len(readings)


def test_csv_and_geojson_have_every_reading_and_every_placed_one(state, tmp_path, capsys):
    state_dir, _, n = state
    out_csv, out_json = tmp_path / "w.csv", tmp_path / "w.geojson"
    rc = export(
        state_dir, "--csv", str(out_csv), "--geojson", str(out_json), "--quantity", "temperature"
    )
    assert rc == 0, capsys.readouterr().err
    rows = list(csv.DictReader(out_csv.open()))
    assert len(rows) == (n - 1) // 2 + 1
    assert {r["quantity"] for r in rows} == {"temperature"}
    assert rows[-1]["lat"] == "" and rows[-1]["value"] == "11.0"
    first = rows[0]
    assert float(first["value"]) == pytest.approx(field(float(first["x"]), float(first["y"])))
    gj = json.loads(out_json.read_text())
    assert len(gj["features"]) == len(rows) - 1
    f = gj["features"][0]
    assert f["geometry"]["coordinates"] == [float(first["lon"]), float(first["lat"])]
    assert f["properties"]["unit"] == "degC"
    assert "1 unplaced left out" in capsys.readouterr().out


def test_since_and_until_bound_the_export_on_the_mission_clock(state, tmp_path):
    state_dir, _, _ = state
    out = tmp_path / "w.csv"
    assert export(state_dir, "--csv", str(out), "--since", "10", "--until", "20") == 0
    times = [float(r["time_mission_s"]) for r in csv.DictReader(out.open())]
    assert times and min(times) >= 10 and max(times) <= 20
    assert len(times) == 2 * 101  # 10 s at 10 Hz, both ends, two quantities


def test_geotiff_is_on_the_chart_in_its_crs_with_land_masked(state, tmp_path, capsys):
    state_dir, chart, _ = state
    out = tmp_path / "t.tif"
    rc = export(state_dir, "--geotiff", str(out), "--quantity", "temperature", "--resolution", "4")
    assert rc == 0, capsys.readouterr().err
    g = chart.grid
    west = g.origin[0] - g.resolution / 2
    north = g.origin[1] + (g.shape[0] - 0.5) * g.resolution
    with rasterio.open(out) as src:
        assert pyproj.CRS(src.crs.to_wkt()).equals(pyproj.CRS(local_crs(chart.datum)))
        assert src.transform.a == 4.0 and src.transform.e == -4.0
        assert (src.transform.c, src.transform.f) == pytest.approx((west, north))
        assert src.nodata == NODATA
        assert src.tags()["unit"] == "degC"
        band = src.read(1)

        def at(x, y):
            r, c = src.index(x, y)
            return band[r, c]

    assert at(40.0, 0.0) == NODATA  # the island: land
    for x, y in ((-50.0, 20.0), (0.0, -30.0), (75.0, 40.0), (-85.0, -50.0)):
        assert at(x, y) == pytest.approx(field(x, y), abs=0.1)  # between the lanes too
    water = band != NODATA
    assert water.mean() > 0.8
    assert band[water].min() >= field(-100, -60) - 0.1 and band[water].max() <= field(100, 60)


def test_the_surface_is_nodata_farther_than_max_distance_from_any_reading(state, tmp_path):
    state_dir, _, _ = state
    out = tmp_path / "t.tif"
    assert (
        export(
            state_dir,
            "--geotiff",
            str(out),
            "--quantity",
            "temperature",
            "--resolution",
            "2",
            "--max-distance",
            "2",
        )
        == 0
    )
    with rasterio.open(out) as src:
        band = src.read(1)
        on_lane, between = src.index(0.0, -5.0), src.index(0.0, 0.0)
    assert band[on_lane] != NODATA and band[between] == NODATA


def test_unknown_quantity_or_no_chart_is_an_error_that_says_why(state, tmp_path, capsys):
    state_dir, _, _ = state
    assert export(state_dir, "--geotiff", str(tmp_path / "t.tif"), "--quantity", "turbidity") == 1
    err = capsys.readouterr().err
    assert "turbidity" in err and "temperature" in err
    (state_dir / "map.sqlite3").unlink()
    assert export(state_dir, "--geotiff", str(tmp_path / "t.tif"), "--quantity", "ph") == 1
    assert "--config" in capsys.readouterr().err
    assert not (tmp_path / "t.tif").exists()


def test_no_store_or_no_output_is_refused(tmp_path, capsys):
    assert cli.main(["export", "--state-dir", str(tmp_path), "--csv", str(tmp_path / "a")]) == 1
    assert "no water readings" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        cli.main(["export", "--state-dir", str(tmp_path)])
    with pytest.raises(SystemExit):
        cli.main(["export", "--state-dir", str(tmp_path), "--geotiff", "x.tif"])
