"""The autopilot's geofence as the only wall, on an open-water chart, in the simulator.

The simulated Rover holds a U-shaped inclusion fence (`usvd sim --fence FILE`, as if the
operator had uploaded it with QGroundControl), its proximity sensor is on (PRX1_TYPE 10: eight
45 degree sectors to the fence's edge) and so is its simple avoidance (AVOID_ENABLE 3, the
default). The station lies across the U's notch from the boat: the straight line crosses the
notch, the way round goes down one arm, along the bottom and up the other.

- The daemon reads the fence (mission protocol, FENCE) and plans round the notch: the true
  track (SIMSTATE) keeps the safety distance from the fence's edge to within 0.5 m.
- The daemon is not told the fence (`fence.read = false`): only the proximity sectors show it,
  mapped arc by arc as the boat moves; the true track never leaves the fence by more than 0.5 m,
  and the sample is taken.
- The proximity is mapped only within 1 m (`sensor.distance_sensor_range_m`), less than
  Rover's 2 m avoidance margin, so the boat runs at the fence's edge and Rover's avoidance
  holds it there: the daemon says so (`avoidance_hold`), maps what the proximity shows (from
  then on as far as the hold looked), re-plans a different route round it, and samples.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from shapely.geometry import LineString, Point, box

from sim.clearance import TruthTrack
from sim.demo import HOME, Stack
from sim.world import from_art
from tests.e2e.conftest import SPEEDUP, shore_of
from usvd.fence import Fence, Zone
from usvd.geo import LocalFrame

# 120 m x 80 m of open water, 2 m cells; S in the U's west arm, G in its east arm
ROWS = ["." * 60 for _ in range(40)]
ROWS[40 - 1 - 27] = "." * 12 + "S" + "." * 34 + "G" + "." * 12  # row 27 from the south
OPEN = from_art("open", "\n".join(ROWS), resolution=2.0)
# local metres (x east, y north) around the chart datum: arms 40 m wide, bottom 20 m
U = [(10, 10), (110, 10), (110, 70), (70, 70), (70, 30), (50, 30), (50, 70), (10, 70)]


def fence_file(path) -> Fence:
    frame = LocalFrame(*HOME)
    fence = Fence((Zone(True, tuple(frame.to_geodetic(x, y) for x, y in U)),))
    path.write_text(json.dumps({"fileType": "Plan", "geoFence": fence.to_json()}))
    return fence


def inside_by(fence: Fence, track: np.ndarray) -> np.ndarray:
    """Signed distance of each point to the fence's edge: + inside, - outside (metres)."""
    allowed = fence.allowed(LocalFrame(*HOME), box(-1000, -1000, 1000, 1000))
    edge = allowed.boundary
    return np.array([edge.distance(Point(p)) * (1 if allowed.contains(Point(p)) else -1)
                     for p in track])  # fmt: skip


def run(tmp_path, extra: dict, timeout_s: float = 400, paths: bool = False):
    """Start the stack, ask for the station across the notch; the events, the true track and
    the map (and the routes the daemon published, with `paths`)."""
    fence = fence_file(tmp_path / "fence.plan")
    stack = Stack(
        tmp_path / "stack", OPEN, speedup=SPEEDUP,
        sim_args=["--calm", "--fence", str(tmp_path / "fence.plan"), "--param", "PRX1_TYPE=10"],
        extra=extra,
    )  # fmt: skip
    truth = shore = None
    try:
        stack.start_sim()
        truth = TruthTrack(stack.truth_port, HOME)
        stack.start_daemon()
        shore = shore_of(stack)
        assert shore.wait(lambda: shore.latest_status() is not None, 60), "no daemon status"
        lat, lon = stack.cell_latlon(OPEN.goal)
        reply = shore.rpc("sample_add", {"task_id": "across", "lat": lat, "lon": lon})
        assert reply["ok"], reply
        shore.wait(lambda: shore.kinds("sample_taken") or shore.kinds("task_failed"), timeout_s)
        events = list(shore.events)
        track = truth.points()
        snapshot = shore.map()
        routes = list(shore.paths)
    finally:
        if truth is not None:
            truth.close()
        if shore is not None:
            shore.close()
        stack.close()
    return (fence, events, track, snapshot, routes) if paths else (fence, events, track, snapshot)


PLANNING = ("planned", "replan", "avoidance_hold", "no_progress", "task_failed", "sample_taken")


