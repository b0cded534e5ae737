"""A GPS outage on the simulated Rover behaves as on ArduPilot SITL (SIM_GPS1_ENABLE 0):
GPS_RAW_INT goes on with fix type 1 and a frozen time_usec while lat/lon still change; about
7 s in the EKF stops aiding; about 8 s in the EKF failsafe switches the boat to HOLD; the fix
is back within 0.4 s of the receiver's return and the boat stays in HOLD."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sim.autopilot import SimAutopilot, SimConfig
from sim.autopilot.modes import GUIDED, HOLD
from sim.ekf import CHECK_ITERATIONS, DEAD_RECKON_S, EkfCheck, SimEkf
from tests.sim.test_autopilot import FAST, HOME, open_lake, start_sim
from usvd.grid import FREE, OBSTACLE, OccupancyGrid

__all__ = ["start_sim"]  # the fixture, used by name
OUTAGE = (60.0, 90.0)  # a 30 s outage, as measured on SITL


def flags_ok(flags: int) -> bool:
    return bool(flags & mavlink.EKF_POS_HORIZ_ABS) and not flags & mavlink.EKF_CONST_POS_MODE


def driving_sim(**config) -> SimAutopilot:
    """Armed in GUIDED on open water (120 m square, 2 m cells), the EKF using GPS."""
    cells = np.full((60, 60), FREE, dtype=np.uint8)
    cells[[0, -1], :] = cells[:, [0, -1]] = OBSTACLE
    lake = OccupancyGrid(cells, 2.0)
    cfg = SimConfig(gps_fix_s=1, ekf_s=2, **config)
    sim = SimAutopilot(lake, (20.0, 20.0), 0.7, HOME, cfg, log=lambda t: None)
    while not sim.ekf_ready:
        sim.step()
    assert sim.set_mode(GUIDED)
    sim.armed = True
    return sim


def run_to(sim: SimAutopilot, t: float, record: list) -> None:
    """Step to `t`, recording (t, GPS_RAW_INT, EKF flags, mode, texts so far) every step."""
    while sim.t < t - 1e-9:
        sim.step()
        gps = sim.telemetry.gps_raw_int()
        ekf = sim.telemetry.ekf_status_report()
        record.append((sim.t, gps, ekf.flags, sim.mode, list(sim._last_text)))


def test_an_outage_freezes_gps_time_then_the_ekf_gives_up_and_the_autopilot_holds():
    sim = driving_sim(gps_outages=(OUTAGE,))
    sim.guidance.set_destination(100.0, 100.0)
    rec: list = []
    run_to(sim, OUTAGE[1] + 5.0, rec)
    start, end = OUTAGE

    inside = [r for r in rec if start + 0.2 < r[0] < end]
    assert {r[1].fix_type for r in inside} == {1}
    frozen = {r[1].time_usec for r in inside}
    assert len(frozen) == 1 and start - 0.2 <= frozen.pop() / 1e6 < start  # the last fix's time
    assert len({(r[1].lat, r[1].lon) for r in inside}) > 20  # the position still changes

    def first(cond):
        return next(r[0] for r in rec if r[0] >= start and cond(r)) - start

    stopped = first(lambda r: not flags_ok(r[2]))
    hold = first(lambda r: r[3] == HOLD)
    assert 6.5 <= stopped <= 7.5 and flags_ok(rec[0][2])
    assert 7.5 <= hold <= 8.5  # SITL: 8 s
    texts = rec[-1][4]
    assert not [t for t in texts if "collision" in t]
    assert texts.index("EKF3 IMU0 stopped aiding") < texts.index("EKF failsafe!")

    back = first(lambda r: r[0] >= end and r[1].fix_type == 3) - (end - start)
    assert 0.0 <= back <= 0.4
    fix = next(r[1] for r in rec if r[0] >= end and r[1].fix_type == 3)
    assert fix.time_usec / 1e6 >= end  # time_usec moves again
    assert flags_ok(rec[-1][2]) and "EKF3 IMU0 is using GPS" in texts[-3:]
    assert "EKF failsafe cleared" in texts and rec[-1][3] == HOLD  # the autopilot stays in HOLD


def test_the_receiver_switch_parameter_and_a_disarmed_boat():
    """SIM_GPS1_ENABLE 0 is an outage too; disarmed, the EKF failsafe does not act."""
    sim = driving_sim()
    sim.armed = False
    sim.params["SIM_GPS1_ENABLE"] = 0
    rec: list = []
    run_to(sim, sim.t + 12.0, rec)
    assert rec[-1][1].fix_type == 1 and not flags_ok(rec[-1][2])
    assert rec[-1][3] == GUIDED and "EKF failsafe!" not in rec[-1][4]
    sim.params["SIM_GPS1_ENABLE"] = 1
    run_to(sim, sim.t + 1.0, rec)
    assert rec[-1][1].fix_type == 3 and flags_ok(rec[-1][2])


def test_ekf_model_timeline_and_held_position():
    ekf = SimEkf(align_s=2.0, seed=1)
    assert ekf.update(1.0, 0.02, True, (0.0, 0.0)) == []  # before alignment
    aligned = ekf.update(2.0, 0.02, True, (0.0, 0.0))
    assert aligned == ["EKF3 IMU0 origin set", "EKF3 IMU0 is using GPS"]
    t, texts = 2.0, []
    while t < 2.0 + DEAD_RECKON_S + 1.0:
        t += 0.02
        texts += ekf.update(t, 0.02, False, (t, 0.0))  # the boat moves east at 1 m/s
        if ekf.aiding:
            drifted = ekf.position((t, 0.0))
    assert texts == ["EKF3 IMU0 stopped aiding"]
    assert 0.5 < math.hypot(drifted[0] - (t - 1.0), drifted[1]) < 1.0  # ~0.1 m/s for 7 s
    held = ekf.position((t, 0.0))
    assert ekf.position((t + 50.0, 0.0)) == held  # const-position mode
    assert ekf.update(t + 1.0, 0.02, True, (t + 1.0, 0.0)) == ["EKF3 IMU0 is using GPS"]
    assert ekf.position((t + 1.0, 0.0)) == (t + 1.0, 0.0)


@pytest.mark.parametrize("armed", [True, False])
def test_ekf_check_trips_after_one_second_and_clears_after_one_good_second(armed):
    check, events, t = EkfCheck(), [], 0.0
    for ok in [False] * 25 + [True] * 25:
        t += 0.1
        events.append(check.update(t, armed, ok))
    if not armed:
        assert events == [None] * 50
        return
    assert events.index("failsafe") == CHECK_ITERATIONS - 1
    assert events.index("cleared") == 25 + CHECK_ITERATIONS - 1
    assert events.count("failsafe") == events.count("cleared") == 1


def test_usvd_sim_gps_outage_flag_over_mavlink(start_sim, tmp_path):
    """`usvd sim --gps-outage AT_S:DURATION_S` as a process, seen by a MAVLink client."""
    sim = start_sim(*FAST, *open_lake(tmp_path), "--gps-outage", "10:12")
    c = sim.client()
    c.m.mav.request_data_stream_send(1, 1, mavlink.MAV_DATA_STREAM_ALL, 5, 1)
    c.wait_ekf()
    assert c.set_mode(GUIDED) == 0
    assert c.command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
    no_fix = c.wait("GPS_RAW_INT", lambda m: m.fix_type == 1, timeout=10)
    frozen = no_fix.time_usec
    assert 9.7 <= frozen / 1e6 < 10.0
    assert c.wait("GPS_RAW_INT").time_usec == frozen
    hold = c.wait("HEARTBEAT", lambda h: h.custom_mode == HOLD, timeout=10)
    assert hold.system_status == mavlink.MAV_STATE_CRITICAL
    at_hold = c.clock_ms / 1000
    assert 17.0 <= at_hold <= 19.5, at_hold
    c.wait_text("EKF failsafe!")
    fix = c.wait("GPS_RAW_INT", lambda m: m.fix_type == 3, timeout=10)
    assert 22.0 <= fix.time_usec / 1e6 <= 22.4
    c.wait_text("EKF failsafe cleared")
    assert c.mode() == HOLD
    assert c.set_mode(GUIDED) == 0  # position again: GUIDED is accepted
