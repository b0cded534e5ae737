"""Bottles, battery and home, end to end: the simulator, the daemon and a shore as processes.

- A rack of 3 bottles and 5 stations: 3 samples in bottles 1-3, `bottles_full`, home, held and
  disarmed, 2 stations still queued; resume is refused until `bottles reset`, then the rest is
  sampled into the fresh rack.
- A campaign longer than the battery (a small simulated pack): the boat comes home with at
  least the reserve left by the simulator's own count, the rest stays queued, nothing lost.
- The queue empty: home, disarmed, status `home`; a new station sets the boat off again.
"""

from __future__ import annotations

import json
import math
import subprocess
import time

import pytest
from pymavlink import mavutil

from tests.e2e.conftest import add_points, running_stack
from tests.test_shore import shore_argv
from usvd.geo import LocalFrame

HOME_REACH_M = 2 * 2.0 + 2.0  # HOME_CAPTURES capture radii, plus the autopilot's LOIT_RADIUS
RESERVE_PCT = 20.0
PACK_MAH = 2400  # the simulated pack: a few of the 8 stations below, with the reserve


def cli(stack, *args: str) -> subprocess.CompletedProcess:
    """`usvd shore ARGS` against the stack's daemon."""
    argv = shore_argv(stack.zenoh_port, "--timeout", "10", *args, vessel_id=stack.vessel_id)
    return subprocess.run(argv, capture_output=True, text=True, timeout=60)


def status_is(shore, **want) -> bool:
    st = shore.latest_status()
    return st is not None and all(st.get(k) == v for k, v in want.items())


def home_xy(stack, shore) -> tuple[float, float]:
    """Where the boat was launched (it armed there: the autopilot's home)."""
    return stack.world.truth.cell_to_xy(*stack.world.start)


def distance_home(stack, shore) -> float:
    pose = shore.latest_status()["pose"]
    frame = LocalFrame(*stack.frame_datum())
    return math.dist(frame.to_enu(pose["lat"], pose["lon"]), home_xy(stack, shore))


def wait_home(shore, timeout_s: float) -> bool:
    return shore.wait(lambda: status_is(shore, mission_state="home", armed=False), timeout_s)


def warnings(shore) -> list[str]:
    return [f"{e['kind']}: {e['message']}" for e in shore.events if e["severity"] != "info"][-10:]


def queued(shore) -> list[str]:
    return [t["task_id"] for t in shore.rpc("tasks")["tasks"] if t["status"] == "queued"]


@pytest.mark.timeout(900)
def test_a_full_rack_brings_the_boat_home_with_the_rest_queued_until_a_fresh_one(
    tmp_path, small_lake
):
    mission = {"return_home": True, "bottles": 3}
    with running_stack(tmp_path, small_lake, mission=mission) as (stack, shore):
        ids = add_points(stack, shore, small_lake, 5, seed=2, prefix="b")
        assert shore.wait(lambda: shore.kinds("bottles_full"), 400), warnings(shore)
        [full] = shore.kinds("bottles_full")
        assert full["data"] == {"bottles": 3, "used": 3, "queued": 2}
        assert wait_home(shore, 120), (shore.latest_status(), warnings(shore))
        # parked on the home point, not driven or coasted into the shore 3 m off it (pressed
        # there, the boat failed every station after the rack swap with no_progress)
        assert "collision" not in (tmp_path / "sim.log").read_text()
        assert distance_home(stack, shore) <= HOME_REACH_M
        st = shore.latest_status()
        assert st["mode"] == "HOLD" and st["queue_length"] == 2
        assert st["bottles"] == {"rack": 1, "bottles": 3, "used": 3, "left": 0, "full": True}
        ok = [s for s in shore.rpc("samples")["samples"] if s["status"] == "ok"]
        assert sorted(s["bottle"] for s in ok) == [1, 2, 3] and {s["rack"] for s in ok} == {1}
        assert sorted(queued(shore)) == [i for i in ids if i not in {s["task_id"] for s in ok}]
        # home it stays: resume is refused until the rack is swapped
        time.sleep(3.0)
        assert status_is(shore, mission_state="home", armed=False)
        refused = cli(stack, "resume")
        assert refused.returncode == 1 and "the rack is full (3 of 3 bottles)" in refused.stderr
        reset = cli(stack, "bottles", "reset", "--reason", "fresh rack")
        assert reset.returncode == 0, reset.stderr
        assert json.loads(reset.stdout) == {"schema": 1, "ok": True, "rack": 2, "bottles": 3,
                                            "used": 0}  # fmt: skip
        assert shore.kinds("bottles_reset")[0]["reason"] == "fresh rack"
        assert cli(stack, "resume").returncode == 0
        assert shore.wait(lambda: len(shore.kinds("sample_taken")) == 5, 300), warnings(shore)
        ok = [s for s in shore.rpc("samples")["samples"] if s["status"] == "ok"]
        assert sorted((s["rack"], s["bottle"]) for s in ok) == [
            (1, 1), (1, 2), (1, 3), (2, 1), (2, 2),
        ]  # fmt: skip
        assert sorted(s["task_id"] for s in ok) == sorted(ids)
        assert wait_home(shore, 120), shore.latest_status()  # queue empty: home again
    assert "collision" not in (tmp_path / "sim.log").read_text()


