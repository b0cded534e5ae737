"""Daemon parts that need no processes: chart loading, loop timing, shore-point validation, the
configured planner and sensor, failsafe actions, refused pump starts. The whole daemon is
exercised over real sockets in tests/e2e/."""

import asyncio
import dataclasses
import json
import logging
import math
import time

import numpy as np
import pytest

from usvd.autopilot import RaySet
from usvd.config import ConfigError, load_config
from usvd.daemon import Daemon, load_chart
from usvd.estimation import GpsFix, Heading, Imu
from usvd.fence import Fence, Zone
from usvd.grid import FREE, OBSTACLE
from usvd.messages import CommandRejected, VerbCommand
from usvd.mission import MissionState as S
from usvd.mission import TaskStatus
from usvd.pump import PumpFailed
from usvd.services.inputs import limit_rays
from usvd.services.planner import make_router
from usvd.services.telemetry import LoopTimer

POND = """
....................
....................
..######............
..#..#..............
..####..............
....................
....................
"""


def config(tmp_path, chart=None, **extra):
    overrides = {"state_dir": str(tmp_path / "state"), "chart.resolution_m": 2.0, **extra}
    if chart is not None:
        path = tmp_path / "chart.txt"
        path.write_text(chart)
        overrides["chart.file"] = str(path)
    return load_config(None, overrides)


def test_open_water_chart_is_centred_on_the_datum(tmp_path):
    g = load_chart(config(tmp_path)).grid
    assert (g.cells == FREE).all() and g.resolution == 2.0
    assert g.cell_to_xy(0, 0)[0] == pytest.approx(-g.cell_to_xy(*[s - 1 for s in g.shape])[0])


def test_loop_timer_reports_period_p99_jitter_and_planning():
    t = LoopTimer(0.1)
    for i, now in enumerate([0.0, 0.1, 0.2, 0.35, 0.45]):
        t.tick(now)
        assert t.loops == i + 1
    t.planned(0.25)
    t.planned(0.05)
    s = t.stats()
    assert s.period_ms_mean == pytest.approx(112.5)
    assert s.jitter_ms == pytest.approx(50.0)
    assert s.period_ms_p99 == pytest.approx(148.5)
    assert s.plan_ms_last == pytest.approx(50.0) and s.plan_ms_max == pytest.approx(250.0)


def test_shore_points_are_checked_against_the_chart(tmp_path):
    d = Daemon(config(tmp_path, POND))
    try:
        d.inputs.home = (0.0, 0.0)  # the boat is at the south-west corner
        to_latlon = d.frame.to_geodetic
        d.shore.check_point(*to_latlon(30.0, 10.0))  # open water: fine
        with pytest.raises(CommandRejected, match="off the chart"):
            d.shore.check_point(*to_latlon(-100.0, 0.0))
        rock = next((r, c) for r in range(7) for c in range(20) if d.known.cells[r, c] == OBSTACLE)
        with pytest.raises(CommandRejected, match="on land"):
            d.shore.check_point(*to_latlon(*d.known.cell_to_xy(*rock)))
        # the water inside the ring of rocks (north-up row 3, cols 3-4) is a pond
        pond = d.known.cell_to_xy(6 - 3, 3)
        assert d.known.cells[d.known.cell_of(*pond)] == FREE
        with pytest.raises(CommandRejected, match="cannot be reached"):
            d.shore.check_point(*to_latlon(*pond))
        assert math.isfinite(d.telemetry.status(d.helm, None).loop.loops)
    finally:
        d.store.close()


