"""A hull without thrust coasts: to rest with its motors stopped (HOLD, disarmed), to the speed
it was seen to make at next to no throttle (the lw state); how sure the filter may be of its
speed through the water meanwhile."""

import math

import numpy as np
import pytest

from sim.tracks import station_hold
from tests.estimation.test_throttle import CHI2_2D_99, _outage
from usvd.estimation.coasting import Coasting
from usvd.estimation.motion import LW


def test_the_bound_decays_from_the_speed_beyond_the_leeway_to_the_rest_sigma():
    c = Coasting(tau_s=5.0, rest_sigma=0.2)
    assert c.bound(0.0, powered=True, excess=2.0) is None
    assert c.bound(10.0, powered=False, excess=-2.0) == pytest.approx(2.0)  # the thrust went
    assert c.bound(15.0, powered=False, excess=0.0) == pytest.approx(2.0 * math.exp(-1.0))
    assert c.bound(40.0, powered=False, excess=0.0) == pytest.approx(0.2)


def test_thrust_shorter_than_the_hulls_time_does_not_start_a_new_coast():
    """A station-keeping controller's throttle crosses the threshold back and forth; the bound
    must not restart each time from the estimate's own error."""
    c = Coasting(tau_s=5.0, rest_sigma=0.2)
    c.bound(0.0, powered=False, excess=1.0)
    c.bound(30.0, powered=True, excess=1.0)  # a 2 s blip of thrust
    assert c.bound(32.0, powered=False, excess=1.0) == pytest.approx(0.2)
    c.bound(40.0, powered=True, excess=1.0)  # thrust for 6 s: the hull may be going again
    c.bound(46.0, powered=True, excess=1.0)
    assert c.bound(47.0, powered=False, excess=1.0) == pytest.approx(1.0)


def test_coasting_to_another_speed_is_a_new_coast():
    c = Coasting(tau_s=5.0, rest_sigma=0.2)
    c.bound(0.0, powered=False, excess=0.1)
    c.restart()  # idle at 1% throttle, then HOLD: the hull now coasts to rest
    assert c.bound(30.0, powered=False, excess=0.5) == pytest.approx(0.5)


@pytest.fixture(scope="module")
def held_by_the_wind():
    """Holding a station in LOITER, bow into a 0.36 m/s current, at next to no throttle: the
    breeze pushes the hull through the water at ~0.34 m/s against the current."""
    return station_hold(seed=2200, duration_s=200.0)


def test_a_boat_held_against_the_current_by_the_wind_has_next_to_no_thrust(held_by_the_wind):
    held = held_by_the_wind.t > 20.0
    assert abs(np.median(held_by_the_wind.throttle[held])) < 0.03
    assert np.mean(held_by_the_wind.speed[held]) > 0.25  # through the water, by the wind


def test_without_thrust_the_speed_keeps_its_leeway_through_an_outage(held_by_the_wind):
    """Driving on (LOITER kept its position): no throttle relation holds at 0-6%, so only the
    accelerometer carried the speed, and its bias ran it 1.4 m/s astern in 30 s (18.8 m off
    with these sensors before the leeway model); the hull without thrust settles at its
    leeway, learned from the GPS while it held the station."""
    filt, error, distance = _outage(held_by_the_wind, 150.0, seed=1, propulsion=True)
    est = filt.estimate()
    assert est.state[LW] > 0.0 and math.sqrt(est.covariance[LW, LW]) < 0.25  # learned ahead
    assert error <= 5.0 and distance <= math.sqrt(CHI2_2D_99), f"{error:.1f} m, {distance:.2f}"


def test_with_its_motors_stopped_the_hull_coasts_to_rest_not_to_its_idle_speed():
    """The same hull in HOLD: the breeze alone pushes it at 0.12 m/s, not the 0.34 it made
    with its idle thrust; Rover's failsafe stops it 8 s into the outage."""
    track = station_hold(seed=2200, duration_s=200.0, hold=(158.0, 180.0))
    stopped = (track.t > 165.0) & (track.t < 180.0)
    assert abs(np.mean(track.speed[stopped])) < 0.2
    _, error, distance = _outage(track, 150.0, seed=1, propulsion=True)
    assert error <= 5.0 and distance <= math.sqrt(CHI2_2D_99), f"{error:.1f} m, {distance:.2f}"
