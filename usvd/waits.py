"""What the daemon is waiting for, said while it waits: in the log every few seconds, in the
status message and in systemd's STATUS=.

Bringing a boat up is a chain of waits on things outside the daemon: the planner's compiled
code, the autopilot at the configured URL, its EKF using GPS, then (for a task) a settled pose
and arming. Each may take long or never end (no autopilot on that port, no GPS); a daemon that
waits silently looks hung. `blocker` names the first wait in that chain from plain values;
`WaitLog` logs it when it begins, every `REPEAT_S` while it lasts, and when it ends.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

REPEAT_S = 4.0  # said again on this beat: at least every 5 s, with a late loop tick to spare


@dataclass(frozen=True)
class Wait:
    """One thing waited for: `key` names the step, `text` what is awaited (may change while
    the step lasts, e.g. new flags), `done` is said when it ends."""

    key: str
    text: str
    done: str


PLANNER = Wait("planner", "the planner's compiled code to load", "planner loaded")


@dataclass(frozen=True)
class OffChart:
    """The autopilot's GPS puts the boat `distance_m` off the chart (at `lat`, `lon`): the
    chart (`chart`: its file, or open water) and its `datum` belong to another place."""

    distance_m: float
    lat: float
    lon: float
    chart: str
    datum: tuple[float, float]

    @property
    def text(self) -> str:
        d = self.distance_m
        far = f"{d / 1000:.1f} km" if d >= 1000 else f"{d:.0f} m"
        return (
            f"a GPS position on the chart: the GPS puts the boat at {self.lat:.6f}, "
            f"{self.lon:.6f}, {far} off the chart ({self.chart}, datum {self.datum[0]:.6f}, "
            f"{self.datum[1]:.6f}); set chart.datum_lat/lon or chart.file for this water"
        )


def blocker(
    *,
    url: str,
    connected: bool,
    ekf_ok: bool,
    ekf_flags: int | None,
    gps_fix: int | None,
    task_id: str | None,
    pose_ok: bool,
    armed: bool,
    arm_text: str | None,
    off_chart: OffChart | None = None,
) -> Wait | None:
    """The first thing in the start-up chain that is not there yet, or None.

    `task_id`: a task waiting to start (None when there is none, or one is under way);
    `arm_text`: the autopilot's latest word on arming (a refusal's STATUSTEXT);
    `off_chart`: the GPS puts the boat off the chart (no pose there will ever do).
    """
    if not connected:
        return Wait("autopilot", f"the autopilot at {url} (no HEARTBEAT)", "autopilot answered")
    if off_chart is not None:
        return Wait("off_chart", off_chart.text, "GPS position on the chart")
    if not ekf_ok:
        if ekf_flags is None:
            seen = "no EKF_STATUS_REPORT yet"
        else:
            seen = f"EKF_STATUS_REPORT flags {ekf_flags:#06x}"
        fix = "no GPS_RAW_INT yet" if gps_fix is None else f"GPS fix type {gps_fix}"
        return Wait("ekf", f"the autopilot's EKF to use GPS ({seen}, {fix})", "EKF uses GPS")
    if task_id is None:
        return None
    if not pose_ok:
        return Wait("pose", f"a settled pose estimate to start task {task_id}", "pose settled")
    if not armed:
        why = f": {arm_text}" if arm_text else ""
        return Wait("arming", f"the autopilot to arm for task {task_id}{why}", "armed")
    return None


class WaitLog:
    """Logs the current wait: when it begins, every `repeat_s` while it lasts, when it ends.

    `on_change(text)` is called when the step changes (None: nothing awaited any more).
    """

    def __init__(
        self,
        logger: logging.Logger,
        clock: Callable[[], float] = time.monotonic,
        repeat_s: float = REPEAT_S,
        on_change: Callable[[str | None], None] | None = None,
    ) -> None:
        self.log, self.clock, self.repeat_s = logger, clock, repeat_s
        self.on_change = on_change
        self.current: Wait | None = None
        self.since = 0.0
        self._next = 0.0

    @property
    def text(self) -> str | None:
        return None if self.current is None else self.current.text

    def update(self, wait: Wait | None) -> None:
        """The wait now (None: none); logs as described above."""
        now = self.clock()
        before, self.current = self.current, wait
        if _key(wait) != _key(before):
            if before is not None:
                self.log.info("%s after %.0f s", before.done, now - self.since)
            self.since, self._next = now, now
            if self.on_change is not None:
                self.on_change(self.text)
        if wait is not None and now >= self._next:
            self.log.info("waiting for %s (%.0f s)", wait.text, now - self.since)
            while self._next <= now:  # on the beat from its start: late ticks do not add up
                self._next += self.repeat_s


def _key(wait: Wait | None) -> str | None:
    return None if wait is None else wait.key


def in_daemon_thread(fn: Callable[[], object]) -> asyncio.Future:
    """Run `fn()` in a daemon thread; its result as a future of the running loop.

    For work the daemon may walk away from: a worker of an executor is joined when the
    process exits, so a SIGTERM during a long first compile would wait for it to end.
    """
    loop = asyncio.get_running_loop()
    fut = loop.create_future()

    def settle(method, value) -> None:
        if not fut.done():
            method(value)

    def run() -> None:
        try:
            result = fn()
        except BaseException as exc:  # handed to the awaiting side
            outcome = (fut.set_exception, exc)
        else:
            outcome = (fut.set_result, result)
        with contextlib.suppress(RuntimeError):  # the loop closed meanwhile
            loop.call_soon_threadsafe(settle, *outcome)

    threading.Thread(target=run, name=f"usvd-{getattr(fn, '__name__', 'job')}", daemon=True).start()
    return fut
