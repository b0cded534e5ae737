"""The daemon's failsafes against the real processes: the GPS going away mid-transit (and the
autopilot's own EKF failsafe), and the shore's liveliness token going away.

One simulator + daemon for the module, configured `failsafe.on_gps_lost = "pause"` and
`failsafe.on_shore_link_loss = "pause"` (shore_link_timeout_s 2 s of wall time): a pause
resumes by itself when its cause clears. The GPS is switched off and on as a SITL user does,
with `param set SIM_GPS1_ENABLE 0/1` from a second MAVLink client on the autopilot's second
port (`usvd sim --gps-outage AT_S:DURATION_S` does the same on a schedule: tests/sim).
"""

from __future__ import annotations

import math
import os

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from sim.demo import free_port, pick_points  # noqa: E402
from tests.e2e.conftest import running_stack  # noqa: E402
from usvd.autopilot import mavlink  # noqa: E402

pytestmark = pytest.mark.faults  # the GPS goes dark mid-transit

SHORE_TIMEOUT_S = 2.0
CAPTURE_M = 2.0


class Gcs:
    """A second MAVLink client on the simulator (as MAVProxy on SITL): sets parameters."""

    def __init__(self, port: int) -> None:
        self.m = mavutil.mavlink_connection(
            f"tcp:127.0.0.1:{port}", source_system=250, source_component=190
        )
        assert self.m.wait_heartbeat(timeout=30), "no heartbeat on the simulator's second port"
        self.m.mav.request_data_stream_send(1, 1, mavlink.MAV_DATA_STREAM_ALL, 0, 0)

    def param_set(self, name: str, value: float) -> None:
        self.m.mav.param_set_send(1, 1, name.encode(), value, mavlink.MAV_PARAM_TYPE_REAL32)
        end = 20
        while end:
            end -= 1
            msg = self.m.recv_match(type="PARAM_VALUE", blocking=True, timeout=1.0)
            if msg is not None and msg.param_id == name:
                assert msg.param_value == value, msg
                return
        raise AssertionError(f"{name} not acknowledged")

    def close(self) -> None:
        self.m.close()


class ShoreToken:
    """The test shore's liveliness token (`usv/<v>/shore/pytest`): how the boat knows it is
    there."""

    def __init__(self, shore) -> None:
        self.shore, self.token = shore, None
        self.declare()

    def declare(self) -> None:
        if self.token is None:
            self.token = self.shore.session.liveliness().declare_token(
                self.shore.keys.shore("pytest")
            )

    def undeclare(self) -> None:
        if self.token is not None:
            self.token.undeclare()
            self.token = None


@pytest.fixture(scope="module")
def boat(small_lake, tmp_path_factory):
    gcs_port = free_port()
    extra = {
        "failsafe.on_gps_lost": "pause",
        "failsafe.on_shore_link_loss": "pause",
        "failsafe.shore_link_timeout_s": SHORE_TIMEOUT_S,
    }
    workdir = tmp_path_factory.mktemp("failsafes")
    sim_args = ["--listen", f"tcp:127.0.0.1:{gcs_port}"]
    with running_stack(workdir, small_lake, extra=extra, sim_args=sim_args) as (stack, shore):
        token = ShoreToken(shore)
        ok = shore.wait(lambda: (shore.latest_status() or {})["links"]["shore"], 20)
        assert ok, "the daemon does not see the shore's token"
        gcs = Gcs(gcs_port)
        try:
            yield stack, shore, gcs, token
        finally:
            gcs.close()
            token.undeclare()


def point_ahead(stack, shore, world, seed, metres=45.0):
    """A sampling point about `metres` from the boat: the transit outlasts the failsafe's
    timeout, and what is left after it is short."""
    with shore.lock:
        here = (shore.poses[-1]["x"], shore.poses[-1]["y"])
    cells = pick_points(world, 12, clearance_m=world.safety_m + 4.0, seed=seed)
    xy = [world.truth.cell_to_xy(*c) for c in cells]
    return min(xy, key=lambda p: abs(math.hypot(p[0] - here[0], p[1] - here[1]) - metres))


def put(stack, shore, task_id, xy, **fields):
    lat, lon = stack.frame.to_geodetic(*xy)
    reply = shore.rpc("sample_add", {"task_id": task_id, "lat": lat, "lon": lon, **fields})
    assert reply["ok"], reply


def state(shore):
    return (shore.latest_status() or {}).get("mission_state")


