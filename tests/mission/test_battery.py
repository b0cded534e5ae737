"""The consumption estimator, the meter that feeds it, and the check before each station."""

from __future__ import annotations

import pytest

from usvd.mission.battery import (
    DRIVE,
    HOLD,
    LEARN_M,
    LEARN_S,
    NEED_MARGIN,
    BatteryLevel,
    Consumption,
    ConsumptionEstimator,
    Meter,
    check_station,
)


def test_the_prior_is_used_until_enough_of_each_activity_was_seen():
    est = ConsumptionEstimator(prior_per_m_mah=5.0, prior_per_s_mah=2.0)
    c = est.estimate()
    assert (c.per_m_mah, c.per_s_mah, c.source) == (5.0, 2.0, "prior (not learned yet)")
    est.add(DRIVE, 30.0, LEARN_M / 2)
    assert est.estimate().per_m_mah == 5.0  # half the metres it needs
    est.add(DRIVE, 30.0, LEARN_M / 2 + 1)  # (older metres weigh a little less)
    c = est.estimate()
    assert c.per_m_mah == pytest.approx(60.0 / (LEARN_M + 1), rel=0.02) and c.learned_m
    assert c.per_s_mah == 2.0 and c.source == "learned per metre, prior per second"
    est.add(HOLD, 0.5 * LEARN_S, LEARN_S + 1)
    assert (
        est.estimate().per_s_mah == pytest.approx(0.5 * LEARN_S / (LEARN_S + 1))
        and est.estimate().source == "learned"
    )


def test_recent_use_weighs_more_and_bad_pieces_are_dropped():
    est = ConsumptionEstimator(5.0, 2.0)
    for _ in range(40):
        est.add(DRIVE, 100.0, 100.0)  # 1 mAh/m for 4 km
    for _ in range(20):
        est.add(DRIVE, 300.0, 100.0)  # then 3 mAh/m for 2 km (a head wind)
    per_m = est.estimate().per_m_mah
    assert 2.0 < per_m < 3.0  # more than the plain average, 1.67
    for bad in ((float("nan"), 10.0), (-1.0, 10.0), (5.0, 0.0), (5.0, float("inf"))):
        est.add(DRIVE, *bad)
    assert est.estimate().per_m_mah == per_m
    with pytest.raises(ValueError, match="prior per metre"):
        ConsumptionEstimator(0.0, 1.0)


def test_the_meter_learns_from_whole_mah_between_count_changes_and_drops_mixed_pieces():
    est = ConsumptionEstimator(9.0, 9.0)
    meter = Meter(est)
    consumed = 100.0
    # driving east at 2 m/s, 10 ticks a second, drawing 1 mAh per 4 m (a count every 2 s)
    for i in range(400):
        t, x = i / 10, i * 0.2
        meter.observe(t, DRIVE, (x, 0.0), float(int(consumed + x / 4)))
    c = est.estimate()
    assert c.learned_m and c.per_m_mah == pytest.approx(0.25, rel=0.03)
    # holding, 1 mAh every 5 s; the change of activity starts a fresh piece
    base = int(consumed + 80 / 4)
    for i in range(600):
        meter.observe(40 + i / 10, HOLD, (80.0, 0.0), float(base + int(i / 50)))
    assert est.estimate().per_s_mah == pytest.approx(0.2, rel=0.05)
    before = est.estimate()
    # idle, a lost count, time going backwards: nothing learned from those
    meter.observe(200.0, None, (80.0, 0.0), 500.0)
    meter.observe(201.0, None, (80.0, 0.0), 600.0)
    meter.observe(202.0, DRIVE, None, 700.0)
    meter.observe(203.0, DRIVE, (90.0, 0.0), None)
    meter.observe(100.0, DRIVE, (95.0, 0.0), 800.0)
    assert est.estimate() == before


def consumption(per_m: float = 2.0, per_s: float = 1.0, factor: float = 1.0) -> Consumption:
    return Consumption(per_m, per_s, True, True, 500.0, 100.0, factor)


def test_a_station_fits_when_there_home_and_its_hold_leave_the_reserve():
    level = BatteryLevel(remaining_pct=50, consumed_mah=500, capacity_mah=1000)
    assert level.left_mah == 500
    # (2 mAh/m x (60 + 40) m + 1 mAh/s x 30 s) x 1.25 = 287.5 mAh <= 500 - 200
    assert NEED_MARGIN == 1.25
    ok = check_station(level, consumption(), 20.0, 60.0, 40.0, 30.0, "planner")
    assert ok.fits and ok.need_mah == pytest.approx(287.5) and ok.reserve_mah == 200.0
    assert "288 mAh fits in 500 mAh left minus 200 mAh reserve" in ok.text()
    # 30 m more home: 362.5 > 300
    no = check_station(level, consumption(), 20.0, 60.0, 70.0, 30.0, "straight line x 1.5")
    assert not no.fits and no.figures()["need_mah"] == pytest.approx(362.5)
    assert "does not fit" in no.text() and "straight line x 1.5" in no.text()


def test_the_boat_learns_how_much_more_it_drives_than_it_plans_and_the_check_uses_it():
    est = ConsumptionEstimator(5.0, 2.0)
    est.add_leg(30.0, 36.0)
    assert est.estimate().route_factor == 1.0  # not enough legs yet
    est.add_leg(5.0, 50.0)  # too short to say anything
    est.add_leg(40.0, 48.0)
    assert est.estimate().route_factor == pytest.approx(1.2, rel=0.01)
    est.add_leg(100.0, 90.0)  # a shorter drive than planned: never below 1
    assert est.estimate().route_factor >= 1.0
    # (2 mAh/m x 1.2 x 100 m + 30 s x 1 mAh/s) x 1.25 = 337.5 mAh
    level = BatteryLevel(remaining_pct=50, consumed_mah=500, capacity_mah=1000)
    fit = check_station(level, consumption(factor=1.2), 20.0, 60.0, 40.0, 30.0, "planner")
    assert fit.need_mah == pytest.approx(337.5) and "x 1.20 driven per planned" in fit.text()
    # the meter counts every metre driven, across pieces
    meter = Meter(est)
    for i in range(11):
        meter.observe(float(i), DRIVE, (3.0 * i, 4.0 * i), 100.0 + i)
    meter.observe(11.0, HOLD, (100.0, 100.0), 111.0)
    assert meter.driven_m == pytest.approx(50.0)


def test_what_is_left_comes_from_the_count_else_the_percentage_else_is_unknown():
    assert BatteryLevel(remaining_pct=40, capacity_mah=2000).left_mah == 800
    assert BatteryLevel(consumed_mah=2500, capacity_mah=2000).left_mah == 0
    assert BatteryLevel(remaining_pct=40, consumed_mah=100).left_mah is None  # no capacity
    assert check_station(BatteryLevel(), consumption(), 20, 1, 1, 1, "planner") is None
