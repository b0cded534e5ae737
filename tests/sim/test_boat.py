"""The boat model: top speed and turning circle match what its parameters imply; collisions."""

import math

import numpy as np
import pytest

from sim.boat import Boat, BoatParams, BoatState, Environment
from usvd.grid import OccupancyGrid

DT = 0.02


def run(boat: Boat, seconds: float, throttle: float, steering: float) -> np.ndarray:
    track = []
    for _ in range(int(round(seconds / DT))):
        boat.step(DT, throttle, steering)
        track.append((boat.state.x, boat.state.y))
    return np.array(track)


def fit_circle_centre(track: np.ndarray) -> np.ndarray:
    """Least-squares (Kasa) circle fit: x^2 + y^2 = 2 a x + 2 b y + c."""
    a = np.column_stack([2 * track, np.ones(len(track))])
    sol, *_ = np.linalg.lstsq(a, (track**2).sum(axis=1), rcond=None)
    return sol[:2]


@pytest.mark.parametrize("propulsion", ["differential", "rudder"])
def test_top_speed_matches_parameters(propulsion):
    params = BoatParams(propulsion=propulsion)
    assert 2.0 <= params.top_speed() <= 3.0  # a small sampling boat
    boat = Boat(params)
    run(boat, 30.0, 1.0, 0.0)
    assert boat.state.u == pytest.approx(params.top_speed(), rel=1e-3)
    assert boat.speed_over_ground() == pytest.approx(params.top_speed(), rel=1e-3)
    assert boat.state.heading == pytest.approx(0.0, abs=1e-9)  # straight north, no disturbance
    assert boat.state.y > 60.0 and abs(boat.state.x) < 1e-6


@pytest.mark.parametrize("propulsion", ["differential", "rudder"])
def test_turning_circle_matches_parameters(propulsion):
    params = BoatParams(propulsion=propulsion)
    speed, rate = params.steady_turn(1.0, 1.0)
    radius = speed / rate
    assert 1.0 * params.length <= radius <= 3.0 * params.length
    boat = Boat(params)
    run(boat, 20.0, 1.0, 1.0)  # settle into the turn
    track = run(boat, 30.0, 1.0, 1.0)
    centre = fit_circle_centre(track)
    measured = np.hypot(*(track - centre).T)
    assert measured.mean() == pytest.approx(radius, rel=0.05)
    assert measured.std() < 0.02 * radius  # a circle, not a spiral
    assert boat.state.r == pytest.approx(rate, rel=0.01)
    assert math.hypot(boat.state.u, boat.state.v) == pytest.approx(speed, rel=0.01)
    assert boat.state.r > 0  # positive steering turns to starboard (clockwise)


def test_half_steering_turns_wider_and_reverse_is_weaker():
    params = BoatParams()
    full = params.steady_turn(1.0, 1.0)
    half = params.steady_turn(1.0, 0.5)
    assert half[0] / half[1] > full[0] / full[1]
    assert params.forces(-1.0, 0.0, 0.0)[0] == pytest.approx(-0.6 * params.max_thrust)


def test_current_carries_a_stopped_boat():
    env = Environment(current=(0.2, -0.1))
    boat = Boat(BoatParams(windage_area=0.0), env=env)  # no air drag against the drift
    run(boat, 10.0, 0.0, 0.0)
    assert boat.state.x == pytest.approx(2.0, abs=1e-6)
    assert boat.state.y == pytest.approx(-1.0, abs=1e-6)


def test_wind_pushes_downwind_and_is_seeded():
    def drift(seed):
        env = Environment(wind=(5.0, 0.0), wind_sigma=1.0, seed=seed)
        boat = Boat(env=env)
        run(boat, 30.0, 0.0, 0.0)
        return boat.state.x, boat.state.y

    x, _ = drift(3)
    assert x > 1.0  # pushed east
    assert drift(3) == drift(3)
    assert drift(3) != drift(4)


def test_collision_with_obstacle_is_reported_once_and_stops_the_boat():
    cells = np.zeros((20, 20), dtype=np.uint8)
    cells[:, 12] = 1  # a wall of 1 m cells at x = 12 m (east)
    truth = OccupancyGrid(cells, resolution=1.0)
    boat = Boat(truth=truth, state=BoatState(x=5.0, y=10.0, heading=math.pi / 2))
    hits = [h for h in (boat.step(DT, 1.0, 0.0) for _ in range(1000)) if h]
    assert len(hits) == 1 and boat.collisions == hits
    hit = hits[0]
    assert not hit.off_chart and hit.cell[1] == 12
    assert 11.4 <= hit.x <= 11.6  # the bow touched the wall's western edge
    assert boat.state.x < 11.5 - 0.7  # the hull stays clear of the wall, stopped
    assert boat.state.u == 0.0
    assert boat.accel_body == (0.0, 0.0)  # pinned to the wall, full throttle: the IMU feels none


def test_leaving_the_chart_is_a_collision():
    truth = OccupancyGrid(np.zeros((10, 10), dtype=np.uint8), resolution=1.0)
    boat = Boat(truth=truth, state=BoatState(x=5.0, y=5.0, heading=0.0))
    run(boat, 10.0, 1.0, 0.0)
    assert len(boat.collisions) == 1 and boat.collisions[0].off_chart
    assert "left the chart" in boat.collisions[0].describe()


def test_bad_parameters_are_refused():
    with pytest.raises(ValueError, match="propulsion"):
        BoatParams(propulsion="sail")
    with pytest.raises(ValueError, match="m_u"):
        BoatParams(m_u=0.0)
