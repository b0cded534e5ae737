"""The sampling pump: switched with MAV_CMD_DO_SET_RELAY and confirmed, never assumed.

A pump counts as on only when the autopilot has accepted the command (COMMAND_ACK ACCEPTED)
and, where the autopilot streams RELAY_STATUS (ArduPilot 4.5+: `present` and `on` bitmasks,
bit i for relay instance i), a RELAY_STATUS received after the ACK shows the relay on. An
autopilot that sends no RELAY_STATUS is confirmed by its ACK alone, and the record says so.

ArduPilot answers DO_SET_RELAY with FAILED for a relay whose RELAYn_FUNCTION is not Relay
(n = instance + 1); RELAY_STATUS `present` shows the relays that have a function at all. So the
daemon can tell, once the first RELAY_STATUS is in, whether the configured relay exists, and
says so (`check`), while the authority on a start is the autopilot's answer to the command.

The relay is the daemon's from start to stop, because ArduPilot keeps a relay as it was last
set, whoever set it and whether or not they are still there: `switch_off` at start-up (before
anything else commands the autopilot: a previous run may have died pumping) and at shutdown,
and `enforce_off` every tick, which switches it off whenever RELAY_STATUS shows it on while the
mission does not want it (cancel, abort, rtl, a failsafe, leaving the station in any state).
Each switch-off is said as a `pump_off` event.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass

from usvd.autopilot import AutopilotLink, CommandError
from usvd.messages import PumpStatus

CONFIRM_TIMEOUT_S = 3.0  # after the ACK, RELAY_STATUS must show the relay switched within this
STREAM_STALE_S = 5.0  # no RELAY_STATUS for this long: the autopilot does not stream it (now)
NO_STATUS_AFTER_S = 10.0  # link up this long without one: say the pump is confirmed by ACK only
OFF_RETRY_S = 2.0  # RELAY_STATUS still shows the relay on this long after a switch-off: again


class PumpFailed(RuntimeError):
    """The pump did not switch; the message is the autopilot's answer (a refusal, no ACK, or
    a RELAY_STATUS that does not show the relay switched)."""

    def __init__(self, relay: int, on: bool, answer: str, refused: bool = False) -> None:
        super().__init__(f"relay {relay} {'on' if on else 'off'}: {answer}")
        self.relay, self.on, self.answer = relay, on, answer
        self.refused = refused  # the autopilot answered no: the relay did not switch


@dataclass(frozen=True)
class RelayReport:
    """The latest RELAY_STATUS: bitmasks by relay instance, and when it arrived (monotonic)."""

    present: int
    on: int
    at: float


def relay_list(mask: int) -> str:
    """'0, 2' for 0b101; 'none' for 0."""
    return ", ".join(str(i) for i in range(16) if mask >> i & 1) or "none"


class Pump:
    """The pump on relay `relay` of the autopilot behind `link`; call from the link's loop."""

    def __init__(
        self,
        link: AutopilotLink,
        relay: int,
        clock: Callable[[], float] = time.monotonic,
        confirm_timeout_s: float = CONFIRM_TIMEOUT_S,
    ) -> None:
        self.link, self.relay, self.clock = link, relay, clock
        self.confirm_timeout_s = confirm_timeout_s
        self.latest: RelayReport | None = None
        self._count = 0  # RELAY_STATUS messages seen
        self._news = asyncio.Event()
        self._up_since: float | None = None
        self._said: tuple | None = None  # what `check` last reported
        self._off_since = -math.inf  # when `enforce_off` last switched it off
        self._off_job: asyncio.Task | None = None
        self.event: Callable[..., None] = _log_event  # telemetry's, once the daemon wires it
        link.subscribe(self._on_message)

    def _on_message(self, msg) -> None:
        if msg.get_type() != "RELAY_STATUS" or not self.link.clocks.is_autopilot(msg):
            return  # the autopilot's relays, not another component's
        self.latest = RelayReport(int(msg.present), int(msg.on), self.clock())
        self._count += 1
        news, self._news = self._news, asyncio.Event()
        news.set()

    # --- what is known ------------------------------------------------------------------------
    @property
    def streams(self) -> bool:
        """The autopilot streams RELAY_STATUS (one arrived within STREAM_STALE_S)."""
        return self.latest is not None and self.clock() - self.latest.at <= STREAM_STALE_S

    @property
    def present(self) -> bool | None:
        """RELAY_STATUS shows the relay configured (None: no RELAY_STATUS yet)."""
        return None if self.latest is None else bool(self.latest.present >> self.relay & 1)

    @property
    def is_on(self) -> bool | None:
        return None if self.latest is None else bool(self.latest.on >> self.relay & 1)

    def status(self) -> PumpStatus:
        return PumpStatus(
            relay=self.relay, present=self.present, on=self.is_on, relay_status=self.streams
        )

    def check(self, connected: bool) -> tuple[bool, str] | None:
        """Something new to say about the relay, as (fine, text), else None: whether it exists,
        once RELAY_STATUS comes (and again when that changes); that starts are confirmed by
        the ACK only, when none comes within NO_STATUS_AFTER_S of the link being up."""
        if not connected:
            self._up_since = None
            return None
        now = self.clock()
        if self._up_since is None:
            self._up_since = now
        r = self.relay
        if self.latest is not None:
            present = self.present
            if self._said == ("present", present):
                return None
            self._said = ("present", present)
            shown = f"RELAY_STATUS shows relays: {relay_list(self.latest.present)}"
            if present:
                return True, f"pump relay {r} is present on the autopilot ({shown})"
            return False, (
                f"pump relay {r} is not present on the autopilot ({shown}): pumping will fail "
                f"until the autopilot has it (ArduPilot: RELAY{r + 1}_FUNCTION = 1) or "
                "mission.pump_relay names one it has"
            )
        if self._said is None and now - self._up_since >= NO_STATUS_AFTER_S:
            self._said = ("no status",)
            return True, (
                f"the autopilot sends no RELAY_STATUS: pump relay {r} cannot be checked, "
                "a pump start is confirmed by its COMMAND_ACK only"
            )
        return None

    # --- switching ----------------------------------------------------------------------------
    async def switch(self, on: bool) -> str:
        """Switch the relay; return how it was confirmed ("ack+relay_status" or "ack").

        Raises PumpFailed naming the autopilot's answer when it refuses or does not answer,
        or when its RELAY_STATUS does not show the relay switched within the timeout.
        """
        return await self._switch(on, self.confirm_timeout_s, wait_for_stream=False)

    async def _switch(self, on: bool, timeout_s: float, wait_for_stream: bool) -> str:
        """`switch`; with `wait_for_stream`, a RELAY_STATUS is waited for (up to `timeout_s`)
        even when none has come yet (the link just came up)."""
        try:
            await self.link.set_relay(self.relay, on)
        except CommandError as exc:
            refused = exc.result != "no COMMAND_ACK"
            raise PumpFailed(self.relay, on, str(exc), refused) from None
        if not (self.streams or wait_for_stream):
            return "ack"
        seen = self._count  # only a RELAY_STATUS that arrives after the ACK counts
        deadline = self.clock() + timeout_s
        while (left := deadline - self.clock()) > 0:
            news = self._news
            with contextlib.suppress(asyncio.TimeoutError):
                await asyncio.wait_for(news.wait(), left)
            if self._count > seen and self.is_on == on:
                return "ack+relay_status"
        if self._count == seen and wait_for_stream and not self.streams:
            return "ack"  # no RELAY_STATUS at all: the ACK is all there is
        shown = (
            "no RELAY_STATUS came"
            if self._count == seen
            else f"RELAY_STATUS shows it {'on' if self.is_on else 'off'}"
        )
        raise PumpFailed(self.relay, on, f"accepted, but {shown} {timeout_s:g} s after the ACK")

    # --- the relay is ours from start to stop ---------------------------------------------------
    async def switch_off(self, why: str, timeout_s: float) -> str | None:
        """Switch the relay off and say so (`pump_off` event), waiting up to `timeout_s` for a
        RELAY_STATUS to confirm it; how it was confirmed, or None when it could not be (the
        reason is in the event). For start-up and shutdown, when nothing may be left running."""
        try:
            how = await self._switch(False, timeout_s, wait_for_stream=True)
        except PumpFailed as exc:
            severity = "info" if exc.refused and self.present is False else "warning"
            self.event("pump_off", f"{why}: pump relay off failed: {exc}", severity=severity,
                       relay=self.relay, answer=exc.answer)  # fmt: skip
            return None
        self.event("pump_off", f"{why}: pump relay {self.relay} off ({how})",
                   relay=self.relay, confirmed_by=how)  # fmt: skip
        return how

    def enforce_off(self, wanted: bool, state: str) -> None:
        """Once a tick: RELAY_STATUS shows the relay on while the mission (in `state`) does not
        want it on: switch it off (again after OFF_RETRY_S while it still shows on)."""
        if wanted or not (self.streams and self.is_on):
            return
        if self._off_job is not None and not self._off_job.done():
            return
        if self.clock() - self._off_since < OFF_RETRY_S:
            return
        self.request_off(f"RELAY_STATUS shows the pump on in {state}")

    def request_off(self, why: str) -> None:
        """Switch the relay off now, off the caller's tick (`switch_off`, with its event)."""
        self._off_since = self.clock()
        self._off_job = asyncio.ensure_future(self.switch_off(why, self.confirm_timeout_s))


def _log_event(kind: str, message: str = "", severity: str = "info", **data) -> None:
    logging.getLogger(__name__).log(
        logging.WARNING if severity == "warning" else logging.INFO, "%s: %s", kind, message
    )
