"""Per-source clocks: every MAVLink component's timestamps mapped onto the one mission clock.

The mission clock is the autopilot's boot time (time_boot_ms / time_usec of the component whose
HEARTBEAT is the autopilot's), kept increasing across an autopilot reboot. No other component
moves it. A lidar or depth-camera driver on the companion computer is a component of its own
(its own compid) and stamps with its own clock, commonly UNIX-epoch microseconds; taking such a
stamp for the autopilot's time made the daemon's whole timebase jump back and forth with every
scan (issue 8: about 2,000 estimator clock resets in 12 minutes, and no task ever started).

Each component gets a `SourceClock`, keyed by (sysid, compid). A stamp is mapped:

- UNIX-epoch time through the autopilot's SYSTEM_TIME pair (time_unix_usec <-> time_boot_ms);
- boot time of the autopilot's own component onto the mission clock (which it moves);
- boot time of another component as if it were the autopilot's (drivers that stamp with the
  autopilot's clock), which only the check below accepts.

A stamp of another component, or a UNIX stamp of the autopilot, must then agree with its
arrival (the mission clock when it came, within `MAX_SKEW_S`). One that cannot be mapped or
does not agree is timed by its arrival instead, never by moving the mission clock, and the
reason is counted per source (status `clocks`, and one log line per source and reason):

- "zero": no stamp (0; ArduPilot's GPS_RAW_INT before the first fix);
- "unix_before_system_time": UNIX time while the autopilot has sent no SYSTEM_TIME with a UNIX
  time (ArduPilot sends 0 there until its clock is set from the GPS);
- "far_from_arrival": the mapped time is more than `MAX_SKEW_S` from the arrival - a clock
  that is off or jumped, or a boot clock of the component's own.
"""

from __future__ import annotations

import logging
import math
from collections import Counter

log = logging.getLogger(__name__)

UNIX_MIN_S = 1e9  # stamps beyond this (2001-09-09) are UNIX-epoch time, not time since boot
MAX_SKEW_S = 1.0  # a mapped stamp this far from its arrival is not believed
REASONS = {
    "zero": "no timestamp (0)",
    "unix_before_system_time": "UNIX time before the autopilot's SYSTEM_TIME gave one",
    "far_from_arrival": f"more than {MAX_SKEW_S:g} s from the arrival time",
}


class MissionClock:
    """The autopilot's boot time on one increasing scale, and its UNIX time pair.

    ArduPilot stamps messages with its boot clock, so a reboot (or a simulator restart) starts
    them again from zero; an offset keeps the mission clock increasing.
    """

    REBOOT_JUMP_S = 2.0

    def __init__(self) -> None:
        self._offset = 0.0
        self._last_boot = -math.inf
        self._unix_minus_mission: float | None = None

    def boot_s(self, boot_s: float) -> float:
        """The autopilot's boot time `boot_s` on the mission clock, which it moves forward."""
        if boot_s < self._last_boot - self.REBOOT_JUMP_S:  # the autopilot restarted
            self._offset += self._last_boot - boot_s
            self._last_boot = boot_s
        else:
            self._last_boot = max(self._last_boot, boot_s)
        return boot_s + self._offset

    def at_boot(self, boot_s: float) -> float:
        """The autopilot's boot time `boot_s` on the mission clock, without moving it."""
        return boot_s + self._offset

    def now(self) -> float:
        """The latest autopilot time seen (0 before the first stamped message)."""
        return 0.0 if self._last_boot == -math.inf else self._last_boot + self._offset

    def system_time(self, time_unix_usec: int, time_boot_ms: int) -> None:
        """The autopilot's SYSTEM_TIME: its boot time, and the UNIX time then (0: not known)."""
        t = self.boot_s(time_boot_ms * 1e-3)
        if time_unix_usec > 0:
            self._unix_minus_mission = time_unix_usec * 1e-6 - t

    def from_unix(self, unix_s: float) -> float | None:
        """A UNIX time on the mission clock, or None while no SYSTEM_TIME pair is known."""
        if self._unix_minus_mission is None:
            return None
        return unix_s - self._unix_minus_mission


