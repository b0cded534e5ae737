"""A pump that did not start is not a sample: with `mission.pump_relay` naming a relay the
autopilot lacks, the daemon says so at start-up, each start is refused with the autopilot's
answer, the task fails after `mission.pump_attempts` with no sample record, and the queue moves
on. Real processes: simulator (relay 0 only, as Rover SITL), daemon, shore; and a second
MAVLink client on another simulator port, as a ground station, where the operator fixes it."""

from __future__ import annotations

import signal
import threading
import time

import numpy as np

from sim.demo import free_port
from usvd.autopilot import mavlink, mavutil
from usvd.grid import FREE

ATTEMPTS = 2


def points_near_the_start(world, n: int, apart: float = 4.0) -> list[tuple[int, int]]:
    """`n` open-water cells, each the nearest to the last at least `apart` cells from every
    one before (and from the start): short legs, this test is about the pump."""
    clear = world.truth.inflated(world.safety_m + 2.0).cells == FREE
    cells = np.argwhere(clear & (world.chart.cells == FREE))
    chosen = [np.array(world.start)]
    for _ in range(n):
        d = np.min([np.hypot(*(cells - c).T) for c in chosen], axis=0)
        far = np.hypot(*(cells - chosen[-1]).T)
        chosen.append(cells[np.argmin(np.where(d >= apart, far, np.inf))])
    return [(int(r), int(c)) for r, c in chosen[1:]]


def set_param(port: int, name: str, value: float) -> None:
    """PARAM_SET from a ground station on the simulator's second port; wait for the echo."""
    gcs = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=255)
    try:
        assert gcs.wait_heartbeat(timeout=20)
        gcs.mav.param_set_send(1, 1, name.encode(), value, mavlink.MAV_PARAM_TYPE_REAL32)
        echo = gcs.recv_match(
            type="PARAM_VALUE",
            blocking=True,
            timeout=20,
            condition=f"PARAM_VALUE.param_id == '{name}'",
        )
        assert echo is not None and echo.param_value == value
    finally:
        gcs.close()


def test_a_relay_the_autopilot_lacks_fails_the_task_without_a_record_and_the_queue_moves_on(
    make_stack, small_lake
):
    gcs_port = free_port()
    stack = make_stack(
        small_lake,
        speedup=5.0,  # half the other e2e tests': the operator's window (b's hold) is wall time
        mission={"pump_relay": 5, "pump_attempts": ATTEMPTS},
        sim_args=["--listen", f"tcp:127.0.0.1:{gcs_port}"],
    )
    stack.start_sim()
    stack.start_daemon()
    shore = make_stack.shore(stack)

    def pump():
        return (shore.latest_status() or {}).get("pump") or {}

    # start-up: the relay is checked against RELAY_STATUS and found missing (`relay_status`:
    # one came in the last 5 s of wall time; a daemon starved of CPU for longer, as on a loaded
    # machine while the planner loads, has a status with present False before that holds)
    missing = {"relay": 5, "present": False, "on": False, "relay_status": True}
    assert shore.wait(lambda: pump() == missing, 120), shore.latest_status()
    said = (
        "WARNING pump_relay: pump relay 5 is not present on the autopilot (RELAY_STATUS shows "
        "relays: 0): pumping will fail until the autopilot has it (ArduPilot: RELAY6_FUNCTION = 1)"
    )
    assert shore.wait(lambda: said in (stack.workdir / "daemon.log").read_text(), 10)

    a, b = points_near_the_start(small_lake, 2)
    for task_id, cell, extra in (("a", a, {}), ("b", b, {"hold_s": 40.0})):
        lat, lon = stack.cell_latlon(cell)
        assert shore.rpc("sample_add", {"task_id": task_id, "lat": lat, "lon": lon, **extra})["ok"]

    def failed(task_id):
        return [e for e in shore.kinds("task_failed") if e["task_id"] == task_id]

    assert shore.wait(lambda: failed("a"), 300), [e["message"] for e in shore.events][-10:]
    refused = [e for e in shore.kinds("pump_failed") if e["task_id"] == "a"]
    assert len(refused) == ATTEMPTS
    for n, e in enumerate(refused, 1):
        assert e["message"] == (
            f"pump start {n}/{ATTEMPTS}: relay 5 on: MAV_CMD_DO_SET_RELAY: MAV_RESULT_FAILED"
        )
        assert e["data"]["answer"] == "MAV_CMD_DO_SET_RELAY: MAV_RESULT_FAILED"
    assert failed("a")[0]["message"] == (
        f"pump did not start in {ATTEMPTS} attempts: relay 5 on: "
        "MAV_CMD_DO_SET_RELAY: MAV_RESULT_FAILED"
    )
    assert shore.rpc("samples")["samples"] == []  # no pump ran: no record

    # the queue moves on to b; meanwhile the operator gives relay 5 the Relay function
    assert shore.wait(lambda: (shore.latest_status() or {}).get("current_task") == "b", 60)
    set_param(gcs_port, "RELAY6_FUNCTION", 1)
    # (the start-up's "not present" event is heard too when the shore subscribed before it;
    # the status saying present may come a moment before the event does)
    def present_events():
        return [e for e in shore.kinds("pump_relay") if " is present " in e["message"]]

    assert shore.wait(lambda: present_events() and pump().get("present") is True, 30)
    [found] = present_events()
    assert found["severity"] == "info"
    assert (
        found["message"]
        == "pump relay 5 is present on the autopilot (RELAY_STATUS shows relays: 0, 5)"
    )
    assert shore.wait(lambda: shore.kinds("sample_taken"), 300), [
        e["message"] for e in shore.events
    ][-10:]
    [rec] = shore.rpc("samples")["samples"]
    assert (rec["task_id"], rec["status"], rec["confirmed_by"]) == ("b", "ok", "ack+relay_status")
    assert not [e for e in shore.kinds("pump_failed") if e["task_id"] == "b"]
    states = [e["message"] for e in shore.events if e["kind"] == "state"]
    assert "station_keeping -> sampling: held on the point, pump on (ack+relay_status)" in states
    assert shore.wait(lambda: shore.latest_status()["queue_length"] == 0, 30)

    # and it stops like a service with a mission behind it
    t0 = time.monotonic()
    stack.daemon.send_signal(signal.SIGTERM)
    assert stack.daemon.wait(15) == 0
    assert time.monotonic() - t0 <= 5.0  # well inside the unit's TimeoutStopSec=20


