"""Water data end to end: the simulator's echosounder (WATER_DEPTH) and sonde (NMEA over UDP),
the daemon, a shore; a mission of three stations on the simulated lake's seeded fields; the
data exported by `usvd data export` while the daemon runs."""

from __future__ import annotations

import csv
import json
import math
import subprocess

import numpy as np
import pyproj
import pytest
import rasterio

from sim.demo import PYTHON
from sim.sonde import free_udp_url, sonde_instrument
from sim.water import LakeFields
from usvd.charts import load_chart
from usvd.grid import OBSTACLE
from usvd.water.surface import NODATA, local_crs

from .conftest import SPEEDUP, add_points

QUANTITIES = {"depth", "temperature", "ph", "dissolved_oxygen", "conductivity"}
NEAR_M = 4.0  # the boat's excursion while it pumps (loiter radius) plus the pose's error


def field_range(fields: LakeFields, q: str, x: float, y: float) -> tuple[float, float]:
    """The lowest and highest value of `q` within NEAR_M of (x, y)."""
    r = np.linspace(-NEAR_M, NEAR_M, 9)
    values = [fields.at(q, x + dx, y + dy) for dx in r for dy in r if math.hypot(dx, dy) <= NEAR_M]
    return min(values), max(values)


def all_readings(shore) -> list[dict]:
    rows, after = [], None
    while True:
        reply = shore.rpc("water", {"limit": 10_000, "after": after})
        assert reply["ok"], reply
        rows += reply["readings"]
        after = reply.get("next")
        if after is None:
            return rows


def test_three_stations_each_sample_carries_the_water_of_its_place(make_stack, small_lake):
    url = free_udp_url()
    stack = make_stack(
        small_lake,
        sim_args=["--nmea", url],
        extra={"instruments": [sonde_instrument(url, SPEEDUP)]},
        mission={"pump_s": 10.0},
    )
    stack.start_sim()
    stack.start_daemon()
    shore = make_stack.shore(stack)
    assert shore.wait(lambda: shore.latest_status() is not None, 180), "no status from the daemon"
    ids = add_points(stack, shore, small_lake, 3, seed=5, prefix="w")
    done = shore.wait(lambda: len(shore.kinds("sample_taken")) == 3, 600)
    assert done, [e["message"] for e in shore.events if e["severity"] != "info"][-10:]

    fields = LakeFields(
        load_chart(stack.truth_file, small_lake.resolution, datum=stack.datum).grid, stack.seed
    )
    samples = [s for s in shore.rpc("samples")["samples"] if s["status"] == "ok"]
    assert sorted(s["task_id"] for s in samples) == sorted(ids)
    for s in samples:
        x, y = stack.frame.to_enu(s["lat"], s["lon"])
        water = s["water"]
        assert set(water) == QUANTITIES, water
        for q, st in water.items():
            lo, hi = field_range(fields, q, x, y)
            sigma = fields.noise(q, hi)
            slack = 4 * sigma / math.sqrt(st["n"]) + 1e-3
            assert st["n"] >= 5 and st["min"] <= st["mean"] <= st["max"], (q, st)
            assert lo - slack <= st["mean"] <= hi + slack, (s["task_id"], q, st, lo, hi)
            assert st["unit"] == fields.unit(q)
        event = next(e for e in shore.kinds("sample_taken") if e["task_id"] == s["task_id"])
        assert set(event["data"]["water"]) == QUANTITIES

    # the track's readings are stored with their positions, and the positions are right
    rows = all_readings(shore)
    placed = [r for r in rows if r.get("x") is not None]  # (a reply leaves out what is null)
    # before the loop's first estimate (the daemon loads its planner first) nothing is placed;
    # after it, only what fell in a gap of over 5 s of mission time between two ticks (0.5 s
    # of a loaded machine's time at x10: 9 % in a run at load 30 on 2 cores)
    since = min(r["time"] for r in placed)
    after = [r for r in rows if r["time"] >= since]
    assert len(placed) > 0.8 * len(after) and len(placed) > 300, (len(placed), len(after))
    depth_err = [
        r["value"] - fields.depth(r["x"], r["y"]) for r in placed if r["quantity"] == "depth"
    ]
    assert np.median(np.abs(depth_err)) < 0.3, np.percentile(np.abs(depth_err), [50, 90])
    assert {r["instrument"] for r in rows} == {"sonde", "echosounder.0"}
    assert all(r["cov_xx"] > 0 and r["cov_yy"] > 0 for r in placed)
    times = [r["time"] for r in rows]
    assert times == sorted(times)

    # the latest values at 1 Hz, and each instrument in the status
    assert shore.wait(lambda: len(shore.water) >= 5, 10)
    latest = {(v["instrument"], v["quantity"]) for v in shore.water[-1]["values"]}
    assert {("echosounder.0", "depth"), ("sonde", "conductivity"), ("sonde", "ph")} <= latest
    instruments = {i["name"]: i for i in shore.latest_status()["instruments"]}
    assert set(instruments) == {"sonde", "echosounder"}
    sonde, echo = instruments["sonde"], instruments["echosounder"]
    assert sonde["port"]["connected"] and sonde["readings"] > 100 and not sonde["stale"]
    assert set(sonde["dropped"]) <= {"checksum", "garbage"} and sum(sonde["dropped"].values()) > 0
    assert echo["readings"] > 100 and not echo["stale"]
    assert set(echo["dropped"]) <= {"unhealthy"}

    # usvd data export while the daemon runs: CSV and GeoJSON of every reading, and a GeoTIFF
    # of the temperature on the daemon's chart, as rasterio reads it back
    out = stack.workdir / "export"
    out.mkdir()
    base = [PYTHON, "-m", "usvd.cli", "data", "export", "--state-dir", str(stack.workdir / "state")]
    for args in (
        ["--csv", str(out / "w.csv"), "--geojson", str(out / "w.geojson")],
        ["--geotiff", str(out / "t.tif"), "--quantity", "temperature", "--resolution", "2"],
    ):
        done = subprocess.run([*base, *args], capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, done.stderr
    with (out / "w.csv").open() as f:
        exported = list(csv.DictReader(f))
    assert len(exported) >= len(rows)  # the daemon kept writing
    assert {r["quantity"] for r in exported} == QUANTITIES
    features = json.loads((out / "w.geojson").read_text())["features"]
    assert len(features) >= len(placed)
    chart = load_chart(stack.chart_file, small_lake.resolution, datum=stack.datum).grid
    with rasterio.open(out / "t.tif") as tif:
        assert pyproj.CRS(tif.crs.to_wkt()).equals(pyproj.CRS(local_crs(stack.datum)))
        west, north = (
            chart.origin[0] - chart.resolution / 2,
            chart.origin[1] + (chart.shape[0] - 0.5) * chart.resolution,
        )
        assert tuple(tif.transform)[:6] == pytest.approx((2.0, 0, west, 0, -2.0, north))
        band = tif.read(1)
        index = tif.index
    land_r, land_c = np.nonzero(chart.cells == OBSTACLE)
    x, y = chart.cell_to_xy(land_r[0], land_c[0])
    assert band[index(x, y)] == NODATA
    temps = [r for r in placed if r["quantity"] == "temperature"]
    for r in temps[:: max(1, len(temps) // 20)]:
        v = band[index(r["x"], r["y"])]
        lo, hi = field_range(fields, "temperature", r["x"], r["y"])
        slack = 4 * fields.noise("temperature", hi)
        assert lo - slack <= v <= hi + slack, (r, v, lo, hi)
