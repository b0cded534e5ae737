"""Campaign files as the tools people use write them, and every bad input with its message."""

from __future__ import annotations

import json

import pytest

from usvd.campaign.files import CampaignFileError, read_campaign


def qgc_item(seq, command, params, frame=3):
    """A SimpleItem as QGroundControl 4.x saves it."""
    return {
        "AMSLAltAboveTerrain": None,
        "Altitude": params[6],
        "AltitudeMode": 1,
        "autoContinue": True,
        "command": command,
        "doJumpId": seq,
        "frame": frame,
        "params": params,
        "type": "SimpleItem",
    }


HOME = [47.0, 8.0, 400.0]


def qgc_plan(items):
    return {
        "fileType": "Plan",
        "geoFence": {"circles": [], "polygons": [], "version": 2},
        "groundStation": "QGroundControl",
        "mission": {
            "cruiseSpeed": 15,
            "firmwareType": 3,
            "globalPlanAltitudeMode": 1,
            "hoverSpeed": 5,
            "items": items,
            "plannedHomePosition": HOME,
            "vehicleType": 10,
            "version": 2,
        },
        "rallyPoints": {"points": [], "version": 2},
        "version": 1,
    }


def write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text if isinstance(text, str) else json.dumps(text, indent=4))
    return p


def problems(path, **kw):
    with pytest.raises(CampaignFileError) as e:
        read_campaign(path, **kw)
    return e.value.problems


def test_a_qgroundcontrol_plan_gives_stations_speed_and_the_way_home(tmp_path):
    items = [
        qgc_item(1, 178, [1, 2.5, -1, 0, 0, 0, 0], frame=2),  # DO_CHANGE_SPEED 2.5 m/s
        qgc_item(2, 16, [20, 0, 0, None, 47.001, 8.001, 0]),  # hold 20 s
        qgc_item(3, 19, [45, 0, 0, 1, 47.002, 8.001, 0]),  # LOITER_TIME 45 s
        qgc_item(4, 17, [0, 0, 0, None, 47.002, 8.002, 0]),  # LOITER_UNLIM: default hold
        qgc_item(5, 16, [0, 0, 0, None, 47.003, 8.002, 0]),
        qgc_item(6, 20, [0, 0, 0, 0, 0, 0, 0], frame=2),  # RTL
    ]
    c = read_campaign(write(tmp_path, "Lake Survey.plan", qgc_plan(items)))
    assert c.name == "Lake-Survey" and c.return_home and c.cruise_speed_m_s == 2.5
    assert [s.task_id for s in c.stations] == [f"Lake-Survey-{n}" for n in (1, 2, 3, 4)]
    assert [s.hold_s for s in c.stations] == [20.0, 45.0, None, None]
    assert (c.stations[1].lat, c.stations[1].lon) == (47.002, 8.001)
    assert c.stations[0].where == "mission.items[1] (NAV_WAYPOINT)"


def test_a_last_waypoint_at_home_means_come_home(tmp_path):
    items = [
        qgc_item(1, 16, [0, 0, 0, None, 47.001, 8.001, 0]),
        qgc_item(2, 16, [0, 0, 0, None, HOME[0], HOME[1], 0]),
    ]
    c = read_campaign(write(tmp_path, "a.plan", qgc_plan(items)), name="a")
    assert c.return_home and [s.task_id for s in c.stations] == ["a-1"]


def test_commands_usvd_does_not_do_are_refused_or_skipped_with_partial(tmp_path):
    survey = {"type": "ComplexItem", "complexItemType": "survey", "version": 5}
    items = [
        qgc_item(1, 16, [0, 0, 0, None, 47.001, 8.001, 0]),
        qgc_item(2, 22, [0, 0, 0, None, 47.001, 8.001, 10]),  # NAV_TAKEOFF
        survey,
        qgc_item(4, 177, [1, 3, 0, 0, 0, 0, 0], frame=2),  # DO_JUMP
    ]
    path = write(tmp_path, "p.plan", qgc_plan(items))
    got = problems(path)
    assert got[0].startswith("mission.items[1]: NAV_TAKEOFF (22) is not a command usvd does")
    assert "mission.items[2]: complex item 'survey'" in got[1]
    assert got[2].startswith("mission.items[3]: DO_JUMP (177)")
    assert all("--partial" in p for p in got)
    c = read_campaign(path, partial=True)
    assert len(c.stations) == 1 and len(c.warnings) == 3 and "skipped" in c.warnings[0]


def test_a_mission_planner_waypoints_file(tmp_path):
    rows = [
        "QGC WPL 110",
        "0\t1\t0\t16\t0\t0\t0\t0\t47.000000\t8.000000\t400.000000\t1",
        "1\t0\t3\t178\t0\t1.800000\t0\t0\t0\t0\t0\t1",
        "2\t0\t3\t16\t15.000000\t0\t0\t0\t47.001000\t8.001000\t0\t1",
        "3\t0\t3\t19\t30.000000\t0\t0\t0\t47.002000\t8.002000\t0\t1",
        "4\t0\t3\t16\t0\t0\t0\t0\t47.000000\t8.000000\t0\t1",
    ]
    c = read_campaign(write(tmp_path, "m.waypoints", "\n".join(rows) + "\n"))
    assert [(s.task_id, s.hold_s, s.where) for s in c.stations] == [
        ("m-1", 15.0, "line 4 (NAV_WAYPOINT)"),
        ("m-2", 30.0, "line 5 (NAV_LOITER_TIME)"),
    ]
    assert c.return_home and c.cruise_speed_m_s == 1.8
    bad = rows[:2] + ["2\t0\t3\t16\t0\t0\t0\t47.001\t8.001\t0\t1", rows[3]]
    assert problems(write(tmp_path, "b.waypoints", "\n".join(bad))) == [
        "line 3: 11 tab-separated fields, expected 12"
    ]
    rtl = rows[:3] + ["3\t0\t3\t21\t0\t0\t0\t0\t47.002\t8.002\t0\t1"]
    assert problems(write(tmp_path, "l.waypoints", "\n".join(rtl)))[0].startswith(
        "line 4: NAV_LAND (21) is not a command usvd does"
    )


