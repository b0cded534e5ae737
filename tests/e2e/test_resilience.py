"""The daemon survives what a boat meets: `kill -9` and restart, the autopilot link cut and
restored, and systemd's notify protocol around start and SIGTERM."""

from __future__ import annotations

import os
import signal
import socket
import time

import pytest

from tests.e2e.conftest import add_points
from tests.e2e.tcp_proxy import TcpProxy


def state(shore):
    return (shore.latest_status() or {}).get("mission_state")


def test_kill_9_mid_mission_then_restart_resumes_the_queue_nothing_lost_or_doubled(
    make_stack, small_lake
):
    stack = make_stack(small_lake)
    stack.start_sim()
    stack.start_daemon()
    shore = make_stack.shore(stack)
    assert shore.wait(lambda: shore.latest_status() is not None, 60)
    ids = add_points(stack, shore, small_lake, 3, seed=5)
    # first point sampled, boat on its way to the second
    assert shore.wait(lambda: len(shore.kinds("sample_taken")) == 1, 120)
    assert shore.wait(lambda: state(shore) == "transit", 30)
    stack.daemon.send_signal(signal.SIGKILL)
    assert stack.daemon.wait(10) == -signal.SIGKILL

    n_status = len(shore.status)
    stack.start_daemon()  # same state directory, same autopilot
    assert shore.wait(lambda: len(shore.status) > n_status, 60), "restarted daemon not heard"
    assert shore.wait(lambda: shore.latest_status()["queue_length"] == 0, 180)
    samples = shore.rpc("samples")["samples"]
    ok = [s for s in samples if s["status"] == "ok"]
    assert sorted(s["task_id"] for s in ok) == ids  # every task sampled exactly once
    assert len({s["sample_id"] for s in samples}) == len(samples)


@pytest.mark.faults
def test_autopilot_link_cut_pauses_and_restored_resumes(make_stack, small_lake):
    stack = make_stack(small_lake)
    sim_port = stack.start_sim()
    proxy = TcpProxy(sim_port)
    try:
        stack.start_daemon(mavlink_port=proxy.port)
        shore = make_stack.shore(stack)
        assert shore.wait(lambda: shore.latest_status() is not None, 60)
        add_points(stack, shore, small_lake, 1, seed=7)
        assert shore.wait(lambda: state(shore) == "transit", 60)

        proxy.cut()
        assert shore.wait(lambda: state(shore) == "paused", 20)
        st = shore.latest_status()
        assert st["links"]["autopilot"] is False and st["resume_to"] == "transit"
        lost = [e for e in shore.events if e["kind"] == "autopilot_link"]
        assert lost and "lost" in lost[-1]["message"]
        time.sleep(2.0)
        assert state(shore) == "paused"  # stays paused while the link is down

        proxy.restore()
        assert shore.wait(lambda: state(shore) in ("planning", "transit", "station_keeping"), 30)
        assert shore.latest_status()["links"]["autopilot"] is True
        back = [e for e in shore.events if e["kind"] == "autopilot_link"]
        assert "back" in back[-1]["message"]
        states = [e["data"]["state"] for e in shore.events if e["kind"] == "state"]
        assert "paused" in states
        assert shore.wait(lambda: len(shore.kinds("sample_taken")) == 1, 120)
    finally:
        proxy.close()


def test_systemd_notifications_ready_watchdog_stopping(make_stack, small_lake, tmp_path):
    path = tmp_path / "notify.sock"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(str(path))
    sock.settimeout(1.0)
    stack = make_stack(small_lake)
    try:
        stack.start_sim()
        stack.start_daemon(env={"NOTIFY_SOCKET": str(path), "WATCHDOG_USEC": "5000000"})
        got: list[str] = []

        def receive_until(word: str, timeout_s: float) -> bool:
            end = time.monotonic() + timeout_s
            while time.monotonic() < end:
                try:
                    got.extend(sock.recv(4096).decode().splitlines())
                except TimeoutError:
                    continue
                if word in got:
                    return True
            return False

        assert receive_until("READY=1", 60), got
        n = got.count("WATCHDOG=1")
        assert receive_until("WATCHDOG=1", 5) and got.count("WATCHDOG=1") > n
        stack.daemon.send_signal(signal.SIGTERM)
        assert receive_until("STOPPING=1", 15), got
        assert stack.daemon.wait(15) == 0
        assert got.index("READY=1") < got.index("STOPPING=1")
    finally:
        sock.close()
        os.unlink(path)
