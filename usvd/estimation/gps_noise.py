"""How noisy a GPS receiver really is, measured from its own fixes.

A receiver's reported accuracy (GPS_RAW_INT h_acc) may be missing (NMEA), or honest about its
white noise but silent about the slowly varying error (multipath, atmosphere) that a filter
cannot average away. `GpsNoise` measures both from the fixes themselves, so that the pose
filter's GPS error model is what the data show rather than what the receiver claims:

- The velocity-corrected position series r_k = p_k - sum of v dt (trapezoid over the fixes'
  own Doppler velocities) holds the receiver's position error plus a constant: the boat's
  motion cancels. Its structure function, the variance of r_k - r_{k-L} per axis,
  V(L) = w + g (1 - exp(-L / tau)), separates the white noise w from a Gauss-Markov error of
  variance g and correlation time tau. V is taken at lags from one fix to 90 s as medians
  (robust to multipath jumps), in units of the fixes' reported variance (so a receiver whose
  accuracy changes keeps its calibration). Each median's standard error counts the slow
  part as what it is: differences within one stretch of min(L, tau) are alike, so that part
  has only a few independent samples at long lags, where the white part has one per pair.
- One slow error, its correlation time equally likely on every scale from a second to an
  hour (log-uniform), is weighed over a grid of tau, at most three times the longest lag (an
  error slower than that shows only the straight start of its rise, which cannot tell its
  size from its time: fitted 10 m at tau 120 s from 30 s of lags, on a 3 m / 30 s error).
  For each tau (w, g) is fitted by weighted least squares and g's normal likelihood is
  taken over a broad prior of sizes (exponential, SHOWN_PRIOR_M): the posterior (its mean
  plus MARGIN of its deviations, as a short record can show a slow error smaller than it
  is) counts an error the fixes show faintly for what it may be, with no threshold that
  lets it in late (a 2-standard-error test did: it left a 2 m error out for the first
  minute or two, NEES 20-30 there). The taus are weighed by their evidence, and so are
  the taus slower than the fit looks, which the fixes cannot refute: their error is the
  modest UNSEEN_PRIOR_M (a large prior there would make every ellipse large, with nothing
  to shrink it). The filter
  is told the mix's variance and the tau that keeps its power at low frequencies,
  E[g tau] / E[g]: that is what it cannot average away (matching the process noise
  2 g / tau instead makes it believe in the short taus, and average a slow error away).
- The part of the receiver's reported variance that the fixes show neither as white noise
  nor as slow error, beyond two standard errors of the white figure (`unshown`): a receiver
  that claims its total error says it has that much more, which the lags may be too short
  to see.
- Velocity white noise from second differences, v_{k+1} - 2 v_k + v_{k-1} (variance 6 sigma^2
  when the boat's acceleration changes slowly; its manoeuvres only make the figure larger).

A gap without velocity or longer than `max_gap_s` starts a new series.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.special import log_ndtr

LAGS = (1, 5, 15, 50, 150, 450)  # in fixes: 0.2 s to 90 s at 5 Hz
TAUS_S = tuple(float(t) for t in np.geomspace(5.0, 300.0, 13))  # steps of 1.4x
TAU_PRIOR_S = (1.0, 3600.0)  # the slow error's correlation time, log-uniform a priori
# the longest tau fitted, over the longest lag: at L = tau / 3 the rise 1 - exp(-L / tau) still
# bends 15% below its start's straight line; for slower errors the lags show a line, whose
# slope is g / tau, and no size
MAX_TAU_OVER_HORIZON = 3.0
MEDIAN_CHI2_2 = 2.0 * math.log(2.0)  # median of a chi-square with 2 dof (both axes summed)
MEDIAN_SE = 1.0 / math.log(2.0)  # relative standard error of an exponential's median x sqrt(n)
MIN_PAIRS = 25
# the slow error's size a priori, per axis: exponential variances of these means squared, a
# broad one for what the fixes can show (they size it) and a modest one for errors slower
# than the fit looks (nothing refutes those: with no MARGIN, the shipped SITL log's NEES was
# 0.25 with it, 0.17 with 0.7 m)
SHOWN_PRIOR_M = 3.13
UNSEEN_PRIOR_M = 0.54
# a short record holds only a few independent stretches of a slow error, whose differences
# can show it smaller than it is (the realised error then sits steadily beyond its ellipse):
# each tau's slow variance is told as its posterior mean plus this many posterior standard
# deviations (tuned on the SITL log's variants of seeds 20-29 and 60-69: on 20-29, 0 left
# 8.6% of the estimates outside their 99% ellipse, 1 4.7%, 2 2.6%; NEES 1.06 on 60-69)
MARGIN = 2.0


@dataclass(frozen=True)
class NoiseModel:
    """What the fixes show, per axis. Position variances are ratios to the reported variance;
    None where there are not yet enough fixes to tell."""

    white: float | None  # white-noise variance / reported variance
    slow: float | None  # Gauss-Markov variance / reported variance (posterior mean + MARGIN sd)
    tau_s: float | None  # its correlation time (that of its power at low frequencies)
    horizon_s: float  # the longest lag measured: slower errors are not visible yet
    vel_var: float | None  # velocity white-noise variance, (m/s)^2
    # the reported variance shown neither as white nor as slow error, beyond two standard
    # errors of the white figure (a ratio, as white; None: not yet measured)
    unshown: float | None = None


UNMEASURED = NoiseModel(None, None, None, 0.0, None)


class GpsNoise:
    """Accumulates fixes (`add`) and fits the receiver's noise (`model`)."""

    def __init__(self, capacity: int = 1000, max_gap_s: float = 1.0, refit_every: int = 25) -> None:
        self.capacity, self.max_gap_s, self.refit_every = capacity, max_gap_s, refit_every
        n = max(LAGS) + 1
        # rings of the last n fixes of the current series (plain floats: cheaper per fix)
        self._ring: list[tuple[float, float, float, float, float, float, float, float]] = [
            (0.0,) * 8
        ] * n  # (t, x, y, ve, vn, r_east, r_north, reported variance)
        self._head = 0  # index of the next slot
        self._len = 0  # fixes in the current series
        self._sq = np.zeros((len(LAGS), capacity))  # normalised squared differences per lag
        self._sq_n = [0] * len(LAGS)
        self._dd = np.zeros(capacity)  # squared velocity second differences
        self._dd_n = 0
        self._added = 0
        self._dt_sum = 0.0  # for the mean fix interval
        self._dt_n = 0
        self._model = UNMEASURED

    def model(self) -> NoiseModel:
        return self._model

    def add(self, t: float, x: float, y: float, ve: float | None, vn: float | None,
            ref_var: float) -> None:  # fmt: skip
        """One fix at time t (s): ENU position (m), velocity (m/s, None if not given) and the
        variance the receiver (or the HDOP) claims for it, per axis (m^2)."""
        ring, n = self._ring, len(self._ring)
        i = self._head
        prev = ring[(i - 1) % n]
        if self._len and not 0.0 < t - prev[0] <= self.max_gap_s:
            self._len = 0  # a gap: a new series
        if ve is None or vn is None or not ref_var > 0.0:
            self._len = 0
            return
        if self._len:
            dt = t - prev[0]
            re = prev[5] + (x - prev[1]) - 0.5 * dt * (prev[3] + ve)
            rn = prev[6] + (y - prev[2]) - 0.5 * dt * (prev[4] + vn)
            self._dt_sum += dt
            self._dt_n += 1
        else:
            re = rn = 0.0
        ring[i] = (t, x, y, ve, vn, re, rn, ref_var)
        self._head = (i + 1) % n
        self._len = min(self._len + 1, n)
        for j, lag in enumerate(LAGS):
            if self._len <= lag:
                break
            old = ring[(i - lag) % n]
            de, dn = re - old[5], rn - old[6]
            self._sq[j, self._sq_n[j] % self.capacity] = (de * de + dn * dn) / (
                0.5 * (ref_var + old[7])
            )
            self._sq_n[j] += 1
        if self._len >= 3:
            a, b = ring[(i - 1) % n], ring[(i - 2) % n]
            dde, ddn = ve - 2.0 * a[3] + b[3], vn - 2.0 * a[4] + b[4]
            self._dd[self._dd_n % self.capacity] = dde * dde + ddn * ddn
            self._dd_n += 1
        self._added += 1
        if self._added % self.refit_every == 0:
            self._model = self._fit()

    def _fit(self) -> NoiseModel:
        counts = np.minimum(np.array(self._sq_n), self.capacity)
        vel_var = None
        if self._dd_n >= MIN_PAIRS:
            m = min(self._dd_n, self.capacity)
            vel_var = float(np.median(self._dd[:m])) / MEDIAN_CHI2_2 / 6.0
        ok = counts >= MIN_PAIRS
        if not ok[0] or self._dt_n == 0:
            return NoiseModel(None, None, None, 0.0, vel_var)
        # per-axis variance of the differences at each lag, over the pairs' reported variance
        v = np.array([np.median(self._sq[j, : counts[j]]) for j in np.flatnonzero(ok)])
        v /= 2.0 * MEDIAN_CHI2_2
        lags_s = np.array(LAGS)[ok] * (self._dt_sum / self._dt_n)
        ref_var = self._ring[(self._head - 1) % len(self._ring)][7]
        w, g, tau = _posterior(v, lags_s, counts[ok], self._dt_sum / self._dt_n, ref_var)
        white_se = w * MEDIAN_SE / math.sqrt(counts[0])  # of the shortest lag's median
        unshown = max(0.0, 1.0 - w - g - 2.0 * white_se)
        return NoiseModel(max(w, 1e-4), g, tau, float(lags_s[-1]), vel_var, unshown)


