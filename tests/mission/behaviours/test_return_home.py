"""RETURNING plans home from where the boat is, drives the route, and keeps station at home;
stalled on the way (aground, held, no progress) it plans home again from where it is; no way
home, or no progress after the last re-plan, is a fault."""

from usvd.control.route import NoRoute
from usvd.mission.behaviours import Next, ReturnHome
from usvd.mission.behaviours.headway import (
    AGROUND_S,
    BACK_OFF_M_S,
    BACK_OFF_S,
    HELD_S,
    STUCK_S,
    STUCK_TRIES,
)
from usvd.mission.state import MissionState as S
from usvd.services.planner import Done

from .fake import CFG, Fake, Store, route, task


def returning(**kw) -> Fake:
    return Fake(state=S.RETURNING, pos=(40.0, 0.0), home=(0.0, 0.0), **kw)


def on_the_way(**kw) -> tuple[Fake, ReturnHome]:
    """Entered RETURNING, the route home adopted, 30 m to go."""
    ctx, b = returning(**kw), ReturnHome()
    b.enter(ctx, "rtl")
    ctx.adopt(route((40.0, 0.0), (0.0, 0.0)), "rtl", "planned")
    ctx.pos = (30.0, 0.0)
    return ctx, b


def test_it_plans_home_then_follows_the_way_home():
    ctx, b = returning(), ReturnHome()
    assert b.step(ctx) is None and ctx.planner.plans == [((40.0, 0.0), (0.0, 0.0))]
    assert b.step(ctx) is None and len(ctx.planner.plans) == 1  # one job at a time
    ctx.planner.finish(Done(None, route((40.0, 0.0), (0.0, 0.0))))
    b.step(ctx)
    assert ctx.adopted == [("rtl", "planned")] and ctx.autopilot.gotos == [(34.0, 0.0)]


def test_in_rtl_with_land_on_the_line_home_it_waits_in_loiter_for_the_route():
    ctx, b = returning(land_between=True), ReturnHome()
    ctx.autopilot.driving, ctx.autopilot.mode_now = False, "RTL"
    b.step(ctx)
    assert ctx.planner.plans and ctx.autopilot.calls == [("mode", "LOITER")]
    ctx.autopilot.mode_now = "LOITER"
    b.step(ctx)
    assert ctx.autopilot.calls == [("mode", "LOITER")]  # once
    ctx.planner.finish(Done(None, route((40.0, 0.0), (0.0, 0.0))))
    b.step(ctx)
    assert ctx.autopilot.calls[-1] == ("drive_ready", "GUIDED and armed")  # the route, in GUIDED


def test_in_rtl_with_the_line_home_clear_rover_drives_it_until_the_route_is_in():
    ctx, b = returning(), ReturnHome()
    ctx.autopilot.driving, ctx.autopilot.mode_now = False, "RTL"
    b.step(ctx)
    assert ctx.planner.plans and ctx.autopilot.calls == []


def test_no_plan_without_a_pose_good_to_drive_on():
    ctx = returning(ready_to_drive=False)
    ReturnHome().step(ctx)
    assert ctx.planner.plans == []


def test_home_within_two_capture_radii_is_home():
    ctx, b = returning(), ReturnHome()
    ctx.adopt(route((40.0, 0.0), (0.0, 0.0)), "rtl", "planned")
    ctx.pos = (3.9, 0.0)
    assert b.step(ctx) == Next(S.HOME, "home")
    b.exit(ctx, S.HOME)
    assert ctx.route is None and ctx.follower is None
    assert ctx.autopilot.calls == []  # HOME parks the boat


def test_within_five_capture_radii_of_home_the_radii_are_narrowed_for_the_settle():
    ctx, b = returning(), ReturnHome()
    ctx.adopt(route((40.0, 0.0), (0.0, 0.0)), "rtl", "planned")
    b.step(ctx)
    assert not b.holds_point()  # 40 m out: Rover's own radii
    ctx.pos = (9.9, 0.0)
    b.step(ctx)
    assert b.holds_point()  # so Rover slows for home itself, not from 2 m out
    ctx.pos = (1.0, 0.0)
    assert b.step(ctx) == Next(S.HOME, "home")
    b.exit(ctx, S.HOME)
    assert not b.holds_point()  # HOME holds it from here


def test_without_return_home_it_keeps_station_on_home_itself_instead():
    ctx, b = returning(cfg=CFG.model_copy(update={"return_home": False})), ReturnHome()
    ctx.adopt(route((40.0, 0.0), (0.0, 0.0)), "rtl", "planned")
    ctx.pos = (3.9, 0.0)
    assert b.step(ctx) == Next(S.IDLE, "home")
    b.exit(ctx, S.IDLE)
    # GUIDED to home, where Rover loiters: not LOITER, which holds where the boat would stop
    assert ctx.route is None and ctx.autopilot.calls == [("goto", (0.0, 0.0))]


