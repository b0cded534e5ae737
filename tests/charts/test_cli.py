"""`usvd chart check FILE` prints what the boat will see and every problem with its feature
(exit 1 on problems); `usvd chart show FILE --png OUT` draws it."""

from __future__ import annotations

import json

import pytest
from PIL import Image

from tests.charts.lakes import write
from usvd.charts.cli import main

EXAMPLE = "examples/lake.geojson"


def test_check_prints_the_crs_water_cells_islands_and_nogo_zones(capsys):
    assert main(["check", EXAMPLE, "--resolution", "2"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0] == f"{EXAMPLE}:"
    fields = {line.split()[0]: line for line in out[1:-1]}
    assert "WGS 84 (EPSG:4326)" in fields["CRS"]
    assert "(the chart's centre)" in fields["datum"]
    assert fields["water"].endswith("m² (0.396 km²), 1 polygon(s)")
    assert " of 2 m, " in fields["cells"] and "wholly in water" in fields["cells"]
    assert fields["islands"].split()[-1] == "3"
    assert out[-2].endswith("1: 'bathing beach' (feature 1)") and out[-1] == "OK"


def test_check_json_of_a_projected_file(tmp_path, capsys):
    path = write(tmp_path / "lake.gpkg", crs="EPSG:32632")
    assert main(["check", str(path), "--resolution", "2", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert "UTM zone 32N" in report["crs"] and report["problems"] == []
    assert report["islands"] == 1 and report["nogo_zones"] == 1 and report["features"] == 2
    water_m2 = 200 * 120 - 314 - 900  # the lake less the island and the no-go zone
    assert report["water_area_m2"] == pytest.approx(water_m2, rel=0.01)
    assert 0.9 * water_m2 < 4 * report["water_cells"] < water_m2


def test_check_lists_each_problem_with_its_feature_and_exits_1(tmp_path, capsys):
    path = tmp_path / "bad.geojson"
    lake = [[8.0, 47.0], [8.003, 47.0], [8.003, 47.002], [8.0, 47.002], [8.0, 47.0]]
    unclosed = [[8.001, 47.001], [8.0011, 47.001], [8.0011, 47.0011]]
    feats = [{"type": "Feature", "properties": p, "geometry": g} for p, g in [
        ({}, {"type": "Polygon", "coordinates": [lake]}),
        ({"usvd": "nogo"}, {"type": "Polygon", "coordinates": [unclosed]}),
        ({}, {"type": "LineString", "coordinates": lake}),
    ]]  # fmt: skip
    path.write_text(json.dumps({"type": "FeatureCollection", "features": feats}))
    assert main(["check", str(path)]) == 1
    out, err = capsys.readouterr()
    assert err.splitlines() == [
        f"{path}: feature 1: a polygon ring does not close (its first and last points differ)",
        f"{path}: feature 2: not a polygon but a LineString",
    ]
    assert "islands      0" in out and out.splitlines()[-1] == "2 problem(s)"


def test_check_of_garbage_exits_1_naming_the_file(tmp_path, capsys):
    path = tmp_path / "lake.gpkg"
    path.write_bytes(b"\x00garbage" * 1000)
    assert main(["check", str(path)]) == 1
    assert capsys.readouterr().err.startswith(f"usvd chart: {path}: not a GIS file GDAL can read")


def test_show_draws_the_chart(tmp_path, capsys):
    out = tmp_path / "lake.png"
    assert main(["show", EXAMPLE, "--resolution", "4", "--png", str(out),
                 "--cache-dir", str(tmp_path / "cache")]) == 0  # fmt: skip
    assert capsys.readouterr().out == f"wrote {out}\n"
    with Image.open(out) as img:
        assert img.format == "PNG" and img.size[0] > 600
    assert list((tmp_path / "cache").glob("chart-*.npz"))
