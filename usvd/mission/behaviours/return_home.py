"""RETURNING: drive home on a planned route, kept up to date like a task's; there, with
`mission.return_home`, hold and disarm (HOME), else keep station on it (IDLE).

rtl puts the autopilot in RTL at once, and this takes over in GUIDED as soon as the route is
planned: Rover's RTL (and the simulator's) drives a straight line home, through any island in
the way; with land on that line the boat waits in LOITER for the route instead. The boat also
comes home by itself (`usvd.mission.behaviours.idle`): queue empty, rack full, battery low; a
station queued on the way home from an empty queue is taken at once. Held by the autopilot's
avoidance, aground or making no progress on the way, it does as TRANSIT does
(`usvd.mission.behaviours.headway`), planning home again from where it is; no progress after
the last re-plan is a fault, as no way home is.
"""

from __future__ import annotations

import math

from usvd.mission.behaviours.base import Behaviour, Context, Next
from usvd.mission.behaviours.follow import drive, held, start_update, take_job, take_update
from usvd.mission.behaviours.headway import STUCK_TRIES, Headway, Stall
from usvd.mission.state import MissionState as S

HOME_CAPTURES = 2.0  # home is reached within this many capture radii
NARROW_CAPTURES = 5.0  # ... and the autopilot's radii are narrowed within this many


class ReturnHome(Behaviour):
    """Plans home from where the boat is, follows the route; home reached: HOME (held and
    disarmed) with `mission.return_home`, else on it in GUIDED and IDLE. No way home: LOITER
    and FAULT (an operator must act). Not halted (an empty queue sent it home), a station
    queued meanwhile goes back to IDLE, which takes it. Stalled on the way (held, aground, no
    progress: `Headway`), it plans home again from where it is, after backing off if aground;
    no progress after STUCK_TRIES re-plans: LOITER and FAULT."""

    state = S.RETURNING

    def __init__(self) -> None:
        self.reason = "rtl"  # why home: rtl, queue empty, bottles_full, battery_low
        self.arrived = False
        self.near = False  # within NARROW_CAPTURES of home
        self.loitering = False  # out of RTL until the route is in: land on the line home
        self.headway = Headway()
        self.trip = 0  # trips home so far: each is a leg of its own for `headway`

    def enter(self, ctx: Context, why: str) -> None:
        self.reason = why
        self.trip += 1
        self.headway.backing = None

    def holds_point(self) -> bool:
        """Near home, the radii HOME settles with are narrowed before it begins: with Rover's
        own 2 m WP_RADIUS it takes home as reached 2 m out and only then slows, at WP_ACCEL:
        from 1.8 m/s it overshot home by 1.1 m, towards the shore home lies 2-3 m off."""
        return self.near

    def step(self, ctx: Context) -> Next | None:
        pos, home = ctx.position, ctx.home
        if pos is None or home is None:
            return None
        r, d = ctx.cfg.capture_radius_m, math.dist(pos, home)
        self.near = d <= r * NARROW_CAPTURES
        if d <= r * HOME_CAPTURES:
            self.arrived = True
            return Next(S.HOME if ctx.cfg.return_home else S.IDLE, "home")
        if not ctx.halted and ctx.store.next_task() is not None:
            return Next(S.IDLE, "a station was queued")
        done = take_job(ctx)
        if done is not None:
            if done.error is not None:
                ctx.event("plan_failed", f"no way home: {done.error}", severity="error")
                self._give_up(ctx, f"no way home: {done.error}")
                return None
            if done.of is None:  # the way home
                ctx.adopt(done.result, self.reason, "planned")
            else:
                take_update(ctx, done)
        if ctx.follower is None:
            if ctx.planner.job is None and ctx.ready_to_drive:
                ctx.planner.plan(pos, home)
            self._off_rtl_through_land(ctx, pos, home)
            return None
        if not ctx.autopilot.driving:
            ctx.autopilot.drive_ready("GUIDED and armed")
            return None
        if self.headway.backing is not None:
            self._back_off(ctx, pos)
            return None
        start_update(ctx)
        g = ctx.follower.update(*pos)
        stall = self.headway.check(ctx, f"home {self.trip}", g.distance_to_goal)
        if stall is Stall.AGROUND:
            self._back_off(ctx, pos)
        elif stall is Stall.GAVE_UP:
            self._give_up(ctx, f"no progress home after {STUCK_TRIES} re-plans")
        elif stall is not None:  # held by the avoidance (mapped), or no progress
            self._drop_route(ctx)
        elif not held(ctx):  # (held: stopped until the planner's answer is in)
            drive(ctx, g.target, pos)
        return None

    def _back_off(self, ctx: Context, pos: tuple[float, float]) -> None:
        if not self.headway.back_off(ctx, pos):
            self._drop_route(ctx)

    def _drop_route(self, ctx: Context) -> None:
        """The route is done with; still RETURNING, the next step plans home afresh from
        where the boat is, on the map as it is then."""
        ctx.route = ctx.follower = None
        ctx.planner.drop()

    def _give_up(self, ctx: Context, why: str) -> None:
        """LOITER where it is and FAULT: an operator must act."""
        ctx.autopilot.mode("LOITER", "LOITER")
        ctx.fault(why)

    def _off_rtl_through_land(self, ctx: Context, pos, home) -> None:
        """Once, in RTL with land on the straight line home: LOITER until the route is in (a
        loaded machine took 5.7 s to plan it, while RTL drove the boat onto the island)."""
        if self.loitering or ctx.autopilot.mode_now != "RTL" or ctx.line_is_clear(pos, home):
            return
        self.loitering = True
        ctx.autopilot.mode("LOITER", "wait in LOITER for the way home: land on RTL's line")

    def exit(self, ctx: Context, to: S) -> None:
        """Home (HOME parks there; IDLE: keep station on it), or a station to go to (IDLE):
        the route is done with."""
        arrived, self.arrived, self.reason, self.near = self.arrived, False, "rtl", False
        self.loitering = False  # from the next enter on, RTL drives until land is seen
        if to not in (S.IDLE, S.HOME):
            return
        self._drop_route(ctx)
        if to == S.IDLE and arrived:  # home, without return_home: keep station on it
            if ctx.autopilot.driving:  # (arrived: home is known)
                # GUIDED to home itself, where Rover's boats loiter on arrival. LOITER from
                # up to 2 capture radii out held the boat's stopping point instead, at speed
                # and at an angle more than a loiter radius beyond that (6.7 m off, once in CI)
                ctx.autopilot.goto(ctx.home)
            else:  # still in RTL, which loiters at home by itself once there
                ctx.autopilot.mode("LOITER", "keep station at home (LOITER)")

    def resume(self, ctx: Context) -> Next | None:
        self._drop_route(ctx)  # plan home again from here
        self.loitering = False
        ctx.autopilot.mode("RTL", "RTL")
        return None
