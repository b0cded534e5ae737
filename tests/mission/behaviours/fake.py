"""A fake context for the behaviours: plain objects that record what a behaviour asked for
(no processes, no Zenoh, no MAVLink). Positions are local metres; the task's point is
`Fake.goal()`; the mission clock is `Fake.t`."""

from __future__ import annotations

import asyncio
import math
from dataclasses import dataclass, field
from types import SimpleNamespace

import numpy as np

from usvd.config import MissionConfig
from usvd.mission.battery import FitCheck
from usvd.mission.behaviours.base import Next, Visit
from usvd.mission.state import MissionState as S
from usvd.mission.store import Rack


def estimate(x: float, y: float, speed: float = 0.0, heading_deg: float = 0.0,
             current: tuple[float, float] = (0.0, 0.0), yaw_rate_deg_s: float = 0.0):  # fmt: skip
    """A pose estimate at (x, y) with a heading (compass degrees), turning at `yaw_rate_deg_s`,
    and set and drift (`current`, east and north m/s)."""
    return SimpleNamespace(
        x=x, y=y, lat=47.0 + y * 1e-5, lon=8.0 + x * 1e-5, speed=speed,
        heading=math.radians(heading_deg), covariance=np.eye(3) * 0.01, current=current,
        yaw_rate=math.radians(yaw_rate_deg_s),
    )  # fmt: skip


def task(task_id: str = "t1", hold_s: float | None = None, pump_s: float | None = None):
    return SimpleNamespace(task_id=task_id, lat=0.0, lon=0.0, depth_m=0.5, hold_s=hold_s,
                           pump_s=pump_s, cruise_speed_m_s=None)  # fmt: skip


class Autopilot:
    """Records commands; `driving` says armed in GUIDED; actions are kept to be run."""

    def __init__(self) -> None:
        self.calls: list[tuple] = []
        self.actions: list[tuple[str, object]] = []
        self.driving = True
        self.armed = True
        self.mode_now = "GUIDED"  # what the heartbeats show

    def run(self, coro, what: str) -> None:
        self.actions.append((what, coro))

    def run_actions(self) -> None:
        """Await the actions asked for so far, in order (and close any left unawaited)."""
        actions, self.actions = self.actions, []
        for _, coro in actions:
            asyncio.run(coro)

    def close(self) -> None:
        for _, coro in self.actions:
            coro.close()

    def speed_for(self, speed_m_s: float | None) -> None:
        self.calls.append(("speed_for", speed_m_s))

    async def prepare(self) -> None:
        self.calls.append(("prepare",))

    def park(self) -> None:
        self.calls.append(("park",))

    def drive_ready(self, what: str) -> None:
        self.calls.append(("drive_ready", what))

    def mode(self, mode: str, what: str) -> None:
        self.calls.append(("mode", mode))

    def relay_off(self, relay: int, what: str) -> None:
        self.calls.append(("relay_off", relay))

    def goto(self, xy) -> None:
        self.calls.append(("goto", (round(xy[0], 3), round(xy[1], 3))))

    def drive_on_heading(self, speed_m_s: float, heading_rad: float) -> None:
        self.calls.append(("drive_on_heading", speed_m_s, round(math.degrees(heading_rad), 3)))

    def retry_in(self, seconds: float) -> None:
        self.calls.append(("retry_in", seconds))

    @property
    def gotos(self) -> list:
        return [c[1] for c in self.calls if c[0] == "goto"]


class Planner:
    """One job at a time; `finish(done)` makes the running job's answer ready."""

    def __init__(self) -> None:
        self.running = True
        self.job = None
        self.busy = False
        self.slow = False
        self.held = False
        self.plans: list[tuple] = []
        self.updates: list[tuple] = []
        self.measures: list[list] = []
        self._done = None

    def plan(self, start, goal) -> None:
        self.plans.append((start, goal))
        self.job, self.busy, self.held = "plan", True, False

    def measure(self, legs) -> None:
        self.measures.append(legs)
        self.job, self.busy, self.held = "measure", True, False

    def update(self, route, position, leg) -> None:
        self.updates.append((route, position, leg))
        self.job, self.busy, self.held = "update", True, False

    def finish(self, done) -> None:
        self.job, self.busy, self._done = "done", False, done

    def take(self):
        done, self._done, self.job = self._done, None, None
        return done

    def drop(self) -> None:
        self.job, self.busy, self._done = None, False, None


class Pump:
    def __init__(self, fails: Exception | None = None) -> None:
        self.fails, self.switched = fails, []

    async def switch(self, on: bool) -> str:
        if on and self.fails is not None:
            raise self.fails
        self.switched.append(on)
        return "relay"


class Store:
    def __init__(self, queued=(), recovery_pending: bool = False) -> None:
        self.queued = list(queued)
        self.calls: list[tuple] = []
        self.recovery_pending = recovery_pending

    def next_task(self):
        return self.queued[0] if self.queued else None

    def queue_length(self) -> int:
        return len(self.queued)

    def mark_active(self, task_id):
        self.calls.append(("mark_active", task_id))
        return self.queued.pop(0)

    def begin_sample(self, task_id, **kw):
        self.calls.append(("begin_sample", task_id, kw["depth_m"], kw["confirmed_by"]))
        return "s1"

    def finish_sample(self, sample_id, **kw):
        self.calls.append(("finish_sample", sample_id, kw["ok"], kw["pump_result"]))
        self.where = kw.get("where")
        return SimpleNamespace(sample_id=sample_id, started_mission=70.0, ended_mission=100.0)

    def set_sample_water(self, sample_id, water):
        self.calls.append(("set_sample_water", sample_id, water))

    def confirm_sample(self, sample_id, confirmed_by):
        self.calls.append(("confirm_sample", sample_id, confirmed_by))

    def withdraw_sample(self, sample_id, why, pump_ran):
        self.calls.append(("withdraw_sample", sample_id, pump_ran))


