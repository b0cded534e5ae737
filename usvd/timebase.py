"""What time it is, for records and messages: the mission clock and a UTC time with its source.

A Raspberry Pi has no real-time clock: at boot its system clock is days or years off until NTP
or a GPS sets it, and then it jumps. So no record is ordered or timed by it:

- order is insertion order (SQLite rowid, the task queue's seq);
- durations come from the mission clock (the autopilot's time, `usvd.clocks`), or a monotonic
  clock where there is none;
- the UTC time of a record or message says where it came from (`utc_source`): "gps" - the
  autopilot's SYSTEM_TIME (ArduPilot sets time_unix_usec from its GPS), carried on by the
  monotonic clock between messages; "system" - the system clock, which the kernel says is
  synchronised (NTP, chrony, gpsd); "system_unsynced" - the system clock, which the kernel
  says is not (adjtimex TIME_ERROR), so not to be believed.

A jump of the system clock against the monotonic clock (`check_jump`) is an event.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import time
from collections.abc import Callable
from dataclasses import dataclass

GPS, SYSTEM, UNSYNCED = "gps", "system", "system_unsynced"
JUMP_S = 2.0  # the system clock moving this much against the monotonic clock is a jump
_TIME_ERROR = 5  # adjtimex(2): the clock is not synchronised


def _kernel_says_synced() -> bool:
    """adjtimex(2) read-only (modes 0): True unless the kernel flags the clock unsynchronised."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        buf = ctypes.create_string_buffer(512)  # struct timex, zeroed: modes = 0, only read
        return libc.adjtimex(buf) not in (-1, _TIME_ERROR)
    except (OSError, AttributeError):
        return False  # not Linux: cannot tell, so do not believe it


@dataclass(frozen=True)
class Stamp:
    """One moment: the mission clock (None before the autopilot gave a time), UTC seconds and
    where that UTC came from (GPS, SYSTEM, UNSYNCED)."""

    mission_s: float | None
    utc: float
    utc_source: str


class TimeBase:
    """The daemon's source of stamps; every clock is injectable (tests shift the wall clock)."""

    def __init__(
        self,
        mission: Callable[[], float | None] = lambda: None,
        wall: Callable[[], float] = time.time,
        mono: Callable[[], float] = time.monotonic,
        synced: Callable[[], bool] = _kernel_says_synced,
    ) -> None:
        self.mission, self.wall, self.mono, self.synced = mission, wall, mono, synced
        self._gps: tuple[float, float] | None = None  # (UTC, monotonic) at the last SYSTEM_TIME
        self._wall_minus_mono = wall() - mono()
        self._synced_at = (-1e18, False)  # (monotonic, answer): asked at most once a second

    def gps_time(self, utc_s: float) -> None:
        """The autopilot's SYSTEM_TIME time_unix_usec (as seconds), when it is not 0."""
        self._gps = (utc_s, self.mono())

    def now(self) -> Stamp:
        mono = self.mono()
        if self._gps is not None:
            utc, at = self._gps
            return Stamp(self.mission(), utc + (mono - at), GPS)
        at, synced = self._synced_at
        if mono - at >= 1.0:
            synced = self.synced()
            self._synced_at = (mono, synced)
        return Stamp(self.mission(), self.wall(), SYSTEM if synced else UNSYNCED)

    def utc(self) -> float:
        return self.now().utc

    def check_jump(self) -> float | None:
        """Seconds the system clock jumped against the monotonic clock since the last call
        (beyond JUMP_S), else None."""
        offset = self.wall() - self.mono()
        jump = offset - self._wall_minus_mono
        self._wall_minus_mono = offset
        return jump if abs(jump) >= JUMP_S else None


# The process's stamps: messages take their `time` from it; the daemon feeds it the autopilot's
# mission clock and SYSTEM_TIME.
DEFAULT = TimeBase()
