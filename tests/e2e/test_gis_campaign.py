"""A campaign on a real lake, end to end: the GeoJSON lake (examples/lake.geojson: three islands,
a no-go beach) as the simulator's truth and the daemon's chart, the QGroundControl campaign
(examples/lake.plan: eight stations, DO_CHANGE_SPEED, RTL) loaded with `usvd shore campaign
load`; the boat visits the stations in the order it planned over water, samples each once,
drives home and disarms. Real processes (`usvd sim`, `usvd run`, `usvd shore`)."""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from sim.demo import launch_cell
from sim.world import World
from tests.test_shore import shore_argv
from usvd.charts import load_chart

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
LAKE, PLAN = EXAMPLES / "lake.geojson", EXAMPLES / "lake.plan"
RESOLUTION = 2.0
HOME_REACH_M = 2 * 2.0 + 2.0  # HOME_CAPTURES capture radii, plus the autopilot's LOIT_RADIUS


@pytest.mark.timeout(1200)
def test_a_plan_on_a_geojson_lake_is_sampled_once_each_in_the_planned_order_then_home(
    make_stack,
):
    chart = load_chart(LAKE, RESOLUTION)
    water = tuple(int(v) for v in np.argwhere(chart.grid.cells == 0)[0])
    world = World("example", chart.grid, chart.grid, water, water, RESOLUTION, 3.0)
    world = dataclasses.replace(world, start=launch_cell(world))  # home: the open water's middle
    stack = make_stack(
        world, datum=chart.datum, truth_file=LAKE, chart_file=LAKE, mission={"return_home": True}
    )
    stack.start_sim()
    stack.start_daemon()
    shore = make_stack.shore(stack)
    # ordered from where the boat is (before its first pose, from the file's first station)
    assert shore.wait(lambda: (shore.latest_status() or {}).get("pose"), 120), "no pose"

    load = subprocess.run(
        shore_argv(stack.zenoh_port, "campaign", "load", str(PLAN), vessel_id=stack.vessel_id),
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert load.returncode == 0, load.stderr
    reply = json.loads(load.stdout)
    assert reply["ok"] and reply["stations"] == 8 and reply["added"] == 8, reply
    order = reply["order"]
    assert sorted(order) == [f"lake-{k}" for k in range(1, 9)]
    # the solver's order over water is shorter than the file's
    assert reply["planned_distance_m"] < reply["previous_distance_m"], reply

    def home() -> bool:
        st = shore.latest_status() or {}
        return st.get("mission_state") == "home" and st.get("armed") is False

    def problems() -> list[str]:
        return [f"{e['kind']}: {e['message']}" for e in shore.events if e["severity"] != "info"]

    assert shore.wait(lambda: len(shore.kinds("sample_taken")) == 8 and home(), 900), (
        shore.latest_status(),
        problems()[-10:],
    )
    visited = [e["task_id"] for e in shore.kinds("sample_taken")]
    # visited in the order planned: the load's, or the last re-order's for the stations then
    # still queued (a re-order plans from where the boat is at that moment)
    reordered = [e for e in shore.kinds("queue_reordered") if e["data"]["order"]]
    last = reordered[-1]["data"]["order"] if reordered else order
    assert visited[len(visited) - len(last) :] == last, (visited, order, reordered)
    ok = Counter(s["task_id"] for s in shore.rpc("samples")["samples"] if s["status"] == "ok")
    assert ok == {t: 1 for t in order}  # every station sampled once
    st = shore.latest_status()
    pose = chart.frame.to_enu(st["pose"]["lat"], st["pose"]["lon"])
    assert math.dist(pose, chart.grid.cell_to_xy(*world.start)) <= HOME_REACH_M
    assert st["queue_length"] == 0
    assert "collision" not in (stack.workdir / "sim.log").read_text()