class Resources:
    """A rack of `bottles` with `used` of them; the battery check answers `fits` (None: the
    battery is not known) and records what it was asked."""

    def __init__(self, bottles: int = 0, used: int = 0, fits: bool | None = True) -> None:
        self.bottles, self.used, self.fits = bottles, used, fits
        self.checks: list[tuple] = []

    def rack(self) -> Rack:
        return Rack(1, self.bottles, self.used, 0.0)

    def check(self, to_station_m, home_m, hold_s, distances):
        self.checks.append((round(to_station_m, 3), round(home_m, 3), hold_s, distances))
        if self.fits is None:
            return None
        return FitCheck(self.fits, 100.0, 500.0, 200.0, to_station_m, home_m, hold_s, 2.0, 1.0, 1.0,
                        "learned", distances)  # fmt: skip


CFG = MissionConfig(capture_radius_m=2.0, hold_still_s=10.0, pump_s=30.0, pump_relay=5,
                    pump_attempts=2)  # fmt: skip


@dataclass
class Fake:
    """The behaviours' context, as plain data."""

    state: S = S.IDLE
    task: object | None = None
    pos: tuple[float, float] | None = (0.0, 0.0)
    speed: float = 0.0
    heading_deg: float = 0.0
    yaw_rate_deg_s: float = 0.0
    current: tuple[float, float] = (0.0, 0.0)  # the estimate's set and drift
    home: tuple[float, float] | None = (0.0, 0.0)
    point: tuple[float, float] = (50.0, 0.0)
    ready_to_drive: bool = True
    t: float = 100.0
    halted: bool = False
    cfg: MissionConfig = field(default_factory=lambda: CFG)
    visit: Visit = field(default_factory=Visit)
    route: object | None = None
    follower: object | None = None
    progress: tuple = (math.inf, None)
    samples_taken: int = 0
    autopilot: Autopilot = field(default_factory=Autopilot)
    planner: Planner = field(default_factory=Planner)
    pump: Pump = field(default_factory=Pump)
    store: Store = field(default_factory=Store)
    resources: Resources = field(default_factory=Resources)
    lease: object | None = None  # usvd.mission.lease.FleetLease
    water: object | None = None
    hold: SimpleNamespace = field(default_factory=lambda: SimpleNamespace(applied=True))
    events: list = field(default_factory=list)
    went: list = field(default_factory=list)  # what was applied through go()
    adopted: list = field(default_factory=list)
    ended: list = field(default_factory=list)  # end_task / fail_task / fault reasons
    proximity_ahead: float | None = None  # what the autopilot's proximity sees off the bow
    mapped_ahead: list = field(default_factory=list)  # map_ahead's calls (within_m)
    land_between: bool = False  # the map has land on every straight line asked about

    @property
    def estimate(self):
        if self.pos is None:
            return None
        return estimate(*self.pos, self.speed, self.heading_deg, self.current,
                        self.yaw_rate_deg_s)  # fmt: skip

    @property
    def position(self):
        return self.pos

    def now(self) -> float:
        return self.t

    def map_ahead(self, within_m: float) -> float | None:
        self.mapped_ahead.append(within_m)
        d = self.proximity_ahead
        return d if d is not None and d <= within_m else None

    def line_is_clear(self, p: tuple[float, float], q: tuple[float, float]) -> bool:
        return not self.land_between

    def goal(self) -> tuple[float, float]:
        return self.point

    def point_of(self, task) -> tuple[float, float]:
        return getattr(task, "xy", self.point)

    def event(self, kind: str, message: str = "", **data) -> None:
        self.events.append((kind, message))

    def go(self, nxt: Next) -> None:
        self.went.append(nxt)
        self.state = nxt.state

    def adopt(self, route, reason: str, kind: str) -> None:
        from usvd.control.follower import PathFollower

        self.adopted.append((reason, kind))
        self.progress = (math.inf, None)
        self.route = route
        self.follower = PathFollower(route.waypoints, 2.0, 6.0)

    def end_task(self, reason: str) -> None:
        self.ended.append(reason)
        self.task, self.state = None, S.IDLE

    def fail_task(self, reason: str) -> None:
        self.end_task(f"failed: {reason}")

    def fault(self, reason: str) -> None:
        self.ended.append(f"fault: {reason}")
        self.state = S.FAULT

    async def stored(self, fn, *args, **kwargs):
        return fn(*args, **kwargs)

    @property
    def kinds(self) -> list[str]:
        return [k for k, _ in self.events]


def route(*points, pending: bool = False):
    """A route through `points` (local metres), as the planner returns it."""
    pts = np.asarray(points, dtype=float)
    length = float(np.hypot(*np.diff(pts, axis=0).T).sum())
    return SimpleNamespace(
        waypoints=pts, length_m=length, pending=pending, is_clear=None, grid=None
    )
