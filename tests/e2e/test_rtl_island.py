"""rtl with land between the boat and home: the boat must come home round it, not through it.

Rover's RTL mode (and our simulator's) drives a straight line home, so the daemon plans the way
home itself and follows it in GUIDED. Reuses the module stack and helpers of test_commands.py.
"""

from __future__ import annotations

import math

import pytest

from tests.e2e.test_commands import CAPTURE_M, LOIT_RADIUS_M, boat, running, state_event

# the route home must come before Rover's RTL reaches the island: under -n 2 it came 5.7 s after
# rtl once and the boat hit it (since then RETURNING waits in LOITER for it, af400ad)
pytestmark = pytest.mark.alone

__all__ = ["boat", "running"]  # the fixtures, used by name


def test_rtl_goes_round_land_between_the_boat_and_home(boat):
    home = boat.home()
    behind = [p for p in boat.candidates if not boat.line_is_clear(home, p, 0.0)]
    goal = max(behind, key=lambda p: math.hypot(p[0] - home[0], p[1] - home[1]))
    boat.add("isl1", goal)
    boat.in_transit("isl1")
    # past the land: the straight line home now crosses it
    assert boat.shore.wait(lambda: not boat.line_is_clear(boat.xy(), home, 0.0), 60)
    sim_log = boat.stack.workdir / "sim.log"
    hits = sim_log.read_text().count("collision")
    since = boat.n_events()
    reply = boat.send("rpc", "rtl")
    assert reply["ok"] and reply["state"] == "returning", reply
    state_event(boat, since, "returning")
    assert boat.wait_status(90, mission_state="idle"), f"not home: {boat.status()}"
    assert boat.distance_to(home) <= 2 * CAPTURE_M + LOIT_RADIUS_M
    assert sim_log.read_text().count("collision") == hits, "ran aground on the way home"
    assert boat.status()["queue_length"] == 1  # isl1 kept for after resume
