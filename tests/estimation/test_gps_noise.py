"""GpsNoise: the receiver's white noise, its slow error and its velocity noise, from its fixes."""

import math

import numpy as np
import pytest

from usvd.estimation.gps_noise import GpsNoise


def _feed(noise: GpsNoise, seconds: float, white=2.5, gm=0.0, tau=30.0, vel=0.0, speed=0.0,
          jumps=0.0, ref=2.5, seed=0, t0=0.0):  # fmt: skip
    """A boat circling at `speed` m/s seen by a 5 Hz receiver with the given errors."""
    rng = np.random.default_rng(seed)
    g = rng.normal(0.0, gm, 2)
    for k in range(int(seconds * 5)):
        t = t0 + 0.2 * k
        w = 0.05  # rad/s: a 125 s circle
        x, y = speed / w * math.sin(w * t), speed / w * (1 - math.cos(w * t))
        ve, vn = speed * math.cos(w * t), speed * math.sin(w * t)
        phi = math.exp(-0.2 / tau)
        g = phi * g + rng.normal(0.0, gm * math.sqrt(1 - phi * phi), 2)
        e = g + rng.normal(0.0, white, 2)
        if rng.random() < jumps:
            e += 30.0
        dv = rng.normal(0.0, vel, 2) if vel else (0.0, 0.0)
        noise.add(t, x + e[0], y + e[1], ve + dv[0], vn + dv[1], ref**2)


def test_before_enough_fixes_nothing_is_claimed():
    noise = GpsNoise()
    _feed(noise, 2.0)
    m = noise.model()
    assert m.white is None and m.slow is None and m.vel_var is None


@pytest.mark.parametrize("speed", [0.0, 4.8])
def test_an_honest_white_receiver_is_found_honest_and_free_of_slow_error(speed):
    noise = GpsNoise()
    _feed(noise, 300.0, white=2.5, speed=speed, seed=1)
    m = noise.model()
    assert m.white == pytest.approx(1.0, abs=0.12)  # the boat's motion cancels
    assert m.slow == 0.0 and m.tau_s is None
    assert m.horizon_s == pytest.approx(90.0)


def test_a_receiver_that_underreports_is_calibrated():
    noise = GpsNoise()
    _feed(noise, 200.0, white=5.0, ref=2.5, seed=2)  # claims 2.5 m, is 5 m
    assert noise.model().white == pytest.approx(4.0, rel=0.15)


def test_a_slowly_correlated_error_is_seen_with_its_size_and_time():
    noise = GpsNoise()
    _feed(noise, 300.0, white=1.0, gm=2.5, tau=30.0, speed=3.0, seed=3, ref=1.0)
    m = noise.model()
    assert m.slow == pytest.approx(2.5**2, rel=0.5)
    assert 15.0 <= m.tau_s <= 60.0
    assert m.white == pytest.approx(1.0, rel=0.3)


def test_multipath_jumps_barely_move_the_noise_figure():
    noise = GpsNoise()
    _feed(noise, 200.0, white=2.5, jumps=0.05, seed=4)
    # 5% of fixes 30 m off spoil 10% of the differences: a mean would read ~8, the median
    # reads a little high (on the safe side)
    assert 1.0 <= noise.model().white < 1.4


def test_velocity_noise_from_second_differences():
    noise = GpsNoise()
    _feed(noise, 100.0, vel=0.2, speed=2.0, seed=5)
    assert math.sqrt(noise.model().vel_var) == pytest.approx(0.2, rel=0.15)


def test_no_difference_spans_a_gap_or_a_fix_without_velocity():
    noise, rng = GpsNoise(), np.random.default_rng(6)
    t = 0.0
    for offset in (0.0, 500.0, -300.0):  # the boat moved, unseen, between the series
        for _ in range(100):
            e = rng.normal(0.0, 2.5, 2)
            noise.add(t, offset + e[0], e[1], 0.0, 0.0, 6.25)
            t += 0.2
        noise.add(t, offset + 40.0, 0.0, None, None, 6.25)  # no velocity: cannot be bridged
        t += 5.0  # and a gap
    assert noise.model().white == pytest.approx(1.0, abs=0.2)
