"""The autopilot changing its mode by itself: a failsafe, a pilot's switch, a ground station.

ArduPilot switches modes on its own: Rover's EKF failsafe puts a boat in HOLD about 8 s into a
GPS outage, its battery failsafe may RTL, and a pilot's RC switch or another ground station can
change the mode at any time. `ModeWatch` tells those changes from the ones the daemon asked
for: a change in the autopilot's heartbeat to a mode that no request explains. A request for
a mode explains the first change to it after the request went out (several can be on their
way, e.g. a failsafe's LOITER and a resume's GUIDED, and a loaded daemon may see the change many
seconds later); once the autopilot has shown that mode, the request is used up. The
daemon reports it and stops driving rather than switching back, which would fight a failsafe or
a pilot; it goes on when the cause is gone (the autopilot's EKF has a position again) or when
the shore says resume.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

TEXT_LEAD_S = 2.0  # the autopilot's STATUSTEXT may come this long before the new heartbeat
PENDING_S = 60.0  # a request not shown by the autopilot after this long explains nothing


@dataclass(frozen=True)
class ModeChange:
    """A mode change the autopilot made by itself; `since`: when `previous` was last seen."""

    previous: str
    mode: str
    since: float


class ModeWatch:
    """The autopilot's mode as its heartbeats show it, and who changed it."""

    def __init__(self) -> None:
        self.mode: str | None = None
        self._seen_at = 0.0
        self._shown: dict[str, float] = {}  # mode -> when it was last seen

    def update(
        self, mode: str, requested_at: float | None, connected: bool, now: float
    ) -> ModeChange | None:
        """Give the heartbeat's `mode`, when that mode was last requested (None: never) and the
        time; a ModeChange when the autopilot changed it by itself. After a link loss the first
        mode seen is taken as is (what happened meanwhile is the link failsafe's business)."""
        if not connected or mode == "UNKNOWN":
            self.mode = None
            return None
        previous, self.mode = self.mode, mode
        since, self._seen_at = self._seen_at, now
        shown, self._shown[mode] = self._shown.get(mode, -math.inf), now
        ours = requested_at is not None and shown < requested_at and now - requested_at <= PENDING_S
        if previous is None or mode == previous or ours:
            return None
        return ModeChange(previous, mode, since)


def warnings_since(texts: Iterable[tuple[float, int, str]], since: float) -> list[str]:
    """STATUSTEXTs of warning severity or worse (<= 4) among `(time, severity, text)` from
    TEXT_LEAD_S before `since` on: the autopilot's own word on why it changed mode."""
    return [text for t, severity, text in texts if severity <= 4 and t >= since - TEXT_LEAD_S]