def _posterior(v: np.ndarray, lags_s: np.ndarray, n: np.ndarray, dt: float,
               ref_var: float) -> tuple[float, float, float]:  # fmt: skip
    """(white, slow, tau) from the medians `v` at `lags_s` of `n` pairs each, fixes `dt` s
    apart, of fixes reporting `ref_var` (module doc): the slow variance is its posterior
    mean, tau the one that keeps the mix's power at low frequencies."""
    lo, hi = TAU_PRIOR_S
    longest = min(MAX_TAU_OVER_HORIZON * float(lags_s[-1]), hi)
    nominal = n / (v * MEDIAN_SE) ** 2  # 1 / standard error^2 of independent pairs' medians
    white_only = float(np.sum(nominal * v) / np.sum(nominal))
    # the log-likelihood of the medians with no slow error shown: the taus' reference
    plain = n / (white_only * MEDIAN_SE) ** 2
    base = _log_like(v - white_only, plain)
    log_w, slows, taus_mean, whites = [], [], [], []
    if longest < hi:  # the taus slower than the fit looks: the fixes say nothing of them
        log_w.append(math.log(math.log(hi / longest) / math.log(hi / lo)))
        slows.append(UNSEEN_PRIOR_M**2 / ref_var)
        taus_mean.append((hi - longest) / math.log(hi / longest))  # E[tau] over them
        whites.append(white_only)
    taus = [t for t in TAUS_S if t <= longest]
    for k, tau in enumerate(taus):
        first = _fit_tau(v, lags_s, nominal, tau)
        if first is None:
            continue
        # the medians' standard errors with the slow part's few independent stretches
        shape = 1.0 - np.exp(-lags_s / tau)
        slow = max(first[1], 0.0) * shape
        total = max(first[0], 1e-4) + slow
        stretches = n * np.minimum(1.0, dt / np.minimum(lags_s, tau))
        wts = 1.0 / (MEDIAN_SE**2 * ((total**2 - slow**2) / n + slow**2 / stretches))
        fit = _fit_tau(v, lags_s, wts, tau)
        if fit is None:
            continue
        w, g, cov = fit
        evidence, mean = shrunk(g, math.sqrt(cov[1, 1]), SHOWN_PRIOR_M**2 / ref_var)
        # this tau's cell of the log-uniform prior
        edge_lo = lo if k == 0 else math.sqrt(taus[k - 1] * tau)
        edge_hi = longest if k == len(taus) - 1 else math.sqrt(tau * taus[k + 1])
        log_w.append(math.log(math.log(edge_hi / edge_lo) / math.log(hi / lo))
                     + _log_like(w + g * shape - v, wts) - base + evidence)  # fmt: skip
        slows.append(mean)
        taus_mean.append(tau)
        whites.append(w)
    p = np.exp(np.array(log_w) - max(log_w))
    p /= p.sum()
    g_mix = float(p @ np.array(slows))
    tau_mix = float(p @ (np.array(slows) * np.array(taus_mean))) / g_mix
    return float(p @ np.array(whites)), g_mix, tau_mix