def test_the_shore_sees_the_task_queue_and_what_the_sensor_changed_on_the_chart(tmp_path):
    d = Daemon(config(tmp_path, POND))
    try:
        d.store.put_task("a", *d.frame.to_geodetic(30.0, 10.0))
        d.store.put_task("b", *d.frame.to_geodetic(20.0, 10.0), priority=5)
        d.store.cancel_task("a")

        listed = asyncio.run(d.shore.tasks())["tasks"]
        statuses = [(t["task_id"], t["status"]) for t in listed]
        assert statuses == [("b", "queued"), ("a", "cancelled")]
        assert listed[0]["priority"] == 5 and listed[1]["lat"] < 0
        d.known.cells[0, 0] = OBSTACLE  # the sensor found a rock in charted water
        snap = d.telemetry.map_snapshot()
        assert snap.to_revealed().sum() == 1 and snap.to_revealed()[0, 0]
    finally:
        d.store.close()


def test_the_configured_planner_gets_the_apf_parameters_and_detection_zone(tmp_path):
    cfg = config(tmp_path, **{"planner.apf.k_rep": 3.0, "planner.detection_cells": 4})
    router = make_router(cfg, resolution=2.0)
    assert router.algorithm == "hybrid" and router.hybrid.params.k_rep == 3.0
    assert router.hybrid.detection_range == pytest.approx(8 / math.sqrt(math.pi))
    short = config(tmp_path, **{"sensor.range_m": 6.0, "planner.algorithm": "astar"})
    router = make_router(short, resolution=2.0)
    assert router.algorithm == "astar" and router.hybrid.detection_range == 3.0  # 6 m sensor


def test_scans_are_cut_to_the_configured_range_and_field_of_view():
    angles = np.radians([-60.0, -30.0, 0.0, 30.0, 60.0])
    rays = RaySet(1.0, angles, np.array([5.0, 25.0, np.inf, 8.0, 3.0]), 0.3, 30.0)
    cut = limit_rays(rays, range_m=20.0, fov_deg=90.0)
    assert cut.max_range == 20.0  # the 25 m hit is now beyond range: no hit
    assert np.isnan(cut.ranges[[0, 4]]).all()  # outside +-45 degrees
    assert cut.ranges[1:4].tolist() == [25.0, np.inf, 8.0]


def in_transit(d):
    d.helm.mission.transition(S.PLANNING, "task_start", "t1")
    d.helm.mission.transition(S.TRANSIT, "planned", "t1")


@pytest.mark.parametrize(
    "action, state, mode, halted",
    [
        ("continue", S.TRANSIT, None, False),
        ("pause", S.PAUSED, None, False),  # link down: the autopilot's own failsafe acts
        ("hold", S.PAUSED, "HOLD", False),
        ("rtl", S.RETURNING, "RTL", True),
        ("abort", S.IDLE, "HOLD", True),
    ],
)
def test_each_failsafe_action_changes_the_mission_and_says_so(
    tmp_path, caplog, action, state, mode, halted
):
    d = Daemon(config(tmp_path))
    try:
        in_transit(d)
        with caplog.at_level(logging.WARNING, "usvd"):
            d.helm.failsafe("gps", action, "no GPS fix for 5 s")
        assert f"failsafe: no GPS fix for 5 s: {action}" in caplog.text
        assert d.helm.mission.state == state and d.helm.halted == halted
        assert d.commands.mode_on_link == mode  # the autopilot link is down: sent when it is back
    finally:
        d.store.close()


def test_pause_resumes_when_its_own_cause_clears_and_hold_waits_for_the_shore(tmp_path):
    async def scenario():
        d = Daemon(config(tmp_path))
        try:
            in_transit(d)
            d.helm.failsafe("gps", "pause", "no GPS fix")
            d.helm.failsafe_cleared("shore_link", "shore contact back")  # not what paused it
            assert d.helm.mission.state == S.PAUSED
            d.helm.failsafe_cleared("gps", "GPS fix back")
            assert d.helm.mission.state == S.TRANSIT
            d.helm.failsafe("gps", "hold", "no GPS fix")
            d.helm.failsafe_cleared("gps", "GPS fix back")
            assert d.helm.mission.state == S.PAUSED and d.helm.mission.resume_to == S.TRANSIT
        finally:
            if d.commands.action is not None:  # GUIDED for the resumed transit: no autopilot here
                await asyncio.gather(d.commands.action, return_exceptions=True)
            d.store.close()

    asyncio.run(scenario())