def test_geojson_points_with_their_properties(tmp_path):
    doc = {
        "type": "FeatureCollection",
        "features": [
            {
                "type": "Feature",
                "properties": {"id": "inlet", "hold_s": 20, "pump_s": 60, "depth_m": 1.5},
                "geometry": {"type": "Point", "coordinates": [8.001, 47.001]},
            },
            {
                "type": "Feature",
                "properties": {"priority": 2},
                "geometry": {"type": "Point", "coordinates": [8.002, 47.002]},
            },
        ],
    }
    c = read_campaign(write(tmp_path, "st.geojson", doc), name="lake")
    a, b = c.stations
    assert (a.task_id, a.lat, a.lon, a.hold_s, a.pump_s, a.depth_m) == (
        "inlet",
        47.001,
        8.001,
        20.0,
        60.0,
        1.5,
    )
    assert (b.task_id, b.priority, b.where) == ("lake-2", 2, "features[1]")
    doc["features"][1]["geometry"] = {"type": "LineString", "coordinates": [[8, 47], [8.1, 47]]}
    doc["features"][0]["properties"]["hold_s"] = -3
    assert problems(write(tmp_path, "bad.geojson", doc)) == [
        "features[0]: hold_s -3 is out of range [0, 86400]",
        "features[1]: geometry LineString, expected a Point",
    ]
    doc["crs"] = {"type": "name", "properties": {"name": "urn:ogc:def:crs:EPSG::2056"}}
    assert problems(write(tmp_path, "ch.geojson", doc)) == [
        "crs: declares 'urn:ogc:def:crs:EPSG::2056': GeoJSON stations must be WGS84 lon/lat"
    ]


def test_csv_with_a_header_and_optional_columns(tmp_path):
    text = "id,lat,lon,hold_s,priority,notes\ns1,47.001,8.001,12,1,inflow\n,47.002,8.002,,,\n"
    c = read_campaign(write(tmp_path, "stations.csv", text))
    assert [(s.task_id, s.hold_s, s.priority) for s in c.stations] == [
        ("s1", 12.0, 1),
        ("stations-2", None, 0),
    ]
    assert c.warnings == [f"{tmp_path / 'stations.csv'}: columns ignored: notes"]
    semi = read_campaign(write(tmp_path, "eu.csv", "id;lat;lon\na;47.001;8.001\n"))
    assert semi.stations[0].lat == 47.001


@pytest.mark.parametrize(
    "text, expected",
    [
        ("id,lat\na,47\n", "line 1: missing column 'lon' (the header has: id, lat)"),
        ("id,lat,lon\na,nan,8\n", "line 2: lat is nan (a finite number is needed)"),
        ("id,lat,lon\na,47,8\nb,47.1\n", "line 3: 2 fields, the header has 3"),
        ("id,lat,lon\na,95,8\n", "line 2: lat 95 is out of range [-90, 90]"),
        ("id,lat,lon\na,47,east\n", "line 2: lon 'east' is not a number"),
        ("id,lat,lon\na,47,8\na,47.1,8\n", "line 3: id 'a' is also the id of line 2"),
        ("id,lat,lon\na b,47,8\n", "line 2: id 'a b': use 1-64 letters, digits, '_', '.', '-'"),
        ("id,lat,lon\n", "no stations in the file"),
    ],
)
def test_bad_csv_names_the_line_and_the_reason(tmp_path, text, expected):
    path = write(tmp_path, "bad.csv", text)
    with pytest.raises(CampaignFileError) as e:
        read_campaign(path)
    assert e.value.problems == [expected]
    assert str(e.value) == f"{path}: {expected}"  # every message names the file


def test_garbage_is_refused_without_reading_it_all(tmp_path):
    big = tmp_path / "big.csv"
    big.write_bytes(b"\xff\x00garbage" * 1_250_000)  # 11 MB
    assert problems(big) == ["11.2 MB: a campaign file may be at most 4.0 MB"]
    binary = tmp_path / "x.plan"
    binary.write_bytes(b"\x89PNG\r\n\x1a\n\xff\xfe")
    assert problems(binary) == ["not UTF-8 text (byte 0)"]
    assert problems(write(tmp_path, "t.plan", '{"mission": {"items": [}'))[0].startswith(
        "line 1: not JSON"
    )
    assert problems(write(tmp_path, "n.geojson", '{"type": "Feature", "x": NaN}')) == [
        "NaN is not valid JSON"
    ]
    assert problems(write(tmp_path, "g.csv", "hello world\n\x01\x02\n")) == [
        "line 1: missing column 'id', 'lat', 'lon' (the header has: hello world)"
    ]
