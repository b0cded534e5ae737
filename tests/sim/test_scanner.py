"""The simulated scanner is a MAVLink component of its own, reached through the autopilot's
MAVLink routing, as a companion lidar on a serial port of ArduPilot Rover is.

Over real sockets: `python -m sim.autopilot` and pymavlink clients (tests/sim/test_autopilot).
"""

from __future__ import annotations

import pytest

from sim.autopilot import SimAutopilot, SimConfig
from sim.obstacle_sensor import ObstacleSensor
from sim.scanner import Scanner
from sim.world import get_world
from tests.sim.test_autopilot import FAST, HOME, Client, mavlink, sent_by, start_sim

__all__ = ["start_sim"]  # the fixture, used by name
SCANNER = (1, mavlink.MAV_COMP_ID_PERIPHERAL)


def test_the_scanner_has_its_own_heartbeat_and_stamps_unix_time(start_sim):
    c = start_sim(*FAST).client()
    c.heartbeat()
    hb = c.wait("HEARTBEAT", source=SCANNER)
    assert hb.type == mavlink.MAV_TYPE_ONBOARD_CONTROLLER
    assert hb.autopilot == mavlink.MAV_AUTOPILOT_INVALID
    st = c.wait("SYSTEM_TIME", lambda m: m.time_unix_usec > 0)  # the GPS has set the clock
    scan = c.wait("OBSTACLE_DISTANCE", source=SCANNER)
    # UNIX time, on the autopilot's GPS time: mapped through SYSTEM_TIME it is the boot time
    # of the moment it was sent (the newest stamp of the autopilot's own messages)
    boot_ms = (scan.time_usec - st.time_unix_usec) / 1000 + st.time_boot_ms
    assert scan.time_usec > 1.6e15 and abs(boot_ms - c.clock_ms) < 200


def test_the_scanner_can_stamp_its_time_since_boot(start_sim):
    c = start_sim(*FAST, "--scanner-stamp", "boot", "--scanner-clock-offset", "99").client()
    c.heartbeat()
    c.wait("ATTITUDE")
    scan = c.wait("OBSTACLE_DISTANCE", source=SCANNER)
    assert abs(scan.time_usec / 1000 - c.clock_ms) < 200


def test_obstacle_distance_intervals_are_denied_as_rover_does(start_sim):
    c = start_sim(*FAST).client()
    od = mavlink.MAVLINK_MSG_ID_OBSTACLE_DISTANCE
    assert c.command_long(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, od, 100_000) == 2  # DENIED
    assert c.wait_text("No ap_message for mavlink id (330)")
    ds = mavlink.MAVLINK_MSG_ID_DISTANCE_SENSOR  # Rover has it; no rangefinder: none sent
    assert c.command_long(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, ds, 100_000) == 0
    assert "DISTANCE_SENSOR" not in c.drain(0.5)


def test_scans_are_forwarded_to_a_link_only_once_something_was_heard_on_it(start_sim):
    c = start_sim(*FAST).client()
    seen = [c.recv(0.01) for _ in range(100)]  # 1 s of wall time, 20 s of the simulator's
    assert "ATTITUDE" in {m.get_type() for m in seen if m is not None}  # its own streams
    assert not [m for m in seen if m is not None and sent_by(m, SCANNER)]
    c.heartbeat()
    c.wait("HEARTBEAT", source=SCANNER)
    c.wait("OBSTACLE_DISTANCE", source=SCANNER)


def test_messages_are_routed_between_two_links(start_sim):
    sim = start_sim(*FAST, "--listen", "tcp:127.0.0.1:0")
    second = int(sim.proc.stdout.readline().split(":")[-1])
    gcs = sim.client()  # (255, 190)
    companion = Client(f"tcp:127.0.0.1:{second}", sysid=1, compid=191)
    try:
        gcs.heartbeat()  # each link is active once it has spoken
        companion.heartbeat()
        hb = gcs.wait("HEARTBEAT", source=(1, 191))  # forwarded, its ids intact
        assert hb.type == mavlink.MAV_TYPE_GCS
        gcs.heartbeat()
        companion.wait("HEARTBEAT", source=(255, 190))
        # addressed to the companion: forwarded to its link only, not handled by the autopilot
        gcs.m.mav.command_long_send(1, 191, mavlink.MAV_CMD_DO_SET_RELAY, 0, 0, 1, 0, 0, 0, 0, 0)
        cmd = companion.wait("COMMAND_LONG", source=(255, 190))
        assert cmd.target_component == 191
        # addressed to the autopilot: answered, and not forwarded
        ds = mavlink.MAVLINK_MSG_ID_DISTANCE_SENSOR
        assert gcs.command_long(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, ds, 100_000) == 0
        seen = [m for m in (companion.recv(0.01) for _ in range(50)) if m is not None]
        assert not [m for m in seen if m.get_type() in ("COMMAND_LONG", "COMMAND_ACK")]
        assert not [m for m in seen if sent_by(m, (1, 191))]  # nothing of its own comes back
        # a broadcast from the companion reaches the GCS (and both get the scanner's scans)
        companion.m.mav.statustext_send(mavlink.MAV_SEVERITY_INFO, b"companion up")
        assert gcs.wait_text("companion up")
        gcs.wait("OBSTACLE_DISTANCE", source=SCANNER)
        companion.wait("OBSTACLE_DISTANCE", source=SCANNER)
    finally:
        companion.close()
        gcs.close()


@pytest.mark.parametrize(
    "bad, message",
    [
        ({"scanner_stamp": "gps"}, "scanner stamp"),
        ({"scanner_rate_hz": 0.0}, "rate"),
        ({"scanner_clock_offset_s": float("nan")}, "offset"),
    ],
)
def test_bad_scanner_settings_are_refused(bad, message):
    with pytest.raises(ValueError, match=message):
        SimConfig(**bad)


def test_system_time_has_no_unix_time_before_the_first_gps_fix():
    sim = SimAutopilot.from_world(
        get_world("paper30"), HOME, SimConfig(gps_fix_s=1.0, ekf_s=2.0), log=lambda _: None
    )
    for _ in range(10):
        sim.step()
    assert sim.telemetry.system_time().time_unix_usec == 0
    for _ in range(50):
        sim.step()
    st = sim.telemetry.system_time()
    assert st.time_unix_usec == pytest.approx((sim._unix0 + 1.2) * 1e6, abs=1e3)
    sent = sim.scanner.step(sim.t + 0.1, 0.0, 0.0, 0.0)  # its next scan, 10 Hz
    scans = [m for m in sent if m.get_type() == "OBSTACLE_DISTANCE"]
    assert len(scans) == 1
    assert scans[0].time_usec == pytest.approx((sim._unix0 + 1.3) * 1e6, abs=1e3)


def test_a_unix_clock_offset_moves_unix_stamps_only():
    sensor = ObstacleSensor(get_world("paper30").truth)
    unix = Scanner(sensor, 1, 1_000.0, "unix", clock_offset_s=5.0)
    boot = Scanner(sensor, 1, 1_000.0, "boot", clock_offset_s=5.0)
    assert unix.time_usec(2.0) == 1_007_000_000 and boot.time_usec(2.0) == 2_000_000


def test_a_bad_scanner_rate_on_the_command_line_is_refused(capsys):
    from sim.autopilot.cli import main

    assert main(["--scanner-rate", "0", "--listen", "tcp:127.0.0.1:0"]) == 2
    assert "scanner rate must be > 0 Hz" in capsys.readouterr().err