@pytest.mark.parametrize("action", ["pause", "hold", "rtl"])
def test_autopilot_link_loss_takes_the_configured_action(tmp_path, caplog, action):
    d = Daemon(config(tmp_path, **{"failsafe.on_autopilot_link_loss": action}))
    try:
        in_transit(d)
        with caplog.at_level(logging.WARNING, "usvd"):
            d.watch.on_link(False)
        assert f"autopilot heartbeat lost: {action}" in caplog.text
        assert d.helm.mission.state == (S.RETURNING if action == "rtl" else S.PAUSED)
        # pause lets the autopilot's own failsafe act until the link is back; the others
        # command their mode once it is
        assert d.commands.mode_on_link == {"pause": None, "hold": "HOLD", "rtl": "RTL"}[action]
    finally:
        d.store.close()


def test_the_autopilot_holding_by_itself_pauses_and_its_ekf_coming_back_resumes(tmp_path, caplog):
    async def scenario():
        d = Daemon(config(tmp_path))
        link = d.link
        link._ekf_event = asyncio.Event()  # as start() makes it; no position yet (EKF failsafe)
        link.connected, link.mode = True, "GUIDED"
        link.mode_requests["GUIDED"] = time.monotonic()
        link.statustexts.append((time.monotonic(), 2, "EKF failsafe!"))
        try:
            in_transit(d)
            d.watch.check_mode()
            link.mode = "HOLD"  # Rover's EKF failsafe, as its next heartbeat says
            with caplog.at_level(logging.WARNING, "usvd"):
                d.watch.check_mode()
            assert "autopilot switched itself GUIDED -> HOLD (EKF failsafe!)" in caplog.text
            assert d.helm.mission.state == S.PAUSED and d.helm.mission.resume_to == S.TRANSIT
            d.watch.check_mode()
            assert d.helm.mission.state == S.PAUSED  # stays paused while the EKF has no position
            link._ekf_event.set()
            d.watch.check_mode()
            assert d.helm.mission.state == S.TRANSIT
            # a pilot taking over (the EKF is fine): paused until the shore says resume
            link.mode = "MANUAL"
            d.watch.check_mode()
            d.watch.check_mode()
            assert d.helm.mission.state == S.PAUSED and d.helm.paused_by is None
        finally:
            if d.commands.action is not None:
                await asyncio.gather(d.commands.action, return_exceptions=True)
            d.store.close()

    asyncio.run(scenario())


def test_rovers_fence_breach_action_is_reported_and_waits_for_the_shores_resume(tmp_path, caplog):
    async def scenario():
        d = Daemon(config(tmp_path))
        link = d.link
        link._ekf_event = asyncio.Event()
        link._ekf_event.set()
        link.connected, link.mode = True, "GUIDED"
        link.mode_requests["GUIDED"] = time.monotonic()
        try:
            in_transit(d)
            d.watch.check_mode()
            link.statustexts.append((time.monotonic(), 2, "Fence Breached"))
            link.mode = "RTL"  # FENCE_ACTION 1
            with caplog.at_level(logging.WARNING, "usvd"):
                d.watch.check_mode()
            assert "fence_breach: the boat left the autopilot's geofence" in caplog.text
            assert "switched to RTL" in caplog.text
            assert d.helm.mission.state == S.PAUSED and d.helm.paused_by is None
            d.watch.check_mode()
            assert d.helm.mission.state == S.PAUSED  # until the operator resumes
        finally:
            d.store.close()

    asyncio.run(scenario())


