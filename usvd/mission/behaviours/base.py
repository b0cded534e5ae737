"""What a behaviour is, and the context it works through.

A behaviour never holds the daemon: everything it reads or asks for goes through `ctx`
(`Context`), which the helm provides and a test fakes with a plain object.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import ClassVar, Protocol

import numpy as np

from usvd.mission.state import MissionState
from usvd.mission.store import PumpedPosition


@dataclass(frozen=True)
class Next:
    """The state a behaviour wants next, and why (the transition's reason)."""

    state: MissionState
    reason: str


STRAY_WINDOW_S = 5.0  # a stray is the estimate's mean over this long off the station


@dataclass
class PumpTrack:
    """The estimates while the pump runs, summed for their mean (`usvd.mission.store.
    PumpedPosition`), and the farthest the boat was from the station: by the estimate's mean
    over the last STRAY_WINDOW_S, as the estimate's own jitter (the GPS white noise it
    follows: 0.55-0.73 m at its farthest in calm 30 s holds of 0.2 m) is not a boat that
    strayed. The pump starts on a boat held on the point, so the first window is judged once
    it is full (or at the end of a shorter pump time)."""

    n: int = 0
    sums: np.ndarray = field(default_factory=lambda: np.zeros(4))  # lat, lon, x, y
    cov: np.ndarray = field(default_factory=lambda: np.zeros((2, 2)))
    stray_m: float = 0.0
    recent: deque = field(default_factory=deque)  # (t, x, y) of the last STRAY_WINDOW_S
    since: float | None = None  # the first estimate's time
    station: tuple[float, float] | None = None
    judged: bool = False  # a full window was

    def add(self, estimate, station: tuple[float, float], t: float) -> float | None:
        """One tick's estimate at mission time `t` (a NaN one is left out); how far the boat
        is from `station` by the window's mean, None before the first full window."""
        e = estimate
        values = np.array([e.lat, e.lon, e.x, e.y], dtype=float)
        cov = np.asarray(e.covariance, dtype=float)[:2, :2]
        if np.isfinite(values).all() and np.isfinite(cov).all():
            self.n += 1
            self.sums += values
            self.cov += cov
            self.recent.append((t, float(e.x), float(e.y)))
            self.since = t if self.since is None else self.since
        self.station = station
        while self.recent and self.recent[0][0] <= t - STRAY_WINDOW_S:
            self.recent.popleft()
        if self.since is None or t - self.since < STRAY_WINDOW_S:
            return None
        self.judged = True
        return self._off()

    def _off(self) -> float:
        """The window's mean from the station (inf with no finite estimate in the window)."""
        if not self.recent:
            return math.inf
        _, x, y = np.mean(self.recent, axis=0)
        off = math.hypot(x - self.station[0], y - self.station[1])
        self.stray_m = max(self.stray_m, off)
        return off

    def position(self) -> PumpedPosition | None:
        """The mean position and covariance over the pump time (None: no estimate in it)."""
        if self.n == 0:
            return None
        if not self.judged:  # a pump time shorter than the window: all of it
            self._off()
        lat, lon, x, y = (float(v) for v in self.sums / self.n)
        return PumpedPosition(lat, lon, x, y, (self.cov / self.n).tolist(), self.stray_m)


@dataclass
class Visit:
    """Where the current task's visit of its point is: within the sample radius since (the
    hold), the autopilot's target and when it was sent, pumping since, the sample and where
    its water comes from."""

    hold_since: float | None = None
    target: tuple[float, float] | None = None
    sent_at: float = -math.inf
    pump_since: float | None = None
    sample_id: str | None = None
    pumped: PumpTrack = field(default_factory=PumpTrack)
    strayed: bool = False


class Context(Protocol):
    """What behaviours use (`usvd.mission.helm.Helm` provides it)."""

    cfg: object  # usvd.config.MissionConfig
    task: object | None  # the active SampleTask
    halted: bool  # after abort / rtl: start no task until `resume`
    visit: Visit
    route: object | None  # usvd.control.route.Route being followed
    follower: object | None  # usvd.control.follower.PathFollower on it
    progress: tuple[float, float | None]  # (best distance to the goal, since)
    samples_taken: int
    autopilot: object  # usvd.services.commands.AutopilotCommands
    planner: object  # usvd.services.planner.PlannerService
    pump: object  # usvd.pump.Pump
    store: object  # usvd.mission.store.MissionStore
    resources: object  # usvd.services.resources.Resources: the rack, the battery
    lease: object | None  # usvd.mission.lease.FleetLease: may a fleet station start
    water: object | None  # usvd.services.water.WaterService (None: no water data)
    hold: object  # usvd.services.hold_tuning.HoldTuning: the autopilot's radii for the hold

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
    def line_is_clear(self, p: tuple[float, float], q: tuple[float, float]) -> bool: ...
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

    def holds_point(self) -> bool:
        """This phase holds the boat on a point: the helm narrows the autopilot's radii
        meanwhile (`usvd.services.hold_tuning`). Default: no."""
        return False
