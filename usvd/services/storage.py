"""The state directory's space as the daemon acts on it (`usvd.storage`): measured every
CHECK_S in a worker thread (the reserve file's write is an fsync); a change to low is said
once (log, `disk_full` event with the bytes free, status `storage`), and back (`disk_ok`);
new work is refused with the reason meanwhile; a crash recovery that found no room at start
is done as soon as it can be written."""

from __future__ import annotations

import asyncio
import logging
import sqlite3
from collections.abc import Callable

from usvd.messages import CommandRejected, StorageStatus
from usvd.mission.store import MissionStore
from usvd.storage import DiskSpace, Space, is_disk_full

log = logging.getLogger("usvd.storage")

CHECK_S = 1.0


class StorageWatch:
    """`check(t)` once a tick (on the loop); `refusal()` before taking new work."""

    def __init__(
        self, disk: DiskSpace, space: Space, store: MissionStore, event: Callable[..., None]
    ) -> None:
        """`space`: `disk.check()` at start, taken before the stores opened (so a low disk
        had given them its reserve)."""
        self.disk, self.space, self.store, self.event = disk, space, store, event
        self._said_low = False
        self._job: asyncio.Future | None = None
        self._next = 0.0

    def announce(self) -> None:
        """At start, once the shore can hear it: a low disk and a recovery still to do."""
        self._said_low = False
        self._apply(self.space)

    def refusal(self) -> str | None:
        """Why new work is refused now (None: it is taken)."""
        return self.space.reason() if self.space.low else None

    def refuse_if_low(self) -> None:
        """Raise CommandRejected with the reason while the disk is low."""
        why = self.refusal()
        if why is not None:
            raise CommandRejected(f"{why}: finishing the work held, taking no new work")

    def status(self) -> StorageStatus:
        s = self.space
        return StorageStatus(
            free_bytes=s.free_bytes,
            min_free_bytes=s.min_free_bytes,
            low=s.low,
            recovery_pending=self.store.recovery_pending,
        )

    def check(self, loop: asyncio.AbstractEventLoop, t: float) -> None:
        job = self._job
        if job is not None:
            if not job.done():
                return
            self._job = None
            if job.exception() is not None:
                log.error("state directory space not checked: %s", job.exception())
            else:
                self._apply(job.result())
        if t < self._next:
            return
        self._next = t + CHECK_S
        self._job = loop.run_in_executor(None, self._measure)

    def _measure(self) -> Space:
        """In a worker thread: the space now, and the deferred crash recovery if it fits."""
        space = self.disk.check()
        if self.store.recovery_pending:
            try:
                put_back = self.store.recover()
            except sqlite3.OperationalError as exc:
                if not is_disk_full(exc):
                    raise
            else:
                log.warning("crash recovery done once there was room: %s put back", put_back)
        return space

    def _apply(self, space: Space) -> None:
        self.space = space
        if space.low and not self._said_low:
            self._said_low = True
            pending = (
                "; crash recovery waits for room (no task starts until then)"
                if self.store.recovery_pending
                else ""
            )
            self.event(
                "disk_full",
                f"{space.reason()}: new work is refused, the work held goes on{pending}",
                severity="error",
                free_bytes=space.free_bytes,
                min_free_bytes=space.min_free_bytes,
                path=space.path,
            )
        elif not space.low and self._said_low:
            self._said_low = False
            self.event(
                "disk_ok",
                f"the state directory {space.path} has room again: {space.free_bytes} bytes"
                " free; new work is taken",
                free_bytes=space.free_bytes,
            )
