"""RoutePlanner: the configured planner's routes in metres, from the boat itself to the point
itself, kept, repaired or re-planned as the sensor changes the map."""

import numpy as np
import pytest

from usvd.control.route import NoRoute, RoutePlanner
from usvd.grid import FREE, OBSTACLE, UNKNOWN, OccupancyGrid
from usvd.planning.geometry import segment_is_free

WALL = """
..............................
..............................
..............................
..............................
..............................
..............................
..............................
..............................
..............................
..............................
...............#..............
...............#..............
...............#..............
...............#..............
...............#..............
...............#..............
...............#..............
...............#..............
...............#..............
...............#..............
"""


def grid():
    return OccupancyGrid.from_ascii(WALL, resolution=2.0, origin=(-10.0, -10.0))


def legs_clear(g, waypoints, safety_m, skip_first=False):
    blocked = g.inflated(safety_m).cells == OBSTACLE
    cells = [g.xy_to_cell(*p) for p in waypoints]
    pairs = list(zip(cells, cells[1:], strict=False))[1 if skip_first else 0 :]
    return all(segment_is_free(blocked, p, q) for p, q in pairs)


@pytest.mark.parametrize("algorithm", ["hybrid", "astar"])
def test_route_goes_round_the_wall_keeping_the_safety_distance(algorithm):
    g = grid()
    r = RoutePlanner(algorithm, safety_m=3.0).plan(g, (0.0, 0.0), (40.0, 0.0))
    assert tuple(r.waypoints[0]) == (0.0, 0.0) and tuple(r.waypoints[-1]) == (40.0, 0.0)
    assert r.length_m > 40.0 and r.planning_time_s >= 0
    assert r.planner == algorithm and r.reason == "initial"
    assert r.counts["astar_calls"] == 1 and r.nodes_expanded > 0
    assert legs_clear(g, r.waypoints, 3.0)
    top = max(p[1] for p in r.waypoints)
    assert top > 9 * 2.0 - 10 + 3.0  # went north past the wall's end plus the margin


def test_by_default_the_route_keeps_clear_of_the_wall_where_the_water_allows():
    g = grid()
    wall_end_y = 9 * 2.0 - 10 + 1.0  # the edge of the wall's last cell
    paper = RoutePlanner("hybrid", 3.0, clearance=None).plan(g, (0.0, 0.0), (40.0, 0.0))
    kept = RoutePlanner("hybrid", 3.0).plan(g, (0.0, 0.0), (40.0, 0.0))
    # the paper's route rounds the wall's end on the inflated boundary; ours with a berth
    assert max(p[1] for p in paper.waypoints) - wall_end_y < 4.5
    assert max(p[1] for p in kept.waypoints) - wall_end_y >= 6.0
    assert kept.length_m - paper.length_m < 10.0  # for 6 m more berth: a short detour


def test_in_a_narrow_passage_the_route_still_goes_through():
    # a 14 m gap between two walls: less than the safety distance plus the clearance each side
    art = "\n".join(["." * 30] * 9 + ["#" * 11 + "." * 7 + "#" * 12] + ["." * 30] * 9)
    g = OccupancyGrid.from_ascii(art, resolution=2.0)
    r = RoutePlanner("hybrid", 3.0).plan(g, (30.0, 0.0), (30.0, 36.0))
    assert r.length_m < 40.0  # through the gap, not round the walls (they reach the chart edge)
    assert legs_clear(g, r.waypoints, 3.0)


def test_open_water_route_is_a_straight_line_between_the_exact_points():
    g = OccupancyGrid(np.zeros((20, 20), dtype=np.uint8), 1.0, (0.0, 0.0))
    r = RoutePlanner(safety_m=3.0).plan(g, (1.2, 1.7), (15.4, 12.1))
    assert r.waypoints.tolist() == [[1.2, 1.7], [15.4, 12.1]]
    assert r.length_m == pytest.approx(np.hypot(14.2, 10.4))


def test_goal_close_to_shore_is_reached_by_a_last_short_leg():
    g = grid()
    goal = (18.0, -6.0)  # 2 m west of the wall's cells (x = 20): inside the margin, on water
    r = RoutePlanner(safety_m=3.0).plan(g, (0.0, 0.0), goal)
    assert tuple(r.waypoints[-1]) == goal
    assert legs_clear(g, r.waypoints[:-1], 3.0)  # only the last leg enters the margin


def test_boat_inside_the_margin_leaves_it_by_the_nearest_clear_cell():
    g = grid()
    start = (17.5, -4.0)  # 2.5 m from the wall's west face
    r = RoutePlanner(safety_m=3.0).plan(g, start, (-6.0, -6.0))
    assert tuple(r.waypoints[0]) == start and r.offset == 1
    assert legs_clear(g, r.waypoints, 3.0, skip_first=True)


POCKET = """
###.............
###.............
####...##.#.....
####..#####.....
####..#####.....
####..####......
####...##.......
#####.......##..
#####.......###.
#####........#..
#####...........
#####...........
#####...........
#####...........
#####...........
#####...........
"""  # a corner of a lake's shore (sim.world.random_lake(50, 4), rows 20-35)


IN_POCKET = (7.3, 58.7)  # 1 m from the land's cell edges, west and south


@pytest.mark.parametrize("algorithm", ["hybrid", "astar"])
@pytest.mark.parametrize("start, goal", [(IN_POCKET, (26.0, 42.0)), ((26.0, 42.0), IN_POCKET)])
def test_a_boat_or_a_point_in_a_pocket_of_the_shore_is_left_or_reached_clear_of_the_land(
    algorithm, start, goal
):
    # the nearest cell outside the margin is across the corner of the land south-east of the
    # pocket: the leg straight to it would clip that corner
    g = OccupancyGrid.from_ascii(POCKET, resolution=2.0, origin=(0.0, 40.0))
    r = RoutePlanner(algorithm, safety_m=3.0).plan(g, start, goal)
    assert tuple(r.waypoints[0]) == start and tuple(r.waypoints[-1]) == goal
    cells = [g.xy_to_cell(*p) for p in r.waypoints]
    assert all(segment_is_free(g.blocked(), p, q) for p, q in zip(cells, cells[1:], strict=False))


