"""IDLE starts the queue's next task once the pose is good to drive on, never while halted,
only with a bottle for it and the charge for it and the way home; else, and with the queue
empty, it goes home. HOME does the same from home, where it stays when it cannot go."""

from types import SimpleNamespace

from usvd.mission.behaviours import Home, Idle, Next
from usvd.mission.state import MissionState as S
from usvd.services.planner import Done

from .fake import CFG, Fake, Resources, Store, task


def station(task_id: str = "t1", xy=(30.0, 40.0), hold_s=None, pump_s=None):
    return SimpleNamespace(**vars(task(task_id, hold_s, pump_s)), xy=xy)


def measured(ctx: Fake, b, lengths) -> None:
    """Step once (the planner is asked for the legs), then answer with `lengths`."""
    assert b.step(ctx) is None and ctx.autopilot.actions == []
    ctx.planner.finish(Done(None, lengths))


def test_the_next_task_is_checked_against_the_battery_then_made_ready_and_planned():
    ctx, b = (
        Fake(store=Store([station("t1", hold_s=8.0)]), pos=(0.0, 0.0), home=(0.0, 10.0)),
        Idle(),
    )
    measured(ctx, b, [55.0, 47.0])
    assert ctx.planner.measures == [[((0.0, 0.0), (30.0, 40.0)), ((30.0, 40.0), (0.0, 10.0))]]
    assert b.step(ctx) is None
    # the planner's metres, the task's hold and the default pump time
    assert ctx.resources.checks == [(55.0, 47.0, 8.0 + CFG.pump_s, "the planner's routes")]
    assert [what for what, _ in ctx.autopilot.actions] == ["start task t1"]
    ctx.autopilot.run_actions()
    assert ctx.autopilot.calls == [("speed_for", None), ("prepare",)]  # no campaign speed
    assert ctx.store.calls == [("mark_active", "t1")] and ctx.task.task_id == "t1"
    assert ctx.went == [Next(S.PLANNING, "task_start")]


def test_nothing_starts_while_halted_without_a_pose_with_an_empty_queue_or_before_recovery():
    for ctx in (
        Fake(store=Store([station()]), halted=True),
        Fake(store=Store([station()], recovery_pending=True)),  # a full disk at start
        Fake(store=Store([station()]), ready_to_drive=False),
        Fake(store=Store([])),
    ):
        ctx.autopilot.armed = False
        assert Idle().step(ctx) is None
        assert ctx.autopilot.actions == [] and ctx.store.calls == []
        assert ctx.planner.measures == [] and ctx.events == []


def test_an_empty_queue_sends_a_boat_that_is_out_home():
    ctx = Fake(store=Store([]))
    assert Idle().step(ctx) == Next(S.RETURNING, "queue empty")
    assert Home().step(Fake(store=Store([]), state=S.HOME)) is None  # home already
    off = Fake(store=Store([]), cfg=CFG.model_copy(update={"return_home": False}))
    assert Idle().step(off) is None


def test_a_full_rack_takes_no_station_halts_and_goes_home():
    ctx = Fake(store=Store([station("t4"), station("t5")]), resources=Resources(3, used=3))
    assert Idle().step(ctx) == Next(S.RETURNING, "bottles_full")
    assert ctx.events == [("bottles_full", "the rack is full (3 of 3 bottles): 2 stations "
                           "stay queued")]  # fmt: skip
    assert ctx.halted and ctx.store.calls == [] and ctx.autopilot.actions == []
    assert ctx.planner.measures == []


def test_a_station_that_does_not_fit_in_the_battery_halts_and_goes_home_with_the_figures():
    ctx, b = Fake(store=Store([station("t2")]), resources=Resources(fits=False)), Idle()
    measured(ctx, b, [55.0, 47.0])
    assert b.step(ctx) == Next(S.RETURNING, "battery_low")
    [(kind, message)] = ctx.events
    assert kind == "battery_low" and message.startswith("station t2: 55 m there")
    assert "does not fit" in message and message.endswith("1 stations stay queued")
    assert ctx.halted and ctx.store.calls == [] and ctx.autopilot.actions == []
    # at home it stays home
    home, b = Fake(state=S.HOME, store=Store([station()]), resources=Resources(fits=False)), Home()
    b.step(home)  # parks: it is on the home point, still
    measured(home, b, [55.0, 47.0])
    assert b.step(home) is None and home.halted and home.kinds == ["battery_low"]


def test_without_a_route_the_straight_line_times_the_factor_is_used_and_said():
    ctx, b = Fake(store=Store([station(xy=(30.0, 40.0))]), pos=(0.0, 0.0), home=(0.0, 0.0)), Idle()
    measured(ctx, b, [None, 50.0])
    b.step(ctx)
    f = CFG.battery_distance_factor
    [(there, home_m, _, how)] = ctx.resources.checks
    assert (there, home_m) == (50.0 * f, 50.0)
    assert how == f"straight line x {f:g} where the planner had no route"
    ctx.autopilot.close()


