"""A GeoJSON lake (examples/lake.geojson: three islands, a no-go beach) as the simulator's truth
and the daemon's chart, each reading the file itself: the daemon's map is the simulator's
truth cell for cell, a point across the lake is sampled, and a point in the no-go zone is
refused with the zone's name. Real processes (`usvd sim --truth FILE`, `usvd run`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sim.demo import pick_points
from sim.world import World
from usvd.charts import load_chart

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "lake.geojson"
RESOLUTION = 2.0


def test_the_example_lake_is_truth_and_chart_alike_and_its_nogo_zone_is_refused(make_stack):
    chart = load_chart(EXAMPLE, RESOLUTION)
    lat0, lon0 = chart.datum
    free = np.argwhere(chart.grid.cells == 0)
    start = tuple(int(v) for v in free[np.argmin(free[:, 1])] + (0, 40))  # near the west end
    world = World("example", chart.grid, chart.grid, start, start, RESOLUTION, 3.0)
    stack = make_stack(
        world,
        sim_args=[f"--home={lat0},{lon0}"],  # the datum the daemon computes too
        extra={"chart.file": str(EXAMPLE), "chart.datum_lat": lat0, "chart.datum_lon": lon0},
    )
    stack.truth_file = EXAMPLE  # the simulator reads the GeoJSON itself
    stack.start_sim()
    stack.start_daemon()
    shore = make_stack.shore(stack)
    assert shore.wait(lambda: shore.latest_status() is not None, 90), "no status from the daemon"

    snap = shore.map()
    assert (snap.rows, snap.cols) == chart.grid.shape
    assert (snap.datum_lat, snap.datum_lon) == chart.datum
    assert (snap.origin_x_m, snap.origin_y_m) == chart.grid.origin
    assert (snap.to_cells() == chart.grid.cells).all()

    to_latlon = chart.frame.to_geodetic
    beach = np.argwhere(chart.nogo > 0)
    lat, lon = to_latlon(*chart.grid.cell_to_xy(*beach[len(beach) // 2]))
    reply = shore.rpc("sample_add", {"task_id": "beach", "lat": lat, "lon": lon})
    assert not reply["ok"] and "in no-go zone 'bathing beach' (feature 1)" in reply["error"]

    (goal,) = pick_points(world, 1, clearance_m=15.0, seed=3)
    lat, lon = to_latlon(*chart.grid.cell_to_xy(*goal))
    assert shore.rpc("sample_add", {"task_id": "far", "lat": lat, "lon": lon})["ok"]
    assert shore.wait(lambda: shore.kinds("sample_taken"), 240), [
        e["message"] for e in shore.events if e["severity"] != "info"
    ][-10:]
    assert "collision" not in (stack.workdir / "sim.log").read_text()
