"""A forward scanner stamping UNIX time, as companion lidar drivers do, is a MAVLink component of
its own (sysid 1, compid 158) whose scans reach the daemon through the autopilot's routing: the
mission runs, the obstacles the chart hides are mapped, and no scanner stamp ever resets the
autopilot's clock (in the field: ~2,000 estimator clock resets in 12 minutes, no task started).

The daemon is up before the simulator starts, and the simulator's GPS gets its fix late (120 s
simulated): until then the autopilot's SYSTEM_TIME carries no UNIX time, as ArduPilot's does
before its clock is set, so the scanner's stamps cannot be mapped and are timed by their
arrival (counted in status); afterwards they are mapped through SYSTEM_TIME.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from sim.demo import free_port, pick_points
from usvd.grid import OBSTACLE

LATE_GPS = ["--gps-fix-after", "120", "--ekf-after", "130"]  # 24 s of wall time at x5
SPEEDUP = 5.0  # not x10: on a loaded machine the daemon falls behind and the boat crawls
SCANNER = "1/158"


def clock_of(status: dict | None, source: str) -> dict:
    clocks = (status or {}).get("clocks", [])
    return next((c for c in clocks if c["source"] == source), {})


def test_unix_stamped_scans_map_hidden_obstacles_and_never_reset_the_clock(make_stack, small_lake):
    stack = make_stack(small_lake, sim_args=LATE_GPS, speedup=SPEEDUP)  # UNIX stamps: default
    port = free_port()
    stack.start_daemon(mavlink_port=port)
    shore = make_stack.shore(stack)

    def daemon_up() -> bool:  # its liveliness token: Zenoh is up, the MAVLink link is trying
        replies = shore.session.liveliness().get(shore.keys.alive, timeout=1.0)
        return any(r.ok is not None for r in replies)

    assert shore.wait(daemon_up, 60), "the daemon did not come up"
    stack.start_sim(port)

    def scanner() -> dict:
        return clock_of(shore.latest_status(), SCANNER)

    unmapped = shore.wait(
        lambda: scanner().get("by_arrival", {}).get("unix_before_system_time", 0) > 0, 60
    )
    assert unmapped, f"no scans timed by arrival before SYSTEM_TIME: {shore.latest_status()}"
    assert scanner()["stamps"] == 0 and not scanner()["autopilot"]

    cells = pick_points(small_lake, 1, clearance_m=small_lake.safety_m + 4.0, seed=2)
    for i, cell in enumerate(cells):
        lat, lon = stack.cell_latlon(cell)
        reply = shore.rpc("sample_add", {"task_id": f"t{i}", "lat": lat, "lon": lon})
        assert reply["ok"], reply
    done = shore.wait(lambda: len(shore.kinds("sample_taken")) == len(cells), 300)
    assert done, [e["message"] for e in shore.events if e["severity"] != "info"][-10:]

    # once the GPS had set the autopilot's clock, the scans were mapped through SYSTEM_TIME
    status = shore.latest_status()
    assert scanner()["stamps"] > 100
    assert set(scanner()["by_arrival"]) == {"unix_before_system_time"}
    autopilot = status["clocks"][0]
    assert autopilot["source"] == "1/1" and autopilot["autopilot"] and autopilot["stamps"] > 1000
    log = (stack.workdir / "daemon.log").read_text()
    assert "clock_reset" not in log
    assert log.count("stamps timed by their arrival") == 1  # said once, then counted
    assert not [e for e in shore.events if "clock_reset" in e["message"]]

    # the scans found obstacles the chart does not show and put them in the map: within a cell
    # of a hidden one (the GPS receiver's slow bias shifts the boat's whole map by a metre or
    # so, and a hit is placed 1 cm past the surface, on a cell edge)
    assert shore.kinds("obstacle_found")
    found = (shore.map().to_cells() == OBSTACLE) & (small_lake.chart.cells != OBSTACLE)
    near = ndimage.binary_dilation(found, np.ones((3, 3), bool))
    assert (near & small_lake.hidden_obstacles).sum() > 0