def test_refused_pump_starts_fail_the_task_after_pump_attempts_with_no_sample(tmp_path, caplog):
    async def scenario():
        d = Daemon(config(tmp_path, **{"mission.pump_relay": 5, "mission.pump_attempts": 2}))
        try:
            d.store.put_task("t1", 47.0, 8.0)
            d.store.put_task("t2", 47.0, 8.0)
            d.helm.task = d.store.mark_active("t1")
            in_transit(d)
            d.helm.mission.transition(S.STATION_KEEPING, "arrived", "t1")
            keep = d.helm.behaviours[S.STATION_KEEPING]
            refused = PumpFailed(5, True, "MAV_CMD_DO_SET_RELAY: MAV_RESULT_FAILED")
            with caplog.at_level(logging.WARNING, "usvd"):
                keep.pump_failed(d.helm, "t1", refused)
                assert d.helm.mission.state == S.STATION_KEEPING  # tried again shortly
                assert d.commands.retry_at > time.monotonic()
                keep.pump_failed(d.helm, "t1", refused)
            assert "pump_failed: pump start 1/2: relay 5 on: MAV_CMD_DO_SET_RELAY" in caplog.text
            assert "pump_failed: pump start 2/2" in caplog.text
            why = f"pump did not start in 2 attempts: {refused}"
            assert f"task_failed: {why}" in caplog.text
            assert d.helm.mission.state == S.IDLE and d.helm.task is None
            t1 = d.store.get_task("t1")
            assert (t1.status, t1.note) == (TaskStatus.FAILED, why)
            assert d.store.samples() == [] and d.store.next_task().task_id == "t2"
        finally:
            if d.commands.action is not None:  # GUIDED after the task: no autopilot here
                await asyncio.gather(d.commands.action, return_exceptions=True)
            d.store.close()

    asyncio.run(scenario())


def test_scans_are_mapped_only_with_a_healthy_pose(tmp_path):
    """Without GPS the pose is dead-reckoned: its scans would put obstacles in wrong cells."""
    d = Daemon(config(tmp_path))
    try:
        lat, lon = d.frame.to_geodetic(0.0, 0.0)
        rays = RaySet(0.0, np.zeros(1), np.array([10.0]), 0.3, 20.0)  # something 10 m ahead
        t = 0.0
        for i in range(100):  # 10 s at rest heading north, GPS at 5 Hz
            t = i * 0.1
            d.inputs.filter.update(Imu(t, 0.0))
            d.inputs.filter.update(Heading(t, 0.0, math.radians(1.0)))
            if i % 2 == 0:
                d.inputs.filter.update(GpsFix(t, lat, lon, 1.0))
        assert d.inputs.filter.estimate(t).health == "ok"
        # charted water takes three hits to become an obstacle (usvd.obstacles)
        changed = [len(d.inputs.map_scan(rays, t)) for _ in range(3)]
        assert changed == [0, 0, 1]
        before, evidence = d.known.cells.copy(), d.mapper.evidence.copy()
        for i in range(1, 40):  # 4 s more without GPS
            d.inputs.filter.update(Imu(t + i * 0.1, 0.0))
            d.inputs.filter.update(Heading(t + i * 0.1, 0.0, math.radians(1.0)))
        t += 3.9
        assert d.inputs.filter.estimate(t).health == "degraded"
        rays = dataclasses.replace(rays, ranges=np.array([14.0]))
        assert [len(d.inputs.map_scan(rays, t)) for _ in range(3)] == [0, 0, 0]
        assert (d.known.cells == before).all() and (d.mapper.evidence == evidence).all()
    finally:
        d.store.close()


