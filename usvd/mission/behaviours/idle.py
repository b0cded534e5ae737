"""IDLE: no task. Start the next queued one once the pose is good enough to drive on, if the
rack has a bottle for it and the battery the charge for it and the way home from it
(`usvd.mission.battery`); else, and when the queue is empty, go home (`mission.return_home`).
HOME: the same, parked at home (held, disarmed) until a station or `resume` sets it off again.
"""

from __future__ import annotations

import math

from usvd.mission.battery import FitCheck
from usvd.mission.behaviours.base import Behaviour, Context, Next
from usvd.mission.state import MissionState as S

MEASURING = object()  # the planner is measuring the next station's legs
STILL_M_S = 0.2  # HOME: this slow it may be disarmed (the sim's boat coasts 2.4 m from 0.5 m/s)
SETTLE_S = 15.0  # HOME: disarmed after this long (mission clock) off the point, once slow
SETTLE_MAX_S = 60.0  # ... and after this long even at speed (it draws power meanwhile)


class Idle(Behaviour):
    """Takes the queue's next task: GUIDED and armed, the task marked active, then PLANNING.
    Nothing starts while halted (after abort / rtl, a full rack or a low battery, until the
    shore says resume). A full rack (`bottles_full`) or a station that does not fit in the
    battery (`battery_low`, with the figures) halts the mission with the stations queued, and
    the boat goes home; so does an empty queue, once the boat has been armed."""

    state = S.IDLE

    def __init__(self) -> None:
        self._legs_for: str | None = None  # the task whose legs the planner measures
        self._unknown_said = False
        self._lease_said: str | None = None  # the fleet station whose wait was said

    def step(self, ctx: Context) -> Next | None:
        if ctx.halted or not ctx.ready_to_drive or ctx.store.recovery_pending:
            return None  # recovery pending: a full disk, nothing could be recorded
        task = ctx.store.next_task()
        if task is None:
            return self.queue_empty(ctx)
        if (why := self.lease_refuses(ctx, task)) is not None:
            if self._lease_said != task.task_id:
                self._lease_said = task.task_id
                ctx.event("fleet_lease_wait", f"not starting {task.task_id}: {why}",
                          task_id=task.task_id)  # fmt: skip
            return None
        queued = ctx.store.queue_length()
        rack = ctx.resources.rack()
        if rack.full:
            why = f"the rack is full ({rack.used} of {rack.bottles} bottles)"
            return self.stop(ctx, "bottles_full", f"{why}: {queued} stations stay queued",
                             bottles=rack.bottles, used=rack.used, queued=queued)  # fmt: skip
        fit = self.battery_check(ctx, task)
        if fit is MEASURING:
            return None
        if fit is not None and not fit.fits:
            return self.stop(ctx, "battery_low",
                             f"station {task.task_id}: {fit.text()}; {queued} stations stay queued",
                             station=task.task_id, queued=queued, **fit.figures())  # fmt: skip
        self.start(ctx, task)
        return None

    def lease_refuses(self, ctx: Context, task) -> str | None:
        """Why a fleet station may not start now (`usvd.mission.lease`), else None. A station
        already active (resumed after a restart) is the current one: it goes on."""
        lease = ctx.lease
        if lease is None or getattr(task, "status", None) == "active":
            return None
        return lease.may_start(task.task_id, getattr(task, "epoch", None))

    def start(self, ctx: Context, task) -> None:
        async def start():
            ctx.autopilot.speed_for(task.cruise_speed_m_s)  # its campaign's, else the default
            await ctx.autopilot.prepare()
            ctx.task = await ctx.stored(ctx.store.mark_active, task.task_id)
            ctx.go(Next(S.PLANNING, "task_start"))

        ctx.autopilot.run(start(), f"start task {task.task_id}")

    def queue_empty(self, ctx: Context) -> Next | None:
        """Nothing to do: home, if the boat is out (armed) and return_home is on."""
        if ctx.cfg.return_home and ctx.autopilot.armed and ctx.home is not None:
            return Next(S.RETURNING, "queue empty")
        return None

    def stop(self, ctx: Context, kind: str, message: str, **data) -> Next | None:
        """No more stations (`kind`: bottles_full, battery_low): say so, halt, go home."""
        ctx.event(kind, message, severity="warning", **data)
        ctx.halted = True
        if ctx.cfg.return_home and ctx.home is not None:
            return Next(S.RETURNING, kind)
        return None

    def battery_check(self, ctx: Context, task) -> FitCheck | object | None:
        """The way to `task`, its hold and pump time and the way home from it against the
        battery: a FitCheck, MEASURING while the planner measures the legs, None when the
        battery's charge is not known (said once)."""
        pos, home, station = ctx.position, ctx.home, ctx.point_of(task)
        if pos is None:
            return MEASURING
        legs = [(pos, station)] + ([(station, home)] if home is not None else [])
        planner = ctx.planner
        lengths: list[float | None] = [None] * len(legs)
        if planner.running:
            if self._legs_for != task.task_id or planner.job is None:
                planner.drop()
                planner.measure(legs)
                self._legs_for = task.task_id
                return MEASURING
            if planner.busy:
                return MEASURING
            done = planner.take()
            self._legs_for = None
            if done is not None and done.error is None:
                lengths = done.result
        factor = ctx.cfg.battery_distance_factor
        metres = [
            d if d is not None else factor * math.dist(a, b)
            for d, (a, b) in zip(lengths, legs, strict=True)
        ]
        if all(d is not None for d in lengths):
            distances = "the planner's routes"
        else:
            distances = f"straight line x {factor:g} where the planner had no route"
        if home is None:
            distances += "; no home known"
        hold = task.hold_s if task.hold_s is not None else ctx.cfg.hold_still_s
        pump = task.pump_s if task.pump_s is not None else ctx.cfg.pump_s
        home_m = metres[1] if home is not None else 0.0
        fit = ctx.resources.check(metres[0], home_m, hold + pump, distances)
        if fit is None and not self._unknown_said:
            self._unknown_said = True
            why = "the autopilot reports no charge or capacity: stations are not checked"
            ctx.event("battery_unknown", why, severity="warning")
        return fit


