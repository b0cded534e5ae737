"""PathFollower: line of sight along each leg, corners driven through and not cut, waypoints in
order, stopping at the goal."""

import math

import numpy as np
import pytest

from usvd.control.follower import PathFollower

L_PATH = [(0.0, 0.0), (20.0, 0.0), (20.0, 20.0)]


def test_carrot_is_lookahead_ahead_on_the_current_leg():
    f = PathFollower(L_PATH, capture_radius=2.0, lookahead=5.0)
    g = f.update(3.0, 1.0)
    assert g.target == pytest.approx((8.0, 0.0))
    assert g.waypoint == 1
    assert g.cross_track == pytest.approx(1.0)
    assert g.distance_to_goal == pytest.approx(17.0 + 20.0)
    assert not g.arrived


def test_at_a_corner_the_target_goes_on_past_it_along_the_leg_not_round_it():
    f = PathFollower(L_PATH, capture_radius=2.0, lookahead=5.0)
    assert f.corner.tolist() == [False, True, False]
    g = f.update(17.0, 0.0)
    assert g.target == pytest.approx((22.0, 0.0))  # 5 m ahead: 3 to the corner, 2 past it
    g = f.update(19.0, 0.5)
    assert g.waypoint == 1  # inside the capture radius, but not past the corner yet
    assert g.target == pytest.approx((24.0, 0.0))  # at most 2 capture radii past it


def test_the_next_leg_begins_once_the_boat_is_past_the_corner():
    f = PathFollower(L_PATH, capture_radius=2.0, lookahead=5.0)
    f.update(19.0, 0.5)
    g = f.update(20.2, 0.3)
    assert g.waypoint == 2
    assert g.target == pytest.approx((20.0, 5.3))


def test_a_gentle_bend_is_not_a_corner_the_target_flows_round_it():
    f = PathFollower([(0.0, 0.0), (20.0, 0.0), (40.0, 2.0)], capture_radius=2.0, lookahead=5.0)
    assert not f.corner.any()
    target = f.update(17.0, 0.0).target
    assert target[0] > 20.0 and target[1] > 0.0  # on the second leg


def test_a_corner_that_cannot_be_driven_through_is_a_plain_waypoint():
    # land just past the corner: the target stops at the corner and is taken within the radius
    def is_clear(p, q):
        return q[0] <= 20.5

    f = PathFollower(L_PATH, capture_radius=2.0, lookahead=5.0, is_clear=is_clear)
    assert f.update(17.0, 0.0).target == pytest.approx((20.0, 0.0))
    g = f.update(18.5, 0.0)
    assert g.waypoint == 2 and g.target[1] > 0.0


def test_waypoint_passed_wide_is_still_captured():
    f = PathFollower(L_PATH, capture_radius=1.0, lookahead=3.0)
    assert f.update(22.0, 4.0).waypoint == 2  # beyond the end of leg 0, outside the radius


def test_waypoints_are_captured_in_order_not_by_proximity():
    # a path that comes back close to its start: the late waypoint is not taken early
    path = [(0, 0), (10, 0), (10, 10), (0, 10), (0, 2)]
    f = PathFollower(path, capture_radius=2.5, lookahead=2.0)
    assert f.update(1.0, 0.5).waypoint == 1


def test_the_last_target_is_the_goal_and_arrival_needs_the_capture_radius():
    f = PathFollower(L_PATH, capture_radius=2.0, lookahead=5.0)
    f.update(20.5, 0.0)
    assert f.update(20.0, 12.0).target == pytest.approx((20.0, 17.0))  # still on the leg
    g = f.update(19.0, 16.0)
    assert g.target == pytest.approx((20.0, 20.0)) and not g.arrived
    g = f.update(20.5, 18.5)
    assert g.arrived and g.target == pytest.approx((20.0, 20.0))


def test_single_point_path_targets_the_point():
    f = PathFollower([(5.0, 5.0)], capture_radius=1.0, lookahead=5.0)
    g = f.update(0.0, 0.0)
    assert g.target == (5.0, 5.0) and not g.arrived
    assert f.update(5.0, 2.0).target == (5.0, 5.0)
    assert f.update(5.5, 5.0).arrived


def test_following_a_path_with_a_point_boat_reaches_the_goal():
    """Drive a kinematic point at the target: it ends inside the capture radius, on the path."""
    path = np.array([(0, 0), (30, 0), (30, 30), (60, 30)], dtype=float)
    f = PathFollower(path, capture_radius=2.0, lookahead=4.0)
    p = np.array([0.0, 0.0])
    worst = 0.0
    for _ in range(1000):
        g = f.update(*p)
        worst = max(worst, g.cross_track)
        if g.arrived:
            break
        d = np.array(g.target) - p
        p = p + d / max(np.hypot(*d), 1e-9) * min(0.5, np.hypot(*d))
    assert g.arrived
    assert math.hypot(*(p - path[-1])) <= 2.0
    assert worst < 0.5  # it drives round the corners, not across them


@pytest.mark.parametrize(
    "args",
    [([], 1.0, 1.0), ([(0, 0), (math.nan, 1)], 1.0, 1.0), (L_PATH, 0.0, 1.0), (L_PATH, 1.0, -1)],
)
def test_bad_paths_and_parameters_are_refused(args):
    with pytest.raises(ValueError):
        PathFollower(*args)


def test_target_comes_closer_when_the_line_to_it_is_not_clear():
    # off the leg, with the line to anything beyond x = 14 pretended blocked: halved to 4 m
    def is_clear(p, q):
        return q[0] <= 14.0

    f = PathFollower([(0.0, 0.0), (40.0, 0.0)], 1.0, lookahead=8.0, is_clear=is_clear)
    assert f.update(10.0, 5.0).target == pytest.approx((14.0, 0.0))