class RelayWatch:
    """The autopilot's own RELAY_STATUS, read on a second simulator port by a MAVLink client
    of its own (as a ground station): what the relay really does, whoever controls it."""

    def __init__(self, port: int) -> None:
        self.m = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=254)
        assert self.m.wait_heartbeat(timeout=30), "no heartbeat on the simulator's second port"
        self.m.mav.command_long_send(
            1, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
            mavlink.MAVLINK_MSG_ID_RELAY_STATUS, 100_000, 0, 0, 0, 0, 0,
        )  # fmt: skip
        self.reports: list[tuple[float, bool]] = []  # (monotonic, relay 0 on)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        while not self._stop.is_set():
            msg = self.m.recv_match(type="RELAY_STATUS", blocking=True, timeout=0.2)
            if msg is not None:
                self.reports.append((time.monotonic(), bool(msg.on & 1)))

    def on(self) -> bool | None:
        return self.reports[-1][1] if self.reports else None

    def off_since(self, t0: float) -> float | None:
        """When RELAY_STATUS first showed the relay off after `t0` (monotonic), if it did."""
        return next((t for t, on in self.reports if t >= t0 and not on), None)

    def on_since(self, t0: float) -> float | None:
        """When RELAY_STATUS first showed the relay on after `t0`, if it did."""
        return next((t for t, on in self.reports if t >= t0 and on), None)

    def switch(self, on: bool) -> None:
        """DO_SET_RELAY from this client: someone else switches the pump."""
        self.m.mav.command_long_send(
            1, 1, mavlink.MAV_CMD_DO_SET_RELAY, 0, 0, 1 if on else 0, 0, 0, 0, 0, 0
        )

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)
        self.m.close()


