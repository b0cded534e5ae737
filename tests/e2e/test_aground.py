"""A boat with its bow on the shore: the daemon backs it off astern and goes on to its station.

Rover drives on against whatever its bow is on (a skid-steering boat pivoting there pushes
forward too: its motors' reverse thrust is the weaker), and the simulator holds a boat that
touches land where it touched (`sim.boat`). In CI the boat in tests/e2e/test_commands.py went
aground on a charted rock and stayed there, re-planning from the same place, until its tasks
failed. Here the boat is launched 0.25 m from the lake's west shore, facing it, and sent east.
"""

from __future__ import annotations

import dataclasses

from tests.e2e.conftest import running_stack

START = (4, 5)  # the cell next to the shore's (4, 4): its centre is 1 m from the land
STATION = (44.0, 14.0)  # open water east of it (a candidate of test_commands)


def test_a_boat_launched_with_its_bow_on_the_shore_backs_off_and_samples(small_lake, tmp_path):
    world = dataclasses.replace(small_lake, start=START)
    with running_stack(tmp_path, world, sim_args=["--heading", "270"]) as (stack, shore):
        lat, lon = stack.frame.to_geodetic(*STATION)
        assert shore.rpc("sample_add", {"task_id": "a1", "lat": lat, "lon": lon})["ok"]
        assert shore.wait(lambda: shore.kinds("sample_taken"), 120), shore.kinds("aground")
        sim_log = (stack.workdir / "sim.log").read_text()
        assert "SIM collision" in sim_log  # it did go aground (pivoting for the east)
        # off within seconds, not after re-plans from where it sat pushing (before the fix:
        # no_progress twice, 60 s simulated, then free by chance on the third route)
        assert not shore.kinds("no_progress") and not shore.kinds("task_failed")
        [aground, *_] = shore.kinds("aground")
        assert aground["task_id"] == "a1" and "backing off" in aground["message"]
