"""A campaign loaded into a real daemon (`usvd run`) over a real Zenoh session, with
`usvd shore campaign load`: one bad station refuses all, loading again changes nothing, the
queue is in the computed order, and adding or cancelling a station re-orders it (an event with
the old and new planned distance). No autopilot: the daemon waits for one, the queue stays."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from sim.demo import DEMO_LAKE, Stack, pick_points
from sim.world import from_art, random_lake
from tests.bus_daemon import free_port
from tests.e2e.conftest import shore_of

LAKE = """
##############################
#............................#
#..S.........................#
#............................#
#.......#######..............#
#.......#.....#.....###......#
#.......#.....#.....###......#
#.......#.....#..............#
#.......#.....#..............#
#.......#######..........G...#
#............................#
#............................#
##############################
"""
ROWS = 13
EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def cell(line: int, col: int) -> tuple[int, int]:
    """(row, col) of the drawing's line (0 = top) and column."""
    return (ROWS - 1 - line, col)


@pytest.fixture(scope="module")
def boat(tmp_path_factory):
    world = from_art("ring", LAKE, resolution=5.0)
    stack = Stack(tmp_path_factory.mktemp("campaign"), world, vessel_id="camp")
    stack.start_daemon(mavlink_port=free_port())  # nobody there: the daemon waits
    shore = shore_of(stack)
    try:
        assert shore.rpc("tasks", timeout_s=90)["ok"], "the daemon did not answer"
        yield stack, shore
    finally:
        shore.close()
        stack.close()


def campaign(stack, *args):
    """`usvd shore campaign ...` against the daemon."""
    cmd = [sys.executable, "-m", "usvd.cli", "shore", "--vessel-id", stack.vessel_id,
           "--connect", f"tcp/127.0.0.1:{stack.zenoh_port}", "--timeout", "30",
           "campaign", *args]  # fmt: skip
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120, cwd=stack.workdir)


def load(stack, path, *flags):
    return campaign(stack, "load", str(path), *flags)


def csv_of(stack, rows):
    lines = ["id,lat,lon,hold_s"]
    for tid, c in rows:
        lat, lon = stack.cell_latlon(c)
        lines.append(f"{tid},{lat:.8f},{lon:.8f},5")
    return "\n".join(lines) + "\n"


WATER = [("w1", cell(2, 3)), ("w2", cell(10, 26)), ("w3", cell(2, 26)), ("w4", cell(10, 3)),
         ("w5", cell(6, 17))]  # fmt: skip


def queue(shore):
    reply = shore.rpc("tasks")
    assert reply["ok"], reply
    return reply


def test_one_bad_station_refuses_the_whole_campaign(boat, tmp_path):
    stack, shore = boat
    bad = [*WATER[:2], ("rock", cell(5, 21)), WATER[2], ("pond", cell(6, 11)), *WATER[3:]]
    path = tmp_path / "bad.csv"
    path.write_text(csv_of(stack, bad))
    r = load(stack, path)
    assert r.returncode == 1, r.stdout
    assert f"{path}: line 4 (rock): point (" in r.stderr and "is on land" in r.stderr
    assert f"{path}: line 6 (pond): cannot be reached over water" in r.stderr
    assert "2 of 7 stations refused, nothing loaded" in r.stderr
    assert queue(shore)["tasks"] == []


def test_a_campaign_loads_in_the_computed_order_and_again_changes_nothing(boat, tmp_path):
    stack, shore = boat
    path = tmp_path / "lake.csv"
    path.write_text(csv_of(stack, WATER))
    r = load(stack, path)
    assert r.returncode == 0, r.stderr
    reply = json.loads(r.stdout)
    assert reply["added"] == 5 and sorted(reply["order"]) == [t for t, _ in WATER]
    assert reply["planned_distance_m"] <= reply["previous_distance_m"]
    q = queue(shore)
    assert [t["task_id"] for t in q["tasks"]] == reply["order"]  # the queue IS the order
    assert q["plan"]["distance_m"] == pytest.approx(reply["planned_distance_m"])
    assert q["plan"]["time_s"] > 5 * 5 and q["plan"]["bottles_left"] is None
    assert shore.wait(lambda: shore.kinds("campaign"), 10)
    status = campaign(stack, "status")
    assert status.returncode == 0, status.stderr
    *rows, summary = status.stdout.splitlines()
    assert [r.split()[:3] for r in rows] == [
        [str(n), t, "queued"] for n, t in enumerate(reply["order"], 1)
    ]
    assert summary.startswith(f"5 station(s) to visit: {reply['planned_distance_m']:.0f} m")

    again = load(stack, path)
    assert again.returncode == 0, again.stderr
    assert json.loads(again.stdout)["unchanged"] == 5
    assert queue(shore)["tasks"] == q["tasks"]  # not a field, not a place changed


