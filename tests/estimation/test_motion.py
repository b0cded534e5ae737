"""The boat motion model: its Jacobian matches finite differences, its physics is right."""

import math

import numpy as np
import pytest

from usvd.estimation.motion import BA, CE, CN, DIM, GE, PSI, B, ProcessNoise, S, X, Y, transition


@pytest.mark.parametrize("seed", range(5))
@pytest.mark.parametrize("accel", [None, -0.8])
@pytest.mark.parametrize("dt", [0.1, -0.1])  # back in time: how a lagged GPS fix is compared
def test_jacobian_matches_finite_differences(seed, accel, dt):
    rng = np.random.default_rng(seed)
    x = rng.normal(0.0, 1.0, DIM)
    x[S] = 2.0 + rng.random()
    noise = ProcessNoise(current_tau=50.0, gps_error_tau=30.0)
    _, f = transition(x, dt, noise, accel)
    numeric = np.zeros((DIM, DIM))
    for j in range(DIM):
        d = np.zeros(DIM)
        d[j] = 1e-6
        plus, _ = transition(x + d, dt, noise, accel)
        minus, _ = transition(x - d, dt, noise, accel)
        diff = plus - minus
        diff[PSI] = math.remainder(diff[PSI], 2 * math.pi)
        numeric[:, j] = diff / 2e-6
    np.testing.assert_allclose(f, numeric, atol=1e-7)


def test_a_boat_moves_along_its_heading_plus_the_current():
    x = np.zeros(DIM)
    x[PSI], x[S], x[CE], x[CN] = math.pi / 2, 2.0, 0.0, -0.5  # east at 2 m/s, current south
    new, _ = transition(x, 1.0, ProcessNoise())
    assert new[X] == pytest.approx(2.0) and new[Y] == pytest.approx(-0.5, rel=1e-3)


def test_station_keeping_into_a_current_stays_put():
    x = np.zeros(DIM)
    x[PSI], x[S], x[CN] = 0.0, 0.4, -0.4  # heading north into a 0.4 m/s southward current
    new, _ = transition(x, 10.0, ProcessNoise())
    assert math.hypot(new[X], new[Y]) < 0.01


def test_gauss_markov_states_decay_and_bias_persists():
    x = np.zeros(DIM)
    x[CE], x[GE], x[B] = 1.0, 1.0, 0.01
    noise = ProcessNoise(current_tau=600.0, gps_error_tau=300.0)
    new, _ = transition(x, 300.0, noise)
    assert new[CE] == pytest.approx(math.exp(-0.5)) and new[GE] == pytest.approx(math.exp(-1))
    assert new[B] == 0.01
    assert new[CN] == 0.0


def test_the_accelerometer_drives_the_speed_less_its_bias():
    x = np.zeros(DIM)
    x[PSI], x[S], x[BA] = math.pi / 2, 3.0, 0.1  # east at 3 m/s, accelerometer reads 0.1 high
    new, _ = transition(x, 2.0, ProcessNoise(), accel=-0.9)  # braking at 1 m/s^2
    assert new[S] == pytest.approx(1.0)
    assert new[X] == pytest.approx(3.0 * 2.0 - 0.5 * 1.0 * 4.0)
    back, _ = transition(new, -2.0, ProcessNoise(), accel=-0.9)
    assert back[S] == pytest.approx(3.0) and back[X] == pytest.approx(0.0, abs=1e-12)
    coast, _ = transition(x, 2.0, ProcessNoise())  # no accelerometer: the speed is kept
    assert coast[S] == 3.0