def test_a_battery_the_autopilot_does_not_report_is_said_once_and_not_checked():
    ctx, b = (
        Fake(store=Store([station("t1"), station("t2")]), resources=Resources(fits=None)),
        Idle(),
    )
    measured(ctx, b, [10.0, 10.0])
    b.step(ctx)
    assert ctx.kinds == ["battery_unknown"] and len(ctx.autopilot.actions) == 1
    ctx.autopilot.close()
    ctx.autopilot.actions = []
    ctx.store.queued.pop(0)
    measured(ctx, b, [10.0, 10.0])
    b.step(ctx)
    assert ctx.kinds == ["battery_unknown"] and len(ctx.autopilot.actions) == 1
    ctx.autopilot.close()


def test_a_new_head_of_the_queue_while_measuring_is_measured_afresh():
    ctx, b = Fake(store=Store([station("t1", xy=(10.0, 0.0))])), Idle()
    b.step(ctx)
    ctx.store.queued.insert(0, station("urgent", xy=(0.0, 20.0)))
    b.step(ctx)
    assert [legs[0][1] for legs in ctx.planner.measures] == [(10.0, 0.0), (0.0, 20.0)]
    assert ctx.resources.checks == []


def test_home_settles_on_the_home_point_then_holds_and_disarms_before_taking_a_station():
    ctx, b = Fake(state=S.HOME, store=Store([station()]), pos=(3.5, 0.0), speed=1.2), Home()
    b.enter(ctx, "home")
    assert b.holds_point()  # the helm narrows the radii: Rover drives onto the point
    ctx.hold.applied = False  # the radii are narrowed a moment after HOME begins
    b.step(ctx)
    b.step(ctx)
    assert ctx.autopilot.gotos == [(0.0, 0.0)]  # the point, once: Rover drives onto it
    ctx.pos, ctx.speed = (0.1, -0.3), 0.1
    b.step(ctx)
    assert ("park",) not in ctx.autopilot.calls  # on the point, still, not held there yet
    ctx.hold.applied = True
    ctx.pos, ctx.speed = (0.0, -1.8), 0.5
    b.step(ctx)
    b.step(ctx)
    assert ctx.autopilot.gotos == [(0.0, 0.0)] * 2  # once more, narrowed; Rover holds it
    assert ctx.planner.measures == []  # nothing taken before it is parked
    # CI: 1.8 m past home towards the launch shore, at 0.5 m/s; parked there, it coasted ashore
    for pos, speed in (((0.0, -1.8), 0.5), ((0.0, -1.8), 0.1), ((0.1, -0.3), 0.5)):
        ctx.pos, ctx.speed = pos, speed
        b.step(ctx)
        assert ("park",) not in ctx.autopilot.calls
    ctx.speed = 0.1
    b.step(ctx)
    assert ctx.autopilot.calls[-1] == ("park",) and not b.holds_point()
    assert ctx.autopilot.gotos == [(0.0, 0.0)] * 2
    b.step(ctx)  # parked: a station sets it off again, after the checks
    assert len(ctx.planner.measures) == 1


def test_home_parks_after_a_while_even_if_it_cannot_settle_and_at_once_when_disarmed():
    ctx, b = Fake(state=S.HOME, pos=(5.0, 0.0), speed=1.0), Home()
    b.enter(ctx, "home")
    ctx.t += 14.0
    b.step(ctx)
    assert ("park",) not in ctx.autopilot.calls
    ctx.t += 1.0
    b.step(ctx)
    assert ("park",) not in ctx.autopilot.calls  # off the point after SETTLE_S, but at speed
    ctx.speed = 0.3
    b.step(ctx)
    assert ("park",) not in ctx.autopilot.calls  # still too fast: it would coast on
    ctx.speed = 0.15
    b.step(ctx)
    assert ctx.autopilot.calls[-1] == ("park",)  # still: parked where it is
    ctx, b = Fake(state=S.HOME, pos=(5.0, 0.0), speed=1.0), Home()
    b.enter(ctx, "home")
    ctx.t += 59.0
    b.step(ctx)
    assert ("park",) not in ctx.autopilot.calls
    ctx.t += 1.0
    b.step(ctx)
    assert ctx.autopilot.calls[-1] == ("park",)  # SETTLE_MAX_S: parked even at speed
    off, b = Fake(state=S.HOME, pos=(5.0, 0.0), speed=1.0), Home()
    off.autopilot.armed = False
    b.enter(off, "resume")
    b.step(off)
    assert off.autopilot.calls == []


def test_a_fleet_station_waits_for_the_fleets_lease_and_starts_once_taken_under_it():
    from usvd.mission.lease import FleetLease

    fleet = SimpleNamespace(**vars(station("f1")), epoch=7, status="queued")
    lease = FleetLease(10.0)
    ctx = Fake(store=Store([fleet]), lease=lease, home=None)
    b = Idle()
    for _ in range(3):
        assert b.step(ctx) is None
    assert ctx.kinds == ["fleet_lease_wait"]  # said once
    assert ctx.autopilot.actions == [] and ctx.planner.measures == []
    lease.renew("fleet", {"f1": 7}, {})
    lease.commit(("f1", 7), busy=False)
    measured(ctx, b, [50.0])
    assert b.step(ctx) is None
    assert [what for what, _ in ctx.autopilot.actions] == ["start task f1"]
    ctx.autopilot.close()