def sim_battery(port: int) -> tuple[mavutil.mavlink.MAVLink_battery_status_message, tuple]:
    """The simulator's own BATTERY_STATUS and true position (SIMSTATE), on a spare port."""
    conn = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=250)
    try:
        conn.mav.request_data_stream_send(1, 1, mavutil.mavlink.MAV_DATA_STREAM_ALL, 2, 1)
        battery = conn.recv_match(type="BATTERY_STATUS", blocking=True, timeout=20)
        truth = conn.recv_match(type="SIMSTATE", blocking=True, timeout=20)
        assert battery is not None and truth is not None, "no BATTERY_STATUS / SIMSTATE"
        return battery, (truth.lat / 1e7, truth.lng / 1e7)
    finally:
        conn.close()


@pytest.mark.timeout(900)
def test_a_campaign_longer_than_the_battery_comes_home_with_the_reserve_and_loses_nothing(
    tmp_path, small_lake
):
    mission = {"return_home": True, "battery_reserve_pct": RESERVE_PCT}
    sim_args = ["--battery-mah", str(PACK_MAH)]
    with running_stack(tmp_path, small_lake, mission=mission, sim_args=sim_args) as (
        stack,
        shore,
    ):
        ids = add_points(stack, shore, small_lake, 8, seed=2, prefix="c")
        assert shore.wait(lambda: shore.kinds("battery_low"), 400), warnings(shore)
        [low] = shore.kinds("battery_low")
        print("battery_low:", low["message"])
        d = low["data"]
        assert not d["fits"] and d["need_mah"] > d["left_mah"] - d["reserve_mah"]
        assert d["reserve_mah"] == pytest.approx(PACK_MAH * RESERVE_PCT / 100)
        assert d["consumption"].startswith("learned") and d["distances"] == "the planner's routes"
        assert wait_home(shore, 180), (shore.latest_status(), warnings(shore))
        st = shore.latest_status()
        print("home:", st["battery"])
        assert st["battery"]["capacity_mah"] == PACK_MAH and st["battery"]["mah_per_m"] > 0
        battery, truth = sim_battery(stack.truth_port)
        frame = LocalFrame(*stack.frame_datum())
        assert math.dist(frame.to_enu(*truth), home_xy(stack, shore)) <= HOME_REACH_M
        print(f"simulator: {battery.current_consumed} mAh used, {battery.battery_remaining}% left")
        assert battery.battery_remaining >= RESERVE_PCT
        assert battery.current_consumed <= PACK_MAH * (1 - RESERVE_PCT / 100)
        # nothing lost: every station sampled once or still queued, none failed
        samples = shore.rpc("samples")["samples"]
        assert samples and all(s["status"] == "ok" for s in samples)
        done = {s["task_id"] for s in samples}
        tasks = {t["task_id"]: t["status"] for t in shore.rpc("tasks")["tasks"]}
        assert tasks == {i: "done" if i in done else "queued" for i in ids}
        assert d["station"] in queued(shore) and len(done) == len(samples)
    assert "collision" not in (tmp_path / "sim.log").read_text()


@pytest.mark.timeout(600)
def test_with_the_queue_empty_the_boat_goes_home_and_a_new_station_sets_it_off_again(
    tmp_path, small_lake
):
    with running_stack(tmp_path, small_lake, mission={"return_home": True}) as (stack, shore):
        add_points(stack, shore, small_lake, 1, seed=3, prefix="e")
        assert wait_home(shore, 240), (shore.latest_status(), warnings(shore))
        assert distance_home(stack, shore) <= HOME_REACH_M
        assert shore.latest_status()["mode"] == "HOLD"
        states = [e["data"]["state"] for e in shore.kinds("state")]
        assert states[-2:] == ["returning", "home"]
        [second] = add_points(stack, shore, small_lake, 1, seed=5, prefix="f")
        assert shore.wait(lambda: status_is(shore, armed=True, current_task=second), 60)
        assert shore.wait(lambda: len(shore.kinds("sample_taken")) == 2, 240), warnings(shore)
        assert wait_home(shore, 240), shore.latest_status()
    assert "collision" not in (tmp_path / "sim.log").read_text()
