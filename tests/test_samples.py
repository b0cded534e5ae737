"""`usvd samples`: GeoJSON and CSV exports of real store records; the live store is not touched."""

from __future__ import annotations

import csv
import json

import pytest

from usvd import samples
from usvd.mission.store import MissionStore, TaskStatus
from usvd.timebase import Stamp

COV = [[0.5, 0.1], [0.1, 0.4]]


class Clock:
    """The store's clock: `at` seconds of UTC from the GPS, the mission clock 1000 s behind."""

    at = 1_700_000_000.0

    def __call__(self) -> Stamp:
        return Stamp(self.at - 1_699_999_000.0, self.at, "gps")


@pytest.fixture
def state(tmp_path):
    clock = Clock()
    with MissionStore.open(tmp_path, clock=clock) as s:
        s.put_task("a", 47.1, 8.1)
        s.put_task("b", 47.2, 8.2)
        s.mark_active("a")
        sid = s.begin_sample(
            "a",
            lat=47.1000001,
            lon=8.1000002,
            x=1.5,
            y=-2.5,
            cov=COV,
            confirmed_by="ack+relay_status",
        )
        clock.at += 30.5
        s.finish_sample(sid, True, "relay 0 on 30 s")
        s.mark_active("b")
        clock.at += 69.5
        s.begin_sample("b", lat=47.2, lon=8.2, x=3.0, y=4.0, cov=COV)
    return tmp_path  # b is left pumping, as if the daemon were running


def test_export_geojson_and_csv(state, tmp_path, capsys):
    gj, cs = tmp_path / "s.geojson", tmp_path / "s.csv"
    assert (
        samples.main(["--state-dir", str(state), "export", "--geojson", str(gj), "--csv", str(cs)])
        == 0
    )
    assert "2 sample record(s)" in capsys.readouterr().out
    fc = json.loads(gj.read_text())
    assert fc["type"] == "FeatureCollection" and len(fc["features"]) == 2
    f0 = fc["features"][0]
    assert f0["geometry"] == {"type": "Point", "coordinates": [8.1000002, 47.1000001]}
    p = f0["properties"]
    assert (p["task_id"], p["status"], p["duration_s"], p["cov"]) == ("a", "ok", 30.5, COV)
    assert p["started_utc"] == "2023-11-14T22:13:20.000+00:00"
    assert (p["started_utc_source"], p["ended_utc_source"]) == ("gps", "gps")
    assert p["started_mission_s"] == 1000.0
    rows = list(csv.DictReader(cs.open()))
    assert [r["task_id"] for r in rows] == ["a", "b"]
    assert rows[0]["cov_xy"] == "0.1" and rows[0]["x"] == "1.5"
    assert [r["confirmed_by"] for r in rows] == ["ack+relay_status", "unconfirmed"]
    assert rows[1]["status"] == "pumping" and rows[1]["ended_utc"] == ""


def test_ok_only_and_list(state, capsys):
    assert samples.main(["--state-dir", str(state), "--ok-only", "list"]) == 0
    out = capsys.readouterr().out
    assert "1 sample record(s)" in out and " a " in out and "relay 0 on 30 s" in out


def test_reading_does_not_recover_the_live_store(state):
    samples.main(["--state-dir", str(state), "list"])
    with MissionStore(state / "usvd.sqlite3") as s:
        assert s.get_task("b").status == TaskStatus.ACTIVE
        assert s.samples("b")[0].status == "pumping"


def test_missing_store_and_missing_outputs(tmp_path, capsys):
    assert samples.main(["--state-dir", str(tmp_path), "list"]) == 1
    assert "no sample store" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        samples.main(["--state-dir", str(tmp_path), "export"])


def test_unwritable_output_is_a_clear_error(state, tmp_path, capsys):
    out = tmp_path / "no" / "such" / "dir" / "s.csv"
    assert samples.main(["--state-dir", str(state), "export", "--csv", str(out)]) == 1
    err = capsys.readouterr().err
    assert "cannot write" in err and str(out) in err


def test_water_statistics_are_columns_and_properties_per_quantity(state, tmp_path):
    temp = {"mean": 14.25, "min": 14.0, "max": 14.5, "n": 300, "unit": "degC"}
    ph = {"mean": 7.5, "min": 7.4, "max": 7.6, "n": 60, "unit": "pH"}
    with MissionStore(state / "usvd.sqlite3") as s:
        a, b = s.samples()
        s.set_sample_water(a.sample_id, {"temperature": temp, "ph": ph})
        s.set_sample_water(b.sample_id, {"ph": ph})
        records = s.samples()
    out = tmp_path / "s.csv"
    samples.write_csv(records, out)
    rows = list(csv.DictReader(out.open()))
    assert list(rows[0])[-10:] == [
        f"{q}_{s}" for q in ("temperature", "ph") for s in ("mean", "min", "max", "n", "unit")
    ]
    assert (rows[0]["temperature_mean"], rows[0]["temperature_unit"]) == ("14.25", "degC")
    assert (rows[1]["temperature_mean"], rows[1]["ph_n"]) == ("", "60")
    p = samples.to_geojson(records)["features"][0]["properties"]
    assert p["water"] == {"temperature": temp, "ph": ph} and p["ph_max"] == 7.6


def test_records_without_water_export_as_before(state, tmp_path):
    with MissionStore(state / "usvd.sqlite3") as s:
        records = s.samples()
    out = tmp_path / "s.csv"
    samples.write_csv(records, out)
    assert list(csv.DictReader(out.open()))[0].keys() == set(samples.CSV_FIELDS)
    assert "water" not in samples.to_geojson(records)["features"][0]["properties"]
