"""ScanMapper: water along each ray, an obstacle where it hit, weighed against what is known."""

import math

import numpy as np

from sim.obstacle_sensor import ObstacleSensor
from sim.world import random_lake
from usvd.autopilot import RaySet
from usvd.grid import FREE, OBSTACLE, UNKNOWN, OccupancyGrid
from usvd.obstacles import ScanMapper, ray_bearings


def scan(angles_deg, ranges, max_range=10.0, earth=False):
    return RaySet(
        time=0.0,
        angles=np.radians(np.asarray(angles_deg, dtype=float)),
        ranges=np.asarray(ranges, dtype=float),
        min_range=0.2,
        max_range=max_range,
        earth_frame=earth,
    )


def unknown_grid(n=30):
    return OccupancyGrid(np.full((n, n), UNKNOWN, dtype=np.uint8), 1.0, (-15.0, -15.0))


def test_hit_straight_ahead_in_unknown_water_marks_water_then_obstacle_on_the_second_scan():
    g = unknown_grid()
    m = ScanMapper(g)
    # boat at the centre cell (15, 15) heading east; something 6.5 m ahead
    first = m.apply(g, scan([0.0], [6.5]), 0.0, 0.0, 0.0)
    assert g.cells[15, 22] == UNKNOWN and (g.cells[15, 15:22] == FREE).all()
    changed = np.concatenate([first, m.apply(g, scan([0.0], [6.5]), 0.0, 0.0, 0.0)])
    row = g.cells[15]
    assert (row[15:22] == FREE).all()  # x = 0 .. 6
    assert row[22] == OBSTACLE  # x = 7: the cell the surface at 6.5 m belongs to
    assert (row[23:] == UNKNOWN).all()  # nothing is known behind the obstacle
    assert {tuple(c) for c in changed} == {(15, c) for c in range(15, 23)}


def test_clear_ray_frees_out_to_max_range_only():
    g = unknown_grid()
    ScanMapper(g).apply(g, scan([0.0], [math.inf], max_range=5.0), 0.0, 0.0, math.pi / 2)
    col = g.cells[:, 15]
    assert (col[15:21] == FREE).all() and (col[21:] == UNKNOWN).all()
    assert not (g.cells == OBSTACLE).any()


def test_ray_angles_are_clockwise_from_the_bow():
    g = unknown_grid()
    # heading north, a ray 90 degrees to starboard points east
    m = ScanMapper(g)
    for _ in range(2):
        m.apply(g, scan([90.0], [4.5]), 0.0, 0.0, math.pi / 2)
    assert g.cells[15, 20] == OBSTACLE and g.cells[15, 17] == FREE


def test_earth_frame_rays_ignore_the_heading():
    r = scan([0.0, 90.0], [1.0, 1.0], earth=True)
    assert np.allclose(ray_bearings(r, yaw=1.234), [math.pi / 2, 0.0])


def test_rays_without_reading_change_nothing():
    g = unknown_grid()
    changed = ScanMapper(g).apply(g, scan([0.0, 10.0], [math.nan, math.nan]), 0.0, 0.0, 0.0)
    assert changed.shape == (0, 2) and (g.cells == UNKNOWN).all()


def test_charted_land_stays_and_charted_water_needs_three_hits():
    g = OccupancyGrid(np.zeros((30, 30), dtype=np.uint8), 1.0, (-15.0, -15.0))
    g.cells[15, 18] = OBSTACLE  # charted rock 3 m east: a clear ray passes over it
    m = ScanMapper(g)
    m.apply(g, scan([0.0], [math.inf]), 0.0, 0.0, 0.0)
    assert g.cells[15, 18] == OBSTACLE
    port = scan([-90.0], [5.5])  # port side = north: something not on the chart
    for _ in range(2):
        assert len(m.apply(g, port, 0.0, 0.0, 0.0)) == 0 and g.cells[21, 15] == FREE
    changed = m.apply(g, port, 0.0, 0.0, 0.0)
    assert g.cells[21, 15] == OBSTACLE and [tuple(c) for c in changed] == [(21, 15)]


def test_an_obstacle_no_longer_seen_is_cleared_by_later_clear_passes():
    g = unknown_grid()
    m = ScanMapper(g)
    for _ in range(2):
        m.apply(g, scan([0.0], [4.5]), 0.0, 0.0, 0.0)
    assert g.cells[15, 20] == OBSTACLE
    for _ in range(5):  # evidence -2 + 2 * 3 = 4, down to -1 after five clear passes
        changed = m.apply(g, scan([0.0], [math.inf]), 0.0, 0.0, 0.0)
    assert g.cells[15, 20] == FREE and [tuple(c) for c in changed] == [(15, 20)]