def test_the_rack_is_fitted_from_the_config_listed_with_the_tasks_and_reset_from_shore(tmp_path):
    d = Daemon(config(tmp_path, POND, **{"mission.bottles": 2}))
    try:
        listed = asyncio.run(d.shore.tasks())
        assert listed["bottles"] == {"rack": 1, "bottles": 2, "used": 0, "left": 2, "full": False}
        assert listed["battery"]["consumption"] == "prior (not learned yet)"
        assert listed["battery"]["mah_per_m"] == d.cfg.mission.battery_prior_mah_per_m
        status = d.telemetry.status(d.helm, None)
        assert status.bottles.left == 2 and status.battery.left_mah is None  # no autopilot yet
        d.helm.mission.transition(S.PLANNING, "test")
        d.helm.mission.transition(S.TRANSIT, "test")
        d.helm.mission.transition(S.STATION_KEEPING, "test")
        with pytest.raises(CommandRejected, match="the boat is station_keeping"):
            asyncio.run(d.shore.bottles_reset(VerbCommand()))
        d.helm.mission.transition(S.IDLE, "test")
        reply = asyncio.run(d.shore.bottles_reset(VerbCommand(reason="swapped")))
        assert reply == {"rack": 2, "bottles": 2, "used": 0}
    finally:
        d.store.close()
    d = Daemon(config(tmp_path, POND))  # mission.bottles = 0: no rack to reset
    try:
        assert asyncio.run(d.shore.tasks())["bottles"] is None
        with pytest.raises(CommandRejected, match="no rack"):
            asyncio.run(d.shore.bottles_reset(VerbCommand()))
    finally:
        d.store.close()


def test_a_configured_home_off_the_chart_or_on_land_is_refused_naming_the_keys(tmp_path):
    frame = load_chart(config(tmp_path, POND)).frame
    on_land = frame.to_geodetic(6.0, 4.0)  # row 2, col 3 of POND: '#'
    water = frame.to_geodetic(30.0, 2.0)
    for home, why in ((on_land, "is on land"), ((0.0, 10.0), "is off the chart")):
        keys = {"mission.home_lat": home[0], "mission.home_lon": home[1]}
        with pytest.raises(ConfigError, match=f"mission.home_lat, mission.home_lon: home .* {why}"):
            Daemon(config(tmp_path, POND, **keys))
    d = Daemon(
        config(tmp_path, POND, **{"mission.home_lat": water[0], "mission.home_lon": water[1]})
    )
    try:
        assert d.helm.home == pytest.approx((30.0, 2.0))
    finally:
        d.store.close()


def test_a_chart_file_that_is_no_chart_stops_the_daemon_as_a_config_error(tmp_path, capsys):
    from usvd.daemon import _serve

    bad = tmp_path / "lake.geojson"
    bad.write_text('{"type": "FeatureCollection", "features": []}')
    cfg = load_config(None, {"chart.file": str(bad), "state_dir": str(tmp_path / "state")})
    assert asyncio.run(_serve(cfg)) == 2
    assert capsys.readouterr().err == f"usvd run: chart.file: {bad}: no polygon features\n"


def test_a_gis_chart_places_the_daemon_at_its_centre_and_names_its_nogo_zone(tmp_path):
    d = Daemon(load_config(None, {"chart.file": "examples/lake.geojson",
                                  "state_dir": str(tmp_path / "state")}))  # fmt: skip
    try:
        lat, lon = d.frame.lat0, d.frame.lon0
        assert 46.99 < lat < 47.01 and 7.99 < lon < 8.01  # the lake's centre, not SITL's home
        snap = d.telemetry.map_snapshot()
        assert (snap.datum_lat, snap.datum_lon) == (lat, lon)
        zone = np.argwhere(d.charted.nogo > 0)[0]
        with pytest.raises(CommandRejected, match=r"in no-go zone 'bathing beach' \(feature 1\)"):
            d.shore.check_point(*d.frame.to_geodetic(*d.known.cell_to_xy(*zone)))
    finally:
        d.store.close()