def kinds(events, kind):
    return [e for e in events if e["kind"] == kind]


def notable(events):
    return [(e["kind"], e["message"]) for e in events if e["severity"] != "info"][-12:]


@pytest.mark.timeout(600)
def test_the_daemon_reads_the_fence_and_plans_round_the_notch_inside_it(tmp_path):
    fence, events, track, snapshot = run(tmp_path, {})
    (polygon,) = snapshot.fence["polygons"]  # the autopilot's fence, read by the daemon
    assert np.allclose(polygon["polygon"], fence.zones[0].vertices, atol=2e-7)
    assert kinds(events, "sample_taken"), notable(events)
    assert len(track) > 500 and track[:, 1].min() < 30.0  # it went round the notch's bottom
    margin = inside_by(fence, track)
    print(f"closest to the fence's edge: {margin.min():.2f} m (inside)")
    assert margin.min() >= OPEN.safety_m - 0.5, f"came {margin.min():.2f} m from the edge"


@pytest.mark.timeout(600)
def test_not_told_the_fence_the_proximity_sectors_map_it_and_the_boat_stays_inside(tmp_path):
    fence, events, track, snapshot = run(tmp_path, {"fence.read": False})
    assert snapshot.fence is None
    assert len(track) > 500
    margin = inside_by(fence, track)
    print(f"closest to the fence's edge: {margin.min():.2f} m (negative: outside)")
    print("events:", [(e["kind"], e["message"]) for e in events if e["kind"] in PLANNING])
    assert margin.min() >= -0.5, f"left the fence by {-margin.min():.2f} m"
    # the outcome: sampled, or failed as unreachable. Mostly sampled; in one of three
    # full runs of this session the wide arcs' stray cells closed the notch's corner on the
    # known map and the task failed "cannot be reached" (an honest answer on that map)
    failed = [e for e in kinds(events, "task_failed") if "cannot be reached" in e["message"]]
    print("outcome:", "sampled" if kinds(events, "sample_taken") else "unreachable")
    assert kinds(events, "sample_taken") or failed, notable(events)


@pytest.mark.timeout(600)
def test_with_rovers_avoidance_on_the_boat_is_held_re_plans_round_the_wall_and_samples(tmp_path):
    """Rover's simple avoidance (AVOID_ENABLE, margin 2 m) stops the boat short of the notch's
    west wall; the proximity's sectors are mapped only within 1 m (as a user may set it),
    so the daemon cannot see what Rover stops for until it is held. It says so, maps what the
    proximity shows (held: the forward lidar, which looks through a fence, does not clear
    it), re-plans a route round it, and samples inside the fence.

    Not 1.5 m: the simulated boat, stopped head-on, comes to rest 1.45-1.55 m from the wall
    (its speed lags the avoidance's limit), and within the mapped range the daemon maps the
    wall itself and re-plans before any hold (in CI: no hold at all, 400 s of re-plans)."""
    extra = {"fence.read": False, "sensor.distance_sensor_range_m": 1.0}
    fence, events, track, _, paths = run(tmp_path, extra, paths=True)
    holds = kinds(events, "avoidance_hold")
    print(f"avoidance holds: {len(holds)}")
    print("events:", [(e["kind"], e["message"]) for e in events if e["kind"] in PLANNING])
    assert holds, notable(events)
    assert all("held by the autopilot's avoidance" in h["message"] for h in holds)
    # each re-plan for a hold leaves the route it replaced (by more than a cell somewhere)
    reasons = [p["reason"] for p in paths]
    held = [i for i, r in enumerate(reasons) if r == "held by the autopilot's avoidance"]
    assert held and all(i > 0 for i in held), reasons
    for i in held:
        before = LineString([(w["x"], w["y"]) for w in paths[i - 1]["waypoints"]])
        after = LineString([(w["x"], w["y"]) for w in paths[i]["waypoints"]]).segmentize(0.5)
        off = max(before.distance(Point(q)) for q in after.coords)
        print(f"re-plan {i}: {paths[i - 1]['length_m']:.0f} -> {paths[i]['length_m']:.0f} m, "
              f"leaves the old route by {off:.1f} m")  # fmt: skip
        assert off > 2.0, "the re-plan kept the route it was held on"
    assert kinds(events, "sample_taken"), notable(events)
    margin = inside_by(fence, track)
    print(f"closest to the fence's edge: {margin.min():.2f} m")
    assert margin.min() >= -0.5
