"""The autopilot changing its mode by itself: a failsafe, a pilot's switch, a ground station.

ArduPilot switches modes on its own: Rover's EKF failsafe puts a boat in HOLD about 8 s into a
GPS outage, its battery failsafe may RTL, and a pilot's RC switch or another ground station can
change the mode at any time. `ModeWatch` tells those changes from the ones the daemon asked
for: a change in the autopilot's heartbeat to a mode other than the one last requested. The
daemon reports it and stops driving rather than switching back, which would fight a failsafe or
a pilot; it goes on when the cause is gone (the autopilot's EKF has a position again) or when
the shore says resume.
"""

from __future__ import annotations

from collections.abc import Iterable


class ModeWatch:
    """The autopilot's mode as its heartbeats show it, and who changed it."""

    def __init__(self) -> None:
        self.mode: str | None = None

    def update(self, mode: str, requested: str | None, connected: bool) -> tuple[str, str] | None:
        """Give the heartbeat's `mode` and the mode last requested; (previous, mode) when the
        autopilot changed it by itself. After a link loss the first mode seen is taken as is
        (what happened meanwhile is the link failsafe's business)."""
        if not connected or mode == "UNKNOWN":
            self.mode = None
            return None
        previous, self.mode = self.mode, mode
        if previous is None or mode in (previous, requested):
            return None
        return previous, mode


def recent_warnings(
    texts: Iterable[tuple[float, int, str]], now: float, window_s: float = 3.0
) -> list[str]:
    """STATUSTEXTs of warning severity or worse (<= 4) from the last `window_s` seconds of
    `(time, severity, text)`: the autopilot's own word on why it changed mode."""
    return [text for t, severity, text in texts if severity <= 4 and now - t <= window_s]
