"""The boat motion model: its Jacobian matches finite differences, its physics is right."""

import math

import numpy as np
import pytest

from usvd.estimation.motion import (
    BA,
    BL,
    CE,
    CN,
    DIM,
    GE,
    PSI,
    B,
    ProcessNoise,
    R,
    S,
    V,
    X,
    Y,
    transition,
)


@pytest.mark.parametrize("seed", range(5))
@pytest.mark.parametrize("accel", [None, (-0.8, 0.3)])
@pytest.mark.parametrize("dt", [0.1, -0.1])  # back in time: how a lagged GPS fix is compared
def test_jacobian_matches_finite_differences(seed, accel, dt):
    rng = np.random.default_rng(seed)
    x = rng.normal(0.0, 1.0, DIM)
    x[S] = 2.0 + rng.random()
    x[V] = 0.3 * rng.normal()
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
    new, _ = transition(x, 2.0, ProcessNoise(), accel=(-0.9, 0.0))  # braking at 1 m/s^2
    assert new[S] == pytest.approx(1.0)
    assert new[X] == pytest.approx(3.0 * 2.0 - 0.5 * 1.0 * 4.0)
    back, _ = transition(new, -2.0, ProcessNoise(), accel=(-0.9, 0.0))
    assert back[S] == pytest.approx(3.0) and back[X] == pytest.approx(0.0, abs=1e-12)
    coast, _ = transition(x, 2.0, ProcessNoise())  # no accelerometer: the speed is kept
    assert coast[S] == 3.0


def test_the_sideways_channel_follows_the_accelerometer_and_forgets_a_steady_offset():
    x = np.zeros(DIM)
    x[PSI] = 0.0  # north; starboard is east
    kick, _ = transition(x, 0.5, ProcessNoise(), accel=(0.0, 0.4))  # pushed sideways
    assert kick[V] == pytest.approx(0.2) and kick[X] == pytest.approx(0.05)
    steady = x.copy()
    for _ in range(200):  # a 0.05 m/s^2 offset (bias, tilt) held for 20 s
        steady, _ = transition(steady, 0.1, ProcessNoise(sway_tau=2.0), accel=(0.0, 0.05))
    assert steady[V] == pytest.approx(0.05 * 2.0, rel=0.05)  # bounded: tau x offset
    turning = x.copy()
    turning[S], turning[R] = 2.0, 0.2
    new, _ = transition(turning, 0.1, ProcessNoise(), accel=(0.0, 2.0 * 0.2))  # centripetal
    assert abs(new[V]) < 1e-9  # a turn's lateral acceleration is no sideways motion


def test_the_sideways_channel_takes_its_bias_off_and_by_default_forgets_nothing():
    """With the starboard accelerometer's bias a state (bl), the sideways velocity keeps what
    the accelerometer says: no high-pass lags or shrinks the waves' sway (its remnants in the
    GPS velocity were once taken as the split between speed and current)."""
    x = np.zeros(DIM)
    biased = x.copy()
    biased[BL] = 0.05
    for _ in range(200):  # 20 s of a reading that is all bias
        biased, _ = transition(biased, 0.1, ProcessNoise(), accel=(0.0, 0.05))
    assert abs(biased[V]) < 1e-12 and abs(biased[X]) < 1e-12
    pushed = x.copy()
    for _ in range(200):  # and 0.05 m/s^2 of true push, kept in full
        pushed, _ = transition(pushed, 0.1, ProcessNoise(), accel=(0.0, 0.05))
    assert pushed[V] == pytest.approx(1.0)


def test_without_gps_the_sideways_velocity_relaxes_to_its_mean_not_to_zero():
    """In an outage (the filter's dark model) v relaxes within seconds, as a hull's damped
    sway does, to the mean GPS last saw (the leeway the current state has not taken up)."""
    x = np.zeros(DIM)
    x[V] = 0.4
    dark = ProcessNoise(sway_tau=2.0, sway_rest=0.1)
    for _ in range(100):  # 10 s, an accelerometer reading nothing sideways
        x, _ = transition(x, 0.1, dark, accel=(0.0, 0.0))
    assert x[V] == pytest.approx(0.1, abs=0.3 * math.exp(-5.0) + 1e-9)