class Home(Idle):
    """HOME: first the boat settles on the home point, then it is held and disarmed (HOLD). It
    settles as on a station: a GUIDED target at the point with the autopilot's radii narrowed
    (`holds_point`), until it is within `mission.sample_radius_m` of it and still; after
    SETTLE_S once still wherever it is, after SETTLE_MAX_S in any case, for it draws power
    meanwhile. Home is where the boat was launched, a safety distance off the shore: with
    Rover's own 2 m WP_RADIUS it stopped short or overshot anywhere within 2 m of the point,
    and a boat disarmed there at 0.5 m/s coasted on into that shore (CI and runs beside load),
    where it stayed pressed and could not set off again (`no_progress` at every station after).
    A new station sets it off again (re-arming), after the same checks as IDLE; a full rack or a
    low battery keeps it home, halted."""

    state = S.HOME

    def __init__(self) -> None:
        super().__init__()
        self._parked = False
        self._since: float | None = None
        self._sent: bool | None = None  # the home target was sent with the radii narrowed?

    def enter(self, ctx: Context, why: str) -> None:
        self._parked, self._since, self._sent = False, ctx.now(), None

    def resume(self, ctx: Context) -> Next | None:
        self.enter(ctx, "resume")
        return None

    def holds_point(self) -> bool:
        return not self._parked

    def step(self, ctx: Context) -> Next | None:
        if not self._parked:
            self._settle(ctx)
            return None
        return super().step(ctx)

    def _settle(self, ctx: Context) -> None:
        pos, home, e = ctx.position, ctx.home, ctx.estimate
        if not ctx.autopilot.armed:  # disarmed already (or by someone else)
            self._parked = True
            return
        if pos is None or home is None or e is None:
            return
        slow, waited = e.speed <= STILL_M_S, ctx.now() - (self._since or ctx.now())
        on_point = ctx.hold.applied and math.dist(pos, home) <= ctx.cfg.sample_radius_m
        # never cut at speed before SETTLE_MAX_S: it would coast on, towards the shore
        if (slow and (on_point or waited >= SETTLE_S)) or waited >= SETTLE_MAX_S:
            ctx.autopilot.park()
            self._parked = True
        elif ctx.autopilot.driving and self._sent is not ctx.hold.applied:
            # once, and once more with the radii narrowed (Rover took a target within its
            # own 2 m as reached); then Rover's loiter holds the point, backing onto it when
            # past it. Sent again every tick, a target behind the boat had it pivot on the spot
            # while it coasted on: it wandered 2 m round home, once into the shore.
            ctx.autopilot.goto(home)
            self._sent = ctx.hold.applied

    def queue_empty(self, ctx: Context) -> Next | None:
        return None

    def stop(self, ctx: Context, kind: str, message: str, **data) -> Next | None:
        super().stop(ctx, kind, message, **data)
        return None  # home already
