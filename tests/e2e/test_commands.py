"""The shore's mission verbs against the real daemon: pause, resume, hold, rtl, abort (over
`rpc/<verb>` and `cmd/<verb>`), cancelling the active task, and `usvd shore` on the command line.

What the daemon does (usvd/daemon.py `verb`):
- pause / hold: the mission goes to `paused`, remembering the state it was in; the autopilot
  goes to LOITER (pause: keeps station) or HOLD (hold: motors stopped). resume goes back.
- rtl: the current task goes back to the queue front, the autopilot to RTL, the mission to
  `returning`, then `idle` at home; no task starts until `resume`.
- abort: the current task goes back to the queue front (not failed, not cancelled), the
  autopilot to HOLD, the mission to `idle`; no task starts until `resume`.
A verb that is not legal now is refused with a `command_rejected` event and changes nothing.

One simulator + daemon for the module; each test leaves the daemon idle with an empty queue.
A paused transit resumed and its task then sampled is in test_failsafes (the shore's token lost
and back) and test_resilience (the autopilot link cut and back).
"""

from __future__ import annotations

import json
import math
import subprocess
import time

import pytest

from sim.demo import pick_points
from tests.e2e.conftest import running_stack
from tests.test_shore import shore_argv
from usvd.planning.geometry import segment_is_free

CAPTURE_M = 2.0
LOIT_RADIUS_M = 2.0  # the autopilot keeps station within this (sim ROVER_PARAMS, as Rover)


@pytest.fixture(scope="module")
def running(small_lake, tmp_path_factory):
    with running_stack(tmp_path_factory.mktemp("commands"), small_lake) as (stack, shore):
        yield stack, shore


@pytest.fixture
def boat(running, small_lake):
    """The shared stack; afterwards every task of the test is cancelled and the daemon is
    idle and not halted, whatever the test did."""
    stack, shore = running
    b = Boat(stack, shore, small_lake)
    yield b
    for task_id in b.added:
        shore.rpc("sample_cancel", {"task_id": task_id})  # done ones refuse: fine
    shore.rpc("resume", {"reason": "test cleanup"})  # clears halt after rtl / abort
    assert b.wait_status(30, mission_state="idle", queue_length=0, current_task=None)