def test_the_last_fence_read_is_no_go_and_refuses_points_outside_it_after_a_restart(tmp_path):
    cfg = config(tmp_path, POND)
    state = tmp_path / "state"
    state.mkdir()
    d = Daemon(cfg)
    d.store.close()
    frame = d.frame
    square = [(0.0, 0.0), (24.0, 0.0), (24.0, 12.0), (0.0, 12.0)]  # the pond's west half
    fence = Fence((Zone(True, tuple(frame.to_geodetic(x, y) for x, y in square)),))
    (state / "fence.json").write_text(json.dumps(fence.to_json()))
    d = Daemon(cfg)  # a restart: the fence read last time is in force until read again
    try:
        east = d.known.cell_of(34.0, 6.0)
        assert d.known.cells[east] == OBSTACLE and d.known.cells[d.known.cell_of(2.0, 2.0)] == 0
        with pytest.raises(CommandRejected, match="outside the autopilot's geofence"):
            d.shore.check_point(*frame.to_geodetic(34.0, 6.0))
        d.inputs.home = (0.0, 0.0)
        d.shore.check_point(*frame.to_geodetic(2.0, 2.0))  # inside: fine
        assert d.telemetry.map_snapshot().fence == fence.to_json()
        d.mapper.evidence[east] = 5  # the sensor had seen an obstacle there: it stays one
        west = d.known.cell_of(2.0, 0.0)
        d.fence._apply(Fence(), np.zeros(d.known.shape, bool))  # the autopilot's fence cleared
        assert d.known.cells[east] == OBSTACLE and d.known.cells[d.known.cell_of(34.0, 10.0)] == 0
        assert d.known.cells[west] == FREE and d.mapper.fixed.sum() == (d.chart.cells == 1).sum()
    finally:
        d.store.close()


def test_a_broken_fence_file_is_ignored(tmp_path, caplog):
    cfg = config(tmp_path, POND)
    (tmp_path / "state").mkdir()
    (tmp_path / "state" / "fence.json").write_text('{"polygons": [{"polygon": [[1, 2]]}]}')
    with caplog.at_level(logging.WARNING):
        d = Daemon(cfg)
    try:
        assert d.fence.fence == Fence() and "not used" in caplog.text
        assert (d.known.cells == d.chart.cells).all()
    finally:
        d.store.close()


def test_a_fence_read_from_the_autopilot_names_the_tasks_it_leaves_outside(tmp_path, caplog):
    from tests.test_autopilot import Autopilot

    ap = Autopilot(items=1)  # one CIRCLE_INCLUSION item: 10 m round (47.0, 8.0)
    cfg = config(tmp_path, **{"chart.datum_lat": 47.0, "chart.datum_lon": 8.0,
                              "mavlink.url": f"tcp:127.0.0.1:{ap.port}"})  # fmt: skip

    async def scenario():
        d = Daemon(cfg)
        try:
            d.store.put_task("near", *d.frame.to_geodetic(3.0, 0.0))
            d.store.put_task("far", *d.frame.to_geodetic(30.0, 0.0))
            await d.link.start()
            await d.link.wait_connected(5)
            with caplog.at_level(logging.INFO, "usvd"):
                await d.fence._read()
            assert "fence: autopilot fence: 1 zones" in caplog.text
            assert "tasks outside it: far" in caplog.text and "near" not in caplog.text
            assert d.known.cells[d.known.cell_of(30.0, 0.0)] == OBSTACLE
            assert d.known.cells[d.known.cell_of(0.0, 0.0)] == FREE
            with pytest.raises(CommandRejected, match="geofence"):
                d.shore.check_point(*d.frame.to_geodetic(30.0, 0.0))
            assert (tmp_path / "state" / "fence.json").exists()
        finally:
            await d.link.close()
            d.store.close()

    try:
        asyncio.run(scenario())
    finally:
        ap.close()


def test_a_new_fence_plans_the_route_again_at_once(tmp_path, caplog):
    d = Daemon(config(tmp_path))
    try:
        d.store.put_task("t1", *d.frame.to_geodetic(30.0, 10.0))
        d.helm.task = d.store.mark_active("t1")
        in_transit(d)
        with caplog.at_level(logging.INFO, "usvd"):
            d.helm.fence_changed()  # not only once the fence is inside the detection zone
        assert d.helm.mission.state == S.PLANNING and "transit -> planning: fence_changed" in (
            caplog.text
        )
        d.helm.task = None
        d.helm.mission.transition(S.IDLE, "done")
        d.helm.fence_changed()  # nothing to plan
        assert d.helm.mission.state == S.IDLE
    finally:
        d.store.close()
