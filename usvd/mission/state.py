"""The mission state machine: which state the boat's mission is in and which moves are legal.

Every transition is returned as a `Transition` record and handed to the `on_transition`
callback (the daemon publishes it on `usv/<v>/events`). `pause` remembers the state to go back
to; `resume` returns there. An illegal move raises `IllegalTransition` and changes nothing.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from enum import Enum
from typing import Any


class MissionState(str, Enum):
    IDLE = "idle"  # no task, boat holding
    PLANNING = "planning"  # a path to the current task is being computed
    TRANSIT = "transit"  # following the path to the sampling point
    STATION_KEEPING = "station_keeping"  # at the point, holding still before pumping
    SAMPLING = "sampling"  # pump running
    PAUSED = "paused"  # stopped by command or failsafe; resume goes back
    RETURNING = "returning"  # going home (rtl; queue empty, rack full, battery low)
    HOME = "home"  # at home, held and disarmed (mission.return_home)
    FAULT = "fault"  # cannot continue without an operator


S = MissionState
_ACTIVE = {S.PLANNING, S.TRANSIT, S.STATION_KEEPING, S.SAMPLING, S.RETURNING}

# from -> the states it may move to (pause/resume/fault handled here too, for one table)
TRANSITIONS: dict[MissionState, frozenset[MissionState]] = {
    S.IDLE: frozenset({S.PLANNING, S.RETURNING, S.PAUSED, S.FAULT}),
    # planned -> transit; nothing to plan / plan failed -> idle; re-plan stays
    S.PLANNING: frozenset({S.TRANSIT, S.IDLE, S.PLANNING, S.PAUSED, S.RETURNING, S.FAULT}),
    # re-plan on a map change; arrived -> station keeping; task cancelled / abort -> idle
    S.TRANSIT: frozenset({S.PLANNING, S.STATION_KEEPING, S.IDLE, S.PAUSED, S.RETURNING, S.FAULT}),
    # still long enough -> sampling; drifted out of the capture radius -> transit / planning
    S.STATION_KEEPING: frozenset(
        {S.SAMPLING, S.TRANSIT, S.PLANNING, S.IDLE, S.PAUSED, S.RETURNING, S.FAULT}
    ),
    # sample done -> next task (planning) or idle
    S.SAMPLING: frozenset({S.PLANNING, S.IDLE, S.PAUSED, S.RETURNING, S.FAULT}),
    # resume -> the remembered state (checked in resume()); rtl / abort from pause
    S.PAUSED: frozenset(_ACTIVE | {S.IDLE, S.HOME, S.FAULT}),
    # home reached -> home (return_home) or idle; a station queued on the way -> idle
    S.RETURNING: frozenset({S.IDLE, S.HOME, S.PLANNING, S.PAUSED, S.FAULT}),
    # set off again -> planning; abort -> idle
    S.HOME: frozenset({S.PLANNING, S.IDLE, S.PAUSED, S.FAULT}),
    # an operator clears a fault (abort) -> idle
    S.FAULT: frozenset({S.IDLE}),
}


class IllegalTransition(ValueError):
    """A move the mission state machine does not allow (nothing changed)."""


@dataclass(frozen=True)
class Transition:
    """One state change, as published in the events stream."""

    previous: MissionState
    state: MissionState
    reason: str
    time: float
    task_id: str | None = None
    resume_to: MissionState | None = None  # set while paused

    def as_dict(self) -> dict[str, Any]:
        """The fields with plain-string states, for an `events` entry."""
        d = asdict(self)
        d["previous"], d["state"] = self.previous.value, self.state.value
        d["resume_to"] = self.resume_to.value if self.resume_to else None
        return d


class Mission:
    """The current mission state, its legal moves, and the pause/resume memory."""

    def __init__(
        self,
        on_transition: Callable[[Transition], None] | None = None,
        clock: Callable[[], float] = time.time,
    ) -> None:
        self.state = MissionState.IDLE
        self.task_id: str | None = None
        self.resume_to: MissionState | None = None
        self._on_transition = on_transition
        self._clock = clock

    def can(self, to: MissionState | str) -> bool:
        """Is `to` a legal next state from here?"""
        return MissionState(to) in TRANSITIONS[self.state]

    def transition(
        self, to: MissionState | str, reason: str, task_id: str | None = None
    ) -> Transition:
        """Move to `to` giving the reason; a `task_id` becomes the current task (None keeps it;
        IDLE clears it)."""
        to = MissionState(to)
        if to == S.PAUSED:
            return self.pause(reason)
        if not self.can(to):
            raise IllegalTransition(f"{self.state.value} -> {to.value} is not allowed ({reason})")
        return self._move(to, reason, task_id)

    def pause(self, reason: str) -> Transition:
        """Pause, remembering the state to resume to. Pausing while paused is illegal."""
        if self.state in (S.PAUSED, S.FAULT):
            raise IllegalTransition(f"cannot pause in {self.state.value} ({reason})")
        self.resume_to = self.state
        return self._move(S.PAUSED, reason, None)

    def resume(self, reason: str) -> Transition:
        """Go back to the state the mission was paused in."""
        if self.state != S.PAUSED or self.resume_to is None:
            raise IllegalTransition(f"cannot resume in {self.state.value} ({reason})")
        target, self.resume_to = self.resume_to, None
        return self._move(target, reason, None)

    def fault(self, reason: str) -> Transition:
        """Enter FAULT from any state but FAULT."""
        return self.transition(S.FAULT, reason)

    def _move(self, to: MissionState, reason: str, task_id: str | None) -> Transition:
        previous = self.state
        if task_id is not None:
            self.task_id = task_id
        if to != S.PAUSED:
            self.resume_to = None
        if to == S.IDLE:
            self.task_id = None
        self.state = to
        t = Transition(previous, to, reason, self._clock(), self.task_id, self.resume_to)
        if self._on_transition is not None:
            self._on_transition(t)
        return t
