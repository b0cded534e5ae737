"""The water store: batches on disk, paged time ranges, per-quantity statistics, other readers."""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import sqlite3
import subprocess
import sys

import pytest

from usvd.water.placed import PlacedReading
from usvd.water.store import SLOTS, WATER_DB_NAME, WaterStore, WaterStoreError


def reading(
    t: float,
    q: str = "temperature",
    v: float = 12.5,
    unit: str = "degC",
    inst: str = "sonde",
    placed: bool = True,
) -> PlacedReading:
    if not placed:
        return PlacedReading(t, q, v, unit, inst, None, None, None, None, None, None, None)
    return PlacedReading(
        t, q, v, unit, inst, 10.25 + t, -3.5, 47.1234567, 8.7654321, 0.25, -0.0125, 0.5
    )


def test_readings_come_back_as_written_to_the_millisecond_and_millimetre(tmp_path):
    with WaterStore.open(tmp_path) as s:
        s.append([reading(1.0001), reading(2.5, "depth", 7.125, "m", "echo", placed=False)])
    with WaterStore(tmp_path / WATER_DB_NAME) as s:
        page, cursor = s.readings()
    assert cursor is None
    a, b = page
    assert (a.quantity, a.unit, a.instrument, a.value) == ("temperature", "degC", "sonde", 12.5)
    assert a.time == pytest.approx(1.0001, abs=5e-4)
    assert a.x == pytest.approx(11.2501, abs=5e-4) and a.y == pytest.approx(-3.5, abs=5e-4)
    assert a.lat == pytest.approx(47.1234567, abs=1e-7)
    assert a.lon == pytest.approx(8.7654321, abs=1e-7)
    assert (a.cov_xx, a.cov_xy, a.cov_yy) == pytest.approx((0.25, -0.0125, 0.5), abs=1e-6)
    assert (b.quantity, b.value, b.x, b.lat, b.cov_xx) == ("depth", 7.125, None, None, None)
    assert b.id > a.id


def test_pages_of_a_time_range_and_quantity_follow_the_cursor_to_the_end(tmp_path):
    with WaterStore.open(tmp_path) as s:
        s.append([reading(t / 10, q) for t in range(100) for q in ("temperature", "depth")])
        got, cursor, pages = [], None, 0
        while True:
            page, cursor = s.readings(
                since=2.0, until=7.95, quantity="depth", limit=7, after=cursor
            )
            got += page
            pages += 1
            if cursor is None:
                break
    assert [r.time for r in got] == pytest.approx([t / 10 for t in range(20, 80)])
    assert {r.quantity for r in got} == {"depth"}
    assert pages == math.ceil(60 / 7)


def test_an_unknown_quantity_has_no_readings(tmp_path):
    with WaterStore.open(tmp_path) as s:
        s.append([reading(1.0)])
        assert s.readings(quantity="ph") == ([], None)
        assert s.stats(None, None).keys() == {"temperature"}


def test_stats_over_a_pump_time_per_quantity_with_units(tmp_path):
    with WaterStore.open(tmp_path) as s:
        s.append([reading(t, v=10 + t) for t in range(10)])
        s.append([reading(t, "ph", 7 + t / 100, "pH") for t in range(3, 6)])
        st = s.stats(3.0, 5.0)
        assert s.quantities() == {"temperature": "degC", "ph": "pH"}
    assert st["temperature"] == {"mean": 14.0, "min": 13.0, "max": 15.0, "n": 3, "unit": "degC"}
    assert st["ph"]["n"] == 3 and st["ph"]["mean"] == pytest.approx(7.04)


def test_a_quantity_in_two_units_is_never_averaged_together(tmp_path):
    with WaterStore.open(tmp_path) as s:
        s.append([reading(t, v=10.0) for t in range(4)])
        s.append([reading(1.0, v=50.0, unit="degF", inst="other")])
        st = s.stats(None, None)
    assert st["temperature"]["mean"] == 10.0 and st["temperature"]["n"] == 4
    assert st["temperature [degF]"]["mean"] == 50.0


