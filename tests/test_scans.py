"""DISTANCE_SENSOR and OBSTACLE_DISTANCE become the same scan evidence (real MAVLink 2 bytes)."""

import math

import numpy as np
import pytest

from usvd.autopilot import mavlink
from usvd.clocks import SourceClock
from usvd.grid import FREE, OBSTACLE, UNKNOWN, OccupancyGrid
from usvd.obstacles import ScanMapper
from usvd.scans import scan_rays

FORWARD, STARBOARD, DOWN = 0, mavlink.MAV_SENSOR_ROTATION_YAW_90, 25


def parsed(build, source=(1, 1)):
    tx = mavlink.MAVLink(None, *source)
    (msg,) = mavlink.MAVLink(None).parse_buffer(build(tx).pack(tx))
    return msg


def distance_sensor(current_cm, orientation=FORWARD, fov=0.0, sensor_id=0, covariance=0):
    return parsed(
        lambda m: m.distance_sensor_encode(
            2_000, 20, 1000, current_cm, mavlink.MAV_DISTANCE_SENSOR_LASER, sensor_id,
            orientation, covariance, horizontal_fov=fov,
        )
    )  # fmt: skip


def unknown_grid():
    return OccupancyGrid(np.full((30, 30), UNKNOWN, dtype=np.uint8), 1.0, (-15.0, -15.0))


def test_a_narrow_rangefinder_reading_is_one_ray_at_its_orientation():
    rays = scan_rays(distance_sensor(650, STARBOARD, covariance=16), SourceClock())
    assert rays.time == pytest.approx(2.0) and not rays.earth_frame
    assert rays.angles.tolist() == pytest.approx([math.pi / 2])  # 90 deg clockwise of the bow
    assert rays.ranges.tolist() == [6.5] and rays.beam_rad == 0.0
    assert (rays.min_range, rays.max_range) == (0.2, 10.0)
    assert rays.range_sigma == pytest.approx(0.04)  # covariance 16 cm^2


def test_out_of_range_no_reading_and_vertical_sensors():
    clock = SourceClock()
    assert np.isposinf(scan_rays(distance_sensor(1000), clock).ranges).all()  # at max: clear
    assert np.isnan(scan_rays(distance_sensor(10), clock).ranges).all()  # under min
    assert np.isnan(scan_rays(distance_sensor(65535), clock).ranges).all()
    assert scan_rays(distance_sensor(300, DOWN), clock) is None  # a depth sounder
    assert scan_rays(parsed(lambda m: m.heartbeat_encode(6, 8, 0, 0, 4)), clock) is None


def test_a_wide_beam_clears_its_whole_cone_and_an_arrow_one_marks_the_hit():
    g = unknown_grid()
    m = ScanMapper(g)
    # ArduPilot's proximity sector 2 (starboard), closest echo 6.5 m: 45 degrees wide, so the
    # water across the sector is known, the obstacle's place on the 5 m arc is not
    sector = scan_rays(distance_sensor(650, STARBOARD, sensor_id=12), SourceClock())
    assert sector.beam_rad == pytest.approx(math.radians(45)) and len(sector.angles) == 45
    for _ in range(3):
        m.apply(g, sector, 0.0, 0.0, math.pi / 2)  # heading north: starboard is east
    assert not (g.cells == OBSTACLE).any()
    assert g.cells[15, 20] == FREE and g.cells[13, 20] == FREE and g.cells[17, 20] == FREE
    # a narrow rangefinder the same way marks the cell it hit, as OBSTACLE_DISTANCE does
    for _ in range(2):
        m.apply(g, scan_rays(distance_sensor(650, STARBOARD), SourceClock()), 0, 0, math.pi / 2)
    assert g.cells[15, 22] == OBSTACLE and g.cells[15, 21] == FREE


def test_distance_sensor_and_obstacle_distance_give_the_same_evidence():
    d = [65535] * 72
    d[36] = 650  # the ray straight ahead
    od = parsed(
        lambda m: m.obstacle_distance_encode(
            2_000_000, 0, d, 0, 20, 1000, increment_f=1.25, angle_offset=-45.0, frame=12
        )
    )
    a, b = unknown_grid(), unknown_grid()
    ma, mb = ScanMapper(a), ScanMapper(b)
    forward = scan_rays(distance_sensor(650), SourceClock())
    lidar = scan_rays(od, SourceClock())
    for _ in range(2):
        ma.apply(a, forward, 0.0, 0.0, 0.0)
        mb.apply(b, lidar, 0.0, 0.0, 0.0)
    assert (a.cells == b.cells).all() and a.cells[15, 22] == OBSTACLE


def water_grid(n=41):
    return OccupancyGrid(np.full((n, n), FREE, dtype=np.uint8), 1.0, (-(n // 2), -(n // 2)))


def bearings_of(cells, grid, x=0.0, y=0.0):
    """Compass bearings (degrees) from (x, y) to the centres of (row, col) cells."""
    xy = np.array([grid.cell_to_xy(r, c) for r, c in cells])
    return np.degrees(np.arctan2(xy[:, 0] - x, xy[:, 1] - y)) % 360


@pytest.mark.parametrize("orientation", range(8))
def test_every_horizontal_orientation_maps_its_hit_at_its_body_bearing(orientation):
    from usvd.services.inputs import limit_rays

    g = water_grid()
    m = ScanMapper(g)
    heading = 30.0  # compass degrees: the body frame turns with the boat
    rays = scan_rays(distance_sensor(650, orientation), SourceClock())
    cut = limit_rays(rays, range_m=10.0, fov_deg=90.0)  # the forward scanner's cut: not this
    for _ in range(3):  # charted water: three hits
        m.apply(g, cut, 0.0, 0.0, math.radians(90.0 - heading))
    hit = np.argwhere(g.cells == OBSTACLE)
    assert len(hit) == 1
    want = (heading + 45.0 * orientation) % 360
    off = (bearings_of(hit, g)[0] - want + 180) % 360 - 180
    assert abs(off) <= 6.0, f"orientation {orientation}: cell at {off:+.1f} deg from {want}"


@pytest.mark.parametrize("orientation", range(8))
def test_a_proximity_sector_held_on_an_obstacle_maps_its_arc_inside_the_sector(orientation):
    g = water_grid()
    m = ScanMapper(g)
    rays = scan_rays(distance_sensor(650, orientation, sensor_id=10 + orientation), SourceClock())
    assert rays.angles.min() >= -math.pi and rays.angles.max() <= math.pi  # wrapped
    for n in range(1, 12):
        m.apply(g, rays, 0.0, 0.0, math.pi / 2)  # heading north
        if n == 6:  # one arc is no obstacle, nor six: charted water needs seven net
            assert not (g.cells == OBSTACLE).any()
    hit = np.argwhere(g.cells == OBSTACLE)
    assert len(hit) >= 3
    off = (bearings_of(hit, g) - 45.0 * orientation + 180) % 360 - 180
    assert np.abs(off).max() <= 22.5 + 6.0 and abs(np.mean(off)) <= 6.0
    d = np.hypot(*np.array([g.cell_to_xy(r, c) for r, c in hit]).T)
    assert np.abs(d - 6.5).max() <= 1.0  # on the arc at the reading
