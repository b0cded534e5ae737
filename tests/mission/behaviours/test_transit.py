"""TRANSIT drives the carrot along the route, keeps the route up to date with the map,
arrives in STATION_KEEPING, and re-plans (then fails) when it makes no progress."""

import math

import numpy as np
import pytest

from usvd.control.route import NoRoute
from usvd.grid import FREE, OBSTACLE, OccupancyGrid
from usvd.mission.behaviours import Next, Transit
from usvd.mission.behaviours.headway import (
    AGROUND_S,
    AGROUND_TRIES,
    BACK_OFF_M_S,
    BACK_OFF_S,
    HELD_RANGE_M,
    HELD_S,
    HELD_TRIES,
    STUCK_S,
    STUCK_TRIES,
    contact_ahead,
)
from usvd.mission.state import MissionState as S
from usvd.services.planner import Done

from .fake import Fake, route, task


def transit(**kw) -> Fake:
    ctx = Fake(state=S.TRANSIT, task=task(), **kw)
    ctx.adopt(route((0.0, 0.0), (50.0, 0.0)), "task_start", "planned")
    ctx.adopted.clear()
    return ctx


def test_it_steers_for_the_carrot_ahead_on_the_route():
    ctx = transit(pos=(10.0, 1.0))
    assert Transit().step(ctx) is None
    assert ctx.autopilot.gotos == [(16.0, 0.0)]  # 3 capture radii ahead on the path


def test_within_the_capture_radius_of_the_point_it_arrives():
    ctx = transit(pos=(49.0, 0.5))
    assert Transit().step(ctx) == Next(S.STATION_KEEPING, "arrived")
    assert ctx.autopilot.gotos == []


def test_not_armed_in_guided_it_makes_ready_before_driving():
    ctx = transit(pos=(10.0, 0.0))
    ctx.autopilot.driving = False
    Transit().step(ctx)
    assert ctx.autopilot.calls == [("drive_ready", "GUIDED and armed")]


def test_a_carrot_behind_a_moving_boat_brakes_where_it_is_first():
    ctx = transit(pos=(10.0, 0.0), speed=1.5, heading_deg=270.0)  # heading west, route east
    Transit().step(ctx)
    assert ctx.autopilot.gotos == [(10.0, 0.0)]
    ctx.speed = 0.3  # slow now: turn round towards the carrot
    Transit().step(ctx)
    assert ctx.autopilot.gotos[-1] == (16.0, 0.0)


def test_map_changes_go_to_the_planner_and_a_replanned_route_is_adopted():
    ctx, b = transit(pos=(10.0, 0.0)), Transit()
    b.step(ctx)
    assert [(leg, pos) for _, pos, leg in ctx.planner.updates] == [(0, (10.0, 0.0))]
    detour = route((10.0, 0.0), (20.0, 10.0), (50.0, 0.0))
    ctx.planner.finish(Done(ctx.route, (detour, True)))
    b.step(ctx)
    assert ctx.adopted == [("map_changed", "replan")] and ctx.route is detour


def test_while_a_slow_update_runs_the_boat_stays_stopped():
    ctx, b = transit(pos=(10.0, 0.0)), Transit()
    ctx.planner.update(ctx.route, (10.0, 0.0), 0)
    ctx.planner.slow = True
    b.step(ctx)
    b.step(ctx)
    assert ctx.autopilot.gotos == [(10.0, 0.0)]  # the stop, and no carrot meanwhile


def test_no_way_to_the_point_any_more_fails_the_task():
    ctx = transit()
    ctx.planner.finish(Done(ctx.route, error=NoRoute("blocked")))
    assert Transit().step(ctx) is None and ctx.ended == ["failed: blocked"]


def test_no_progress_re_plans_and_after_the_last_try_fails_the_task():
    ctx, b = transit(pos=(10.0, 0.0), speed=1.0), Transit()  # under way, no closer
    for tries in range(1, STUCK_TRIES + 1):
        ctx.progress = (40.0, None)
        assert b.step(ctx) is None  # the clock starts
        ctx.t += STUCK_S
        nxt = b.step(ctx)
        assert ctx.kinds.count("no_progress") == tries
        if tries < STUCK_TRIES:
            assert nxt == Next(S.PLANNING, "no_progress")
    assert nxt is None and ctx.ended == [f"failed: no progress after {STUCK_TRIES} re-plans"]


def test_resuming_plans_again_from_where_the_boat_is():
    ctx = transit()
    assert Transit().resume(ctx) == Next(S.PLANNING, "resume")
    assert ctx.autopilot.calls == [("drive_ready", "GUIDED")]


