"""Dead-reckoning on the autopilot's throttle: the hull's throttle-to-speed relation is learned
from the boat's own GPS, and a 30 s GPS outage ends within 5 m and inside its ellipse, whether
Rover's failsafe stops the boat in the current or it drives on."""

import math

import numpy as np
import pytest

from sim.sensors import GpsModel
from sim.tracks import lawnmower, station_hold, transit
from tests.estimation.conftest import FRAME, Drive
from usvd.estimation import Throttle
from usvd.estimation.filter import PoseFilter
from usvd.estimation.motion import KL, KR, K
from usvd.estimation.throttle import ThrottleSpeed

CHI2_2D_99 = 9.21


def _speed(lag_s=1.0, smooth_s=4.0, min_throttle=0.2, min_low=0.02, settle_s=0.0):
    return ThrottleSpeed(lag_s, smooth_s, min_throttle, min_low, settle_s)


def test_the_throttle_says_nothing_near_rest_and_follows_the_hull_when_it_drives():
    th = _speed(min_throttle=0.1)
    assert th.feature(0.0, 0.01) is None  # near rest: not this relation
    values = [th.feature(0.5 * k, 0.64) for k in range(1, 80)]  # a step to 64%, at 2 Hz
    cruise = [v for v, regime in filter(None, values) if regime == "cruise"]
    assert values[0] is None or values[0][1] == "low"  # the hull has not followed yet
    assert cruise[-1] == pytest.approx(math.sqrt(0.64), rel=1e-3)  # steady: sqrt(throttle)
    assert np.all(np.diff(cruise) >= 0.0)  # it follows, never overshoots


@pytest.mark.parametrize(
    ("throttle", "root", "regime"), [(0.09, 0.3, "low"), (-0.09, -0.3, "astern")]
)
def test_below_cruise_and_astern_the_throttle_is_a_relation_of_its_own(throttle, root, regime):
    th = _speed()
    values = [th.feature(0.5 * k, throttle) for k in range(1, 80)]
    followed = [v for v, r in filter(None, values) if r == regime]
    assert len(followed) > 60 and followed[-1] == pytest.approx(root, rel=1e-3)
    assert np.all(np.diff(followed) * np.sign(root) >= 0.0)


def test_crossing_from_cruise_to_creeping_is_no_relation_until_the_hull_has_slowed():
    th = _speed()
    for k in range(40):
        th.feature(0.5 * k, 0.64)
    crossing = [th.feature(20.0 + 0.5 * k, 0.05) for k in range(1, 40)]
    assert crossing[0] is None  # the hull still goes as at 64%
    assert crossing[-1] == (pytest.approx(math.sqrt(0.05), rel=0.05), "low")


def test_below_cruise_the_throttle_says_nothing_until_the_boat_has_settled_there():
    """The SITL motorboat slows for and pivots into each leg below 20% for 10-20 s, where
    neither gain holds; a boat holding a station stays there for minutes."""
    th = _speed(settle_s=30.0)
    for k in range(40):
        th.feature(0.5 * k, 0.64)
    after = [th.feature(20.0 + 0.5 * k, -0.09) for k in range(1, 120)]
    assert after[:58] == [None] * 58 and after[58] is not None  # 30 s after the last at cruise
    assert after[-1] == (pytest.approx(-0.3, rel=1e-3), "astern")


def test_braking_astern_for_a_pivot_does_not_drag_the_relation_ahead_down():
    """Rover brakes with reverse throttle before a pivot while the boat still goes ahead: the
    root ahead then decays as if the throttle were cut, not below it."""
    readings = [0.64] * 40 + [-0.6] * 6 + [0.64] * 4
    braked, cut = _speed(), _speed()
    for k, value in enumerate(readings):
        a = braked.feature(0.5 * k, value)
        b = cut.feature(0.5 * k, max(value, 0.0))
    assert a is not None and a == (pytest.approx(b[0]), b[1])


def test_a_throttle_reading_that_is_not_one_is_refused():
    filt = PoseFilter(FRAME)
    for bad in (math.nan, 1.5, -2.0, "60"):
        assert filt.update(Throttle(1.0, bad)).reason == "invalid"  # type: ignore[arg-type]
    assert filt.update(Throttle(1.0, 0.3)).reason == "idle"  # motors' state not known yet


def _steady_gain(track) -> float:
    """The track's own throttle-to-speed gain: least squares of the surge through the water on
    the square root of the throttle, wherever it drives above 10% throttle."""
    f = np.sqrt(np.clip(track.throttle, 0.0, None))
    m = track.throttle > 0.1
    return float(np.sum(track.speed[m] * f[m]) / np.sum(f[m] ** 2))


@pytest.fixture(scope="module")
def survey():
    """The breezy lawn-mower survey; Rover's EKF failsafe holds it (HOLD, motors stopped) from
    8 s into a 30 s GPS outage at 150 s."""
    return lawnmower(seed=1, duration_s=200.0, hold=(158.0, 180.0))


def _outage(track, start: float, seed: int = 7, **drive) -> tuple[PoseFilter, float, float]:
    """(filter, error m, Mahalanobis distance) at the end of a 30 s outage from `start`."""
    gps = GpsModel(FRAME, seed=seed, outages=((start, start + 30.0),))
    filt = PoseFilter(FRAME)
    run = Drive(filt, track, gps=gps, seed=seed, **drive)
    run.run_until(start + 29.9)
    _, _, e = run.error()
    p = filt.estimate().covariance[:2, :2]
    return filt, float(np.hypot(*e)), math.sqrt(e @ np.linalg.solve(p, e))


