"""The state directory's free space: a full SD card stops new work, never the boat.

A boat whose card fills (logs, water data, the learned map) must still start, say so and
finish what it already holds. So the daemon watches the space left on the state directory's
file system (`shutil.disk_usage`, a statvfs: microseconds) and

- below `storage.min_free_bytes` refuses new work (stations, campaigns) with the bytes free,
  and says so once (log, event, status) until there is room again;
- keeps a reserve file of `storage.reserve_bytes` (`STATE_DIR/reserve`) while there is room,
  and deletes it when space runs low, so that the tasks it holds (marked active, their sample
  records, the crash recovery after a restart) can still be written when something else has
  filled the card to the last byte. The reserve counts as free space in the low test, so
  freeing it does not flip the state back and forth.
"""

from __future__ import annotations

import os
import shutil
import sqlite3
from dataclasses import dataclass
from pathlib import Path

RESERVE_NAME = "reserve"


def is_disk_full(exc: BaseException) -> bool:
    """An error that means the file system (or SQLite's file) has no room left."""
    if isinstance(exc, sqlite3.OperationalError):
        return "disk is full" in str(exc) or getattr(exc, "sqlite_errorcode", 0) == 13
    return isinstance(exc, OSError) and exc.errno == 28  # ENOSPC


@dataclass(frozen=True)
class Space:
    """The state directory's file system now: the bytes it has free, and whether they (with
    the reserve's, released or not) are below what new work needs."""

    path: str
    free_bytes: int
    min_free_bytes: int
    low: bool

    def reason(self) -> str:
        return (
            f"the state directory {self.path} is full: {self.free_bytes} bytes free"
            f" (new work needs {self.min_free_bytes})"
        )


class DiskSpace:
    """Free space on `state_dir`'s file system, and the reserve file kept there."""

    def __init__(self, state_dir: str | Path, min_free_bytes: int, reserve_bytes: int) -> None:
        self.path = Path(state_dir)
        self.min_free_bytes = min_free_bytes
        self.reserve_bytes = reserve_bytes
        self.reserve = self.path / RESERVE_NAME

    def check(self) -> Space:
        """Measure; release the reserve when low, (re)make it when there is room."""
        self.path.mkdir(parents=True, exist_ok=True)
        free = shutil.disk_usage(self.path).free
        low = free + self._reserved() < self.min_free_bytes + self.reserve_bytes
        if low:
            self.release()
        elif self._reserved() < self.reserve_bytes:
            self._make_reserve()
        return Space(str(self.path), shutil.disk_usage(self.path).free, self.min_free_bytes, low)

    def release(self) -> bool:
        """Give the reserve's bytes back to the file system (for the work held); whether
        there was one to give."""
        try:
            self.reserve.unlink()
        except FileNotFoundError:
            return False
        return True

    def _reserved(self) -> int:
        try:
            return self.reserve.stat().st_blocks * 512
        except FileNotFoundError:
            return 0

    def _make_reserve(self) -> None:
        """Write the reserve's blocks for real (a sparse file would reserve nothing)."""
        try:
            with open(self.reserve, "wb") as f:
                block = b"\0" * 65536
                left = self.reserve_bytes
                while left > 0:
                    left -= f.write(block[: min(left, len(block))])
                f.flush()
                os.fsync(f.fileno())
        except OSError as exc:
            if not is_disk_full(exc):
                raise
            self.release()  # the space went meanwhile: no half reserve either