def guided_sim(truth, route, config):
    """The simulated Rover (`sim.autopilot`, in process) at the route's start, facing its first
    leg, its EKF ready, armed in GUIDED."""
    from sim.autopilot import SimAutopilot
    from sim.autopilot.modes import GUIDED

    (x0, y0), (x1, y1) = route.waypoints[0], route.waypoints[1]
    sim = SimAutopilot(truth, (x0, y0), math.atan2(x1 - x0, y1 - y0), (47.0, 8.0), config,
                       log=lambda text: None)  # fmt: skip
    while not sim.ekf_ready:
        sim.step()
    assert sim.set_mode(GUIDED)
    sim.armed = True
    return sim


def drive(truth, route, seed: int, lag_m: float = 0.0, steps: int = 15000) -> np.ndarray:
    """The simulated Rover (`sim.autopilot`, in process, in its seeded current and breeze) in
    GUIDED, given the follower's target at 10 Hz from the autopilot's own position estimate
    (`lag_m` behind it along the course); the boat's true track until it arrives."""
    from sim.autopilot import SimConfig

    sim = guided_sim(truth, route, SimConfig(seed=seed, gps_fix_s=0.5, ekf_s=1.0))
    f = PathFollower(route.waypoints, 2.0, 6.0, route.is_clear)
    track = []
    for i in range(steps):
        if i % 5 == 0:
            (x, y), (ve, vn) = sim.position(), sim.boat.ground_velocity()
            speed = max(math.hypot(ve, vn), 1e-9)
            g = f.update(x - lag_m * ve / speed, y - lag_m * vn / speed)
            if g.arrived:
                return np.array(track)
            sim.guidance.set_destination(*g.target)
        sim.step()
        track.append((sim.boat.state.x, sim.boat.state.y))
    raise AssertionError(f"not arrived after {steps * 0.02:.0f} s, at {track[-1]}")


def wall_route():
    from usvd.control.route import RoutePlanner
    from usvd.grid import OBSTACLE, OccupancyGrid

    cells = np.zeros((60, 60), np.uint8)
    cells[0:40, 28:32] = OBSTACLE  # 2 m cells: a wall 80 m out from the south shore
    truth = OccupancyGrid(cells, 2.0)
    return truth, RoutePlanner("hybrid", 3.0, clearance=None).plan(
        truth, (40.0, 20.0), (80.0, 20.0)
    )


@pytest.mark.parametrize(("seed", "lag_m"), [(0, 1.5), (1, 0.0), (3, 0.0)])
def test_round_the_end_of_a_wall_the_boat_keeps_the_safety_distance_in_wind(seed, lag_m):
    """The paper's route (no clearance cost) runs on the inflated boundary, 3 m off the wall's
    end, turning 78 degrees twice there; followed leg by leg, the boat's true track stays at least
    2.5 m from the wall (a carrot on the path ahead cut it to 2.44 m with seed 3), also when
    the position it is given lags the autopilot's own."""
    from sim.clearance import clearance

    truth, route = wall_route()
    track = drive(truth, route, seed, lag_m)
    assert clearance(truth, track).min() >= 3.0 - 0.5


def lake_route():
    """The e2e tests' small lake (tests/e2e/conftest.py) and the route from its launch cell
    across it: north-east along a leg aimed at a charted rock (cells 11-12, 25-26), then north
    at the corner (44, 20), 5 m short of the rock."""
    from sim.world import random_lake
    from usvd.control.route import RoutePlanner

    world = random_lake(50, 4, resolution=2.0)
    route = RoutePlanner("hybrid", world.safety_m).plan(
        world.chart, world.truth.cell_to_xy(*world.start), (88.0, 90.0)
    )
    return world, route


@pytest.mark.parametrize("corner", [(32.0, 12.0), (40.0, 16.0), (44.0, 20.0)])
def test_a_target_left_standing_at_a_corner_leaves_the_boat_room_to_stop_clear_of_land(corner):
    """The daemon stops sending targets when the task is cancelled (and between two ticks
    late under load): the boat drives on to the last one and stops beyond it. Left standing
    as the boat comes up to a corner (the leg's last, the farthest past it), the boat
    comes to rest with the safety distance all but kept: 4.4 m from the rock, where the full
    overrun past that corner left 1.3 m (the hull's bow reaches 0.75 m ahead; CI: aground)."""
    from sim.autopilot import SimConfig
    from sim.clearance import clearance

    world, route = lake_route()
    [k] = [i for i, p in enumerate(route.waypoints) if tuple(p) == corner]
    sim = guided_sim(world.truth, route, SimConfig(gps_fix_s=0.5, ekf_s=1.0, disturbances=False))
    f = PathFollower(route.waypoints, 2.0, 6.0, route.is_clear)
    for i in range(5000):  # a target each simulated second: the daemon's 10 Hz at x10
        if i % 50 == 0:
            g = f.update(*sim.position())
            if g.waypoint > k:
                break  # the next leg's: not sent, the last target of the leg stays standing
            sim.guidance.set_destination(*g.target)
        sim.step()
    else:
        raise AssertionError(f"never came up to the corner {corner}")
    track = []
    for _ in range(1000):  # 20 s with that target standing
        sim.step()
        track.append((sim.boat.state.x, sim.boat.state.y))
    assert not sim.boat.collisions
    assert clearance(world.truth, np.array(track)).min() >= world.safety_m - 1.0