class Boat:
    """The shore's view of the boat with the helpers the tests below share."""

    def __init__(self, stack, shore, world) -> None:
        self.stack, self.shore, self.world = stack, shore, world
        self.added: list[str] = []
        self.goals: dict[str, tuple[float, float]] = {}
        self.candidates = [
            world.truth.cell_to_xy(*c)
            for c in pick_points(world, 12, clearance_m=world.safety_m + 4.0, seed=3)
        ]

    # --- what the boat says ---
    def status(self) -> dict:
        return self.shore.latest_status() or {}

    def wait_status(self, timeout_s: float, **want) -> bool:
        def now() -> bool:
            st = self.status()
            return all(st.get(k) == v for k, v in want.items())

        return self.shore.wait(now, timeout_s)

    def xy(self) -> tuple[float, float]:
        with self.shore.lock:
            p = self.shore.poses[-1]
        return (p["x"], p["y"])

    def distance_to(self, xy: tuple[float, float]) -> float:
        x, y = self.xy()
        return math.hypot(x - xy[0], y - xy[1])

    def events(self, kind: str, since: int = 0) -> list[dict]:
        with self.shore.lock:
            return [e for e in self.shore.events[since:] if e["kind"] == kind]

    def n_events(self) -> int:
        with self.shore.lock:
            return len(self.shore.events)

    def wait_event(self, kind: str, since: int, timeout_s: float = 10.0, **match) -> dict:
        def found() -> list[dict]:
            return [
                e
                for e in self.events(kind, since)
                if all(e.get(k, e["data"].get(k)) == v for k, v in match.items())
            ]

        assert self.shore.wait(lambda: bool(found()), timeout_s), (kind, match)
        return found()[0]

    def line_is_clear(self, p: tuple[float, float], q: tuple[float, float], margin_m: float):
        """Does the straight line p-q keep `margin_m` from every real obstacle?"""
        truth = self.world.truth
        blocked = truth.inflated(margin_m).blocked() if margin_m > 0 else truth.blocked()
        return segment_is_free(blocked, truth.xy_to_cell(*p), truth.xy_to_cell(*q))

    # --- commands ---
    def add(self, task_id: str, goal: tuple[float, float] | None = None) -> tuple[float, float]:
        """Queue a sampling point (by default the candidate farthest from the boat and the
        other goals); its ENU xy."""
        taken = list(self.goals.values())
        here = self.xy()

        def score(p):
            return min(math.hypot(p[0] - q[0], p[1] - q[1]) for q in [here, *taken])

        goal = goal or max(self.candidates, key=score)
        lat, lon = self.stack.frame.to_geodetic(*goal)
        reply = self.shore.rpc("sample_add", {"task_id": task_id, "lat": lat, "lon": lon})
        assert reply["ok"], reply
        self.added.append(task_id)
        self.goals[task_id] = goal
        return goal

    def send(self, via: str, verb: str, **payload) -> dict:
        """A verb through `rpc/<verb>` (the reply) or a put on `cmd/<verb>` (the event it got,
        command_accepted or command_rejected, as {"ok": ..., "event": ...})."""
        if via == "rpc":
            return self.shore.rpc(verb, payload)
        key = self.shore.keys.cmd(verb)
        since = self.n_events()
        self.shore.put(key, json.dumps(payload))

        def answer() -> list[dict]:
            with self.shore.lock:
                return [
                    e
                    for e in self.shore.events[since:]
                    if e["kind"] in ("command_accepted", "command_rejected") and e["key"] == key
                ]

        assert self.shore.wait(lambda: bool(answer()), 10), f"no answer to {key}"
        e = answer()[0]
        return {"ok": e["kind"] == "command_accepted", "event": e}

    def in_transit(self, task_id: str) -> tuple[float, float]:
        """Wait until the boat is driving to `task_id` and has come closer; its goal."""
        assert self.wait_status(60, current_task=task_id, mission_state="transit")
        goal = self.goals[task_id]
        d0 = self.distance_to(goal)
        assert self.shore.wait(lambda: self.distance_to(goal) < d0 - 3.0, 10), "not moving"
        return goal

    def stays_put(self, goal: tuple[float, float], window_s: float = 1.5) -> None:
        """After a second to stop, the boat neither nears its goal nor wanders off for
        `window_s` (15 s simulated; in transit it covers 30 m in that time)."""
        time.sleep(1.0)
        with self.shore.lock:
            n = len(self.shore.poses)
        d0 = self.distance_to(goal)
        time.sleep(window_s)
        # a starved daemon (load 11) published 4 poses in the window: wait for a few more
        assert self.shore.wait(lambda: len(self.shore.poses) > n + 5, 2 * window_s)
        with self.shore.lock:
            track = [(p["x"], p["y"]) for p in self.shore.poses[n:]]
        assert d0 - self.distance_to(goal) < LOIT_RADIUS_M, "still making progress"
        x0, y0 = track[0]
        assert max(math.hypot(x - x0, y - y0) for x, y in track) < 2 * LOIT_RADIUS_M

    def sampled(self, task_id: str, timeout_s: float = 90.0) -> dict:
        """Wait for the sample of `task_id`; its record (checked within the capture radius)."""
        assert self.shore.wait(
            lambda: any(e["task_id"] == task_id for e in self.events("sample_taken")), timeout_s
        ), f"{task_id} not sampled"
        [rec] = [s for s in self.shore.rpc("samples")["samples"] if s["task_id"] == task_id]
        x, y = self.stack.frame.to_enu(rec["lat"], rec["lon"])
        gx, gy = self.goals[task_id]
        assert rec["status"] == "ok" and math.hypot(x - gx, y - gy) <= CAPTURE_M
        return rec

    def records(self, task_id: str) -> list[dict]:
        return [s for s in self.shore.rpc("samples")["samples"] if s["task_id"] == task_id]

    def home(self) -> tuple[float, float]:
        """Where the boat was launched (the autopilot's home: calm water, it had not moved)."""
        return self.world.truth.cell_to_xy(*self.world.start)


def state_event(boat: Boat, since: int, to: str) -> dict:
    return boat.wait_event("state", since, state=to)


