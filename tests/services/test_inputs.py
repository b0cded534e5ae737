"""The input pipeline: what the autopilot's avoidance stopped the boat for, mapped and kept."""

import math

import numpy as np
import pytest

from tests.test_daemon import config
from usvd.autopilot import RaySet, mavlink
from usvd.daemon import Daemon
from usvd.estimation import GpsFix, Heading, Imu
from usvd.grid import FREE, OBSTACLE
from usvd.services.inputs import HOLD_KEEP_S

MAX_CM = 20000  # Rover's proximity: 200 m


def proximity_round(t: float, bow_cm: int, beam_cm: int = MAX_CM) -> list:
    """One send_proximity of Rover's: sectors 0-7 (ids 10-17) as pymavlink parses them,
    something `bow_cm` off the bow (and `beam_cm` off the starboard beam), nothing elsewhere."""
    tx = mavlink.MAVLink(None, 1, 1)
    out = []
    for i in range(8):
        cm = {0: bow_cm, 2: beam_cm}.get(i, MAX_CM)
        msg = tx.distance_sensor_encode(
            int(t * 1000), 0, MAX_CM, cm, mavlink.MAV_DISTANCE_SENSOR_LASER, 10 + i, i, 0
        )
        out += mavlink.MAVLink(None).parse_buffer(msg.pack(tx))
    return out


@pytest.fixture
def held_boat(tmp_path):
    """A daemon whose boat rests at the datum heading north, its proximity mapped to 1.5 m
    (`sensor.distance_sensor_range_m`), with a wall 2.0 m off the bow: where Rover's 2 m
    avoidance margin stops it. Returns (daemon, time now, the wall's cell)."""
    d = Daemon(config(tmp_path, **{"sensor.distance_sensor_range_m": 1.5}))
    t = at_rest(d, 0.0, 12.0)
    yield d, t, d.known.cell_of(0.0, 2.01)
    d.store.close()


def at_rest(d: Daemon, t0: float, seconds: float, beam_cm: int = MAX_CM) -> float:
    """`seconds` of the boat at rest at the datum heading north from `t0`, GPS and proximity
    rounds (the wall 2.0 m off the bow) at 5 Hz; the time at the end."""
    lat, lon = d.frame.to_geodetic(0.0, 0.0)
    t = t0
    for i in range(round(seconds * 10)):
        t = t0 + i * 0.1
        d.link.clocks.mission.boot_s(t)  # the autopilot's time, as its messages move it
        d.inputs.filter.update(Imu(t, 0.0))
        d.inputs.filter.update(Heading(t, 0.0, math.radians(1.0)))
        if i % 2 == 0:
            d.inputs.filter.update(GpsFix(t, lat, lon, 1.0))
            for msg in proximity_round(t, 200, beam_cm):
                d.inputs.on_mavlink(msg)
        d.inputs.update()
    return t


def test_held_the_boat_maps_what_stopped_it_and_a_lidar_looking_through_it_does_not_clear_it(
    held_boat,
):
    d, t, wall = held_boat
    assert d.inputs.estimate.health == "ok"
    assert d.known.cells[wall] == FREE  # 2.0 m: beyond the 1.5 m the sectors are mapped to
    assert d.inputs.map_ahead(5.0) == pytest.approx(2.0)
    changed = d.inputs.update()
    assert d.known.cells[wall] == OBSTACLE and tuple(wall) in {tuple(c) for c in changed}
    assert d.inputs.map_ahead(5.0) is None  # held again: nothing new to re-plan round
    # a forward lidar sees no wall there (a geofence the proximity reports is no surface):
    # 50 clear passes through the cell, which would clear any other obstacle in 10
    lidar = RaySet(t, np.zeros(1), np.array([math.inf]), 0.3, 10.0)
    for _ in range(50):
        d.inputs.map_scan(lidar, t)
    assert d.known.cells[wall] == OBSTACLE
    # HOLD_KEEP_S later the scans decide again: the lidar's passes say water
    d.link.clocks.mission.boot_s(t + HOLD_KEEP_S + 1.0)
    changed = d.inputs.update()
    assert d.known.cells[wall] == FREE and tuple(wall) in {tuple(c) for c in changed}


def test_not_held_nothing_is_mapped(held_boat):
    d, _, wall = held_boat
    assert d.inputs.map_ahead(1.0) is None  # the wall is 2.0 m off: nothing within 1 m
    assert d.inputs.update() is None and d.known.cells[wall] == FREE


def test_once_held_the_proximity_is_mapped_as_far_as_the_hold_looked(held_boat):
    """Held, the boat's route must keep clear of what the autopilot's avoidance acts on: the
    proximity is mapped to the hold's range (not 1.5 m) while the hold's cells are kept, so
    a wall beside the boat, 3.5 m off the beam, is mapped as the boat goes."""
    d, t, _ = held_boat
    beam = d.known.cell_of(3.51, 0.0)
    t = at_rest(d, t + 0.1, 4.0, beam_cm=350)
    assert d.known.cells[beam] == FREE  # not held yet: 3.5 m is beyond the 1.5 m
    t = at_rest(d, t + 0.1, 2.0)  # the beam clear when it is held: the hold maps the bow only
    assert d.inputs.map_ahead(5.0) == pytest.approx(2.0)
    d.inputs.update()
    assert d.known.cells[beam] == FREE
    t = at_rest(d, t + 0.1, 4.0, beam_cm=350)
    assert d.known.cells[beam] == OBSTACLE
