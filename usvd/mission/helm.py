"""The helm: steps the behaviour of the mission's state and applies what it asks for; the
current task's lifecycle; the failsafes' and shore verbs' decisions (`usvd.mission.decisions`).

It is the behaviours' context (`usvd.mission.behaviours.base.Context`): the pose from the
input pipeline, the planner service, the autopilot commands, the store, the pump, telemetry,
the rack and the battery (`resources`), the autopilot's radii for a hold (`hold`); home
(`mission.home_lat/lon`, else where it armed).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import sqlite3
from collections.abc import Callable

from usvd import timebase
from usvd.autopilot import AutopilotLink, CommandError
from usvd.config import MissionConfig
from usvd.control.follower import PathFollower
from usvd.control.route import Route
from usvd.geo import LocalFrame
from usvd.messages import CommandRejected
from usvd.mission.behaviours import Behaviour, Next, all_behaviours
from usvd.mission.behaviours.base import Visit
from usvd.mission.decisions import DECISIONS
from usvd.mission.lease import FleetLease
from usvd.mission.state import IllegalTransition, Mission
from usvd.mission.state import MissionState as S
from usvd.mission.store import MissionStore, StoreError
from usvd.planning.geometry import segment_is_free
from usvd.pump import Pump
from usvd.services.commands import AutopilotCommands
from usvd.services.hold_tuning import HoldTuning
from usvd.services.inputs import InputPipeline
from usvd.services.planner import PlannerService
from usvd.services.resources import Resources
from usvd.services.telemetry import Telemetry
from usvd.storage import is_disk_full

LOOKAHEAD_CAPTURES = 3.0  # carrot distance, in capture radii

log = logging.getLogger("usvd")


class Helm:
    """The mission, its current task and visit, the route followed, and who paused it."""

    def __init__(
        self,
        cfg: MissionConfig,
        frame: LocalFrame,
        inputs: InputPipeline,
        planner: PlannerService,
        autopilot: AutopilotCommands,
        telemetry: Telemetry,
        store: MissionStore,
        pump: Pump,
        link: AutopilotLink,
        resources: Resources,
        hold: HoldTuning,
        lease: FleetLease | None = None,
    ) -> None:
        self.cfg, self.frame, self.inputs, self.planner = cfg, frame, inputs, planner
        self.autopilot, self.telemetry, self.store, self.pump = autopilot, telemetry, store, pump
        self.link, self.resources, self.hold, self.lease = link, resources, hold, lease
        # gives the storage reserve back, True if there was one (`DiskSpace.release`)
        self.free_reserve: Callable[[], bool] = lambda: False
        self._home = None if cfg.home is None else frame.to_enu(*cfg.home)
        self._launch: tuple[float, float] | None = None  # the autopilot's home at first arming
        self.mission = Mission(on_transition=telemetry.on_transition, clock=timebase.DEFAULT.utc)
        self.behaviours: dict[S, Behaviour] = {b.state: b for b in all_behaviours()}
        self.task = None  # the active SampleTask
        self.halted = False  # after abort / rtl: start no task until `resume`
        self.visit = Visit()
        self.route: Route | None = None
        self.follower: PathFollower | None = None
        self.progress: tuple[float, float | None] = (math.inf, None)
        self.samples_taken = 0
        self.paused_by: str | None = None  # the failsafe that paused, to resume when it clears
        self.event = telemetry.event
        self.water = None  # usvd.services.water.WaterService: a sample's water statistics

    # --- the behaviours' context ------------------------------------------------------------
    @property
    def state(self) -> S:
        return self.mission.state

    @property
    def estimate(self):
        return self.inputs.estimate

    @property
    def position(self) -> tuple[float, float] | None:
        return self.inputs.position

    @property
    def home(self) -> tuple[float, float] | None:
        """`mission.home_lat/lon`, else where the boat first armed in this run: the autopilot's
        home then (Rover moves it with the boat while disarmed and keeps it while armed). Not
        where it re-armed after coming home: parked within a few metres of home, that place
        may lie closer to the shore it was launched from, and each trip home would creep."""
        if self._home is not None:
            return self._home
        return self._launch or self.inputs.home

    @property
    def ready_to_drive(self) -> bool:
        return self.inputs.ready_to_drive

    def now(self) -> float:
        return self.inputs.now()

    def map_ahead(self, within_m: float) -> float | None:
        """Map what the autopilot's proximity sectors see off the bow within `within_m`; the
        nearest distance (None: nothing there)."""
        return self.inputs.map_ahead(within_m)

    def line_is_clear(self, p: tuple[float, float], q: tuple[float, float]) -> bool:
        """True when the straight line p-q (local metres) crosses no obstacle on the map and
        stays on it."""
        known = self.inputs.known
        return segment_is_free(known.blocked(), known.xy_to_cell(*p), known.xy_to_cell(*q))

    def goal(self) -> tuple[float, float]:
        return self.point_of(self.task)

    def point_of(self, task) -> tuple[float, float]:
        """A task's point in local metres."""
        return self.frame.to_enu(task.lat, task.lon)

    async def stored(self, fn, *args, **kwargs):
        """`fn(*args, **kwargs)` on the store, in the default executor (each write an fsync).
        A write the disk had no room for is tried once more after `free_reserve` gave the
        reserve's bytes back (the disk filled between two of the storage watch's checks)."""
        loop = asyncio.get_running_loop()
        try:
            return await loop.run_in_executor(None, lambda: fn(*args, **kwargs))
        except sqlite3.OperationalError as exc:
            if not (is_disk_full(exc) and self.free_reserve()):
                raise
            log.warning("the disk filled under a store write: the reserve released, tried again")
            return await loop.run_in_executor(None, lambda: fn(*args, **kwargs))

    # --- arbitration ------------------------------------------------------------------------
    def step(self) -> None:
        """One tick of the current state's behaviour (none while paused or while an
        autopilot action runs or backs off); first, the pump off unless it should run; home
        latched at the first arming; the autopilot's radii narrowed while the behaviour holds a
        point (a station, the home point)."""
        self.pump.enforce_off(self.pumping, self.mission.state.value)
        behaviour = self.behaviours.get(self.mission.state)
        self.hold.want(behaviour is not None and behaviour.holds_point())
        if self._launch is None and self.link.armed:  # armed: the autopilot's home is fixed
            self._launch = self.inputs.home
        if behaviour is None or self.autopilot.waiting:  # PAUSED, FAULT
            return
        nxt = behaviour.step(self)
        if nxt is not None:
            self.go(nxt)

    def go(self, nxt: Next) -> None:
        """Leave the current state's behaviour, move the mission, enter the next one's."""
        left = self.behaviours.get(self.mission.state)
        if left is not None:
            left.exit(self, nxt.state)
        self.mission.transition(nxt.state, nxt.reason, self.task.task_id if self.task else None)
        entered = self.behaviours.get(nxt.state)
        if entered is not None:
            entered.enter(self, nxt.reason)

    @property
    def pumping(self) -> bool:
        """The mission wants the pump on: sampling, or starting it at the station (not paused:
        a pause stops the pump, and the point is sampled again after it)."""
        m = self.mission
        return m.state == S.SAMPLING or (m.state == S.STATION_KEEPING and self.autopilot.waiting)

    def _pump_off(self, why: str) -> None:
        """Switch the pump off when it runs or may run (sampling, or RELAY_STATUS shows it)."""
        if self.pumping or self.pump.is_on:
            self.pump.request_off(why)

    def _pause(self, why: str) -> None:
        """Pause the mission; a pause while sampling stops the pump (`Sample.resume`)."""
        self.mission.pause(why)
        if self.mission.resume_to == S.SAMPLING:
            self.pump.request_off(f"paused while sampling: {why}")

    def adopt(self, route: Route, reason: str, kind: str) -> None:
        """Follow `route` from now on; publish it and say so (`kind`: planned, replan)."""
        self.telemetry.timer.planned(route.planning_time_s)
        if kind == "planned":
            self.resources.leg_planned(route.length_m)
        self.progress = (math.inf, None)
        self.route = route
        r = self.cfg.capture_radius_m
        self.follower = PathFollower(route.waypoints, r, LOOKAHEAD_CAPTURES * r, route.is_clear)
        task_id = self.task.task_id if self.task else None
        self.telemetry.publish_path(route, reason, task_id)
        (x0, y0), (x1, y1) = route.waypoints[0], route.waypoints[min(1, len(route.waypoints) - 1)]
        self.event(
            kind,
            f"{route.planner} {route.reason}: {route.length_m:.0f} m "
            f"in {route.planning_time_s * 1000:.0f} ms, from E{x0:.1f} N{y0:.1f} "
            f"to E{x1:.1f} N{y1:.1f} first",
            task_id=task_id,
            reason=reason,
            planner=route.planner,
            planner_reason=route.reason,
            waypoints=len(route.waypoints),
            **route.counts,
        )

    # --- the current task -------------------------------------------------------------------
    def end_task(self, reason: str) -> None:
        self.task = None
        self.route = self.follower = None
        self.planner.drop()
        self.visit = Visit()
        self.mission.transition(S.IDLE, reason)
        if self.link.mode != "GUIDED":
            self.autopilot.mode("GUIDED", "GUIDED")

    def fail_task(self, reason: str) -> None:
        task = self.task
        self.event("task_failed", reason, severity="warning", task_id=task.task_id)
        with contextlib.suppress(StoreError):
            self.store.mark_failed(task.task_id, reason)
        self.end_task(f"task {task.task_id} failed: {reason}")

    def fault(self, reason: str) -> None:
        self.mission.fault(reason)

    def requeue_current(self, reason: str) -> None:
        """Put the current task back in the queue (pump off if it was pumping)."""
        task = self.task
        if task is None:
            return
        self._pump_off(f"task {task.task_id} put back: {reason}")
        with contextlib.suppress(StoreError):
            self.store.requeue(task.task_id, reason)
        self.task = None
        self.route = self.follower = None
        self.planner.drop()
        self.visit = Visit()

    def cancelled(self, task_id: str) -> None:
        """The shore cancelled `task_id`: if it is the current one, stop it."""
        if self.task is None or self.task.task_id != task_id:
            return
        self._pump_off(f"task {task_id} cancelled")
        self.planner.drop()
        if self.mission.state == S.PAUSED:
            self.mission.resume("task cancelled")
        self.end_task(f"task {task_id} cancelled")

    def resume(self, reason: str) -> None:
        """Back to the paused state; its behaviour picks up from there."""
        state = self.mission.resume(reason).state
        behaviour = self.behaviours.get(state)
        nxt = None if behaviour is None else behaviour.resume(self)
        if nxt is not None:
            self.go(nxt)

    # --- failsafes (`usvd.mission.decisions`) -----------------------------------------------
    def failsafe(self, source: str, action: str, why: str) -> None:
        """Do what `failsafe.on_<source>` says, with an event (the decisions table)."""
        self.event("failsafe", f"{why}: {action}", severity="warning", source=source, action=action)
        d = DECISIONS[action]
        state = self.mission.state
        if d.to is None or state == S.FAULT:
            return
        if d.to == S.PAUSED:
            if state == S.PAUSED:
                return
            self._pause(why)
            self.paused_by = source if d.clears_itself else None
            if d.clears_itself and not self.link.connected:
                return  # the autopilot's own failsafe acts meanwhile; resume when it is back
            self.autopilot.failsafe_mode(d.mode)
            return
        self._halt(why)
        if self.mission.state != d.to:
            self.mission.transition(d.to, why)
        self.autopilot.failsafe_mode(d.mode)

    def _halt(self, why: str) -> None:
        self.requeue_current(why)
        self.planner.drop()  # (e.g. IDLE's measuring of the next station)
        self.halted = True  # start no task until the shore says resume
        if self.mission.state == S.PAUSED:
            self.mission.resume(why)

    def failsafe_cleared(self, source: str, why: str) -> None:
        """The cause went away: resume the mission if that failsafe paused it."""
        if source != "autopilot_link":
            self.event("failsafe", why, source=source, action="cleared")
        if self.paused_by == source and self.mission.state == S.PAUSED:
            self.paused_by = None
            self.resume(why)

    def fence_changed(self) -> None:
        """A new geofence: the route followed (or being planned) may cross it, and the route
        planner reacts to what lies ahead only within its detection zone. Plan again now."""
        state = self.mission.state
        if self.task is None or state not in (S.PLANNING, S.TRANSIT):
            return
        self.planner.drop()  # a plan on the old map; PLANNING submits a new one next tick
        if state == S.TRANSIT:
            self.go(Next(S.PLANNING, "fence_changed"))

    def taken_over(self, mode: str, ekf_ok: bool) -> None:
        """The autopilot switched itself to `mode`: stop driving; after its EKF failsafe (no
        EKF position) go on once it has one, else on the shore's resume."""
        if self.mission.state in (S.IDLE, S.HOME, S.PAUSED, S.FAULT):
            return
        self._pause(f"autopilot switched itself to {mode}")
        self.paused_by = None if ekf_ok else "autopilot_ekf"

    def _can_go_on(self) -> None:
        """A halted mission may resume with a bottle for its next station."""
        rack = self.resources.rack()
        if rack.full and self.store.next_task() is not None:
            raise CommandRejected(
                f"the rack is full ({rack.used} of {rack.bottles} bottles): put a fresh one on "
                "and say `usvd shore bottles reset` first"
            )

    # --- shore verbs (the decisions table; each awaits its mode) ----------------------------
    async def verb(self, verb: str, why: str) -> dict:
        """pause, hold, resume, rtl, abort from the shore; CommandRejected when not now."""
        state = self.mission.state
        link = self.link
        try:
            if verb in ("pause", "hold"):
                self._pause(why)
                self.paused_by = None
                if link.connected:
                    await link.set_mode(DECISIONS[verb].mode)
            elif verb == "resume":
                if state == S.PAUSED:
                    self.resume(why)
                elif not self.halted:
                    raise CommandRejected(f"nothing to resume in {state.value}")
                else:
                    self._can_go_on()
                self.halted = False
            elif verb == "rtl":
                if state != S.PAUSED and not self.mission.can(S.RETURNING):
                    raise CommandRejected(f"cannot return home in {state.value}")
                await link.set_mode(DECISIONS["rtl"].mode)
                self._halt(why)
                self.mission.transition(S.RETURNING, why)
            elif verb == "abort":
                self.requeue_current(why)
                self.halted = True
                if link.connected:
                    await link.set_mode(DECISIONS["abort"].mode)
                if self.mission.state == S.PAUSED:
                    self.mission.resume(why)
                if self.mission.state != S.IDLE:
                    self.mission.transition(S.IDLE, why)
            else:
                raise CommandRejected(f"unknown command {verb!r}")
        except IllegalTransition as exc:
            raise CommandRejected(str(exc)) from None
        except CommandError as exc:
            raise CommandRejected(f"autopilot refused: {exc}") from None
        return {"state": self.mission.state.value}