def events(shore, kind, since):
    with shore.lock:
        return [e for e in shore.events[since:] if e["kind"] == kind]


def sampled(shore, task_id):
    return [e for e in shore.kinds("sample_taken") if e["task_id"] == task_id]


def ready(shore):
    assert shore.wait(lambda: state(shore) == "idle" and shore.poses, 120), shore.latest_status()


def test_gps_lost_in_transit_pauses_the_autopilot_holds_by_itself_and_the_task_completes(
    boat, small_lake
):
    stack, shore, gcs, _ = boat
    ready(shore)
    goal = point_ahead(stack, shore, small_lake, seed=11)
    put(stack, shore, "gps1", goal)
    assert shore.wait(lambda: state(shore) == "transit", 120), shore.latest_status()
    since = len(shore.events)
    gcs.param_set("SIM_GPS1_ENABLE", 0)  # the receiver goes dark

    # the daemon's own failsafe (gps_lost_timeout_s 5 s): pause, LOITER
    assert shore.wait(lambda: events(shore, "failsafe", since), 60)
    fs = events(shore, "failsafe", since)[0]
    assert fs["data"]["source"] == "gps" and fs["data"]["action"] == "pause", fs
    assert shore.wait(lambda: state(shore) == "paused", 10)
    st = shore.latest_status()
    assert st["resume_to"] in ("transit", "planning") and st["links"]["gps_fix"] == 1

    # about 8 s in, the autopilot's EKF failsafe switches it to HOLD: the daemon notices (from
    # LOITER; from GUIDED on a loaded machine, where both failsafes can fall in one tick)
    assert shore.wait(lambda: events(shore, "autopilot_mode", since), 60)
    own = events(shore, "autopilot_mode", since)[0]
    assert own["data"]["mode"] == "HOLD" and own["data"]["previous"] in ("LOITER", "GUIDED"), own
    assert "EKF failsafe" in own["message"]
    texts = [e["message"] for e in events(shore, "autopilot", since)]
    assert any("EKF failsafe!" in t for t in texts), texts
    assert state(shore) == "paused"  # it waits for the GPS, not for the shore
    # the status is published at its own rate: the event can come before it says HOLD
    assert shore.wait(lambda: shore.latest_status()["mode"] == "HOLD", 10)

    gcs.param_set("SIM_GPS1_ENABLE", 1)  # the fix comes back
    assert shore.wait(lambda: sampled(shore, "gps1"), 150), [
        e["message"] for e in shore.events[since:] if e["severity"] != "info"
    ]
    cleared = [e for e in events(shore, "failsafe", since) if e["data"]["action"] == "cleared"]
    assert cleared and cleared[0]["data"]["source"] == "gps"
    states = [e["data"]["state"] for e in events(shore, "state", since)]
    assert states.index("paused") < states.index("sampling")
    assert sampled(shore, "gps1")[0]["data"]["error_m"] <= CAPTURE_M
    assert "collision" not in (stack.workdir / "sim.log").read_text()


def test_shore_token_gone_pauses_and_back_resumes_the_task(boat, small_lake):
    stack, shore, _, token = boat
    ready(shore)
    goal = point_ahead(stack, shore, small_lake, seed=12)
    # a long hold at the point: the task is still on when the failsafe comes, wherever it is
    put(stack, shore, "shore1", goal, hold_s=40.0)
    assert shore.wait(lambda: state(shore) == "transit", 120), shore.latest_status()
    since = len(shore.events)
    token.undeclare()  # the shore goes quiet (sends no command either)

    assert shore.wait(lambda: events(shore, "failsafe", since), 30)
    fs = events(shore, "failsafe", since)[0]
    assert fs["data"]["source"] == "shore_link" and fs["data"]["action"] == "pause", fs
    assert f"no shore contact for {SHORE_TIMEOUT_S:g} s" in fs["message"]
    assert shore.wait(lambda: state(shore) == "paused", 10)
    assert shore.wait(lambda: shore.latest_status()["mode"] == "LOITER", 30)
    assert shore.latest_status()["links"]["shore"] is False
    assert not sampled(shore, "shore1")

    token.declare()
    assert shore.wait(lambda: state(shore) != "paused", 30)
    cleared = [e for e in events(shore, "failsafe", since) if e["data"]["action"] == "cleared"]
    assert cleared and cleared[0]["data"]["source"] == "shore_link"
    assert shore.wait(lambda: sampled(shore, "shore1"), 150)
    assert sampled(shore, "shore1")[0]["data"]["error_m"] <= CAPTURE_M