def test_adding_and_cancelling_a_station_re_orders_the_queue(boat, tmp_path):
    stack, shore = boat
    before = len(shore.kinds("queue_reordered"))
    lat, lon = stack.cell_latlon(cell(3, 15))
    assert shore.rpc("sample_add", {"task_id": "mid", "lat": lat, "lon": lon})["ok"]

    def reordered(reason):
        return [e for e in shore.kinds("queue_reordered")[before:] if e["reason"] == reason]

    assert shore.wait(lambda: reordered("task_added"), 30), shore.kinds("queue_reordered")
    [ev] = reordered("task_added")
    assert ev["data"]["new_distance_m"] <= ev["data"]["old_distance_m"]
    order = [t["task_id"] for t in queue(shore)["tasks"]]
    assert order == ev["data"]["order"] and "mid" in order
    gone = next(t for t in order if t.startswith("w"))
    assert shore.rpc("sample_cancel", {"task_id": gone})["ok"]
    assert shore.wait(lambda: reordered("task_cancelled"), 30)
    assert gone not in reordered("task_cancelled")[-1]["data"]["order"]

    path = tmp_path / "lake.csv"  # the campaign again: the cancelled station stays cancelled
    path.write_text(csv_of(stack, WATER))
    r = load(stack, path)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["unchanged"] == 5 and gone not in json.loads(r.stdout)["order"]
    tasks = {t["task_id"]: t["status"] for t in queue(shore)["tasks"]}
    assert tasks[gone] == "cancelled" and sum(s == "queued" for s in tasks.values()) == 5


def test_the_shipped_examples_load_on_the_demo_lake_and_keep_order_keeps_the_file_order(tmp_path):
    size, seed, res = DEMO_LAKE
    stack = Stack(tmp_path, random_lake(size, seed, resolution=res), vessel_id="demo-camp")
    stack.start_daemon(mavlink_port=free_port())
    shore = shore_of(stack)
    try:
        assert shore.rpc("tasks", timeout_s=90)["ok"], "the daemon did not answer"
        r = load(stack, EXAMPLES / "demo-lake.plan")
        assert r.returncode == 0, r.stderr
        plan = json.loads(r.stdout)
        assert plan["added"] == 10 and plan["campaign"] == "demo-lake"
        r = load(stack, EXAMPLES / "demo-lake-stations.csv", "--keep-order")
        assert r.returncode == 0, r.stderr
        ids = [t["task_id"] for t in queue(shore)["tasks"]]
        # st-05 has priority 1: first; the rest one run among the plan's stations, in file order
        assert ids[0] == "st-05"
        kept = [i for i in ids if i.startswith("st-")]
        assert kept == ["st-05", "st-01", "st-02", "st-03", "st-04", "st-06", "st-07", "st-08"]
    finally:
        shore.close()
        stack.close()


def test_the_simulated_boat_samples_a_campaign_in_the_computed_order(make_stack, small_lake):
    stack = make_stack(small_lake, extra={"campaign.reorder_interval_s": 3600.0})
    stack.start_sim()
    stack.start_daemon()
    shore = make_stack.shore(stack)
    assert shore.wait(lambda: (shore.latest_status() or {}).get("pose"), 90), "no pose"
    cells = pick_points(small_lake, 5, clearance_m=small_lake.safety_m + 4.0, seed=4)
    path = stack.workdir / "five.csv"
    path.write_text(csv_of(stack, [(f"p{i}", c) for i, c in enumerate(cells)]))
    r = load(stack, path)
    assert r.returncode == 0, r.stderr
    reply = json.loads(r.stdout)
    assert reply["planned_distance_m"] <= reply["previous_distance_m"]

    done = shore.wait(lambda: len(shore.kinds("sample_taken")) == 5, 300)
    assert done, [e["message"] for e in shore.events if e["severity"] != "info"][-10:]
    ok = sorted((s for s in shore.rpc("samples")["samples"] if s["status"] == "ok"),
                key=lambda s: s["started"])  # fmt: skip
    assert [s["task_id"] for s in ok] == reply["order"]  # visited in the solver's order