def test_the_filter_learns_the_hulls_throttle_to_speed_gain_from_its_gps(survey):
    filt, _, _ = _outage(survey, 150.0, propulsion=True)
    truth = _steady_gain(survey)
    assert filt.estimate().state[K] == pytest.approx(truth, rel=0.1)
    assert math.sqrt(filt.estimate().covariance[K, K]) < 0.2 * truth


def test_a_boat_stopped_in_the_current_by_the_failsafe_ends_within_5_m_and_its_ellipse(survey):
    _, error, distance = _outage(survey, 150.0, propulsion=True)
    assert error <= 5.0 and distance <= math.sqrt(CHI2_2D_99), f"{error:.1f} m, {distance:.2f}"


def test_a_boat_driving_on_with_its_throttle_ends_within_5_m_and_its_ellipse():
    track = transit(seed=3, duration_s=200.0)
    _, error, distance = _outage(track, 100.0, propulsion=True)
    assert error <= 5.0 and distance <= math.sqrt(CHI2_2D_99), f"{error:.1f} m, {distance:.2f}"


def _steady_reverse_gain(track) -> float:
    """The track's own gain astern: least squares through the origin of the surge through the
    water (smoothed over 4 s as the filter compares it) on the root of the reverse throttle
    (through a 3 s lag, the hull's at these speeds), wherever it reverses past 2%."""
    a = -math.expm1(-0.02 / 3.0)
    lagged, hull = np.empty(len(track.t)), 0.0
    for i, value in enumerate(np.sqrt(np.clip(-track.throttle, 0.0, None))):
        hull += a * (value - hull)
        lagged[i] = hull
    m = track.throttle < -0.02
    return float(np.sum(-track.speed[m] * lagged[m]) / np.sum(lagged[m] ** 2))


@pytest.fixture(scope="module")
def holding():
    """Holding a station in LOITER in a 0.36 m/s current: it points downstream and reverses
    into the current below 20% throttle, where the gain ahead is never learned."""
    return station_hold(seed=201, duration_s=200.0)


def test_braking_astern_before_the_surveys_pivots_teaches_nothing_of_the_gain_astern(survey):
    filt, _, _ = _outage(survey, 150.0, propulsion=True)
    assert (survey.throttle < -0.5).any()  # Rover brakes hard before each pivot
    assert math.sqrt(filt.estimate().covariance[KR, KR]) == pytest.approx(10.0)  # its prior


def test_a_boat_reversing_to_hold_a_station_learns_its_gain_astern(holding):
    filt, _, _ = _outage(holding, 150.0, propulsion=True)
    est = filt.estimate()
    assert math.sqrt(est.covariance[K, K]) > 5.0  # never ahead above 20%: not learned
    truth = _steady_reverse_gain(holding)
    assert 0.5 * truth <= est.state[KR] <= 1.2 * truth, f"{est.state[KR]:.2f} vs {truth:.2f}"


def test_a_boat_holding_a_station_through_an_outage_ends_within_5_m_and_its_ellipse(holding):
    """Driving on (its autopilot's EKF kept a position): the throttle astern pins the speed
    through the water, which the accelerometer alone let run away (21.7 m off with these
    sensors, 3.1 m with it)."""
    _, error, distance = _outage(holding, 150.0, seed=4, propulsion=True)
    assert error <= 5.0 and distance <= math.sqrt(CHI2_2D_99), f"{error:.1f} m, {distance:.2f}"


def test_a_boat_creeping_bow_into_the_current_learns_its_gain_below_cruise():
    """Pointing upstream it holds the station at 2-3% throttle ahead, below the 20% where the
    gain at cruise is learned; its own gain pins the speed through the water (18.8 m off
    without it with these sensors, 1.8 m with it)."""
    track = station_hold(seed=1202, duration_s=200.0)
    assert 0.0 < np.median(track.throttle[track.t > 20.0]) < 0.05
    filt, error, distance = _outage(track, 150.0, seed=1, propulsion=True)
    est = filt.estimate()
    assert math.sqrt(est.covariance[KL, KL]) < 2.0 and est.state[KL] > 0.0
    assert math.sqrt(est.covariance[KR, KR]) == pytest.approx(10.0)  # never astern
    assert error <= 5.0 and distance <= math.sqrt(CHI2_2D_99), f"{error:.1f} m, {distance:.2f}"


def test_the_thrust_the_hull_feels_averages_a_station_keeping_controllers_throttle():
    """Rover's LOITER throttle jumps between 0 and 6% from reading to reading: on average the
    hull has next to no thrust (below min_low); a steady 8% astern is thrust."""
    chatter, astern = _speed(), _speed()
    rng = np.random.default_rng(3)
    for k in range(1, 120):  # 60 s at 2 Hz
        chatter.feature(0.5 * k, float(rng.choice([0.0, 0.0, 0.01, 0.06])))
        astern.feature(0.5 * k, -0.08)
    assert 0.0 < chatter.thrust < 0.02
    assert astern.thrust == pytest.approx(-0.08, rel=0.01)