def _log_like(residual: np.ndarray, wts: np.ndarray) -> float:
    """Log-likelihood of normal residuals of variances 1 / wts (up to a constant)."""
    return -0.5 * float(np.sum(wts * residual**2)) + 0.5 * float(np.sum(np.log(wts)))


def shrunk(g: float, s: float, prior: float) -> tuple[float, float]:
    """A fitted slow variance `g` of standard error `s`, over an exponential prior of mean
    `prior`: (log evidence, the variance to tell: its posterior mean + MARGIN posterior
    standard deviations). The posterior is a normal of mean g - s^2 / prior cut at zero:
    about the prior's own mean while s is much larger than it, g once s is small."""
    mu = g - s * s / prior
    a = mu / s
    cut = float(log_ndtr(a))  # log P(variance >= 0)
    ratio = math.exp(-0.5 * a * a - 0.5 * math.log(2.0 * math.pi) - cut)  # pdf / cdf at a
    mean = mu + s * ratio
    spread = s * math.sqrt(max(1.0 - ratio * (ratio + a), 0.0))
    evidence = math.log(s * math.sqrt(2.0 * math.pi) / prior) + 0.5 * (s / prior) ** 2 - g / prior
    return evidence + cut, max(mean + MARGIN * spread, 0.0)


def _fit_tau(v: np.ndarray, lags_s: np.ndarray, wts: np.ndarray, tau: float):
    """Weighted least squares of V(L) = w + g (1 - exp(-L / tau)): (w, g, covariance) or
    None when the lags cannot tell w from g."""
    shape = 1.0 - np.exp(-lags_s / tau)
    a = np.stack([np.ones_like(shape), shape], axis=1)
    normal = a.T @ (a * wts[:, None])
    if abs(np.linalg.det(normal)) < 1e-12 * float(np.trace(normal)) ** 2:
        return None
    cov = np.linalg.inv(normal)
    w, g = cov @ (a.T @ (wts * v))
    return float(w), float(g), cov
