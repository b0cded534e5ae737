"""GpsNoise: the receiver's white noise, its slow error and its velocity noise, from its fixes."""

import math

import numpy as np
import pytest

from usvd.estimation.gps_noise import MARGIN, SHOWN_PRIOR_M, GpsNoise, shrunk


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
    # nothing shown: a slow error well under the white noise (what the lags cannot refute),
    # and slow
    assert m.slow < 0.25
    assert m.tau_s > 3.0 * m.horizon_s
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


def test_a_short_span_of_lags_does_not_size_a_slow_error_from_the_start_of_its_rise():
    """3 m changing over 30 s under 2.5 m of white noise, seen through 30 s of lags only
    (40 s of fixes): no tau beyond three times the horizon, so the start of the rise is not
    extrapolated into a larger error (fitted with tau up to 300 s: 15 m, tau 300 s)."""
    noise = GpsNoise()
    _feed(noise, 40.0, white=2.5, gm=3.0, tau=30.0, speed=3.0, seed=0, ref=2.5)
    m = noise.model()
    assert m.horizon_s == pytest.approx(30.0)
    assert m.slow * 2.5**2 < 8.0**2  # the truth: 3^2, plus the few stretches' uncertainty


def test_a_faint_slow_error_counts_from_the_first_fits():
    """2 m changing over 60 s under 2.5 m of white noise, 45 s of fixes: too faint for a
    test of significance (which left it out for a minute or two: NEES 20-30), counted at
    once for what it may be; a white receiver over the same time is told much less."""
    def claims(**kw):
        out = []
        for seed in range(10):
            noise = GpsNoise()
            _feed(noise, 45.0, white=2.5, speed=3.0, seed=seed, **kw)
            out.append(noise.model().slow * 2.5**2)
        return np.array(out)

    slow, white = claims(gm=2.0, tau=60.0), claims()
    assert slow.mean() > 2.0  # m^2 (the truth 4)
    assert slow.mean() > 2.5 * white.mean()
    assert white.mean() < 1.0


def test_a_fitted_slow_variance_is_shrunk_by_its_uncertainty_not_cut_by_a_threshold():
    prior = SHOWN_PRIOR_M**2
    # nothing known: the prior (exponential: its spread is its mean); well known: the fit;
    # in between, steadily
    assert shrunk(0.0, 100.0 * prior, prior)[1] == pytest.approx((1 + MARGIN) * prior, rel=0.05)
    assert shrunk(4.0, 0.01, prior)[1] == pytest.approx(4.0, rel=0.01)
    means = [shrunk(g, 1.0, prior)[1] for g in np.linspace(-2.0, 6.0, 81)]
    assert all(np.diff(means) > 0.0) and max(np.diff(means)) < 0.15  # steps of 0.1: no jump
    assert means[0] > 0.0  # a negative fit is a small variance, never none
    # the evidence: a fit near zero with a small error refutes a large slow error
    assert shrunk(0.0, 0.05, prior)[0] < shrunk(5.0, 0.05, prior)[0]


@pytest.mark.parametrize("bias, expected", [(0.0, 0.0), (1.5, 1.5**2 / (2.5**2 + 1.5**2))])
def test_the_part_of_a_claim_the_fixes_do_not_show_is_kept(bias, expected):
    """A receiver claiming its total error, white 2.5 m plus `bias` that changes over 20 min:
    the fixes show the white part; what the claim says beyond it (and beyond the white
    figure's sampling noise) is `unshown`, none for a receiver whose claim is its white."""
    noise = GpsNoise()
    _feed(noise, 300.0, white=2.5, gm=bias, tau=1200.0, speed=2.0, seed=11,
          ref=math.hypot(2.5, bias))  # fmt: skip
    assert noise.model().unshown == pytest.approx(expected, abs=0.12)
