"""What the boat learned survives kill -9: the restarted daemon has the revealed cells before
its sensor could see them again, and loses at most about the last second of map updates.

The lake hides a reef in an unknown band across the way to the sampling point. The daemon's
MAVLink link runs through a relay; after the kill the relay is cut, so the restarted daemon has
no scan at all when its map is read, and whatever it shows came from the state directory.
"""

from __future__ import annotations

import signal
import time

import numpy as np

from sim.world import from_art
from tests.e2e.tcp_proxy import TcpProxy
from usvd.grid import OBSTACLE, UNKNOWN
from usvd.planning.geometry import segment_is_free

FLUSH_MARGIN_S = 0.5  # the flush is once a second; this much more for a loaded machine

REEF_LAKE = from_art(
    "reef_lake",
    "\n".join(
        ["#" * 40]
        + ["#" + "." * 38 + "#"] * 5
        + ["#" + "." * 18 + "G" + "." * 19 + "#"]
        + ["#" + "." * 38 + "#"] * 8
        + ["#" + "?" * 38 + "#"] * 2
        + ["#" + "?" * 12 + "x" * 14 + "?" * 12 + "#"] * 2
        + ["#" + "?" * 38 + "#"] * 3
        + ["#" + "." * 38 + "#"] * 22  # the reef is out of the sensor's 30 m from the start
        + ["#" + "." * 18 + "S" + "." * 19 + "#"]
        + ["#" + "." * 38 + "#"] * 3
        + ["#" * 40]
    ),
    resolution=2.0,
)


def replay(base, deltas: list[dict], upto: int) -> np.ndarray:
    """The map the shore knows at version `upto`: a snapshot with the later deltas applied."""
    cells = base.to_cells().copy()
    for d in sorted(deltas, key=lambda d: d["version"]):
        if base.version < d["version"] <= upto:
            cells[d["rows"], d["cols"]] = d["values"]
    return cells


def test_kill_9_keeps_the_learned_map_and_the_restart_plans_with_it(make_stack):
    world = REEF_LAKE
    stack = make_stack(world)
    proxy = TcpProxy(stack.start_sim())
    try:
        stack.start_daemon(mavlink_port=proxy.port)
        shore = make_stack.shore(stack)
        assert shore.wait(lambda: shore.latest_status() is not None, 60), "no daemon status"
        base = shore.map()  # then the deltas: the shore's view of the map from now on
        lat, lon = stack.cell_latlon(world.goal)
        assert shore.rpc("sample_add", {"task_id": "m1", "lat": lat, "lon": lon})["ok"]

        # the reef is found on the way; the boat goes on mapping round it; then kill -9
        assert shore.wait(lambda: shore.kinds("obstacle_found"), 180), shore.latest_status()
        assert (shore.latest_status() or {}).get("mission_state") in ("transit", "planning")
        time.sleep(1.5)
        with shore.lock:
            recent = [d for d in shore.deltas if d["time"] > time.time() - 3.0]
        assert recent, "the map was not changing any more when the daemon was killed"
        killed_at = time.time()
        stack.daemon.send_signal(signal.SIGKILL)
        assert stack.daemon.wait(10) == -signal.SIGKILL
        with shore.lock:
            before = list(shore.deltas)
        learned = replay(base, before, max(d["version"] for d in before))
        found = (learned == OBSTACLE) & (world.chart.cells == UNKNOWN)
        assert found.any()

        # restarted with the autopilot link cut: nothing can be seen, only remembered
        proxy.cut()
        stack.start_daemon(mavlink_port=proxy.port)
        snap = None
        end = time.monotonic() + 60
        while snap is None and time.monotonic() < end:
            snap = shore.map()
        assert snap is not None, "the restarted daemon answers no map query"
        restored = snap.to_cells()
        assert snap.version >= base.version
        assert (restored == replay(base, before, snap.version)).all()
        unsaved = [d["time"] for d in before if d["version"] > snap.version]
        lost_s = killed_at - min(unsaved) if unsaved else 0.0
        print(f"map updates lost by kill -9: the last {lost_s:.2f} s (version {snap.version})")
        assert lost_s <= 1.0 + FLUSH_MARGIN_S
        remembered = (restored == OBSTACLE) & (world.chart.cells == UNKNOWN)
        assert remembered.sum() >= 0.5 * found.sum() > 0, (remembered.sum(), found.sum())

        # link back: the task (requeued by the restart) is planned round the remembered reef
        # (carrying on to the sample after a kill -9 is tests/e2e/test_resilience.py's)
        n_paths = len(shore.paths)
        proxy.restore()
        assert shore.wait(lambda: len(shore.paths) > n_paths, 120), "no plan after restart"
        path = shore.paths[n_paths]["waypoints"]
        cells = [world.truth.xy_to_cell(w["x"], w["y"]) for w in path]
        blocked = restored == OBSTACLE
        legs = zip(cells[:-1], cells[1:], strict=True)
        assert all(segment_is_free(blocked, p, q) for p, q in legs)
    finally:
        proxy.close()
