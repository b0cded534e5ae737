"""Bad chart files: every error names the file, the feature and the reason, and nothing is
loaded from a file with a problem (`load_chart` raises ChartError with all of them)."""

from __future__ import annotations

import json
import os

import numpy as np
import pyogrio
import pytest
import shapely
from shapely.geometry import Point, Polygon, box

from tests.charts.lakes import FRAME, to_wgs84, write
from usvd.charts import load_chart
from usvd.charts.shapes import read_shapes
from usvd.grid import ChartError


def features(path, geoms, roles=None, names=None):
    """A GeoJSON file of these WGS84 shapes (shapely) with these `usvd` roles, by pyogrio."""
    n = len(geoms)
    pyogrio.raw.write(
        path,
        geometry=shapely.to_wkb(np.array(geoms, dtype=object)),
        field_data=[np.array(roles or [None] * n, dtype=object),
                    np.array(names or [None] * n, dtype=object)],
        fields=["usvd", "name"],
        geometry_type="Unknown",
        crs="EPSG:4326",
    )  # fmt: skip
    return path


def error_of(path, **kw) -> str:
    with pytest.raises(ChartError) as e:
        load_chart(path, 2.0, **kw)
    return str(e.value)


LAKE = to_wgs84(box(-100, -60, 100, 60))


def test_a_polygon_that_does_not_close_is_named(tmp_path):
    path = tmp_path / "open.geojson"
    ring = [[8.0, 47.0], [8.002, 47.0], [8.002, 47.001], [8.0, 47.001]]  # no closing point
    polygon = {"type": "Polygon", "coordinates": [ring]}
    feature = {"type": "Feature", "properties": {}, "geometry": polygon}
    path.write_text(json.dumps({"type": "FeatureCollection", "features": [feature]}))
    assert error_of(path) == (
        f"{path}: feature 0: a polygon ring does not close (its first and last points differ)"
    )


def test_a_self_intersecting_polygon_and_a_feature_that_is_no_polygon_are_named(tmp_path):
    bowtie = Polygon([(8.0, 47.0), (8.002, 47.001), (8.002, 47.0), (8.0, 47.001)])
    path = features(tmp_path / "bad.geojson", [LAKE, bowtie, Point(8.0, 47.0)])
    msg = error_of(path)
    assert msg.startswith(f"{path}: ")
    assert "feature 1: not a valid polygon: Self-intersection[8.001 47.0005]" in msg
    assert "feature 2: not a polygon but a Point" in msg
    assert "feature 0" not in msg  # the lake itself is fine


def test_a_chart_with_no_water_says_so(tmp_path):
    only_land = features(tmp_path / "land.geojson", [LAKE], roles=["land"])
    assert (
        error_of(only_land) == f"{only_land}: no water: no polygon without usvd = 'land' / 'nogo'"
    )
    sliver = features(tmp_path / "sliver.geojson", [to_wgs84(box(0, 0, 200, 1.5))])
    assert error_of(sliver) == f"{sliver}: no water: no 2 m cell lies wholly in water"


def test_an_unknown_role_and_a_nogo_zone_off_the_water_are_named(tmp_path):
    far = to_wgs84(Point(5000, 0).buffer(20))
    path = features(tmp_path / "roles.geojson", [LAKE, far, LAKE], roles=[None, "nogo", "dock"])
    msg = error_of(path)
    assert "feature 2: property usvd = 'dock' (expected 'land', 'nogo' or none for water)" in msg
    path = features(tmp_path / "far.geojson", [LAKE, far], roles=[None, "nogo"])
    assert error_of(path) == f"{path}: feature 1: nogo outside the water (empty intersection)"


@pytest.mark.parametrize("suffix", [".geojson", ".gpkg", ".shp"])
def test_ten_megabytes_of_garbage_is_not_a_gis_file(tmp_path, suffix):
    path = tmp_path / f"garbage{suffix}"
    path.write_bytes(os.urandom(10 * 1024 * 1024))
    msg = error_of(path)
    assert msg.startswith(f"{path}: not a GIS file GDAL can read (")


def test_an_unknown_or_missing_crs_is_named(tmp_path):
    shp = write(tmp_path / "lake.shp", crs="EPSG:32632")
    shp.with_suffix(".prj").write_text("a CRS nobody knows")
    assert error_of(shp) == f"{shp}: unknown CRS: GDAL cannot read lake.prj as a CRS"
    shp.with_suffix(".prj").unlink()
    assert error_of(shp) == f"{shp}: the file declares no CRS (a Shapefile needs its .prj)"


def test_projected_coordinates_declared_as_wgs84_are_named(tmp_path):
    utm = shapely.affinity.translate(box(-100, -60, 100, 60), 437_000, 5_206_000)  # UTM metres
    path = features(tmp_path / "utm-as-wgs84.geojson", [utm])
    msg = error_of(path)
    assert "feature 0: coordinates outside longitude -180..180 / latitude -90..90" in msg
    assert "latitude and longitude swapped?" in msg


def test_a_datum_for_another_lake_is_named(tmp_path):
    path = write(tmp_path / "lake.geojson")
    msg = error_of(path, datum=(-35.363261, 149.16523))
    assert msg.startswith(f"{path}: the datum (-35.363261, 149.165230) lies 1655")
    assert "km from the water (chart.datum_lat/lon for another lake?)" in msg


def test_bad_plans_are_named(tmp_path):
    path = tmp_path / "broken.plan"
    path.write_text('{"fileType": "Plan", "geoFence": ')
    assert error_of(path).startswith(f"{path}: not a QGroundControl plan: not JSON (Expecting")
    path.write_text(json.dumps({"fileType": "Plan", "mission": {"items": []}}))
    assert error_of(path) == f"{path}: no geoFence: the plan draws no water"
    lat, lon = FRAME.to_geodetic(0.0, 0.0)
    path.write_text(json.dumps({"fileType": "Plan", "geoFence": {
        "polygons": [{"inclusion": True, "polygon": [[lat, lon], [lat, lon + 0.001]]}],
        "circles": [{"circle": {"center": [lat, lon], "radius": -5}, "inclusion": False}],
    }}))  # fmt: skip
    msg = error_of(path)
    assert "geoFence polygon 0: a polygon needs 3 or more points, has 2" in msg
    assert "geoFence circle 0: radius -5 is not a positive number of metres" in msg


def test_a_missing_file_is_named(tmp_path):
    assert error_of(tmp_path / "nope.gpkg") == f"{tmp_path / 'nope.gpkg'}: no such file"


def test_every_problem_of_a_file_is_listed_once(tmp_path):
    bowtie = Polygon([(8.0, 47.0), (8.002, 47.001), (8.002, 47.0), (8.0, 47.001)])
    path = features(tmp_path / "two.geojson", [bowtie, Point(8, 47), LAKE])
    assert [p.split(":")[0] for p in read_shapes(path).problems] == ["feature 0", "feature 1"]


def test_a_geopackage_of_several_layers_names_the_layer_too(tmp_path):
    path = write(tmp_path / "lake.gpkg", layer="lake")
    pyogrio.raw.write(
        path, geometry=shapely.to_wkb(np.array([Point(8, 47)], dtype=object)),
        field_data=[], fields=[], geometry_type="Point", crs="EPSG:4326", layer="buoys",
    )  # fmt: skip
    assert error_of(path) == f"{path}: layer 'buoys' feature 0: not a polygon but a Point"
    shapes = read_shapes(path)
    assert [f.label for f in shapes.features] == [
        "layer 'lake' feature 0",
        "layer 'lake' feature 1",
    ]
