"""The simulated battery: drained by thrust, the pump and time; reported as Rover's analog
monitor does in SYS_STATUS and BATTERY_STATUS; Rover's low-capacity failsafe; an empty pack
stops the motors."""

from __future__ import annotations

import pytest

from sim.autopilot.battery import CELLS, Battery, current_a
from tests.sim.test_autopilot import (  # noqa: F401 - start_sim is a fixture
    FAST,
    mavlink,
    offset,
    open_lake,
    position,
    start_sim,
)

POSITION_ONLY = 0x0DF8


def test_driving_draws_many_times_the_current_of_holding_and_the_pump_adds_its_own():
    idle, pump = current_a(0.0, 0.0, False), current_a(0.0, 0.0, True)
    cruise, full = current_a(0.6, 0.1, False), current_a(1.0, 0.0, False)
    assert idle < pump < cruise < full
    assert cruise > 5 * idle


def test_the_voltage_falls_with_the_charge_drawn_and_sags_under_load():
    b = Battery(capacity_mah=1000)
    full = b.voltage()
    assert full == pytest.approx(CELLS * 4.2)
    b.drain(1800.0, 1.0)  # 1 A for half an hour: 500 mAh
    assert b.consumed_mah == pytest.approx(500.0) and b.remaining == pytest.approx(0.5)
    resting = Battery(1000, consumed_mah=500.0).voltage()
    assert CELLS * 3.7 < resting < full
    assert b.voltage() < resting  # 1 A through the pack's resistance
    assert 0 < b.consumed_wh < 500e-3 * 4.2 * CELLS
    assert b.time_remaining_s() == pytest.approx(1800, abs=1)
    b.drain(3600.0, 1.0)
    assert b.empty and b.remaining == 0.0


def test_rover_reports_the_pack_as_its_analog_monitor_and_it_runs_out(start_sim, tmp_path):  # noqa: F811
    fs = ["--param", "BATT_LOW_MAH=25", "--param", "BATT_FS_LOW_ACT=1"]
    c = start_sim(*FAST, *open_lake(tmp_path), "--battery-mah", "40", *fs).client()
    c.m.mav.request_data_stream_send(1, 1, mavlink.MAV_DATA_STREAM_ALL, 5, 1)
    bs = c.wait("BATTERY_STATUS")
    assert (bs.id, bs.battery_function, bs.type, bs.temperature) == (
        0, mavlink.MAV_BATTERY_FUNCTION_UNKNOWN, mavlink.MAV_BATTERY_TYPE_UNKNOWN, 32767,
    )  # fmt: skip
    assert 13000 < bs.voltages[0] < 16900 and set(bs.voltages[1:]) == {65535}
    assert 70 <= bs.current_battery <= 90  # 0.8 A of electronics, in cA
    st = c.wait("SYS_STATUS")
    assert st.battery_remaining > 90 and 13000 < st.voltage_battery < 16900
    c.wait_ekf()
    assert c.set_mode(15) == 0
    assert c.command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
    here = position(c.wait("GLOBAL_POSITION_INT", lambda m: m.lat != 0))
    c.m.mav.set_position_target_global_int_send(
        0, 1, 1, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, POSITION_ONLY,
        *offset(*here, east=60.0, north=60.0), 0, 0, 0, 0, 0, 0, 0, 0, 0,
    )  # fmt: skip
    # energy_consumed is in hJ (Rover: consumed Wh x 36): the first message at the motors' draw
    # may still read 0 (on a loaded CI machine it did), so wait for the first that counts it
    driving = c.wait(
        "BATTERY_STATUS", lambda m: m.current_battery > 500 and m.energy_consumed > 0, timeout=20
    )  # fmt: skip
    assert driving.current_consumed > bs.current_consumed and driving.time_remaining > 0
    assert driving.charge_state == mavlink.MAV_BATTERY_CHARGE_STATE_OK
    # Rover's battery failsafe: 25 mAh left, RTL
    text = c.wait_text("Battery 1 is low", timeout=30)
    assert "used 1" in text and text.endswith(" mAh")  # 15 mAh and a little
    assert c.wait("HEARTBEAT", lambda h: h.custom_mode == 11)
    assert c.wait("BATTERY_STATUS").charge_state == mavlink.MAV_BATTERY_CHARGE_STATE_LOW
    # 40 mAh last a few seconds at cruise: the pack empties and the motors stop
    c.wait_text("SIM battery empty: motors stopped", timeout=30)
    # (a BATTERY_STATUS already on its way when the text came may still show the motors' draw:
    # one full run saw 21.68 A there; the next ones must show the pack flat and the motors off)
    c.wait(
        "BATTERY_STATUS", lambda m: m.battery_remaining == 0 and m.current_battery < 100, timeout=5
    )  # fmt: skip  (raises if the motors still draw current)
    # Rover disarms on the GCS's request, whatever the mode
    assert c.command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0) == 0
    hb = c.wait("HEARTBEAT")
    assert not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED and hb.custom_mode == 11
    c.wait_text("Throttle disarmed")