class SourceClock:
    """One component's stamps on the mission clock (see the module docstring).

    `ms()` and `usec()` take the message's time_boot_ms / time_usec and return mission seconds.
    A clock made alone (`SourceClock()`) is an autopilot's on a mission clock of its own.
    """

    def __init__(
        self, mission: MissionClock | None = None, *, autopilot: bool = True, name: str = ""
    ) -> None:
        self.mission = mission if mission is not None else MissionClock()
        self.autopilot = autopilot
        self.name = name or ("autopilot" if autopilot else "component")
        self.stamps = 0  # stamps mapped and used
        self.by_arrival: Counter[str] = Counter()  # stamps timed by arrival, by reason

    def ms(self, time_boot_ms: int) -> float:
        return self._stamp(time_boot_ms * 1e-3)

    def usec(self, time_usec: int) -> float:
        return self._stamp(time_usec * 1e-6)

    def now(self) -> float:
        return self.mission.now()

    def system_time(self, time_unix_usec: int, time_boot_ms: int) -> None:
        """A SYSTEM_TIME from this source: the autopilot's sets the mission clock's UNIX pair;
        another component's (a companion's own clock) says nothing about the vehicle's."""
        if self.autopilot:
            self.mission.system_time(time_unix_usec, time_boot_ms)

    def _stamp(self, t: float) -> float:
        arrival = self.mission.now()
        if not (isinstance(t, float) and math.isfinite(t)) or t <= 0:
            return self._by_arrival("zero", arrival)
        if t >= UNIX_MIN_S:
            mapped = self.mission.from_unix(t)
            if mapped is None:
                return self._by_arrival("unix_before_system_time", arrival)
        elif self.autopilot:
            self.stamps += 1
            return self.mission.boot_s(t)
        else:
            mapped = self.mission.at_boot(t)
        if abs(mapped - arrival) > MAX_SKEW_S:
            return self._by_arrival("far_from_arrival", arrival)
        self.stamps += 1
        return mapped

    def _by_arrival(self, reason: str, arrival: float) -> float:
        if not self.by_arrival[reason]:
            log.warning(
                "clock of %s: stamps timed by their arrival: %s (%s)",
                self.name,
                reason,
                REASONS[reason],
            )
        self.by_arrival[reason] += 1
        return arrival

    def health(self) -> dict:
        """Plain data for status: source, whether it is the autopilot, stamps used, by arrival."""
        return {
            "source": self.name,
            "autopilot": self.autopilot,
            "stamps": self.stamps,
            "by_arrival": dict(self.by_arrival),
        }


class Clocks:
    """The clocks of one vehicle's MAVLink network, keyed by (sysid, compid).

    `autopilot` is the autopilot component's clock from the start (its key is learnt from its
    HEARTBEAT with `set_autopilot`); every other component gets its own on first sight.
    """

    def __init__(self) -> None:
        self.mission = MissionClock()
        self.autopilot = SourceClock(self.mission, autopilot=True)
        self._autopilot_key: tuple[int, int] | None = None
        self._others: dict[tuple[int, int], SourceClock] = {}

    def set_autopilot(self, sysid: int, compid: int) -> None:
        self._autopilot_key = (sysid, compid)
        self.autopilot.name = f"{sysid}/{compid}"

    def is_autopilot(self, msg) -> bool:
        """The message comes from the autopilot's own component."""
        return (msg.get_srcSystem(), msg.get_srcComponent()) == self._autopilot_key

    def of(self, msg) -> SourceClock:
        """The clock of the component that sent `msg`."""
        key = (msg.get_srcSystem(), msg.get_srcComponent())
        if key == self._autopilot_key:
            return self.autopilot
        clock = self._others.get(key)
        if clock is None:
            clock = SourceClock(self.mission, autopilot=False, name=f"{key[0]}/{key[1]}")
            self._others[key] = clock
        return clock

    def health(self) -> list[dict]:
        """Each clock's `health()`, the autopilot's first."""
        return [self.autopilot.health()] + [c.health() for c in self._others.values()]