def test_held_by_the_autopilots_avoidance_it_maps_what_the_proximity_sees_and_re_plans():
    ctx, b = transit(pos=(10.0, 0.0), proximity_ahead=2.0), Transit()
    assert b.step(ctx) is None  # the clock starts
    ctx.t += HELD_S
    assert b.step(ctx) == Next(S.PLANNING, "held by the autopilot's avoidance")
    assert ctx.mapped_ahead == [HELD_RANGE_M]
    assert ctx.kinds == ["avoidance_hold"]  # not counted as no progress


def test_re_plans_for_map_changes_are_no_progress():
    """The map keeps changing round a boat that stands still (its sensor maps a cell now and
    then): each change re-plans, none restarts the no-progress clock."""
    ctx, b = transit(pos=(10.0, 0.0), yaw_rate_deg_s=20.0), Transit()  # turning on the spot
    assert b.step(ctx) is None  # the clock starts
    for k in range(5):
        ctx.t += STUCK_S / 6
        detour = route((10.0, 0.0), (12.0, 6.0 + k), (50.0, 0.0))
        ctx.planner.finish(Done(ctx.route, (detour, True)))
        assert b.step(ctx) is None and ctx.route is detour
    ctx.t += STUCK_S / 6
    assert b.step(ctx) == Next(S.PLANNING, "no_progress")
    assert ctx.adopted == [("map_changed", "replan")] * 5


def test_a_hold_is_found_on_the_route_the_boat_follows():
    """Slowed for HELD_S, then a re-plan for a map change: the hold waits until the boat has
    had HELD_S on the new route (it turns onto it first), then counts from the last progress."""
    ctx, b = transit(pos=(10.0, 0.0), proximity_ahead=2.0), Transit()
    b.step(ctx)
    ctx.t += HELD_S
    ctx.planner.finish(Done(ctx.route, (route((10.0, 0.0), (10.0, 20.0), (50.0, 0.0)), True)))
    assert b.step(ctx) is None and "avoidance_hold" not in ctx.kinds
    ctx.t += HELD_S / 2
    ctx.pos = (10.0, 3.0)  # 3 m along the detour
    assert b.step(ctx) is None
    ctx.t += HELD_S - 0.1
    assert b.step(ctx) is None and "avoidance_hold" not in ctx.kinds
    ctx.t += 0.1
    assert b.step(ctx) == Next(S.PLANNING, "held by the autopilot's avoidance")


def test_stopped_with_nothing_off_the_bow_is_no_avoidance_hold():
    ctx, b = transit(pos=(10.0, 0.0), proximity_ahead=HELD_RANGE_M + 1.0), Transit()
    assert b.step(ctx) is None
    ctx.t += HELD_S
    assert b.step(ctx) is None and "avoidance_hold" not in ctx.kinds
    ctx.t += AGROUND_S - HELD_S
    assert b.step(ctx) is None and ctx.kinds == ["aground"]  # held by something: backs off


def test_with_nothing_new_off_the_bow_it_looks_again_hold_s_later_not_every_tick():
    """The proximity shows nothing the map lacks (map_ahead: None): no hold; the boat keeps
    turning, and the proximity is looked at again HELD_S later."""
    ctx, b = transit(pos=(10.0, 0.0), proximity_ahead=None), Transit()
    b.step(ctx)
    ctx.t += HELD_S
    b.step(ctx)
    ctx.t += HELD_S / 2
    b.step(ctx)
    assert len(ctx.mapped_ahead) == 1 and "avoidance_hold" not in ctx.kinds
    ctx.proximity_ahead = 2.0  # something new now
    ctx.t += HELD_S / 2
    assert b.step(ctx) == Next(S.PLANNING, "held by the autopilot's avoidance")


def test_moving_boat_is_not_held_however_near_the_obstacle():
    ctx, b = transit(pos=(10.0, 0.0), proximity_ahead=1.0, speed=1.0), Transit()
    assert b.step(ctx) is None
    ctx.t += HELD_S
    assert b.step(ctx) is None and ctx.mapped_ahead == []


def test_avoidance_holds_are_re_planned_a_few_times_then_no_progress_takes_over():
    ctx, b = transit(pos=(10.0, 0.0), proximity_ahead=2.0), Transit()
    for _ in range(HELD_TRIES):
        b.step(ctx)
        ctx.t += HELD_S
        assert b.step(ctx) == Next(S.PLANNING, "held by the autopilot's avoidance")
    ctx.yaw_rate_deg_s = 20.0  # turning on the spot: not aground
    ctx.t += STUCK_S
    assert b.step(ctx) == Next(S.PLANNING, "no_progress")