# --- pause / resume / hold --------------------------------------------------------------------
def test_hold_over_cmd_put_stops_the_motors(boat):
    boat.add("hold1")
    goal = boat.in_transit("hold1")
    since = boat.n_events()
    answer = boat.send("cmd", "hold", reason="hold on")
    assert answer["ok"], answer
    assert answer["event"]["data"]["result"]["state"] == "paused"
    paused = state_event(boat, since, "paused")
    assert paused["reason"] == "hold on" and paused["task_id"] == "hold1"
    assert paused["data"]["resume_to"] == paused["data"]["previous"]
    assert boat.wait_status(5, mission_state="paused", mode="HOLD")
    boat.stays_put(goal)
    assert abs(boat.status()["pose"]["speed_m_s"]) < 0.3  # motors off, drifting to a stop
    assert boat.status()["current_task"] == "hold1"


def test_verbs_illegal_now_are_refused_naming_key_and_reason_and_change_nothing(boat):
    boat.add("ill1")
    boat.in_transit("ill1")
    for via in ("rpc", "cmd"):
        since = boat.n_events()
        before = boat.status()
        answer = boat.send(via, "resume")  # nothing is paused
        assert not answer["ok"]
        key = boat.shore.keys.rpc("resume") if via == "rpc" else boat.shore.keys.cmd("resume")
        ev = boat.wait_event("command_rejected", since, key=key)
        assert "nothing to resume" in ev["reason"] and ev["severity"] == "warning"
        if via == "rpc":
            assert answer["error"] == ev["reason"]
        st = boat.status()
        assert st["mission_state"] in ("transit", "planning") and st["mode"] == "GUIDED"
        assert st["current_task"] == "ill1" and st["queue_length"] == before["queue_length"]
        assert not boat.events("state", since)  # no transition at all

    # paused: pausing or holding again is refused; still paused, same memory, same mode
    assert boat.send("rpc", "pause")["ok"]
    assert boat.wait_status(5, mission_state="paused", mode="LOITER")
    resume_to = boat.status()["resume_to"]
    for verb in ("pause", "hold"):
        since = boat.n_events()
        reply = boat.send("rpc", verb)
        assert not reply["ok"] and "cannot pause in paused" in reply["error"], reply
        ev = boat.wait_event("command_rejected", since, key=boat.shore.keys.rpc(verb))
        assert ev["reason"] == reply["error"]
        time.sleep(0.5)
        st = boat.status()
        assert (st["mission_state"], st["resume_to"], st["mode"]) == ("paused", resume_to, "LOITER")
        assert not boat.events("state", since)


# --- rtl / abort ------------------------------------------------------------------------------
def test_rtl_brings_the_boat_home_and_keeps_the_queue_until_resume(boat):
    home, margin = boat.home(), boat.world.safety_m
    # out along open water, so that the way home is a straight line (with an island between
    # the boat and home: test_rtl_island); halfway there
    # when the boat is there already (the tests before may leave it there: it sampled before
    # it was seen in transit, in 2 of 6 runs)
    open_goals = [p for p in boat.candidates if boat.line_is_clear(home, p, margin)]
    goal = max(open_goals, key=lambda p: math.hypot(p[0] - home[0], p[1] - home[1]))
    if math.dist(goal, boat.xy()) < 20.0:
        goal = ((home[0] + goal[0]) / 2, (home[1] + goal[1]) / 2)
    boat.add("rtl1", goal)
    boat.in_transit("rtl1")  # before the next is queued: the queue is the visiting order
    boat.add("rtl2")
    out = 2 * CAPTURE_M + LOIT_RADIUS_M  # farther out than home counts as reached
    assert boat.shore.wait(
        lambda: boat.line_is_clear(boat.xy(), home, margin) and boat.distance_to(home) > out, 30
    )
    d_home = boat.distance_to(home)
    since = boat.n_events()
    reply = boat.send("rpc", "rtl")
    assert reply["ok"] and reply["state"] == "returning", reply
    ev = state_event(boat, since, "returning")
    assert ev["reason"] == "rtl from shore"
    assert boat.wait_status(5, mission_state="returning", current_task=None)
    assert boat.status()["mode"] in ("RTL", "GUIDED")  # the autopilot's RTL or our own path
    assert boat.status()["queue_length"] == 2  # rtl1 back in the queue, rtl2 still there

    # rtl again while returning: refused, still returning
    again_since = boat.n_events()
    again = boat.send("rpc", "rtl")
    assert not again["ok"] and "returning" in again["error"], again
    boat.wait_event("command_rejected", again_since, key=boat.shore.keys.rpc("rtl"))
    assert boat.status()["mission_state"] == "returning"

    assert boat.wait_status(60, mission_state="idle"), "not home"
    assert boat.distance_to(home) <= out < d_home
    time.sleep(2.0)  # 20 s simulated: no task starts before resume
    st = boat.status()
    assert (st["mission_state"], st["current_task"], st["queue_length"]) == ("idle", None, 2)
    assert not boat.records("rtl1")
    assert "collision" not in (boat.stack.workdir / "sim.log").read_text()

    assert boat.send("rpc", "resume")["ok"]
    boat.in_transit("rtl1")  # the interrupted task first: it went back to the queue front
    assert boat.status()["queue_length"] == 2


