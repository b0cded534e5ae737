"""`usvd run` starts and stops like a service: while it waits for something (the planner's
compiled code, the autopilot at its URL, the autopilot's EKF, an older claim on its vessel id)
it says so at least every 5 s, and SIGTERM ends it within 2 s whatever it is waiting for. Real
processes: the daemon, and the simulator or another boat where one is needed."""

from __future__ import annotations

import re
import signal
import subprocess
import sys
import time
from datetime import datetime

import pytest

from sim.demo import free_port
from tests.test_claim import holder_of, second_daemon

STOP_WITHIN_S = 2.0
SAID_EVERY_S = 5.0


def log_lines(stack, part: str) -> list[tuple[float, str]]:
    """The daemon's log lines containing `part`, with their time stamps (UNIX seconds)."""
    path = stack.workdir / "daemon.log"
    text = path.read_text(errors="replace") if path.exists() else ""
    out = []
    for line in text.splitlines():
        if part in line:
            stamp = datetime.strptime(line[:23], "%Y-%m-%d %H:%M:%S,%f")
            out.append((stamp.timestamp(), line))
    return out


def wait_lines(stack, part: str, n: int, timeout_s: float) -> list[tuple[float, str]]:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        lines = log_lines(stack, part)
        if len(lines) >= n:
            return lines
        assert stack.daemon.poll() is None, "the daemon exited"
        time.sleep(0.2)
    raise AssertionError(f"fewer than {n} log lines with {part!r} in {timeout_s} s")


def said_every(lines: list[tuple[float, str]]) -> float:
    return max(b[0] - a[0] for a, b in zip(lines, lines[1:], strict=False))


def stop_time(proc) -> float:
    """SIGTERM `proc`; seconds until it exited (code 0 asserted)."""
    t0 = time.monotonic()
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(15) == 0
    return time.monotonic() - t0


def test_with_no_autopilot_it_says_it_waits_for_the_url_and_stops_on_sigterm(
    make_stack, small_lake
):
    stack = make_stack(small_lake)
    port = free_port()  # nothing listens here
    stack.start_daemon(mavlink_port=port)
    waiting = f"the autopilot at tcp:127.0.0.1:{port} (no HEARTBEAT)"
    lines = wait_lines(stack, f"waiting for {waiting}", 3, timeout_s=120)
    assert said_every(lines) <= SAID_EVERY_S, lines
    shore = make_stack.shore(stack)
    assert shore.wait(lambda: (shore.latest_status() or {}).get("waiting_for") == waiting, 30)
    assert shore.latest_status()["links"]["autopilot"] is False
    assert stop_time(stack.daemon) <= STOP_WITHIN_S


def test_with_an_autopilot_whose_ekf_never_uses_gps_it_says_so_and_stops_on_sigterm(
    make_stack, small_lake
):
    # simulated time at twice the wall clock: 10 s to a GPS fix, an EKF that never uses it
    stack = make_stack(small_lake, speedup=2.0, sim_args=["--ekf-after", "1000000"])
    stack.start_sim()
    stack.start_daemon()
    shore = make_stack.shore(stack)
    assert shore.wait(lambda: shore.latest_status() is not None, 120)
    # a task waits too: its start is awaiting the EKF (inside an autopilot command sequence)
    lat, lon = stack.cell_latlon(small_lake.start)
    assert shore.rpc("sample_add", {"task_id": "t0", "lat": lat, "lon": lon})["ok"]
    lines = wait_lines(stack, "waiting for the autopilot's EKF to use GPS", 4, timeout_s=60)
    assert said_every(lines) <= SAID_EVERY_S, (lines, shore.latest_status()["loop"])
    assert "GPS fix type 3" in lines[-1][1]  # the receiver has a fix; the EKF does not use it
    assert log_lines(stack, "autopilot heartbeat back")[0][0] <= lines[0][0]
    status = shore.latest_status()
    assert status["waiting_for"].startswith("the autopilot's EKF") and status["queue_length"] == 1
    assert stop_time(stack.daemon) <= STOP_WITHIN_S


def test_sigterm_while_the_planner_code_compiles_stops_it_at_once(make_stack, small_lake, tmp_path):
    stack = make_stack(small_lake)
    # an empty numba cache: the first start compiles for tens of seconds
    stack.start_daemon(mavlink_port=free_port(), env={"NUMBA_CACHE_DIR": str(tmp_path / "nb")})
    wait_lines(stack, "waiting for the planner's compiled code to load", 1, timeout_s=120)
    assert stop_time(stack.daemon) <= STOP_WITHIN_S
    assert not log_lines(stack, "planner loaded")  # it was stopped while compiling


def test_sigterm_while_an_older_claim_holds_the_vessel_id_stops_it_at_once(tmp_path):
    with holder_of(tmp_path) as (holder, port):
        # the default lease: it would wait 12 s for the holder to go before refusing
        cfg = second_daemon(tmp_path, port)
        log = tmp_path / "second.log"
        with log.open("w") as out:
            proc = subprocess.Popen(
                [sys.executable, "-m", "usvd.cli", "run", "--config", str(cfg)],
                stdout=out,
                stderr=subprocess.STDOUT,
            )
            end = time.monotonic() + 120
            while "waiting for it to go" not in log.read_text() and time.monotonic() < end:
                time.sleep(0.1)
            assert "waiting for it to go" in log.read_text()
            assert stop_time(proc) <= STOP_WITHIN_S
        assert "already claimed" not in log.read_text()  # stopped, not refused
        assert holder.proc.poll() is None


def test_a_boat_whose_gps_puts_it_off_the_chart_is_told_how_far_and_which_keys(
    make_stack, small_lake
):
    # the simulator's lake lies at 47.0, 8.0 (as `usvd sim --world lake:100:7`), the daemon's
    # datum is ArduPilot SITL's home (its default): the GPS puts the boat 16 557 km away
    # the first fix 40 s (wall) after the start, when the shore listens: the event is said then
    args = ["--home=47.0,8.0", "--gps-fix-after", "400", "--ekf-after", "440"]
    stack = make_stack(small_lake, sim_args=args)
    stack.start_sim()
    stack.start_daemon()
    shore = make_stack.shore(stack)
    assert shore.wait(lambda: shore.latest_status() is not None, 60)
    assert not shore.kinds("off_chart"), "the GPS fix came before the shore listened"
    assert shore.wait(lambda: shore.kinds("off_chart"), 120), shore.latest_status()
    (event,) = shore.kinds("off_chart")
    assert event["severity"] == "error" and event["data"]["distance_m"] == pytest.approx(
        16_556_700, rel=1e-3
    )
    assert event["data"]["keys"] == ["chart.datum_lat", "chart.datum_lon", "chart.file"]
    said = "a GPS position on the chart: the GPS puts the boat at 47.0"
    assert shore.wait(lambda: shore.latest_status()["waiting_for"].startswith(said), 10)
    waiting = shore.latest_status()["waiting_for"]
    assert re.search(r", 1655\d\.\d km off the chart \(.*chart\.npy, datum -35\.363261,", waiting)
    assert waiting.endswith("; set chart.datum_lat/lon or chart.file for this water")
    lines = wait_lines(stack, "waiting for a GPS position on the chart", 2, timeout_s=30)
    assert said_every(lines) <= SAID_EVERY_S
    assert not log_lines(stack, "waiting for a settled pose estimate")
