"""PLANNING asks for one plan at a time from a current pose, follows it in TRANSIT, and
fails the task when there is no way."""

from usvd.control.route import NoRoute
from usvd.mission.behaviours import Next, Planning
from usvd.mission.state import MissionState as S
from usvd.services.planner import Done

from .fake import Fake, route, task


def planning(**kw) -> Fake:
    return Fake(state=S.PLANNING, task=task(), **kw)


def test_entering_plans_from_the_boat_to_the_point_and_the_route_is_followed():
    ctx, b = planning(pos=(1.0, 2.0)), Planning()
    b.enter(ctx, "task_start")
    assert ctx.planner.plans == [((1.0, 2.0), (50.0, 0.0))]
    assert b.step(ctx) is None  # still planning
    r = route((1.0, 2.0), (50.0, 0.0))
    ctx.planner.finish(Done(None, r))
    assert b.step(ctx) == Next(S.TRANSIT, "task_start")
    assert ctx.adopted == [("task_start", "planned")] and ctx.route is r


def test_a_plan_for_another_reason_is_published_as_a_replan():
    ctx, b = planning(), Planning()
    b.enter(ctx, "no_progress")
    ctx.planner.finish(Done(None, route((0, 0), (50, 0))))
    assert b.step(ctx) == Next(S.TRANSIT, "no_progress")
    assert ctx.adopted == [("no_progress", "replan")]


def test_without_a_current_pose_it_waits_and_plans_once_the_pose_is_good():
    ctx, b = planning(ready_to_drive=False), Planning()
    b.enter(ctx, "task_start")
    assert b.step(ctx) is None and ctx.planner.plans == []
    ctx.ready_to_drive = True
    b.step(ctx)
    assert len(ctx.planner.plans) == 1 and b.reason == "task_start"


def test_no_way_to_the_point_fails_the_task():
    ctx, b = planning(), Planning()
    b.enter(ctx, "task_start")
    ctx.planner.finish(Done(None, error=NoRoute("the point is walled in")))
    assert b.step(ctx) is None
    assert ctx.kinds == ["plan_failed"] and ctx.ended == ["failed: the point is walled in"]


def test_a_slow_plan_stops_the_boat_once_until_it_is_in():
    ctx, b = planning(pos=(3.0, 4.0)), Planning()
    b.enter(ctx, "task_start")
    ctx.planner.slow = True
    b.step(ctx)
    b.step(ctx)
    assert ctx.autopilot.gotos == [(3.0, 4.0)] and ctx.planner.held


def test_an_update_answer_for_a_route_given_up_is_ignored_and_it_plans_afresh():
    ctx, b = planning(), Planning()
    b.reason = ""
    ctx.planner.finish(Done(route((0, 0), (1, 1)), (route((0, 0), (1, 1)), True)))
    assert b.step(ctx) is None and ctx.adopted == []
    assert len(ctx.planner.plans) == 1 and b.reason == "resume"


def test_resuming_drops_the_old_job_makes_ready_and_plans_from_here():
    ctx, b = planning(), Planning()
    ctx.planner.job, ctx.planner.busy = "stale", True
    assert b.resume(ctx) is None
    assert ctx.autopilot.calls == [("drive_ready", "GUIDED")]
    assert len(ctx.planner.plans) == 1 and b.reason == "resume"
