"""An honest ellipse on a real ArduPilot stream whose GPS carries a slow error the filter was
not told of: Gauss-Markov variants of the shipped SITL log (`sim.log_variants`) of five sizes
and correlation times (1 m / 20 s to 5 m / 60 s and 3 m / 120 s), each twice with seeds the
filter was never tuned on, the receiver still reporting only its white noise.

One variant cannot say whether the filter is honest: its 260 s drive holds only a few
independent stretches of a slow error (four of 60 s), and the position error a filter cannot
average away is one slowly changing offset, so even a filter told the true size and time
shows a position NEES mean anywhere from 0.2 to 8 (1st-99th percentile of 4000 simulated
drives per kind; 0.26-4.97 replayed over seeds 20-29 of the five kinds, pooled 1.88). Over ten
independent variants (a seed each) a told filter's pooled mean lies within 1.0-3.5 and its
pooled share inside within 0.93-1 (5th percentile). So: >= 95% of all estimates inside
their 99% ellipse and the pooled NEES mean within 1-3, as the issue asks, and no variant's
NEES mean beyond what a told filter reaches once in a hundred (`CHANCE_NEES`). The seeds were
set before the filter was run on them.

Honest from the first minute: over each drive's first 100 s, when the fixes have shown the
slow error only faintly, still >= 95% inside (a filter that counted the slow error only
once it was two standard errors of its fit had 94%, NEES 20-30 for a minute or two on some).
"""

from __future__ import annotations

import numpy as np
import pytest

from sim import log_variants
from sim.bench_replay import CHI2_2D_99, SHIPPED_LOG, replay

# (sigma m, tau s, seed): seeds 60-69, none of them looked at while the model was made
VARIANTS = [
    (1, 20, 60), (1, 20, 61), (2, 60, 62), (2, 60, 63), (3, 30, 64),
    (3, 30, 65), (3, 120, 66), (3, 120, 67), (5, 60, 68), (5, 60, 69),
]  # fmt: skip
# the 99th percentile of a told filter's position NEES mean over one variant (simulated)
CHANCE_NEES = 8.0
FIRST_S = 100.0  # the drive's first minutes


pytestmark = pytest.mark.skipif(
    not SHIPPED_LOG.exists(), reason="the shipped ArduPilot SITL log is missing"
)


@pytest.fixture(scope="module")
def figures(tmp_path_factory):
    """Each variant written by `sim.log_variants` and replayed: {(sigma, tau, seed): figures}."""
    out = tmp_path_factory.mktemp("variants")
    specs = [f"{s}:{t}:{seed}" for s, t, seed in VARIANTS]
    log_variants.main([str(SHIPPED_LOG), str(out), "--only", "none", "--gm", *specs])
    result = {}
    for s, t, seed in VARIANTS:
        (path,) = out.glob(f"*_gm{s}_tau{t}_seed{seed}.jsonl.xz")
        scores = replay(path)
        f = scores.figures()
        since = (np.asarray(scores.tb) - scores.tb[0]) / 1000.0
        f["first_nees"] = np.asarray(scores.nees)[since < FIRST_S]
        result[(s, t, seed)] = f
        print(f"{(s, t, seed)}: NEES {f['pos_nees_mean']:.2f} inside {f['inside_99pct']:.3f}"
              f" RMSE {f['rmse_m']:.2f} m, first {FIRST_S:.0f} s inside"
              f" {np.mean(f['first_nees'] <= CHI2_2D_99):.3f}")  # fmt: skip
    return result


@pytest.mark.timeout(900)  # writing and replaying ten variants: 2 minutes, more when loaded
def test_a_slow_gps_error_of_unknown_size_gets_an_honest_ellipse(figures):
    inside = np.array([f["inside_99pct"] for f in figures.values()])
    nees = np.array([f["pos_nees_mean"] for f in figures.values()])
    assert inside.mean() >= 0.95, figures
    assert 1.0 <= nees.mean() <= 3.0, figures
    assert nees.max() <= CHANCE_NEES, figures  # none overconfident beyond chance
    assert all(f["reanchors"] == 0 and np.isfinite(f["rmse_m"]) for f in figures.values())


@pytest.mark.timeout(900)
def test_the_ellipse_is_honest_from_the_first_minute(figures):
    first = [np.mean(f["first_nees"] <= CHI2_2D_99) for f in figures.values()]
    assert np.mean(first) >= 0.95, first
