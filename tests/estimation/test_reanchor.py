"""No re-anchor in nominal conditions: a re-anchor means the filter's model could not follow
the boat (ten gate rejections in a row), so a boat doing what boats do must never cause one.

ArduPilot Rover pivots at the start of a leg at 2-5 rad/s^2 of yaw acceleration, which a yaw
rate modelled as a 0.1 rad/s^2 random walk could not follow: the gyro was gated out ten times
in a row and the IMU re-anchored, about 3 s after every transit start (SITL) and 20 times in a
170 s demo.
"""

from __future__ import annotations

import pytest

from sim.bench_replay import SHIPPED_LOG, replay
from sim.boat import Environment
from sim.tracks import drive, lawnmower, station_hold, transit
from tests.estimation.conftest import FRAME, Drive
from usvd.estimation.filter import PoseFilter


def _reanchors(filt: PoseFilter) -> dict[str, int]:
    return {k: r["reanchor"] for k, r in filt.counts().items() if "reanchor" in r}


def _calm_pivots(seed: int):
    """The demo's kind of run in calm water: short legs at a sharp angle, pivot turns."""
    pts = [(0.0, 0.0), (40.0, 0.0), (0.0, 25.0), (40.0, 40.0), (-10.0, 10.0)]
    return drive("pivots", pts, Environment(seed=seed), 150.0, seed)


@pytest.mark.parametrize(
    "make",
    [
        lambda: lawnmower(seed=11, duration_s=200.0, legs=3, leg_m=60.0),
        lambda: transit(seed=12, duration_s=120.0),
        lambda: station_hold(seed=13, duration_s=120.0),
        lambda: _calm_pivots(14),
    ],
    ids=["survey", "transit", "station_hold", "calm_pivots"],
)
@pytest.mark.parametrize("imu_hz", [50.0, 20.0])  # 20 Hz: the SCALED_IMU rate the daemon asks
def test_no_reanchor_on_simulated_rover_runs(make, imu_hz):
    filt = PoseFilter(FRAME)
    track = make()
    Drive(filt, track, seed=5, propulsion=True, imu_hz=imu_hz).run_until(float(track.t[-1]))
    assert _reanchors(filt) == {}, filt.counts()


@pytest.mark.skipif(not SHIPPED_LOG.exists(), reason="the shipped ArduPilot SITL log is missing")
def test_no_reanchor_on_the_ardupilot_sitl_stream():
    scores = replay(SHIPPED_LOG)
    assert scores.reanchors == 0
