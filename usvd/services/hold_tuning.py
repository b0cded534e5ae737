"""Rover's radii narrowed while the boat holds a station, and given back after.

ArduPilot Rover in GUIDED drives to a position target until it is within WP_RADIUS, and a boat
then loiters there (mode_guided.cpp: `start_loiter` once the destination is reached), letting
itself drift anywhere inside LOIT_RADIUS before it drives back (mode_loiter.cpp). Both default
to 2 m: a boat held that way lands its sample up to 2 m off. While the mission holds a station
(STATION_KEEPING, SAMPLING) or the home point (near it in RETURNING, HOME until parked:
`Behaviour.holds_point`) both are set by PARAM_SET to `radius_m`, a fraction of
`mission.sample_radius_m`, and set back to what the autopilot had before once it leaves them,
whichever way it leaves (done, cancel, pause, failsafe): `want` is called every tick with what
the mission is doing, like `usvd.pump.Pump.enforce_off`.

ArduPilot keeps a PARAM_SET across reboots: a daemon that dies holding a station leaves the
narrow radii on the autopilot, so the values before are kept in a file in the state directory
and given back by the next run's first tick that does not hold.
"""

from __future__ import annotations

import asyncio
import json
import logging
import os
import time
from collections.abc import Callable
from pathlib import Path

from usvd.autopilot import AutopilotLink, CommandError

log = logging.getLogger(__name__)

HOLD_PARAMS = ("WP_RADIUS", "LOIT_RADIUS")
# the radii as a fraction of `mission.sample_radius_m`: Rover drives back once this far off,
# leaving the rest of the sample radius for its loiter's overshoot and the two estimates' gap
HOLD_FRACTION = 0.4
HOLD_FILE = "hold_radii.json"  # the autopilot's radii before the hold, in the state directory
RETRY_S = 2.0  # after a PARAM_SET that failed, try again this much later (wall clock)


class HoldTuning:
    """WP_RADIUS and LOIT_RADIUS at `radius_m` while wanted, the autopilot's own otherwise."""

    def __init__(
        self,
        link: AutopilotLink,
        radius_m: float,
        saved_file: Path | None,
        event: Callable[..., None] = lambda *a, **k: None,
    ) -> None:
        self.link, self.radius_m, self.saved_file, self.event = link, radius_m, saved_file, event
        self.saved: dict[str, float] | None = None  # the autopilot's values before, while set
        self.applied = False  # the autopilot has said it holds radius_m for all of them
        self._task: asyncio.Task | None = None
        self._retry_at = 0.0
        if saved_file is not None and saved_file.is_file():
            try:
                self.saved = {k: float(v) for k, v in json.loads(saved_file.read_text()).items()}
            except (ValueError, TypeError, AttributeError) as exc:
                log.warning("hold tuning: %s unreadable (%s): not restored", saved_file, exc)

    def want(self, holding: bool) -> None:
        """Called every tick: narrow the radii when `holding`, else give them back (one
        PARAM_* exchange at a time, off the tick; a failure is tried again RETRY_S later)."""
        busy = self._task is not None and not self._task.done()
        if busy or not self.link.connected or time.monotonic() < self._retry_at:
            return
        if holding and not self.applied:
            self._task = asyncio.ensure_future(self._guard(self._apply(), "narrow"))
        elif not holding and self.saved is not None:
            self._task = asyncio.ensure_future(self._guard(self._restore(), "restore"))

    async def _guard(self, coro, what: str) -> None:
        try:
            await coro
        except CommandError as exc:
            self._retry_at = time.monotonic() + RETRY_S
            self.event("command_refused", f"hold radii ({what}): {exc}", severity="warning")

    async def _apply(self) -> None:
        if self.saved is None:
            saved = {name: await self.link.param(name) for name in HOLD_PARAMS}
            self._keep(saved)
        for name in HOLD_PARAMS:
            await self.link.param(name, self.radius_m)
        self.applied = True
        self.event("hold_radii", f"{', '.join(HOLD_PARAMS)} {self.radius_m:g} m for the hold",
                   radius_m=self.radius_m, before=self.saved)  # fmt: skip

    async def _restore(self) -> None:
        self.applied = False
        saved = self.saved or {}
        for name, value in saved.items():
            await self.link.param(name, value)
        self._keep(None)
        self.event("hold_radii", "the autopilot's own radii back: " + ", ".join(
            f"{k} {v:g} m" for k, v in saved.items()), before=saved)  # fmt: skip

    def _keep(self, saved: dict[str, float] | None) -> None:
        """The values to give back, in memory and in `saved_file` (fsync'd: it outlives us)."""
        self.saved = saved
        if self.saved_file is None:
            return
        if saved is None:
            self.saved_file.unlink(missing_ok=True)
            return
        tmp = self.saved_file.with_suffix(".tmp")
        with tmp.open("w") as f:
            json.dump(saved, f)
            f.flush()
            os.fsync(f.fileno())
        tmp.replace(self.saved_file)

    async def restore_now(self, timeout_s: float) -> None:
        """At shutdown: give the radii back if they are narrowed (within `timeout_s`)."""
        if self._task is not None and not self._task.done():
            self._task.cancel()
        if self.saved is None or not self.link.connected:
            return
        try:
            await asyncio.wait_for(self._restore(), timeout_s)
        except (CommandError, asyncio.TimeoutError) as exc:
            log.warning("hold radii not restored at shutdown: %s", exc)
