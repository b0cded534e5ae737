"""What each failsafe action and shore verb does to the mission, in one table.

    action    mission goes to        autopilot  current task    resumes by itself
    --------  ---------------------  ---------  --------------  --------------------------
    continue  (stays)                -          kept            -
    pause     PAUSED                 LOITER     kept            failsafe: when the cause
                                                                clears; shore: on resume
    hold      PAUSED                 HOLD       kept            on the shore's resume
    rtl       RETURNING              RTL        back to queue   - (halted until resume)
    abort     IDLE                   HOLD       back to queue   - (halted until resume)

A failsafe's mode is sent when the autopilot link is up, else as soon as it is back; a pause
for a lost autopilot link sends nothing (the autopilot's own failsafe acts meanwhile). A
shore verb awaits its mode and is refused if the autopilot refuses. `resume` (shore only)
goes back to the paused state and lifts a halt. The autopilot switching its mode by itself
pauses the mission (`usvd.control.takeover`); after its EKF failsafe it goes on once the EKF
has a position again.
"""

from __future__ import annotations

from dataclasses import dataclass

from usvd.mission.state import MissionState as S


@dataclass(frozen=True)
class Decision:
    """One row: where the mission goes, the autopilot mode, whether the task is requeued and
    no new one starts until the shore resumes (`halts`), whether a failsafe's pause ends when
    its cause clears (`clears_itself`)."""

    to: S | None
    mode: str | None
    halts: bool
    clears_itself: bool


DECISIONS: dict[str, Decision] = {
    #                    to           mode      halts  clears_itself
    "continue": Decision(None,        None,     False, False),
    "pause":    Decision(S.PAUSED,    "LOITER", False, True),
    "hold":     Decision(S.PAUSED,    "HOLD",   False, False),
    "rtl":      Decision(S.RETURNING, "RTL",    True,  False),
    "abort":    Decision(S.IDLE,      "HOLD",   True,  False),
}  # fmt: skip
