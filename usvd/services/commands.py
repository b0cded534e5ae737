"""The autopilot commands the mission may ask for, awaited off the tick.

One command sequence (an "action") runs at a time; the mission steps only when none runs and
after a refused one's back-off (`waiting`). A refused or timed-out command is said as a
`command_refused` event and tried again later by the behaviour that asked; so is an action
that failed otherwise (a store write on a full disk, a bug), logged with its traceback.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from collections.abc import Callable, Coroutine

from usvd.autopilot import AutopilotLink, CommandError
from usvd.geo import LocalFrame
from usvd.pump import PumpFailed

log = logging.getLogger("usvd")


class AutopilotCommands:
    """Modes, arming, targets and the relay, for the behaviours and the failsafes."""

    def __init__(
        self,
        link: AutopilotLink,
        frame: LocalFrame,
        cruise_speed_m_s: float,
        event: Callable[..., None],
    ) -> None:
        self.link, self.frame, self.event = link, frame, event
        self.default_speed_m_s = self.cruise_speed_m_s = cruise_speed_m_s
        self.action: asyncio.Task | None = None
        self._failures = 0
        self.retry_at = 0.0  # time.monotonic() before which no new action starts
        self.mode_on_link: str | None = None  # a failsafe's mode, sent when the link is back

    def run(self, coro: Coroutine, what: str) -> None:
        """Start `coro` as the current action; `what` names it in a refusal."""

        async def wrapped():
            try:
                await coro
                self._failures = 0
            except (CommandError, PumpFailed) as exc:
                self._refused(f"{what}: {exc}", "warning")
            except (TimeoutError, asyncio.TimeoutError):
                self.retry_at = time.monotonic() + 2.0
                self.event("command_refused", f"{what}: timed out", severity="warning")
            except Exception as exc:  # noqa: BLE001 - e.g. the store's disk full: not the loop's
                log.exception("%s failed", what)
                self._refused(f"{what}: {type(exc).__name__}: {exc}", "error")

        self.action = asyncio.ensure_future(wrapped())

    def _refused(self, message: str, severity: str) -> None:
        """Said, and no new action for a while: 2 s more for each failure in a row, 10 s at
        most."""
        self._failures += 1
        self.retry_at = time.monotonic() + min(2.0 * self._failures, 10.0)
        self.event("command_refused", message, severity=severity)

    @property
    def waiting(self) -> bool:
        """An action runs, or a refused one's back-off has not run out."""
        busy = self.action is not None and not self.action.done()
        return busy or time.monotonic() < self.retry_at

    def retry_in(self, seconds: float) -> None:
        self.retry_at = time.monotonic() + seconds

    @property
    def armed(self) -> bool:
        return self.link.armed

    @property
    def mode_now(self) -> str | None:
        """The mode the autopilot's heartbeats show."""
        return self.link.mode

    @property
    def driving(self) -> bool:
        """Armed in GUIDED: targets are followed."""
        return self.link.armed and self.link.mode == "GUIDED"

    def speed_for(self, speed_m_s: float | None) -> None:
        """The cruise speed `prepare` asks for from now on: a task's (its campaign's), or the
        configured one (None)."""
        self.cruise_speed_m_s = speed_m_s or self.default_speed_m_s

    async def prepare(self) -> None:
        """GUIDED, armed, cruise speed: ready to drive."""
        if self.link.mode != "GUIDED":
            await self.link.set_mode("GUIDED")
        if not self.link.armed:
            await self.link.wait_ekf_position(timeout=60.0)
            await self.link.arm()
        with contextlib.suppress(CommandError):
            await self.link.set_speed(self.cruise_speed_m_s)

    def park(self) -> None:
        """HOLD and disarm (home: the motors off until the boat is set off again)."""

        async def park():
            await self.link.set_mode("HOLD")
            await self.link.arm(False)

        self.run(park(), "hold and disarm at home")

    def drive_ready(self, what: str) -> None:
        self.run(self.prepare(), what)

    def mode(self, mode: str, what: str) -> None:
        self.run(self.link.set_mode(mode), what)

    def relay_off(self, relay: int, what: str) -> None:
        self.run(self.link.set_relay(relay, False), what)

    def goto(self, xy: tuple[float, float]) -> None:
        """Drive to `xy` (local metres); the boat's own position stops it there."""
        self.link.goto(*self.frame.to_geodetic(*xy))

    def drive_on_heading(self, speed_m_s: float, heading_rad: float) -> None:
        """Drive at `speed_m_s` (negative: astern) keeping the heading, for a few seconds."""
        self.link.drive_on_heading(speed_m_s, heading_rad)

    def failsafe_mode(self, mode: str) -> None:
        """Switch the autopilot to `mode` now, or as soon as the link is back."""
        if self.link.connected:
            self.mode(mode, f"failsafe {mode}")
        else:
            self.mode_on_link = mode

    def link_back(self) -> None:
        """Send the failsafe mode that waited for the link."""
        if self.mode_on_link is not None:
            mode, self.mode_on_link = self.mode_on_link, None
            self.mode(mode, f"failsafe {mode}")

    def cancel(self) -> None:
        if self.action is not None and not self.action.done():
            self.action.cancel()