@pytest.mark.parametrize(
    "bad",
    [
        dict(value=math.nan),
        dict(value=math.inf),
        dict(time=math.nan),
        dict(x=-math.inf),
        dict(quantity=""),
        dict(value=None),
        dict(value="7"),
    ],
)
def test_a_bad_reading_refuses_its_whole_batch_and_writes_nothing(tmp_path, bad):
    fields = reading(1.0).__dict__ | bad
    with WaterStore.open(tmp_path) as s:
        s.append([reading(0.5)])
        with pytest.raises(WaterStoreError):
            s.append([reading(0.9), PlacedReading(**fields)])
        assert s.count() == 1
        s.append([reading(2.0)])
        assert s.count() == 2


def test_bad_paging_arguments_are_refused(tmp_path):
    with WaterStore.open(tmp_path) as s:
        for kw in (dict(limit=0), dict(limit=10**6), dict(after="x"), dict(since=math.nan)):
            with pytest.raises(WaterStoreError):
                s.readings(**kw)


def test_the_file_is_wal_synchronous_full_and_another_process_reads_while_open(tmp_path):
    s = WaterStore.open(tmp_path)
    s.append([reading(1.0)])
    s.append([reading(2.0, "depth", 3.0, "m")])
    assert s._db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    assert s._db.execute("PRAGMA synchronous").fetchone()[0] == 2  # FULL
    code = (
        "import sys; from usvd.water.store import WaterStore\n"
        "s = WaterStore(sys.argv[1]); p, _ = s.readings(quantity='depth')\n"
        "print(len(p), p[0].value, s.stats(None, None)['temperature']['n'])"
    )
    out = subprocess.run(
        [sys.executable, "-c", code, str(tmp_path / WATER_DB_NAME)],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    ).stdout
    assert out.split() == ["1", "3.0", "1"]
    s.close()


def test_a_batch_committed_survives_kill_9(tmp_path):
    code = (
        "import os, sys; from usvd.water.store import WaterStore\n"
        "from usvd.water.placed import PlacedReading as P\n"
        "s = WaterStore.open(sys.argv[1])\n"
        "s.append([P(t / 10, 'depth', 4.0, 'm', 'e', None, None, None, None, None, None, None)"
        " for t in range(40)])\n"
        "os.kill(os.getpid(), 9)\n"
    )
    p = subprocess.run([sys.executable, "-c", code, str(tmp_path)], timeout=60)
    assert p.returncode == -9
    db = sqlite3.connect(tmp_path / WATER_DB_NAME)
    assert db.execute("SELECT COUNT(*) FROM readings").fetchone()[0] == 40


def test_readings_of_one_millisecond_each_get_a_slot_and_a_full_one_spills_to_the_next(tmp_path):
    with WaterStore.open(tmp_path) as s:
        s.append([reading(5.0, v=float(i)) for i in range(40)])
        s.append([reading(5.0, v=float(40 + i)) for i in range(40)])  # 80 in one ms
        page, _ = s.readings(limit=1000)
    assert sorted(r.value for r in page) == [float(i) for i in range(80)]
    times = sorted(r.time for r in page)
    assert times.count(5.0) == SLOTS and times[-1] == pytest.approx(5.001)


def test_pages_are_in_time_order_whatever_order_the_batches_came_in(tmp_path):
    with WaterStore.open(tmp_path) as s:
        s.append([reading(3.0), reading(1.0)])
        s.append([reading(2.0)])  # a late reading
        page, _ = s.readings()
    assert [r.time for r in page] == [1.0, 2.0, 3.0]


def test_text_pages_quote_names_and_leave_a_missing_position_empty(tmp_path):
    with WaterStore.open(tmp_path) as s:
        s.append([reading(1.0, inst='sonde, "A"'), reading(2.0, placed=False)])
        lines = [line for page in s.text_pages("csv", page=1) for line in page]
        features = [f for page in s.text_pages("geojson") for f in page]
        assert s.unplaced() == 1
    rows = list(csv.reader(lines))
    assert rows[0][:5] == ["1.0", "temperature", "12.5", "degC", 'sonde, "A"']
    assert rows[1][5:] == [""] * 7
    assert len(features) == 1 and json.loads(features[0])["properties"]["x"] == 11.25


def test_a_stored_reading_as_a_dict_is_its_fields(tmp_path):
    with WaterStore.open(tmp_path) as s:
        s.append([reading(1.0)])
        [r], _ = s.readings()
    assert r.as_dict() == dataclasses.asdict(r) and r.as_dict()["id"] == r.id