def test_a_fan_of_rays_reveals_a_wall_and_returns_exactly_the_changed_cells():
    g = unknown_grid(60)
    g.origin = (-30.0, -30.0)
    angles = np.linspace(-45, 45, 72)
    # wall along x = 8.5 m (cell col 39's west edge is at 8.5): range to it along each ray
    ranges = 8.5 / np.cos(np.radians(angles))
    ranges[ranges > 10.0] = math.inf
    m = ScanMapper(g)
    m.apply(g, scan(angles, ranges), 0.0, 0.0, 0.0)
    before = g.cells.copy()
    changed = m.apply(g, scan(angles, ranges), 0.0, 0.0, 0.0)
    diff = np.argwhere(g.cells != before)
    assert {tuple(c) for c in changed} == {tuple(c) for c in diff}
    walls = np.argwhere(g.cells == OBSTACLE)
    assert set(walls[:, 1]) == {39}  # every hit lands in the wall's column
    assert (g.cells[:, 31:39][g.cells[:, 31:39] != UNKNOWN] == FREE).all()


def test_simulated_sensor_with_pose_errors_leaves_open_water_open():
    """Scans from the simulator's sensor, read with a noisy pose: no false obstacle lands
    more than one cell from a true one, and exact poses give none at all."""
    from scipy import ndimage

    world = random_lake(60, 3, resolution=2.0)
    sensor = ObstacleSensor(world.truth)
    x, y = world.truth.cell_to_xy(*world.start)
    rng = np.random.default_rng(1)
    near = ndimage.distance_transform_edt(world.truth.cells != OBSTACLE) <= 1.5
    for pos_sigma, hdg_sigma in ((0.0, 0.0), (0.5, 1.0)):
        known = world.chart.copy()
        m = ScanMapper(world.chart)
        for _ in range(100):
            heading = rng.uniform(0, 2 * math.pi)
            sc = sensor.scan(x, y, heading)
            d = sc.distances_cm.astype(float)
            ranges = np.where(d > sc.max_distance_cm, np.inf, d / 100)
            angles = np.radians(sc.angle_offset + sc.increment_f * np.arange(len(d)))
            rays = RaySet(0.0, angles, ranges, 0.3, sc.max_distance_cm / 100)
            ex, ey = x + rng.normal(0, pos_sigma), y + rng.normal(0, pos_sigma)
            eh = heading + math.radians(rng.normal(0, hdg_sigma))
            m.apply(known, rays, ex, ey, math.pi / 2 - eh)
        false = (known.cells == OBSTACLE) & (world.truth.cells != OBSTACLE)
        if pos_sigma == 0:
            assert not false.any()
        assert not (false & ~near).any()


def test_hits_next_to_charted_land_are_the_land_not_new_obstacles():
    g = OccupancyGrid(np.zeros((30, 30), dtype=np.uint8), 1.0, (-15.0, -15.0))
    g.cells[:, 22:] = OBSTACLE  # charted shore from x = 7 m east
    m = ScanMapper(g)
    for _ in range(5):  # a pose a little off: the hit lands one cell short of the shore
        m.apply(g, scan([0.0], [5.6]), 0.0, 0.0, 0.0)
    assert g.cells[15, 21] == FREE


def free_grid(n=30, resolution=1.0):
    return OccupancyGrid(np.full((n, n), FREE, dtype=np.uint8), resolution, (-15.0, -15.0))


def test_held_cells_are_obstacles_at_once_that_scans_do_not_clear_until_released():
    g = free_grid()
    m = ScanMapper(g)
    changed = m.hold(g, scan([0.0], [4.5]), 0.0, 0.0, 0.0)  # east, 4.5 m: cell (15, 20)
    assert g.cells[15, 20] == OBSTACLE and (15, 20) in {tuple(c) for c in changed}
    assert (g.cells[15, 15:20] == FREE).all() and m.fixed[15, 20]
    for _ in range(20):  # a lidar looking through it (as through a geofence)
        assert len(m.apply(g, scan([0.0], [math.inf]), 0.0, 0.0, 0.0)) == 0
    assert g.cells[15, 20] == OBSTACLE
    changed = m.release(g)
    assert g.cells[15, 20] == FREE and [tuple(c) for c in changed] == [(15, 20)]
    assert not m.fixed.any()


def test_a_held_wide_beam_marks_the_middle_of_its_arc_and_the_fence_keeps_its_no_go():
    g = free_grid()
    m = ScanMapper(g)
    no_go = np.zeros(g.shape, bool)
    no_go[:, 25:] = True  # a fence 10 m east
    m.set_no_go(g, no_go)
    sector = RaySet(0.0, np.radians(np.arange(-22.0, 23.0)), np.full(45, 8.0), 0.2, 10.0,
                    beam_rad=math.radians(45.0), forward=False,
                    arc=np.abs(np.arange(-22.0, 23.0)) <= 11.25)  # fmt: skip
    m.hold(g, sector, 0.0, 0.0, 0.0)
    held = {tuple(c) for c in np.argwhere(m.held)}
    assert held and all(abs(r - 15) <= 2 and c == 23 for r, c in held)  # 8 m east, +-11 deg
    m.set_no_go(g, np.zeros(g.shape, bool))  # the fence is gone; the held cells stay
    assert all(g.cells[c] == OBSTACLE for c in held) and (g.cells[:, 25:] == FREE).all()
    m.release(g)
    assert all(g.cells[c] == OBSTACLE for c in held)  # their evidence (HIGH) says obstacle
