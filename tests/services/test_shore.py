"""The shore verbs (`usvd.services.shore` in a real `Daemon`, no processes): the chart checks,
and what the fleet service hears of the boat."""

from __future__ import annotations

import asyncio

import pytest

from tests.test_autopilot import battery_status
from usvd.config import load_config
from usvd.daemon import Daemon
from usvd.messages import CommandRejected, DistancesCommand, FleetLeaseCommand
from usvd.mission.battery import Budget


def test_a_point_off_the_chart_with_lat_and_lon_swapped_says_so(tmp_path):
    cfg = load_config(
        None,
        {"state_dir": str(tmp_path / "s"), "chart.datum_lat": 47.0, "chart.datum_lon": 8.0},
    )
    d = Daemon(cfg)
    try:
        with pytest.raises(CommandRejected) as e:
            d.shore.check_point(8.0005, 47.0005)  # a spreadsheet's lon, lat
        assert e.value.reason == (
            "point (8.000500, 47.000500) is off the chart "
            "(lat and lon swapped? (47.000500, 8.000500) is on the water)"
        )
        with pytest.raises(CommandRejected) as e:
            d.shore.check_point(47.5, 8.0)  # just off the chart: no hint
        assert e.value.reason == "point (47.500000, 8.000000) is off the chart"
    finally:
        d.store.close()


def test_the_fleet_hears_the_battery_and_the_way_home_as_the_boats_own_check_counts_them(tmp_path):
    """rpc/distances gives the metres home from the boat and each point (over water, else the
    straight line x battery_distance_factor, as the check before a station); the lease's answer
    gives the battery's Budget, whose need is the check's own figure."""
    cfg = load_config(None, {"state_dir": str(tmp_path / "s"), "chart.datum_lat": 47.0,
                             "chart.datum_lon": 8.0, "mission.home_lat": 47.0,
                             "mission.home_lon": 8.0})  # fmt: skip
    d = Daemon(cfg)
    try:
        points = [{"id": i, **dict(zip(("lat", "lon"), d.frame.to_geodetic(*xy), strict=True))}
                  for i, xy in (("near", (30.0, 40.0)), ("off", (3000.0, 4000.0)))]  # fmt: skip
        cmd = DistancesCommand(points=points)
        reply = asyncio.run(d.shore.distances(cmd))
        assert list(reply["refused"]) == ["off"] and reply["matrix"][0][1] == pytest.approx(50.0)
        assert reply["home_m"] == pytest.approx([0.0, 50.0, 1.5 * 5000.0])
        lease = FleetLeaseCommand(fleet="fleet", grants={}, held={})
        assert asyncio.run(d.shore.fleet_lease(lease))["energy"] is None  # no charge known yet
        d.link.latest["BATTERY_STATUS"] = battery_status([15100], 615, 690, 71)
        d.link.params["BATT_CAPACITY"] = 2400.0
        energy = asyncio.run(d.shore.fleet_lease(lease))["energy"]
        assert energy["usable_mah"] == 2400 - 690 - 0.2 * 2400 and energy["capacity_mah"] == 2400
        budget = Budget(**energy)
        fit = d.helm.resources.check(50.0, 50.0, 40.0, "the planner's routes")
        assert budget.need(100.0, 40.0) == pytest.approx(fit.need_mah)
        assert fit.fits == (fit.need_mah <= budget.usable_mah)
    finally:
        d.store.close()
