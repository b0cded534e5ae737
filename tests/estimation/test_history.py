"""The pose history: the pose at a past time, interpolated, never extrapolated or bridged."""

import dataclasses

import numpy as np
import pytest

from usvd.estimation import Estimate
from usvd.estimation.history import PoseHistory


def estimate(t, x, y, var=0.25, health="ok", **kw):
    fields = {f.name: 0.0 for f in dataclasses.fields(Estimate)}
    cov = np.diag([var, var * 4, 0.01])
    cov[0, 1] = cov[1, 0] = 0.1
    fields.update(
        t=t,
        x=x,
        y=y,
        lat=47 + y * 1e-5,
        lon=8 + x * 1e-5,
        state=np.zeros(10),
        covariance=cov,
        health=health,
        health_reasons=(),
        current=(0.0, 0.0),
        **kw,
    )
    return Estimate(**fields)


def test_a_time_between_two_estimates_gets_the_pose_and_covariance_interpolated():
    h = PoseHistory()
    h.add(estimate(10.0, 0.0, 0.0, var=1.0))
    h.add(estimate(10.1, 0.2, -0.1, var=2.0))
    p = h.at(10.025)
    assert (p.t, p.x, p.y) == pytest.approx((10.025, 0.05, -0.025))
    assert (p.cov_xx, p.cov_xy, p.cov_yy) == pytest.approx((1.25, 0.1, 5.0))
    assert p.lat == pytest.approx(47 - 0.025e-5) and p.lon == pytest.approx(8 + 0.05e-5)
    assert h.at(10.1).x == pytest.approx(0.2) and h.newest == 10.1


def test_outside_the_history_or_across_a_gap_there_is_no_pose():
    h = PoseHistory(max_gap_s=1.0)
    for t in (1.0, 1.1, 5.0):
        h.add(estimate(t, t, 0.0))
    assert h.at(0.9) is None and h.at(5.01) is None  # never extrapolated
    assert h.at(3.0) is None  # 1.1 .. 5.0: a gap (no estimate then), not bridged
    assert h.at(1.05).x == pytest.approx(1.05)


def test_lost_unanchored_and_out_of_order_estimates_are_not_kept_and_old_ones_go():
    h = PoseHistory(span_s=10.0)
    h.add(None)
    h.add(estimate(1.0, float("nan"), float("nan")))  # not anchored yet
    h.add(estimate(2.0, 1.0, 1.0, health="lost"))
    assert h.newest is None
    h.add(estimate(3.0, 1.0, 1.0))
    h.add(estimate(2.5, 9.0, 9.0))  # older than the newest
    assert h.newest == 3.0 and h.at(2.5) is None
    for t in np.arange(3.5, 20.0, 0.5):
        h.add(estimate(float(t), 0.0, 0.0))
    assert h.at(5.0) is None and h.at(15.0) is not None  # the last 10 s kept
