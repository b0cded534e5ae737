"""The simulated ArduPilot Rover, driven as a separate process over real MAVLink bytes.

Each test starts `python -m sim.autopilot` on a free loopback port (20x speedup, short GPS / EKF
times) and talks to it with a pymavlink client, the way the daemon or MAVProxy would.
Rates and timeouts are measured on the autopilot's own clock (time_boot_ms), not wall time.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import tempfile
import time

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from usvd.geo import LocalFrame  # noqa: E402

mavutil.set_dialect("ardupilotmega")
mavlink = mavutil.mavlink

HOME = (47.0, 8.0)
SPEEDUP = 20
FAST = ["--gps-fix-after", "2", "--ekf-after", "4"]
POSITION_ONLY = 0x0DF8
AUTOPILOT = (1, 1)  # (sysid, compid); the scanner's messages (1, 158) are forwarded too
REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def sent_by(msg, source: tuple[int, int]) -> bool:
    return (msg.get_srcSystem(), msg.get_srcComponent()) == source


class Client:
    """A pymavlink client on the simulator's port, as a GCS / companion computer."""

    def __init__(self, url: str, sysid: int = 255, compid: int = 190) -> None:
        self.m = mavutil.mavlink_connection(url, source_system=sysid, source_component=compid)
        self.texts: list[str] = []
        self.clock_ms = 0  # the autopilot's time_boot_ms, from the latest stamped message

    def recv(self, timeout: float = 0.2):
        msg = self.m.recv_match(blocking=True, timeout=timeout)
        if msg is not None and msg.get_type() == "STATUSTEXT":
            self.texts.append(msg.text)
        self.clock_ms = getattr(msg, "time_boot_ms", self.clock_ms)
        return msg

    def wait(self, mtype: str, cond=lambda m: True, timeout: float = 10.0, source=AUTOPILOT):
        """The next `mtype` from `source` (sysid, compid) for which `cond` holds."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            msg = self.recv()
            if msg is not None and msg.get_type() == mtype and sent_by(msg, source) and cond(msg):
                return msg
        raise AssertionError(f"no {mtype} matching the condition within {timeout} s")

    def wait_text(self, part: str, timeout: float = 10.0) -> str:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            hit = next((t for t in self.texts if part in t), None)
            if hit:
                return hit
            self.recv()
        raise AssertionError(f"no STATUSTEXT containing {part!r}; saw {self.texts}")

    def command_long(self, command: int, *params: float) -> int:
        p = list(params) + [0.0] * (7 - len(params))
        self.m.mav.command_long_send(1, 1, command, 0, *p)
        return self.wait("COMMAND_ACK", lambda a: a.command == command).result

    def command_int(self, command: int, frame: int, p1=0.0, p2=0.0, x=0, y=0, z=0.0) -> int:
        self.m.mav.command_int_send(1, 1, frame, command, 0, 0, p1, p2, 0.0, 0.0, x, y, z)
        return self.wait("COMMAND_ACK", lambda a: a.command == command).result

    def set_mode(self, mode: int) -> int:
        return self.command_long(
            mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode
        )

    def heartbeat(self) -> None:
        self.m.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def mode(self) -> int:
        return self.wait("HEARTBEAT").custom_mode

    def wait_ekf(self) -> None:
        self.wait(
            "EKF_STATUS_REPORT",
            lambda m: (
                m.flags & mavlink.EKF_POS_HORIZ_ABS and not m.flags & mavlink.EKF_CONST_POS_MODE
            ),
            timeout=15,
        )

    def rate(self, mtype: str, n: int = 12, timeout: float = 10.0) -> float:
        """Messages per simulated second, from the messages' own time_boot_ms (or, for
        messages without one, the clock of the latest stamped message)."""
        stamps: list[int] = []
        end = time.monotonic() + timeout
        while len(stamps) < n and time.monotonic() < end:
            msg = self.recv()
            if msg is not None and msg.get_type() == mtype and sent_by(msg, AUTOPILOT):
                stamps.append(getattr(msg, "time_boot_ms", self.clock_ms))
        assert len(stamps) == n, f"only {len(stamps)} {mtype} in {timeout} s"
        return (n - 1) / ((stamps[-1] - stamps[0]) / 1000.0)

    def drain(self, seconds: float) -> set[str]:
        """Read for `seconds` of wall time; the message types seen."""
        seen = set()
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            msg = self.recv(0.05)
            if msg is not None:
                seen.add(msg.get_type())
        return seen

    def close(self) -> None:
        self.m.close()


class Sim:
    def __init__(self, *args: str, listen: str = "tcp:127.0.0.1:0") -> None:
        cmd = [sys.executable, "-m", "sim.autopilot", "--listen", listen]
        cmd += ["--speedup", str(SPEEDUP), "--seed", "3", "--home", f"{HOME[0]},{HOME[1]}"]
        # stderr to a file: a pipe nobody reads could fill up and stall the simulator
        self.log = tempfile.TemporaryFile(mode="w+")  # noqa: SIM115 (closed in stop())
        self.proc = subprocess.Popen(
            cmd + list(args), cwd=REPO, stdout=subprocess.PIPE, stderr=self.log, text=True
        )
        line = self.proc.stdout.readline().strip()
        if not line:
            self.proc.wait(10)
            self.log.seek(0)
            raise AssertionError(f"simulator did not start: {self.log.read()}")
        self.url = line.split(" ", 2)[-1]
        self.port = int(self.url.rsplit(":", 1)[1])

    def client(self, **kw) -> Client:
        return Client(f"tcp:127.0.0.1:{self.port}", **kw)

    def stop(self) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(5)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self.proc.stdout.close()
        self.log.close()


@pytest.fixture(scope="module")
def shared_sim():
    """One simulator for the tests that neither arm nor change modes (each brings its own
    client; the port serves them one after the other, as SITL does)."""
    sim = Sim(*FAST)
    try:
        yield sim
    finally:
        sim.stop()


@pytest.fixture
def client(shared_sim):
    c = shared_sim.client()
    try:
        yield c
    finally:
        c.close()


@pytest.fixture
def start_sim():
    sims: list[Sim] = []

    def start(*args: str, **kw) -> Sim:
        sim = Sim(*args, **kw)
        sims.append(sim)
        return sim

    try:
        yield start
    finally:
        for sim in sims:
            sim.stop()


def open_lake(tmp_path) -> list[str]:
    """Flags for a 120 m x 120 m open lake (2 m cells) with the boat in its south-west part."""
    rows = ["#" * 60] + ["#" + "." * 58 + "#"] * 58 + ["#" * 60]
    path = tmp_path / "open_lake.txt"
    path.write_text("\n".join(rows) + "\n")
    return ["--truth", str(path), "--resolution", "2", "--start", "20,20", "--heading", "30"]


def offset(lat: float, lon: float, east: float, north: float) -> tuple[int, int]:
    frame = LocalFrame(lat, lon)
    la, lo = frame.to_geodetic(east, north)
    return int(round(la * 1e7)), int(round(lo * 1e7))


def metres_between(a: tuple[float, float], b: tuple[float, float]) -> float:
    return math.hypot(*LocalFrame(*a).to_enu(*b))


def position(msg) -> tuple[float, float]:
    return (msg.lat / 1e7, msg.lon / 1e7)


def truth(c: Client) -> tuple[float, float]:
    s = c.wait("SIMSTATE")
    return (s.lat / 1e7, s.lng / 1e7)


# --- tests -------------------------------------------------------------------------------
def test_heartbeat_is_a_boat_running_ardupilot_in_manual(client):
    c = client
    hb = c.wait("HEARTBEAT")
    assert hb.type == mavlink.MAV_TYPE_SURFACE_BOAT
    assert hb.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1
    hb = c.wait("HEARTBEAT", lambda h: h.custom_mode != 16)  # past INITIALISING
    assert hb.custom_mode == 0  # MANUAL
    assert not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.system_status == mavlink.MAV_STATE_ACTIVE
    # the default world (paper30) is placed with its chart datum at --home: start cell
    from sim.world import get_world

    world = get_world("paper30")
    sx, sy = world.truth.cell_to_xy(*world.start)
    x, y = LocalFrame(*HOME).to_enu(*truth(c))
    assert abs(x - sx) <= 5.0 and abs(y - sy) <= 5.0  # in the 10 m start cell (drifting)
    sys_time = mavlink.MAVLINK_MSG_ID_SYSTEM_TIME
    assert c.command_long(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, sys_time, 20_000) == 0
    assert c.rate("HEARTBEAT", n=6) == pytest.approx(1.0, rel=0.05)


def test_stream_rates_and_message_intervals(client):
    c = client
    c.m.mav.request_data_stream_send(1, 1, mavlink.MAV_DATA_STREAM_POSITION, 2, 1)
    c.drain(0.2)
    assert c.rate("GLOBAL_POSITION_INT") == pytest.approx(2.0, rel=0.1)
    gpi = mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
    assert c.command_long(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, gpi, 100_000) == 0
    c.drain(0.2)
    assert c.rate("GLOBAL_POSITION_INT", n=30) == pytest.approx(10.0, rel=0.1)
    # GET_MESSAGE_INTERVAL reports it
    c.command_long(mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, gpi)
    assert c.wait("MESSAGE_INTERVAL", lambda m: m.message_id == gpi).interval_us == 100_000
    # a later REQUEST_DATA_STREAM resets the intervals of its group
    c.m.mav.request_data_stream_send(1, 1, mavlink.MAV_DATA_STREAM_POSITION, 2, 1)
    c.drain(0.2)
    assert c.rate("GLOBAL_POSITION_INT") == pytest.approx(2.0, rel=0.1)
    # -1 stops a message; an unknown message id fails
    att = mavlink.MAVLINK_MSG_ID_ATTITUDE
    assert c.command_long(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, att, -1) == 0
    c.drain(0.1)
    seen = c.drain(0.5)
    assert "ATTITUDE" not in seen and "GLOBAL_POSITION_INT" in seen
    assert c.command_long(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 100_000) == 4  # FAILED


def test_arming_refused_until_the_ekf_has_a_position(start_sim):
    c = start_sim("--gps-fix-after", "20", "--ekf-after", "40").client()
    c.wait("HEARTBEAT", lambda h: h.custom_mode == 0)
    assert c.command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 4  # MAV_RESULT_FAILED
    assert c.wait_text("Arm: ").startswith("Arm: ")
    gpi = c.wait("GLOBAL_POSITION_INT")
    assert (gpi.lat, gpi.lon) == (0, 0)  # no position yet, sent as zeros like ArduPilot
    assert not c.wait("HEARTBEAT").base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert c.wait("EKF_STATUS_REPORT").flags & mavlink.EKF_CONST_POS_MODE
    assert c.set_mode(15) == 0  # GUIDED is accepted while disarmed
    c.wait_ekf()
    gps = c.wait("GPS_RAW_INT")
    assert gps.fix_type == 3 and gps.satellites_visible >= 6 and gps.eph < 300
    assert c.command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
    hb = c.wait("HEARTBEAT", lambda h: h.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
    assert hb.custom_mode == 15
    c.command_long(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION)
    home = c.wait("HOME_POSITION")
    assert metres_between(HOME, (home.latitude / 1e7, home.longitude / 1e7)) < 1000


def test_guided_target_50m_away_is_reached_and_held(start_sim, tmp_path):
    c = start_sim(*FAST, *open_lake(tmp_path)).client()
    c.m.mav.request_data_stream_send(1, 1, mavlink.MAV_DATA_STREAM_ALL, 5, 1)
    c.wait_ekf()
    assert c.set_mode(15) == 0
    assert c.command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
    here = position(c.wait("GLOBAL_POSITION_INT", lambda m: m.lat != 0))
    target = offset(*here, east=30.0, north=40.0)  # 50 m away
    goal = (target[0] / 1e7, target[1] / 1e7)
    c.m.mav.set_position_target_global_int_send(
        0, 1, 1, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, POSITION_ONLY, *target, 0,
        0, 0, 0, 0, 0, 0, 0, 0,
    )  # fmt: skip
    c.wait("MISSION_ITEM_REACHED", timeout=20)
    arrived = position(c.wait("GLOBAL_POSITION_INT"))
    assert metres_between(arrived, goal) < 2.5
    # station keeping for 60 simulated seconds: GPS estimate and truth both stay close
    t_end = c.wait("GLOBAL_POSITION_INT").time_boot_ms + 60_000
    worst_est = worst_truth = 0.0
    while True:
        msg = c.recv()
        if msg is None:
            continue
        if msg.get_type() == "GLOBAL_POSITION_INT":
            worst_est = max(worst_est, metres_between(position(msg), goal))
            if msg.time_boot_ms > t_end:
                break
        elif msg.get_type() == "SIMSTATE":
            worst_truth = max(worst_truth, metres_between((msg.lat / 1e7, msg.lng / 1e7), goal))
    # LOIT_RADIUS 2 m around the target, plus the steady drift of Rover's loiter P controller
    # against the current (speed = 0.5 x metres outside the radius)
    assert worst_est <= 2.5
    assert worst_truth <= 2.5 + 1.5  # the EKF follows the GPS receiver's slow bias
    hb = c.wait("HEARTBEAT")
    assert hb.custom_mode == 15 and hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    # the battery drained while driving
    used = c.wait("BATTERY_STATUS").current_consumed
    assert used > 50  # mAh for ~90 s of driving and station keeping
    assert c.wait("SYS_STATUS").battery_remaining < 100
    # RTL: back home, then loiter there
    assert c.command_long(mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH) == 0
    assert c.wait("HEARTBEAT", lambda h: h.custom_mode == 11)
    c.wait_text("Reached destination", timeout=20)
    c.command_long(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION)
    home = c.wait("HOME_POSITION")
    at_home = position(c.wait("GLOBAL_POSITION_INT"))
    assert metres_between(at_home, (home.latitude / 1e7, home.longitude / 1e7)) < 2.5
    assert c.wait("BATTERY_STATUS").current_consumed > used


def test_bad_commands_get_the_right_ack_and_change_nothing(start_sim):
    c = start_sim(*FAST).client()
    c.wait_ekf()
    mode_before = c.mode()
    assert mode_before == 0
    assert c.command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 2) == 3  # UNSUPPORTED
    assert c.set_mode(99) == 4  # no such mode: FAILED
    assert c.command_long(mavlink.MAV_CMD_DO_SET_MODE, 0, 15) == 2  # no custom flag: DENIED
    assert c.command_long(31010) == 3  # MAV_CMD_USER_1: UNSUPPORTED
    assert c.command_long(mavlink.MAV_CMD_DO_SET_SERVO, 20, 1500) == 4  # no channel 20
    assert c.command_long(mavlink.MAV_CMD_DO_SET_SERVO, 1, 1900) == 4  # a motor channel
    assert c.command_long(mavlink.MAV_CMD_DO_SET_RELAY, 7, 1) == 4  # no relay 7
    assert c.command_long(mavlink.MAV_CMD_REQUEST_MESSAGE, 9999) == 4
    assert c.command_long(mavlink.MAV_CMD_DO_CHANGE_SPEED, 2, 1.0) == 2  # climb speed: DENIED
    # DO_REPOSITION: only as COMMAND_INT, and only in GUIDED or with the change-mode flag
    lat, lon = offset(*HOME, 10.0, 10.0)
    assert c.command_long(mavlink.MAV_CMD_DO_REPOSITION, 0, 1, 0, 0, lat / 1e7, lon / 1e7) == 3
    frame = mavlink.MAV_FRAME_GLOBAL_INT
    assert c.command_int(mavlink.MAV_CMD_DO_REPOSITION, frame, 0, 0, lat, lon) == 2
    assert c.command_int(mavlink.MAV_CMD_DO_REPOSITION, frame, 0, 1, 95 * 10**7, lon) == 2
    # SET_MODE (the message) is answered with an ACK for DO_SET_MODE
    c.m.mav.set_mode_send(1, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 77)
    assert c.wait("COMMAND_ACK", lambda a: a.command == mavlink.MAV_CMD_DO_SET_MODE).result == 4
    hb = c.wait("HEARTBEAT")
    assert hb.custom_mode == mode_before
    assert not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert c.wait("SERVO_OUTPUT_RAW").servo1_raw == 1500
    assert c.wait("RELAY_STATUS").on == 0
    # ... and the good form of DO_REPOSITION is accepted and switches to GUIDED
    assert c.command_int(mavlink.MAV_CMD_DO_REPOSITION, frame, 0, 1, lat, lon) == 0
    assert c.wait("HEARTBEAT", lambda h: h.custom_mode == 15)


def test_bad_params_and_non_finite_targets_are_refused_and_change_nothing(start_sim):
    c = start_sim(*FAST).client()

    def param_set(name: str, value: float) -> float:
        c.m.mav.param_set_send(1, 1, name.encode(), value, mavlink.MAV_PARAM_TYPE_REAL32)
        return c.wait("PARAM_VALUE", lambda m: m.param_id == name).param_value

    assert param_set("BATT_CAPACITY", 0.0) == 20000  # would divide by zero: kept
    assert c.wait_text("Param write denied (BATT_CAPACITY")
    assert param_set("CRUISE_SPEED", float("nan")) == 2.0
    assert param_set("WP_SPEED", 3.5) == 3.5  # a good value is taken
    c.wait_ekf()
    assert c.set_mode(15) == 0 and c.command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
    # a velocity target with a NaN component (position ignored)
    c.m.mav.set_position_target_global_int_send(
        0, 1, 1, mavlink.MAV_FRAME_GLOBAL_INT, 0x0DC7, 0, 0, 0, float("nan"), 1.0, 0, 0, 0, 0, 0, 0
    )
    assert c.wait_text("Ignoring SET_POSITION_TARGET_GLOBAL_INT; non-f")
    hud = c.wait("VFR_HUD")
    assert math.isfinite(hud.groundspeed) and hud.groundspeed < 0.5  # still loitering


def test_position_targets_need_acc_ignore_and_guided(start_sim, tmp_path):
    c = start_sim(*FAST, *open_lake(tmp_path)).client()
    c.m.mav.request_data_stream_send(1, 1, mavlink.MAV_DATA_STREAM_ALL, 5, 1)
    c.wait_ekf()
    assert c.command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
    start = truth(c)
    target = offset(*start, 0.0, 40.0)

    def send(mask: int) -> None:
        c.m.mav.set_position_target_global_int_send(
            0, 1, 1, mavlink.MAV_FRAME_GLOBAL_INT, mask, *target, 0, 0, 0, 0, 0, 0, 0, 0, 0
        )

    send(POSITION_ONLY)  # in MANUAL: silently ignored
    c.drain(0.5)
    assert c.set_mode(15) == 0
    send(POSITION_ONLY & ~0x1C0)  # acceleration not ignored
    # Rover's text, cut to STATUSTEXT's 50 characters as ArduPilot sends it
    text = c.wait_text("Ignoring SET_POSITION_TARGET_GLOBAL_INT")
    assert text == "Ignoring SET_POSITION_TARGET_GLOBAL_INT; set ACC_I"
    c.drain(0.5)  # 10 simulated seconds
    assert metres_between(start, truth(c)) < 3.0  # still loitering where it was
    assert "POSITION_TARGET_GLOBAL_INT" not in c.m.messages or (
        c.wait("POSITION_TARGET_GLOBAL_INT").lat_int != target[0]
    )
    send(POSITION_ONLY)
    c.wait("POSITION_TARGET_GLOBAL_INT", lambda m: (m.lat_int, m.lon_int) == target)
    # now it goes (within seconds of simulated time; a loaded machine runs the sim slower)
    c.wait("SIMSTATE", lambda m: metres_between(start, (m.lat / 1e7, m.lng / 1e7)) > 10.0, 20.0)
    # a velocity target (position ignored): 1 m/s to the east, kept while it is repeated. It is
    # repeated until the boat heads east at 1 m/s (0.5 s of wall time is 10 simulated seconds,
    # unless a loaded machine runs the simulator slower: under -n 2 it once did not turn in time)
    def heading_and_speed() -> tuple[float, float] | None:
        att, hud = c.m.messages.get("ATTITUDE"), c.m.messages.get("VFR_HUD")  # the latest
        return None if att is None or hud is None else (math.degrees(att.yaw), hud.groundspeed)

    def east_at_1_m_s(hs) -> bool:
        return hs is not None and abs(hs[0] - 90.0) < 20.0 and abs(hs[1] - 1.0) <= 0.35

    end = time.monotonic() + 10.0
    while time.monotonic() < end and not east_at_1_m_s(heading_and_speed()):
        c.m.mav.set_position_target_global_int_send(
            0, 1, 1, mavlink.MAV_FRAME_GLOBAL_INT, 0x0DC7, 0, 0, 0, 0.0, 1.0, 0, 0, 0, 0, 0, 0
        )
        c.drain(0.05)
    assert east_at_1_m_s(heading_and_speed()), heading_and_speed()
    c.wait_text("target not received last 3.0 secs, stopping")  # GUID_TIMEOUT


def test_companion_heartbeat_loss_triggers_hold(start_sim):
    c = start_sim(*FAST, "--fs-gcs-enable").client()
    c.wait_ekf()
    end = time.monotonic() + 0.5
    while time.monotonic() < end:  # heartbeats every ~1 simulated second
        c.heartbeat()
        c.recv(0.05)
    assert c.set_mode(15) == 0
    assert c.command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
    hb = c.wait("HEARTBEAT")
    assert hb.custom_mode == 15 and hb.system_status == mavlink.MAV_STATE_ACTIVE
    t0 = c.wait("SYSTEM_TIME").time_boot_ms
    hb = c.wait("HEARTBEAT", lambda h: h.custom_mode == 4, timeout=5)  # HOLD
    t1 = c.wait("SYSTEM_TIME").time_boot_ms
    assert hb.system_status == mavlink.MAV_STATE_CRITICAL
    servo = c.wait("SERVO_OUTPUT_RAW")
    assert (servo.servo1_raw, servo.servo3_raw) == (1500, 1500)  # HOLD: motors stopped
    assert c.wait("HEARTBEAT").base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED  # still armed
    assert "GCS Failsafe" in c.wait_text("GCS Failsafe")
    assert 5.0 <= (t1 - t0) / 1000 <= 5.0 + 1.5 + 2.0  # FS_GCS_TIMEOUT + FS_TIMEOUT
    # heartbeats back: failsafe clears, the boat stays in HOLD
    for _ in range(10):
        c.heartbeat()
        c.recv(0.05)
    c.wait_text("GCS Failsafe Cleared")
    assert c.mode() == 4


def test_gcs_failsafe_is_off_by_default(start_sim):
    c = start_sim(*FAST).client()
    c.wait_ekf()
    c.heartbeat()
    assert c.set_mode(15) == 0
    c.drain(0.6)  # 12 simulated seconds without heartbeats
    assert c.mode() == 15


def test_pump_relay_and_servo_are_reported(client):
    c = client
    c.wait("HEARTBEAT")
    assert c.command_long(mavlink.MAV_CMD_DO_SET_RELAY, 0, 1) == 0
    assert c.wait_text("SIM pump on")
    assert c.wait("RELAY_STATUS", lambda m: m.on & 1).present & 1
    assert c.command_long(mavlink.MAV_CMD_DO_SET_RELAY, 0, 0) == 0
    assert c.wait_text("SIM pump off")
    assert c.wait("RELAY_STATUS", lambda m: not m.on & 1)
    assert c.command_long(mavlink.MAV_CMD_DO_SET_SERVO, 9, 1900) == 0
    assert c.wait("SERVO_OUTPUT_RAW", lambda m: m.servo9_raw == 1900)
    assert sum(t == "SIM pump on" for t in c.texts) == 2


def test_collision_with_the_truth_map_is_reported(start_sim, tmp_path):
    lake = tmp_path / "lake.txt"
    rows = ["#" * 40] + ["#" + "." * 38 + "#"] * 38 + ["#" * 40]
    rows[10] = "#" + "." * 10 + "#" * 18 + "." * 10 + "#"  # a jetty 30 m south of the top
    lake.write_text("\n".join(rows) + "\n")
    sim = start_sim(*FAST, "--truth", str(lake), "--resolution", "1", "--start", "20,20", "--calm")
    c = sim.client()
    c.heartbeat()  # the scanner's scans are forwarded to a link once it has been heard on
    scan = c.wait("OBSTACLE_DISTANCE", source=(1, mavlink.MAV_COMP_ID_PERIPHERAL))
    assert len(scan.distances) == 72 and scan.frame == mavlink.MAV_FRAME_BODY_FRD
    assert (scan.increment_f, scan.angle_offset) == (1.25, -45.0)
    assert scan.distances[36] == pytest.approx(850, abs=6)  # the jetty, 8.5 m dead ahead
    assert scan.distances[0] == pytest.approx(850 * math.sqrt(2), abs=6)  # its edge, at -45 deg
    assert scan.distances[71] == pytest.approx(850 / math.cos(math.radians(43.75)), abs=6)
    c.wait_ekf()
    assert c.set_mode(15) == 0
    assert c.command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
    here = truth(c)
    beyond = offset(*here, 0.0, 15.0)  # straight north, through the jetty (row 29, 9 m away)
    c.m.mav.set_position_target_global_int_send(
        0, 1, 1, mavlink.MAV_FRAME_GLOBAL_INT, POSITION_ONLY, *beyond, 0, 0, 0, 0, 0, 0, 0, 0, 0
    )
    text = c.wait_text("SIM collision", timeout=10)
    assert "hit an obstacle" in text


def test_tcp_serves_the_next_client_after_one_leaves(shared_sim):
    sim = shared_sim
    a = sim.client()
    a.wait("HEARTBEAT")
    a.close()
    b = sim.client()
    assert b.wait("HEARTBEAT").type == mavlink.MAV_TYPE_SURFACE_BOAT
    assert b.command_long(mavlink.MAV_CMD_REQUEST_MESSAGE, 148) == 0  # AUTOPILOT_VERSION
    assert b.wait("AUTOPILOT_VERSION").capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    b.close()


def test_udpin_answers_the_peer_that_speaks_first(start_sim):
    # Heartbeats only: with every stream at 20x speedup (~360 datagrams/s) a test process
    # starved for a second fills its UDP receive buffer and the kernel drops the COMMAND_ACK
    # (this test's one seen failure); streaming over UDP is not what it checks.
    sim = start_sim(*FAST, "--stream-rate", "0", listen="udpin:127.0.0.1:0")
    c = Client(f"udpout:127.0.0.1:{sim.port}")
    c.heartbeat()
    assert c.wait("HEARTBEAT").type == mavlink.MAV_TYPE_SURFACE_BOAT
    assert c.set_mode(4) == 0
    assert c.wait("HEARTBEAT", lambda h: h.custom_mode == 4)


@pytest.mark.parametrize(
    "args, message",
    [
        (["--listen", "bogus"], "bad link"),
        (["--speedup", "0"], "speedup"),
        (["--param", "NOT_A_PARAM=1"], "NAME=VALUE"),
        (["--param", "CRUISE_SPEED=0"], "CRUISE_SPEED must be a number in [0.1, 100]"),
        (["--param", "SYSID_THISMAV=300"], "SYSID_THISMAV must be a whole number"),
        (["--stream-rate", "-1"], "stream rate"),
        (["--heading", "nan"], "--heading must be a finite number"),
        (["--duration", "nan"], "--duration must be a finite number"),
        (["--relays", "0,9"], "relay instances are 0..5"),
        (["--relays", "x"], "expected relay numbers"),
    ],
)
def test_bad_command_lines_are_refused(args, message, capsys):
    from sim.autopilot.cli import main

    try:
        code = main(args)
    except SystemExit as exc:  # argparse's own refusals
        code = exc.code
    assert code == 2
    assert message in capsys.readouterr().err


def test_in_process_stepping_is_deterministic_for_a_seed():
    """The core class runs without sockets too; a seed fixes noise and disturbances."""
    from sim.autopilot import SimAutopilot, SimConfig
    from sim.autopilot.modes import GUIDED
    from sim.world import get_world

    def track(seed: int) -> list[tuple[float, float]]:
        sim = SimAutopilot.from_world(
            get_world("paper30"), HOME, SimConfig(seed=seed, gps_fix_s=1, ekf_s=2), log=print
        )
        out = []
        for i in range(600):
            sim.step()
            if i == 150:
                assert sim.ekf_ready and sim.set_mode(GUIDED)
                sim.armed = True
                x, y = sim.position()
                sim.guidance.set_destination(x + 5.0, y + 5.0)
            out.append((sim.boat.state.x, sim.boat.state.y))
        return out

    a, b, c = track(1), track(1), track(2)
    assert a == b
    assert a != c
    assert math.dist(a[150], a[-1]) > 4.0  # it drove towards the destination


def test_only_configured_relays_exist_as_on_rover_sitl(start_sim):
    c = start_sim(*FAST).client()
    assert c.wait("RELAY_STATUS").present == 0b1  # relay 0 only (RELAY1_FUNCTION = Relay)
    assert c.command_long(mavlink.MAV_CMD_DO_SET_RELAY, 5, 1) == 4  # no relay 5: FAILED
    assert c.wait("RELAY_STATUS").on == 0
    # the operator gives relay 5 the Relay function: it exists and switches
    c.m.mav.param_set_send(1, 1, b"RELAY6_FUNCTION", 1, mavlink.MAV_PARAM_TYPE_REAL32)
    assert c.wait("PARAM_VALUE", lambda m: m.param_id == "RELAY6_FUNCTION").param_value == 1
    assert c.wait("RELAY_STATUS").present == 0b100001
    assert c.command_long(mavlink.MAV_CMD_DO_SET_RELAY, 5, 1) == 0
    assert c.wait("RELAY_STATUS", lambda m: m.on == 0b100000)
    # a relay given to another function (4: Camera) is present but refuses DO_SET_RELAY
    c.m.mav.param_set_send(1, 1, b"RELAY2_FUNCTION", 4, mavlink.MAV_PARAM_TYPE_REAL32)
    assert c.wait("RELAY_STATUS", lambda m: m.present == 0b100011)
    assert c.command_long(mavlink.MAV_CMD_DO_SET_RELAY, 1, 1) == 4


def test_relays_flag_says_which_relays_exist(start_sim):
    c = start_sim(*FAST, "--relays", "1,2").client()
    assert c.wait("RELAY_STATUS").present == 0b110
    assert c.command_long(mavlink.MAV_CMD_DO_SET_RELAY, 0, 1) == 4
    assert c.command_long(mavlink.MAV_CMD_DO_SET_RELAY, 2, 1) == 0
    assert c.wait("RELAY_STATUS", lambda m: m.on == 0b100)


def test_home_follows_the_disarmed_boat_and_stays_where_it_armed(start_sim, tmp_path):
    """Rover::update_home: while disarmed, home moves with the boat (here drifting in the
    seeded breeze) by 0.5 m steps, announced by HOME_POSITION; armed, it stays put."""
    c = start_sim(*FAST, *open_lake(tmp_path)).client()  # not --calm: it drifts
    c.m.mav.request_data_stream_send(1, 1, mavlink.MAV_DATA_STREAM_ALL, 5, 1)
    c.wait_ekf()

    def home():
        msg = c.wait("HOME_POSITION", timeout=20)
        return msg.latitude / 1e7, msg.longitude / 1e7

    first = home()
    moved = home()
    while metres_between(first, moved) < 0.5:
        moved = home()
    drifted = position(c.wait("GLOBAL_POSITION_INT", lambda m: m.lat != 0))
    assert metres_between(moved, drifted) < 1.5
    assert c.command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
    armed_at = position(c.wait("GLOBAL_POSITION_INT"))
    c.command_long(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION)
    home_armed = home()
    assert metres_between(home_armed, armed_at) < 1.5
    end = c.wait("GLOBAL_POSITION_INT").time_boot_ms + 20_000
    while c.wait("GLOBAL_POSITION_INT").time_boot_ms < end:
        pass
    c.command_long(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION)
    assert home() == home_armed


def test_a_gis_truth_that_is_no_chart_exits_1_naming_file_and_feature(tmp_path, capsys):
    import json

    from sim.autopilot.cli import main

    bad = tmp_path / "lake.geojson"
    point = {
        "type": "Feature",
        "properties": {},
        "geometry": {"type": "Point", "coordinates": [8, 47]},
    }
    bad.write_text(json.dumps({"type": "FeatureCollection", "features": [point]}))
    assert main(["--truth", str(bad)]) == 1
    assert capsys.readouterr().err == (
        f"usvd sim: --truth {bad}: feature 0: not a polygon but a Point\n"
    )
    assert main(["--truth", "/nonexistent/lake.txt"]) == 1  # a picture chart's errors too
    assert capsys.readouterr().err == "usvd sim: --truth /nonexistent/lake.txt: no such file\n"


def test_the_gps_flag_takes_the_receivers_noise_and_bias_and_refuses_nonsense():
    import argparse

    from sim.autopilot.cli import _gps

    assert _gps("0.02:0.01") == (0.02, 0.01)
    assert _gps("1:0") == (1.0, 0.0)  # no slow bias at all
    for bad in ("0.5", "a:b", "0:0.1", "1:-1", "nan:0.1", "1:inf"):
        with pytest.raises(argparse.ArgumentTypeError):
            _gps(bad)


def test_servo_output_raw_wraps_its_32_bit_microseconds_after_71_minutes_as_rover_does():
    """SERVO_OUTPUT_RAW's time_usec is a uint32 (AP_HAL::micros()): a soak past 4295 s of
    simulated time crashed the simulator packing it."""
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    from sim.autopilot import SimAutopilot, SimConfig
    from sim.world import get_world

    sim = SimAutopilot.from_world(get_world("paper30"), HOME, SimConfig(seed=1), log=print)
    sim.t = 4295.0 + 12.5  # past 2**32 us
    msg = sim.telemetry.servo_output_raw()
    mav = mavlink.MAVLink(None)
    (back,) = [mav.decode(bytearray(msg.pack(mav)))]
    assert back.time_usec == int(sim.t * 1e6) - 2**32