def test_aground_it_backs_off_astern_on_its_heading_then_plans_again_from_there():
    """Stopped, not turning, no closer for AGROUND_S while driven: the bow is on something
    (Rover would push on against it for ever). Astern at BACK_OFF_M_S on the heading it has for
    BACK_OFF_S, then a stop where it is and a fresh plan from there."""
    ctx, b = transit(pos=(10.0, 0.0), heading_deg=80.0), Transit()
    assert b.step(ctx) is None  # the clock starts
    ctx.t += AGROUND_S
    ctx.autopilot.calls.clear()
    assert b.step(ctx) is None
    assert ctx.kinds == ["aground"]  # not counted as no progress
    assert ctx.autopilot.calls == [("drive_on_heading", -BACK_OFF_M_S, 80.0)]
    ctx.pos, ctx.heading_deg = (9.0, -0.2), 75.0  # astern; the heading it backs on is kept
    ctx.t += BACK_OFF_S / 2
    assert b.step(ctx) is None
    assert ctx.autopilot.calls[-1] == ("drive_on_heading", -BACK_OFF_M_S, 80.0)
    ctx.t += BACK_OFF_S / 2
    assert b.step(ctx) == Next(S.PLANNING, "backed off after running aground")
    assert ctx.autopilot.calls[-1] == ("goto", (9.0, -0.2))


def test_not_aground_while_under_way_turning_or_stopped_for_the_planner():
    for kw in ({"speed": 1.0}, {"yaw_rate_deg_s": 20.0}):
        ctx, b = transit(pos=(10.0, 0.0), **kw), Transit()
        b.step(ctx)
        ctx.t += AGROUND_S
        assert b.step(ctx) is None and "aground" not in ctx.kinds
    ctx, b = transit(pos=(10.0, 0.0)), Transit()
    b.step(ctx)
    ctx.planner.plan((10.0, 0.0), (50.0, 0.0))
    ctx.planner.held = True  # stopped on purpose until a slow plan is in
    ctx.t += AGROUND_S
    assert b.step(ctx) is None and "aground" not in ctx.kinds


def test_backing_off_is_tried_a_few_times_per_task_then_no_progress_takes_over():
    ctx, b = transit(pos=(10.0, 0.0)), Transit()
    for _ in range(AGROUND_TRIES):
        b.step(ctx)
        ctx.t += AGROUND_S
        b.step(ctx)
        ctx.t += BACK_OFF_S
        assert b.step(ctx) == Next(S.PLANNING, "backed off after running aground")
        b.enter(ctx, "backed off after running aground")  # back in TRANSIT on the new plan
    ctx.t += STUCK_S
    b.step(ctx)
    ctx.t += STUCK_S
    assert b.step(ctx) == Next(S.PLANNING, "no_progress")
    assert ctx.kinds.count("aground") == AGROUND_TRIES


def shore_to_the_west() -> OccupancyGrid:
    cells = np.full((20, 20), FREE, np.uint8)
    cells[:, :5] = OBSTACLE  # 2 m cells: land west of x = 9
    return OccupancyGrid(cells, 2.0)


@pytest.mark.parametrize(
    ("heading_deg", "ahead"), [(270.0, True), (300.0, True), (90.0, False), (32.0, False)]
)
def test_what_the_boat_is_on_is_the_maps_nearest_obstacle_ahead_or_astern(heading_deg, ahead):
    # 0.65 m off the shore: bow on it heading west; the stern swung onto it heading 32
    assert contact_ahead(shore_to_the_west(), (9.65, 20.0), math.radians(heading_deg)) is ahead


def test_nothing_on_the_map_near_it_is_the_bow_on_something_the_map_lacks():
    assert contact_ahead(shore_to_the_west(), (30.0, 20.0), math.radians(90.0))
    assert contact_ahead(None, (30.0, 20.0), math.radians(270.0))


def test_aground_with_the_shore_astern_it_backs_off_ahead():
    ctx, b = transit(pos=(9.65, 20.0), heading_deg=32.0), Transit()
    ctx.route.grid = shore_to_the_west()
    b.step(ctx)
    ctx.t += AGROUND_S
    ctx.autopilot.calls.clear()
    assert b.step(ctx) is None and ctx.kinds == ["aground"]
    assert ctx.autopilot.calls == [("drive_on_heading", BACK_OFF_M_S, 32.0)]