def test_without_return_home_come_home_in_rovers_rtl_it_loiters_there():
    ctx, b = returning(cfg=CFG.model_copy(update={"return_home": False})), ReturnHome()
    ctx.autopilot.driving = False  # the way home not planned yet: still in RTL
    ctx.pos = (3.9, 0.0)
    assert b.step(ctx) == Next(S.IDLE, "home")
    b.exit(ctx, S.IDLE)
    assert ctx.autopilot.calls == [("mode", "LOITER")]


def test_a_station_queued_on_the_way_home_from_an_empty_queue_is_taken_at_once():
    ctx, b = returning(store=Store([task("late")])), ReturnHome()
    b.enter(ctx, "queue empty")
    ctx.adopt(route((40.0, 0.0), (0.0, 0.0)), "queue empty", "planned")
    assert b.step(ctx) == Next(S.IDLE, "a station was queued")
    b.exit(ctx, S.IDLE)
    assert ctx.route is None and ctx.autopilot.calls == []  # IDLE takes it from here
    # halted (rtl, a full rack, a low battery): home first
    halted = returning(store=Store([task("late")]), halted=True)
    assert ReturnHome().step(halted) is None and halted.planner.plans


def test_no_way_home_loiters_and_faults():
    ctx, b = returning(), ReturnHome()
    b.step(ctx)
    ctx.planner.finish(Done(None, error=NoRoute("walled in")))
    assert b.step(ctx) is None
    assert ctx.events == [("plan_failed", "no way home: walled in")]
    assert ctx.autopilot.calls == [("mode", "LOITER")]
    assert ctx.ended == ["fault: no way home: walled in"]


def test_resuming_plans_home_again_from_here_in_rtl_meanwhile():
    ctx = returning()
    ctx.adopt(route((40.0, 0.0), (0.0, 0.0)), "rtl", "planned")
    ctx.planner.job = "old"
    assert ReturnHome().resume(ctx) is None
    assert ctx.route is None and ctx.planner.job is None
    assert ctx.autopilot.calls == [("mode", "RTL")]


def test_aground_on_the_way_home_it_backs_off_then_plans_home_again_from_there():
    ctx, b = on_the_way(heading_deg=270.0)
    assert b.step(ctx) is None  # the clock starts
    ctx.t += AGROUND_S
    ctx.autopilot.calls.clear()
    assert b.step(ctx) is None and ctx.kinds == ["aground"]
    assert ctx.autopilot.calls == [("drive_on_heading", -BACK_OFF_M_S, 270.0)]
    ctx.pos = (31.0, 0.0)  # astern
    ctx.t += BACK_OFF_S
    assert b.step(ctx) is None
    assert ctx.autopilot.calls[-1] == ("goto", (31.0, 0.0)) and ctx.route is None
    assert b.step(ctx) is None and ctx.planner.plans[-1] == ((31.0, 0.0), (0.0, 0.0))


def test_held_by_the_autopilots_avoidance_on_the_way_home_it_maps_it_and_plans_again():
    ctx, b = on_the_way(proximity_ahead=2.0)
    b.step(ctx)
    ctx.t += HELD_S
    assert b.step(ctx) is None and ctx.kinds == ["avoidance_hold"] and ctx.route is None
    assert b.step(ctx) is None and ctx.planner.plans[-1] == ((30.0, 0.0), (0.0, 0.0))


def test_no_progress_home_plans_again_then_after_the_last_try_loiters_and_faults():
    ctx, b = on_the_way(yaw_rate_deg_s=20.0)  # turning on the spot: not aground
    for tries in range(1, STUCK_TRIES + 1):
        assert b.step(ctx) is None  # the clock starts (on a fresh route after the first)
        ctx.t += STUCK_S
        assert b.step(ctx) is None and ctx.kinds.count("no_progress") == tries
        if tries < STUCK_TRIES:
            assert ctx.route is None and ctx.ended == []
            b.step(ctx)  # plans home again
            ctx.planner.finish(Done(None, route((30.0, 0.0), (0.0, 0.0))))
    assert ctx.autopilot.calls[-1] == ("mode", "LOITER")
    assert ctx.ended == [f"fault: no progress home after {STUCK_TRIES} re-plans"]


def test_each_trip_home_counts_its_re_plans_afresh():
    ctx, b = on_the_way(yaw_rate_deg_s=20.0)
    for _ in range(STUCK_TRIES - 1):
        b.step(ctx)
        ctx.t += STUCK_S
        b.step(ctx)
        b.step(ctx)
        ctx.planner.finish(Done(None, route((30.0, 0.0), (0.0, 0.0))))
    b.exit(ctx, S.IDLE)
    b.enter(ctx, "queue empty")  # a later trip home
    ctx.adopt(route((30.0, 0.0), (0.0, 0.0)), "queue empty", "planned")
    b.step(ctx)
    ctx.t += STUCK_S
    assert b.step(ctx) is None and ctx.kinds.count("no_progress") == STUCK_TRIES
    assert ctx.ended == [] and ctx.route is None  # planning again, no fault
