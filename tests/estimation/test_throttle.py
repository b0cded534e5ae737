"""Dead-reckoning on the autopilot's throttle: the hull's throttle-to-speed relation is learned
from the boat's own GPS, and a 30 s GPS outage ends within 5 m and inside its ellipse, whether
Rover's failsafe stops the boat in the current or it drives on."""

import math

import numpy as np
import pytest

from sim.sensors import GpsModel
from sim.tracks import lawnmower, transit
from tests.estimation.conftest import FRAME, Drive
from usvd.estimation import Throttle
from usvd.estimation.filter import PoseFilter
from usvd.estimation.motion import K
from usvd.estimation.throttle import ThrottleSpeed

CHI2_2D_99 = 9.21


def test_the_throttle_says_nothing_near_rest_and_follows_the_hull_when_it_drives():
    th = ThrottleSpeed(lag_s=1.0, smooth_s=4.0, min_throttle=0.1)
    assert th.feature(0.0, 0.05) is None  # near rest: not this relation
    values = [th.feature(0.5 * k, 0.64) for k in range(1, 80)]  # a step to 64%, at 2 Hz
    assert values[:4] == [None] * 4  # the hull has not followed yet
    followed = [v for v in values if v is not None]
    assert followed[-1] == pytest.approx(math.sqrt(0.64), rel=1e-3)  # steady: sqrt(throttle)
    assert np.all(np.diff(followed) >= 0.0)  # it follows, never overshoots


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
