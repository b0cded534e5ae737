"""What a behaviour is, and the context it works through.

A behaviour never holds the daemon: everything it reads or asks for goes through `ctx`
(`Context`), which the helm provides and a test fakes with a plain object.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar, Protocol

from usvd.mission.state import MissionState


@dataclass(frozen=True)
class Next:
    """The state a behaviour wants next, and why (the transition's reason)."""

    state: MissionState
    reason: str


@dataclass
class Visit:
    """Where the current task's visit of its point is: held since, pumping since, the sample."""

    hold_since: float | None = None
    pump_since: float | None = None
    sample_id: str | None = None


class Context(Protocol):
    """What behaviours use (`usvd.mission.helm.Helm` provides it)."""

    cfg: object  # usvd.config.MissionConfig
    task: object | None  # the active SampleTask
    halted: bool  # after abort / rtl: start no task until `resume`
    visit: Visit
    route: object | None  # usvd.control.route.Route being followed
    follower: object | None  # usvd.control.follower.PathFollower on it
    progress: tuple[float, float | None]  # (best distance to the goal, since)
    stuck: int  # re-plans for no progress in this task
    samples_taken: int
    autopilot: object  # usvd.services.commands.AutopilotCommands
    planner: object  # usvd.services.planner.PlannerService
    pump: object  # usvd.pump.Pump
    store: object  # usvd.mission.store.MissionStore
    resources: object  # usvd.services.resources.Resources: the rack, the battery
    lease: object | None  # usvd.mission.lease.FleetLease: may a fleet station start
    water: object | None  # usvd.services.water.WaterService (None: no water data)

    @property
    def state(self) -> MissionState: ...
    @property
    def estimate(self): ...
    @property
    def position(self) -> tuple[float, float] | None: ...
    @property
    def home(self) -> tuple[float, float] | None: ...
    @property
    def ready_to_drive(self) -> bool: ...

    def now(self) -> float: ...
    def map_ahead(self, within_m: float) -> float | None: ...
    def goal(self) -> tuple[float, float]: ...
    def point_of(self, task) -> tuple[float, float]: ...
    def event(self, kind: str, message: str = "", **data) -> None: ...
    def go(self, nxt: Next) -> None: ...
    def adopt(self, route, reason: str, kind: str) -> None: ...
    def end_task(self, reason: str) -> None: ...
    def fail_task(self, reason: str) -> None: ...
    def fault(self, reason: str) -> None: ...
    async def stored(self, fn, *args, **kwargs): ...


def distance_to_task(ctx: Context) -> float:
    """Metres from the boat to the task's point (inf without a position)."""
    goal, pos = ctx.goal(), ctx.position
    return math.inf if pos is None else math.hypot(pos[0] - goal[0], pos[1] - goal[1])


class Behaviour:
    """One mission phase. The helm calls `enter` when a `Next` brings the mission into
    `state`, `step` every tick while in it, `exit` when a `Next` takes it out, `resume` when a
    pause ends in it. Each may return a `Next` (`enter` and `exit` may not)."""

    state: ClassVar[MissionState]

    def enter(self, ctx: Context, why: str) -> None:
        """Entered by a `Next` (default: nothing to do)."""

    def step(self, ctx: Context) -> Next | None:
        """One tick: what to do now, and the state wanted next (None: stay)."""
        return None

    def exit(self, ctx: Context, to: MissionState) -> None:
        """Left by a `Next` to `to` (default: nothing to undo)."""

    def resume(self, ctx: Context) -> Next | None:
        """A pause ended in this state (default: carry on)."""
        return None
