"""The safety distance, kept on the water: in the simulator's seeded current and breeze, the
boat's true track (SIMSTATE, `sim.clearance.TruthTrack`) keeps the safety distance from every
charted obstacle to within 0.5 m, on a route that weaves round the ends of two jetties.

Unlike the other e2e tests the simulator runs with its disturbances here (no `--calm`), and at a
quarter of their speed-up: a daemon starved of CPU on a loaded machine acts on stale positions,
and at x10 a stale second is 10 simulated seconds. Before the route kept clear of obstacles and
the follower drove round corners (it sent a carrot on the path ahead), the boat came 2.1 m from
a jetty on this trip (seed 1, x5), and 0.37 m, aground, on the way back.
"""

from __future__ import annotations

import pytest

from sim.clearance import TruthTrack, clearance
from sim.demo import HOME, Stack
from sim.world import from_art
from tests.e2e.conftest import SPEEDUP, shore_of

# 2 m cells, 120 m x 60 m, drawn north-up: two jetties 2 m wide and 42 m long, from the south
# and the north shore, to weave round; S in the western basin, G in the eastern one
ROWS = ["#" * 60] + ["#" + "." * 58 + "#"] * 28 + ["#" * 60]
for r in range(1, 21):  # rows from the top: the northern jetty, column 40
    ROWS[r] = ROWS[r][:40] + "#" + ROWS[r][41:]
for r in range(9, 29):  # the southern jetty, column 20
    ROWS[r] = ROWS[r][:20] + "#" + ROWS[r][21:]
ROWS[21] = ROWS[21][:8] + "S" + ROWS[21][9:]
ROWS[8] = ROWS[8][:52] + "G" + ROWS[8][53:]
JETTIES = from_art("jetties", "\n".join(ROWS), resolution=2.0)
SEED = 4  # the simulator's: a 1.2 m/s breeze from the north, a 0.12 m/s current to the north


@pytest.mark.timeout(900)
def test_in_wind_and_current_the_track_keeps_the_safety_distance_from_charted_land(tmp_path):
    world = JETTIES
    stack = Stack(tmp_path, world, speedup=SPEEDUP / 4, seed=SEED)
    truth = shore = None
    try:
        stack.start_sim()
        truth = TruthTrack(stack.truth_port, HOME)
        stack.start_daemon()
        shore = shore_of(stack)
        assert shore.wait(lambda: shore.latest_status() is not None, 60), "no daemon status"
        lat, lon = stack.cell_latlon(world.goal)
        reply = shore.rpc("sample_add", {"task_id": "east", "lat": lat, "lon": lon})
        assert reply["ok"], reply
        done = shore.wait(lambda: len(shore.kinds("sample_taken")) == 1, 600)
        assert done, [e["message"] for e in shore.events if e["severity"] != "info"][-10:]
        track = truth.points()
    finally:
        if truth is not None:
            truth.close()
        if shore is not None:
            shore.close()
        stack.close()
    assert "collision" not in (tmp_path / "sim.log").read_text()
    assert len(track) > 1000  # 20 Hz truth over the whole run
    assert track[:, 0].min() < 40.0 < track[:, 0].max()  # it went round both jetties
    gap = clearance(world.chart, track)
    print(f"minimum clearance to charted land: {gap.min():.2f} m")
    assert gap.min() >= world.safety_m - 0.5, f"came {gap.min():.2f} m from charted land"