def test_abort_over_cmd_put_stops_requeues_the_task_and_waits_for_resume(boat):
    boat.add("ab1")
    goal = boat.in_transit("ab1")
    boat.add("ab2")
    since = boat.n_events()
    answer = boat.send("cmd", "abort", reason="operator abort")
    assert answer["ok"], answer
    assert answer["event"]["data"]["result"]["state"] == "idle"
    ev = state_event(boat, since, "idle")
    assert ev["reason"] == "operator abort" and ev["data"]["previous"] in ("transit", "planning")
    assert boat.wait_status(5, mission_state="idle", mode="HOLD", current_task=None)
    boat.stays_put(goal)
    st = boat.status()
    assert (st["mission_state"], st["current_task"], st["queue_length"]) == ("idle", None, 2)
    assert not boat.records("ab1")  # not sampled, not failed: back in the queue

    assert boat.send("cmd", "resume")["ok"]
    boat.in_transit("ab1")


# --- cancelling the active task ---------------------------------------------------------------
def test_cancelling_the_active_task_stops_it_and_the_next_task_starts(boat):
    boat.add("c1")
    boat.in_transit("c1")
    boat.add("c2")
    since = boat.n_events()
    reply = boat.shore.rpc("sample_cancel", {"task_id": "c1"})
    assert reply["ok"] and reply["was"] == "active", reply
    idle = state_event(boat, since, "idle")
    assert "c1 cancelled" in idle["reason"]
    boat.in_transit("c2")
    assert boat.status()["queue_length"] == 1
    boat.sampled("c2")
    assert not boat.records("c1")
    assert not [e for e in boat.events("sample_taken") if e["task_id"] == "c1"]


# --- the shore command line -------------------------------------------------------------------
def test_usvd_shore_cli_adds_pauses_and_cancels_on_the_real_daemon(boat):
    stack = boat.stack

    def shore(*args):
        cmd = shore_argv(stack.zenoh_port, "--timeout", "10", *args, vessel_id=stack.vessel_id)
        return subprocess.run(cmd, capture_output=True, text=True, timeout=60)

    here = boat.xy()
    goal = max(boat.candidates, key=lambda p: math.hypot(p[0] - here[0], p[1] - here[1]))
    lat, lon = stack.frame.to_geodetic(*goal)
    r = shore("sample", "add", "--lat", repr(lat), "--lon", repr(lon), "--id", "cli1")
    boat.added.append("cli1")
    boat.goals["cli1"] = goal
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout) == {"schema": 1, "ok": True, "task_id": "cli1", "result": "added"}
    boat.in_transit("cli1")

    since = boat.n_events()
    r = shore("pause", "--reason", "from the cli")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout) == {"schema": 1, "ok": True, "state": "paused"}
    assert state_event(boat, since, "paused")["reason"] == "from the cli"
    assert boat.wait_status(5, mission_state="paused", mode="LOITER", current_task="cli1")

    r = shore("hold")  # already paused: refused, exit 1, reason on stderr
    assert r.returncode == 1
    assert json.loads(r.stdout)["ok"] is False
    assert "refused: cannot pause in paused" in r.stderr
    assert boat.status()["mode"] == "LOITER"

    r = shore("sample", "cancel", "cli1")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout) == {"schema": 1, "ok": True, "task_id": "cli1", "was": "active"}
    assert boat.wait_status(10, mission_state="idle", current_task=None, queue_length=0)

    r = shore("resume")  # nothing paused any more
    assert r.returncode == 1 and "refused: nothing to resume in idle" in r.stderr