def test_the_pump_relay_is_the_daemons_from_start_to_stop(make_stack, small_lake):
    """kill -9 while pumping: the relay stays on with nobody in control (ArduPilot keeps it),
    until the restarted daemon switches it off within 5 s and samples the task again, once.
    SIGTERM while pumping: off before the daemon exits. Cancel while pumping, and a relay
    someone switched on while the boat keeps station: off, each said as a `pump_off` event."""
    gcs_port = free_port()
    stack = make_stack(
        small_lake,
        mission={"pump_s": 100.0},  # 10 s of wall time at x10: time to kill it pumping
        sim_args=["--listen", f"tcp:127.0.0.1:{gcs_port}"],
    )
    stack.start_sim()
    relay = RelayWatch(gcs_port)
    try:
        stack.start_daemon()
        shore = make_stack.shore(stack)
        assert shore.wait(lambda: shore.latest_status() is not None, 60)
        a, b, c, d = points_near_the_start(small_lake, 4)

        def add(task_id, cell, **extra):
            lat, lon = stack.cell_latlon(cell)
            reply = shore.rpc("sample_add", {"task_id": task_id, "lat": lat, "lon": lon, **extra})
            assert reply["ok"], reply

        def state():
            return (shore.latest_status() or {}).get("mission_state")

        def log() -> str:
            return (stack.workdir / "daemon.log").read_text()

        # --- kill -9 while pumping ------------------------------------------------------------
        add("a", a)
        assert shore.wait(lambda: state() == "sampling" and relay.on(), 240), state()
        stack.daemon.send_signal(signal.SIGKILL)
        assert stack.daemon.wait(10) == -signal.SIGKILL
        killed = time.monotonic()
        time.sleep(2.0)
        assert relay.off_since(killed) is None  # nobody switches it off: the danger
        restarted = time.monotonic()
        stack.start_daemon()
        assert shore.wait(lambda: relay.off_since(restarted) is not None, 20)
        off_after_s = relay.off_since(restarted) - restarted
        print(f"relay off {off_after_s:.2f} s after the restart")
        assert off_after_s <= 5.0
        assert shore.wait(lambda: "pump_off: start-up: pump relay 0 off (ack+relay_status)"
                          in log(), 10)  # fmt: skip
        assert shore.wait(lambda: [e for e in shore.kinds("sample_taken")
                                   if e["task_id"] == "a"], 240)  # fmt: skip
        by_task = [(r["task_id"], r["status"]) for r in shore.rpc("samples")["samples"]]
        assert by_task == [("a", "interrupted"), ("a", "ok")]  # sampled again, once
        assert relay.on() is False

        # --- cancel while pumping -------------------------------------------------------------
        add("b", b)
        assert shore.wait(lambda: state() == "sampling" and relay.on(), 240), state()
        cancelled = time.monotonic()
        assert shore.rpc("sample_cancel", {"task_id": "b"})["ok"]
        assert shore.wait(lambda: relay.off_since(cancelled) is not None, 5)
        assert shore.wait(lambda: [e for e in shore.kinds("pump_off")
                                   if "task b cancelled" in e["message"]], 5)  # fmt: skip

        # --- someone switches the relay on while the boat keeps station -----------------------
        add("c", c, hold_s=200.0)
        assert shore.wait(lambda: state() == "station_keeping", 240), state()
        switched = time.monotonic()
        relay.switch(True)
        assert shore.wait(lambda: relay.on_since(switched) is not None, 5)
        on = relay.on_since(switched)
        assert shore.wait(lambda: relay.off_since(on) is not None, 5)

        def said_at_station():  # the event follows RELAY_STATUS showing it off
            return [e for e in shore.kinds("pump_off") if "station_keeping" in e["message"]]

        assert shore.wait(said_at_station, 5), [e["message"] for e in shore.kinds("pump_off")]
        [said] = said_at_station()
        assert said["message"] == (
            "RELAY_STATUS shows the pump on in station_keeping: pump relay 0 off (ack+relay_status)"
        )
        assert shore.rpc("sample_cancel", {"task_id": "c"})["ok"]

        # --- SIGTERM while pumping -------------------------------------------------------------
        add("d", d)
        assert shore.wait(lambda: state() == "sampling" and relay.on(), 240), state()
        stopped = time.monotonic()
        stack.daemon.send_signal(signal.SIGTERM)
        assert stack.daemon.wait(15) == 0
        exited = time.monotonic()
        assert exited - stopped <= 2.0
        assert "pump_off: shutdown: pump relay 0 off (ack+relay_status)" in log()
        off = relay.off_since(stopped)
        assert off is not None and off <= exited + 0.1, (off, exited)
        time.sleep(1.0)
        assert relay.on() is False
    finally:
        relay.close()
