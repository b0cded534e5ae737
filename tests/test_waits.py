"""What the daemon waits for is named in order (autopilot, EKF, pose, arming) and said when it
begins, every 5 s while it lasts, and when it ends. The whole daemon doing so, and stopping on
SIGTERM in each of those waits, is tested over real processes in tests/e2e/test_service.py."""

from __future__ import annotations

import asyncio
import dataclasses
import logging
import threading

import pytest

from usvd.waits import OffChart, WaitLog, blocker, in_daemon_thread

URL = "tcp:127.0.0.1:5760"
UP = dict(url=URL, connected=True, ekf_ok=True, ekf_flags=0x3FF, gps_fix=3,
          task_id=None, pose_ok=True, armed=False, arm_text=None)  # fmt: skip


def test_the_first_missing_step_is_named():
    assert blocker(**UP | {"connected": False}).text == f"the autopilot at {URL} (no HEARTBEAT)"
    ekf = blocker(**UP | {"ekf_ok": False, "ekf_flags": 0x0400, "gps_fix": 1})
    assert (ekf.key, ekf.text) == (
        "ekf", "the autopilot's EKF to use GPS (EKF_STATUS_REPORT flags 0x0400, GPS fix type 1)"
    )  # fmt: skip
    first = blocker(**UP | {"ekf_ok": False, "ekf_flags": None, "gps_fix": None})
    assert "no EKF_STATUS_REPORT yet, no GPS_RAW_INT yet" in first.text
    assert blocker(**UP) is None  # disarmed, but no task wants it armed
    task = UP | {"task_id": "t7"}
    assert blocker(**task | {"pose_ok": False}).key == "pose"
    arming = blocker(**task | {"arm_text": "PreArm: GPS 1: Bad fix"})
    assert arming.text == "the autopilot to arm for task t7: PreArm: GPS 1: Bad fix"
    assert blocker(**task | {"armed": True}) is None


def test_a_gps_fix_off_the_chart_is_named_with_its_distance_and_the_keys_to_fix():
    off = OffChart(16_556_712.0, 47.0011, 8.0016, "open water", (-35.363261, 149.16523))
    wait = blocker(**UP | {"ekf_ok": False, "task_id": "t1", "pose_ok": False, "off_chart": off})
    assert (wait.key, wait.text) == ("off_chart", (
        "a GPS position on the chart: the GPS puts the boat at 47.001100, 8.001600, 16556.7 km "
        "off the chart (open water, datum -35.363261, 149.165230); set chart.datum_lat/lon or "
        "chart.file for this water"
    ))  # fmt: skip
    assert "320 m off the chart" in dataclasses.replace(off, distance_m=320.4).text
    assert blocker(**UP | {"connected": False, "off_chart": off}).key == "autopilot"


def test_a_wait_is_logged_when_it_begins_every_4_s_and_when_it_ends(caplog):
    now = [0.0]
    changes = []
    w = WaitLog(logging.getLogger("test.waits"), clock=lambda: now[0], on_change=changes.append)
    link = blocker(**UP | {"connected": False})
    with caplog.at_level(logging.INFO, "test.waits"):
        for _ in range(25):  # 12 s, polled twice a second
            w.update(link)
            now[0] += 0.5
        ekf = blocker(**UP | {"ekf_ok": False, "ekf_flags": 0, "gps_fix": 0})
        w.update(ekf)
        w.update(ekf)
        w.update(None)
    lines = [r.getMessage() for r in caplog.records]
    assert lines == [
        f"waiting for the autopilot at {URL} (no HEARTBEAT) (0 s)",
        f"waiting for the autopilot at {URL} (no HEARTBEAT) (4 s)",
        f"waiting for the autopilot at {URL} (no HEARTBEAT) (8 s)",
        f"waiting for the autopilot at {URL} (no HEARTBEAT) (12 s)",
        "autopilot answered after 12 s",
        "waiting for the autopilot's EKF to use GPS (EKF_STATUS_REPORT flags 0x0000, "
        "GPS fix type 0) (0 s)",
        "EKF uses GPS after 0 s",
    ]
    assert changes == [link.text, ekf.text, None]
    assert w.text is None


def test_work_in_a_daemon_thread_hands_back_its_result_or_error():
    async def main():
        assert await in_daemon_thread(lambda: 42) == 42
        with pytest.raises(ZeroDivisionError):
            await in_daemon_thread(lambda: 1 / 0)
        release = threading.Event()
        job = in_daemon_thread(release.wait)
        await asyncio.sleep(0.05)
        assert not job.done()  # the loop goes on meanwhile; the thread never blocks exit
        [t] = [t for t in threading.enumerate() if t.name == "usvd-wait"]
        assert t.daemon
        release.set()
        assert await job is True

    asyncio.run(main())


def test_late_polls_do_not_push_the_beat_back(caplog):
    """Said at the first poll on or after 4, 8, 12 s from the start, however late polls come."""
    now = [0.0]
    w = WaitLog(logging.getLogger("test.waits"), clock=lambda: now[0])
    said = []
    with caplog.at_level(logging.INFO, "test.waits"):
        for _ in range(12):  # polled every 1.3 s (a loaded machine)
            n = len(caplog.records)
            w.update(blocker(**UP | {"connected": False}))
            if len(caplog.records) > n:
                said.append(round(now[0], 1))
            now[0] += 1.3
    assert said == [0.0, 5.2, 9.1, 13.0]
