"""The simulated Rover's geofence, proximity sensor and simple avoidance, over real MAVLink.

As Rover: the fence is uploaded and downloaded with the mission protocol (mission_type
FENCE), and read by the daemon's own client (`AutopilotLink.download`); PRX1_TYPE 10 streams
eight DISTANCE_SENSOR sectors (ids 10-17, orientations 0-7) measuring to the fence's edge along
each centre ray; FENCE_ENABLE 1 adds the breach action; AVOID_ENABLE holds the boat short of
the fence in GUIDED.
"""

from __future__ import annotations

import asyncio
import json
import math
import time

import pytest

from tests.sim.test_autopilot import FAST, HOME, POSITION_ONLY, Sim, mavlink
from usvd.autopilot import AutopilotLink
from usvd.fence import Fence, FenceItem, Zone
from usvd.geo import LocalFrame

FRAME = LocalFrame(*HOME)
START = (60.0, 60.0)  # cell (30, 30) of 2 m cells
BOX = [(40.0, 40.0), (80.0, 40.0), (80.0, 90.0), (40.0, 90.0)]  # local metres
FENCE_TYPE = mavlink.MAV_MISSION_TYPE_FENCE


def box_fence() -> Fence:
    return Fence((Zone(True, tuple(FRAME.to_geodetic(x, y) for x, y in BOX)),))


@pytest.fixture
def world(tmp_path):
    chart = tmp_path / "open.txt"
    chart.write_text("\n".join("." * 60 for _ in range(60)) + "\n")
    plan = tmp_path / "fence.plan"
    plan.write_text(json.dumps({"geoFence": box_fence().to_json()}))
    return ["--truth", str(chart), "--resolution", "2", "--start", "30,30", "--calm"], plan


def upload(c, items: list[FenceItem]) -> int:
    """The mission protocol upload a ground station does; the MISSION_ACK result."""
    c.m.mav.mission_count_send(1, 1, len(items), FENCE_TYPE)
    while True:
        msg = c.wait("MISSION_REQUEST_INT", timeout=10) if items else None
        if msg is None:
            break
        it = items[msg.seq]
        c.m.mav.mission_item_int_send(
            1, 1, msg.seq, mavlink.MAV_FRAME_GLOBAL, it.command, 0, 0, it.param1, 0, 0, 0,
            int(round(it.lat * 1e7)), int(round(it.lon * 1e7)), 0, FENCE_TYPE,
        )  # fmt: skip
        if msg.seq == len(items) - 1:
            break
    return c.wait("MISSION_ACK", lambda a: a.mission_type == FENCE_TYPE).type


def test_a_fence_uploaded_by_a_ground_station_is_what_the_daemons_client_downloads(world):
    args, _ = world
    sim = Sim(*args)
    c = sim.client()
    try:
        c.wait("HEARTBEAT")
        fence = box_fence()
        assert upload(c, fence.items()) == mavlink.MAV_MISSION_ACCEPTED
        bad = [FenceItem(5001, *FRAME.to_geodetic(0, 0), 3.0)] * 2  # 2 of a 3-vertex polygon
        assert upload(c, bad) == mavlink.MAV_MISSION_ERROR  # refused: the old fence stays

        async def download():
            link = AutopilotLink(f"tcp:127.0.0.1:{sim.port}", source_system=1)
            await link.start()
            try:
                await link.wait_connected(10)
                return await link.download(FENCE_TYPE)
            finally:
                await link.close()

        c.close()  # the simulator's TCP port takes one client at a time
        msgs = asyncio.run(download())
        got = Fence.from_items([FenceItem(m.command, m.x * 1e-7, m.y * 1e-7, m.param1)
                                for m in msgs])  # fmt: skip
        assert len(got.zones) == 1 and got.zones[0].inclusion
        for (a, b), (p, q) in zip(got.zones[0].vertices, fence.zones[0].vertices, strict=True):
            assert abs(a - p) < 2e-7 and abs(b - q) < 2e-7
    finally:
        sim.stop()


def test_proximity_sectors_measure_to_the_fence_along_each_centre_ray(world):
    args, plan = world
    sim = Sim(*args, "--fence", str(plan), "--param", "PRX1_TYPE=10", *FAST)
    c = sim.client()
    try:
        got = {}
        while len(got) < 9:
            m = c.wait("DISTANCE_SENSOR", timeout=20)
            got[m.id] = m
        assert sorted(got) == [*range(10, 18), 19]
        assert [got[10 + i].orientation for i in range(8)] == list(range(8))
        assert got[19].orientation == 24  # upward
        # heading north from (60, 60) in the 40..80 x 40..90 box
        diag = 20 / math.cos(math.radians(45))
        want = [30.0, diag, 20.0, diag, 20.0, diag, 20.0, diag]
        for i, w in enumerate(want):
            m = got[10 + i]
            assert (m.min_distance, m.max_distance) == (0, 20000)
            assert abs(m.current_distance / 100 - w) < 0.3, (i, m.current_distance, w)
    finally:
        sim.stop()


def drive_out(c, target_xy):
    """Arm in GUIDED and drive at a point beyond the fence's east edge."""
    c.wait_ekf()
    assert c.set_mode(15) == 0
    assert c.command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
    lat, lon = FRAME.to_geodetic(*target_xy)
    for _ in range(3):
        c.m.mav.set_position_target_global_int_send(
            0, 1, 1, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, POSITION_ONLY,
            int(lat * 1e7), int(lon * 1e7), 0, 0, 0, 0, 0, 0, 0, 0, 0,
        )  # fmt: skip


def east_of_start(c, seconds: float) -> float:
    """The boat's furthest true x (SIMSTATE) over `seconds` of wall time."""
    end, best = time.monotonic() + seconds, -math.inf
    while time.monotonic() < end:
        m = c.recv()
        if m is not None and m.get_type() == "SIMSTATE":
            best = max(best, FRAME.to_enu(m.lat / 1e7, m.lng / 1e7)[0])
    return best


def test_with_fence_enable_a_breach_switches_guided_to_hold(world):
    args, plan = world
    sim = Sim(*args, "--fence", str(plan), *FAST, "--param", "FENCE_ENABLE=1",
              "--param", "FENCE_ACTION=2", "--param", "AVOID_ENABLE=0")  # fmt: skip
    c = sim.client()
    try:
        drive_out(c, (120.0, 60.0))
        c.wait_text("Fence Breached", timeout=30)
        c.wait("HEARTBEAT", lambda h: h.custom_mode == 4, timeout=5)  # HOLD
    finally:
        sim.stop()


def test_simple_avoidance_holds_the_boat_short_of_the_fence(world):
    args, plan = world
    sim = Sim(*args, "--fence", str(plan), "--param", "PRX1_TYPE=10", *FAST)
    c = sim.client()
    try:
        drive_out(c, (120.0, 60.0))
        furthest = east_of_start(c, 6.0)  # 120 simulated seconds at x20
        assert 70.0 < furthest < 80.0, f"the boat got to x = {furthest:.1f} m (fence at 80)"
        assert "Fence Breached" not in " ".join(c.texts)
    finally:
        sim.stop()