@pytest.mark.parametrize(
    "goal, why",
    [((20.0, 0.0), "on an obstacle"), ((500.0, 0.0), "off the chart")],
)
def test_unusable_goals_raise_no_route_saying_why(goal, why):
    with pytest.raises(NoRoute, match=why):
        RoutePlanner(safety_m=3.0).plan(grid(), (0.0, 0.0), goal)


def test_enclosed_goal_is_unreachable():
    g = OccupancyGrid(np.zeros((20, 20), dtype=np.uint8), 1.0, (0.0, 0.0))
    g.cells[8:13, 8] = g.cells[8:13, 12] = g.cells[8, 8:13] = g.cells[12, 8:13] = OBSTACLE
    with pytest.raises(NoRoute, match="cannot be reached"):
        RoutePlanner(safety_m=0.0).plan(g, (1.0, 1.0), (10.0, 10.0))


def test_unknown_algorithm_is_refused():
    with pytest.raises(ValueError, match="unknown planner 'dstar'"):
        RoutePlanner("dstar")


def lake_with_a_hidden_rock():
    """Open water charted UNKNOWN in the middle; the truth has a rock across the straight line."""
    known = OccupancyGrid(np.full((40, 40), FREE, dtype=np.uint8), 1.0, (0.0, 0.0))
    known.cells[10:30, 10:30] = UNKNOWN
    rock = [(r, c) for r in range(17, 23) for c in range(19, 21)]
    return known, np.array(rock)


def test_hybrid_repairs_a_blocked_route_with_a_local_apf_path_or_an_astar_replan():
    known, rock = lake_with_a_hidden_rock()
    rp = RoutePlanner("hybrid", safety_m=1.0, detection_range=8.0)
    route = rp.plan(known.copy(), (20.0, 5.0), (20.0, 35.0))
    assert len(route.waypoints) == 2  # unknown water is passable: straight across
    far = np.array([[35, 2]])
    known.cells[35, 2] = OBSTACLE
    kept, replanned = rp.update(known.copy(), (20.0, 6.0), route, far, leg=0)
    assert not replanned and kept.waypoints is route.waypoints
    assert not kept.is_clear((2.0, 35.0), (2.0, 35.0))  # its map copy has the new cell
    known.cells[rock[:, 0], rock[:, 1]] = OBSTACLE
    new, replanned = rp.update(known.copy(), (20.0, 13.0), kept, rock, leg=0)
    assert replanned and new.planner == "hybrid"
    assert new.reason == "local APF path" or new.reason.startswith("re-plan")
    assert new.counts["replans"] == 1 and new.counts["apf_calls"] + new.counts["astar_calls"] > 1
    assert tuple(new.waypoints[0]) == (20.0, 13.0) and tuple(new.waypoints[-1]) == (20.0, 35.0)
    assert legs_clear(known, new.waypoints, 1.0)


def test_a_pending_obstruction_is_acted_on_once_within_the_detection_zone():
    known, rock = lake_with_a_hidden_rock()
    rp = RoutePlanner("hybrid", safety_m=1.0, detection_range=5.0)
    route = rp.plan(known.copy(), (20.0, 2.0), (20.0, 38.0))
    known.cells[rock[:, 0], rock[:, 1]] = OBSTACLE
    seen, replanned = rp.update(known.copy(), (20.0, 2.0), route, rock, leg=0)
    assert not replanned and seen.pending  # 17 m ahead: out of reach yet
    none = np.empty((0, 2), dtype=np.intp)
    near, replanned = rp.update(known.copy(), (20.0, 14.0), seen, none, leg=0)
    assert replanned and not near.pending
    assert legs_clear(known, near.waypoints, 1.0)


def test_astar_replans_from_scratch_when_the_path_ahead_is_blocked():
    known, rock = lake_with_a_hidden_rock()
    rp = RoutePlanner("astar", safety_m=1.0)
    route = rp.plan(known.copy(), (20.0, 5.0), (20.0, 35.0))
    known.cells[rock[:, 0], rock[:, 1]] = OBSTACLE
    new, replanned = rp.update(known.copy(), (20.0, 6.0), route, rock, leg=0)
    assert replanned and new.reason == "re-plan: path ahead blocked"
    assert new.counts["astar_calls"] == 2 and new.counts["apf_calls"] == 0
    assert legs_clear(known, new.waypoints, 1.0)


@pytest.mark.parametrize("algorithm", ["hybrid", "astar"])
def test_a_boat_caught_inside_a_found_obstacles_margin_replans_from_a_clear_cell(algorithm):
    known = OccupancyGrid(np.full((30, 30), FREE, dtype=np.uint8), 1.0, (0.0, 0.0))
    rp = RoutePlanner(algorithm, safety_m=2.0, detection_range=6.0)
    route = rp.plan(known.copy(), (5.0, 15.0), (25.0, 15.0))
    buoy = np.array([[r, 7] for r in range(13, 18)])  # a cell ahead of the boat, across the way
    known.cells[buoy[:, 0], buoy[:, 1]] = OBSTACLE
    new, replanned = rp.update(known.copy(), (6.0, 15.0), route, buoy, leg=0)
    assert replanned and tuple(new.waypoints[-1]) == (25.0, 15.0)
    assert legs_clear(known, new.waypoints, 2.0, skip_first=new.offset == 1)
