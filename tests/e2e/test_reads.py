"""A viewer must not silence an operator: against the real daemon, a viewer floods reads
(`rpc/samples`, `rpc/tasks`, `map`) while the operator pauses and resumes.

The viewer's queries carry no source id (as a careless or hostile client's would), so they
share one rate-limited bucket; they are answered or refused on a read path of their own, so the
operator's verbs are answered as without the flood, nothing the viewer does changes the queue,
and a refused read is counted in status (`links.shore_reads_refused`), not an event each.
"""

from __future__ import annotations

import statistics
import time

from sim.demo import pick_points
from sim.flood import FloodProcess, timed_verbs
from tests.e2e.conftest import running_stack

VERB_S = 1.0  # an operator's verb is answered within this (the median), flood or not
VERB_MAX_S = 3.0  # and none waits longer (on a starved CI machine one took 1.63 s)


def test_a_viewer_flooding_reads_neither_delays_the_operator_nor_floods_the_events(
    small_lake, tmp_path
):
    with running_stack(tmp_path, small_lake) as (stack, operator):
        [cell] = pick_points(small_lake, 1, clearance_m=small_lake.safety_m + 4.0, seed=11)
        lat, lon = stack.cell_latlon(cell)
        added = operator.rpc("sample_add", {"task_id": "far1", "lat": lat, "lon": lon,
                                            "hold_s": 600})  # fmt: skip
        assert added["ok"], added
        assert operator.wait(
            lambda: (
                (operator.latest_status() or {}).get("mission_state")
                in ("planning", "transit", "station_keeping")
            ),
            60,
        ), operator.latest_status()
        queue_before = [(t["task_id"], t["priority"]) for t in operator.rpc("tasks")["tasks"]]
        # without the flood first: the first LOITER of the run waits longest for the autopilot
        quiet = timed_verbs(operator.session, stack.vessel_id, ["pause", "resume"], 0.5)
        events_before = len(operator.events)
        flood = FloodProcess(f"tcp/127.0.0.1:{stack.zenoh_port}", stack.vessel_id)
        try:
            time.sleep(4.0)  # the viewer's process up, well into the flood
            timed = timed_verbs(operator.session, stack.vessel_id, ["pause", "resume"] * 3, 0.5)
            mine = operator.rpc("tasks")  # her own reads: a bucket of her own
            time.sleep(1.0)
        finally:
            f = flood.stop()
        assert f.sent > 200 and f.refused > f.sent / 2, f
        assert all(reply["ok"] for _, _, reply in timed), timed
        seconds = [s for _, s, _ in timed]
        assert statistics.median(seconds) < VERB_S, (timed, "without the flood:", quiet)
        assert max(seconds) < VERB_MAX_S, (timed, "without the flood:", quiet)
        assert mine["ok"]
        assert [(t["task_id"], t["priority"]) for t in mine["tasks"]] == queue_before
        new = operator.events[events_before:]
        mine_keys = {operator.keys.rpc(v) for v in ("pause", "resume", "tasks")}
        from_flood = [e for e in new if e.get("key") and e["key"] not in mine_keys
                      or e["kind"] == "command_rejected"]  # fmt: skip
        assert len(from_flood) < 10, from_flood[:10]
        assert operator.wait(
            lambda: (
                (operator.latest_status()["links"].get("shore_reads_refused") or 0)
                >= f.refused - 64
            ),
            10,
        ), (operator.latest_status()["links"], f)
