"""The autopilot link's message handling, on real MAVLink 2 bytes from pymavlink."""

import asyncio
import math
import socket
import threading
import time

import numpy as np
import pytest

from usvd.autopilot import (
    POSITION_ONLY_MASK,
    AutopilotLink,
    CommandError,
    LinkClock,
    battery_level,
    ekf_has_position,
    estimator_input,
    is_autopilot_heartbeat,
    mavlink,
    mode_name,
    obstacle_rays,
)
from usvd.estimation import GpsFix, Heading, Imu, Propulsion, Throttle


def wire(build):
    """Encode a message with one MAVLink endpoint and parse the bytes with another."""
    tx = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    rx = mavlink.MAVLink(None)
    msg = build(tx)
    data = msg.pack(tx)
    parsed = rx.parse_buffer(data)
    assert parsed and len(parsed) == 1
    return parsed[0]


def test_gps_raw_int_becomes_a_gps_fix_with_accuracy_and_velocity():
    m = wire(
        lambda mav: mav.gps_raw_int_encode(
            12_500_000,
            3,
            -353632610,
            1491652300,
            584000,
            120,
            200,
            250,
            9000,
            11,
            h_acc=1500,
            vel_acc=300,
        )
    )
    fix = estimator_input(m, LinkClock())
    assert isinstance(fix, GpsFix)
    assert fix.t == pytest.approx(12.5)
    assert (fix.lat, fix.lon) == pytest.approx((-35.363261, 149.16523))
    assert fix.h_acc_m == pytest.approx(1.5) and fix.fix_type == 3 and fix.sats == 11
    assert fix.vel_n == pytest.approx(0.0, abs=1e-9) and fix.vel_e == pytest.approx(2.5)
    assert fix.vel_acc == pytest.approx(0.3)


def test_gps_without_h_acc_uses_hdop_and_unknown_velocity_is_none():
    m = wire(lambda mav: mav.gps_raw_int_encode(1_000_000, 3, 0, 0, 0, 150, 65535, 65535, 65535, 8))
    fix = estimator_input(m, LinkClock())
    assert fix.h_acc_m == pytest.approx(1.5 * 2.0)
    assert fix.vel_n is None and fix.vel_e is None and fix.vel_acc is None


def test_a_no_fix_report_with_a_frozen_time_is_timed_on_arrival_and_moves_no_clock():
    """ArduPilot keeps GPS_RAW_INT.time_usec at the last fix while it has none (fix type 1)."""
    clock = LinkClock()
    attitude = 0
    for i in range(100):  # 20 s of an outage: attitude moves on, the GPS stamp stays at 5 s
        attitude = 5_000 + 200 * i
        clock.ms(attitude)
        gps = wire(lambda mav: mav.gps_raw_int_encode(5_000_000, 1, 1, 2, 0, 65535, 0, 0, 0, 2))
        fix = estimator_input(gps, clock)
        assert fix.fix_type == 1 and fix.t == pytest.approx(attitude / 1000)
    assert clock.now() == pytest.approx(attitude / 1000)  # no "reboot" was taken from it


def test_imu_and_attitude_become_imu_samples_and_heading_with_attitude():
    clock = LinkClock()
    g = estimator_input(
        wire(lambda mav: mav.scaled_imu_encode(2_000, 100, -50, -1000, 0, 0, 250, 0, 0, 0)), clock
    )
    assert isinstance(g, Imu) and g.t == pytest.approx(2.0)
    assert g.rate_rad_s == pytest.approx(0.25)
    assert g.accel == pytest.approx((0.980665, -0.4903325, -9.80665))  # mG -> m/s^2, FRD
    r = estimator_input(
        wire(lambda mav: mav.raw_imu_encode(2_100_000, 0, 0, -1000, 0, 0, -100, 0, 0, 0)), clock
    )
    assert isinstance(r, Imu) and r.t == pytest.approx(2.1)
    assert r.rate_rad_s == pytest.approx(-0.1) and r.accel[2] == pytest.approx(-9.80665)
    h = estimator_input(
        wire(lambda mav: mav.attitude_encode(2_200, 0.05, -0.02, -math.pi / 2, 0, 0, 0)), clock
    )
    assert isinstance(h, Heading) and h.t == pytest.approx(2.2)
    assert h.heading_rad == pytest.approx(-math.pi / 2) and h.sigma_rad > 0
    assert (h.roll_rad, h.pitch_rad) == pytest.approx((0.05, -0.02))
    assert estimator_input(wire(lambda mav: mav.sys_status_encode(*[0] * 13)), clock) is None


@pytest.mark.parametrize(
    ("base_mode", "custom_mode", "driving"),
    [(128 | 1, 15, True), (128 | 1, 4, False), (1, 15, False)],  # GUIDED, HOLD, disarmed
)
def test_the_autopilots_heartbeat_says_whether_the_motors_drive(base_mode, custom_mode, driving):
    clock = LinkClock()
    clock.ms(5_000)
    hb = wire(lambda mav: mav.heartbeat_encode(10, 3, base_mode, custom_mode, 4))  # surface boat
    p = estimator_input(hb, clock)
    assert isinstance(p, Propulsion) and p.driving is driving
    assert p.t == pytest.approx(5.0)  # a heartbeat has no time: timed by arrival
    gcs = wire(lambda mav: mav.heartbeat_encode(6, 8, 0, 0, 0))  # a GCS's heartbeat is no input
    assert estimator_input(gcs, clock) is None


def test_the_hud_throttle_becomes_a_throttle_fraction_timed_by_arrival():
    clock = LinkClock()
    clock.ms(7_000)
    hud = wire(lambda mav: mav.vfr_hud_encode(0.0, 2.1, 90, 37, 0.0, 0.0))
    m = estimator_input(hud, clock)
    assert isinstance(m, Throttle) and m.fraction == pytest.approx(0.37)
    assert m.t == pytest.approx(7.0)  # VFR_HUD carries no time
    astern = wire(lambda mav: mav.vfr_hud_encode(0.0, 0.3, 90, 65536 - 7, 0.0, 0.0))
    assert estimator_input(astern, clock).fraction == pytest.approx(-0.07)  # Rover's int16


def test_a_gps_message_without_a_fix_is_timed_by_arrival_not_by_its_frozen_stamp():
    clock = LinkClock()
    clock.ms(100_000)
    frozen = wire(lambda mav: mav.gps_raw_int_encode(60_000_000, 1, 0, 0, 0, 65535, 65535, 0, 0, 4))
    fix = estimator_input(frozen, clock)
    assert fix.fix_type == 1 and fix.t == pytest.approx(100.0)
    assert clock.ms(100_100) == pytest.approx(100.1)  # the stale stamp did not move the clock


def test_obstacle_distance_becomes_rays_clockwise_from_the_bow():
    d = [65535] * 72
    d[:5] = [350, 1001, 1500, 10, 65535]  # hit 3.5 m, clear (max+1), clear, too close, none
    m = wire(
        lambda mav: mav.obstacle_distance_encode(
            7_000_000,
            mavlink.MAV_DISTANCE_SENSOR_LASER,
            d,
            0,
            20,
            1000,
            increment_f=1.25,
            angle_offset=-45.0,
            frame=mavlink.MAV_FRAME_BODY_FRD,
        )
    )
    rays = obstacle_rays(m, LinkClock())
    assert rays.time == pytest.approx(7.0) and not rays.earth_frame
    assert rays.max_range == pytest.approx(10.0) and rays.min_range == pytest.approx(0.2)
    assert rays.angles[0] == pytest.approx(math.radians(-45.0))
    assert rays.angles[71] == pytest.approx(math.radians(-45.0 + 71 * 1.25))
    assert rays.ranges[0] == pytest.approx(3.5)
    assert np.isposinf(rays.ranges[1]) and np.isposinf(rays.ranges[2])
    assert np.isnan(rays.ranges[3]) and np.isnan(rays.ranges[4]) and np.isnan(rays.ranges[5:]).all()


def test_ekf_position_needs_horizontal_absolute_and_not_const_pos_mode():
    def ekf(flags):
        return wire(lambda mav: mav.ekf_status_report_encode(flags, 0, 0, 0, 0, 0))

    assert ekf_has_position(ekf(mavlink.EKF_POS_HORIZ_ABS | mavlink.EKF_ATTITUDE))
    assert not ekf_has_position(ekf(mavlink.EKF_ATTITUDE))
    assert not ekf_has_position(ekf(mavlink.EKF_POS_HORIZ_ABS | mavlink.EKF_CONST_POS_MODE))


def test_heartbeats_of_gcs_and_companions_are_not_the_autopilot():
    def hb(mav_type, autopilot):
        return wire(lambda mav: mav.heartbeat_encode(mav_type, autopilot, 0, 15, 4))

    rover = hb(mavlink.MAV_TYPE_SURFACE_BOAT, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA)
    assert is_autopilot_heartbeat(rover) and mode_name(rover.custom_mode) == "GUIDED"
    assert not is_autopilot_heartbeat(hb(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID))
    assert not is_autopilot_heartbeat(
        hb(mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID)
    )


def test_position_only_mask_sets_the_acceleration_ignore_bits_rover_requires():
    assert POSITION_ONLY_MASK & 0x1C0 == 0x1C0  # ACC_IGNORE, else Rover drops the target
    assert POSITION_ONLY_MASK & 0x7 == 0  # x, y, z used
    assert POSITION_ONLY_MASK & 0x38 == 0x38  # velocity ignored


# --- the mission protocol client (AutopilotLink.download) against an autopilot that drops
# requests: real MAVLink 2 bytes over TCP on loopback, the autopilot a socket in a thread ---
FENCE = mavlink.MAV_MISSION_TYPE_FENCE


class TcpAutopilot:
    """A TCP autopilot (1, 1) that heartbeats every 0.2 s; `handle(msg, send)` each message
    the client sends, `tick(send)` each turn (`send(message)` packs and sends one)."""

    def __init__(self) -> None:
        self.server = socket.create_server(("127.0.0.1", 0))
        self.port = self.server.getsockname()[1]
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def handle(self, msg, send) -> None:
        """One message from the client (default: nothing)."""

    def tick(self, send) -> None:
        """One turn of the loop (default: nothing)."""

    def _run(self) -> None:
        conn, _ = self.server.accept()
        conn.settimeout(0.05)
        self.mav = mav = mavlink.MAVLink(None, 1, 1)
        rx = mavlink.MAVLink(None)

        def send(msg) -> None:
            conn.sendall(msg.pack(mav))

        beat = 0.0
        while not self._stop.is_set():
            if time.monotonic() - beat > 0.2:
                beat = time.monotonic()
                boat, ardupilot = mavlink.MAV_TYPE_SURFACE_BOAT, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
                send(mav.heartbeat_encode(boat, ardupilot, 0, 15, 4))
            self.tick(send)
            try:
                data = conn.recv(4096)
            except TimeoutError:
                continue
            except OSError:  # the client gone mid-read (reset): as its close
                break
            if not data:
                break
            for msg in rx.parse_buffer(data) or []:
                self.handle(msg, send)
        conn.close()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)
        self.server.close()


class Autopilot(TcpAutopilot):
    """A TCP autopilot that answers the mission protocol, ignoring the first `drop` requests
    of each kind (lost on a radio link); `silent`: never answers."""

    def __init__(self, items: int, drop: int = 0, silent: bool = False) -> None:
        self.items, self.drop, self.silent = items, drop, silent
        self.requests: list[str] = []  # what the client sent, in order
        self.acked: list[int] = []
        self._seen: dict[str, int] = {}
        super().__init__()

    def handle(self, msg, send) -> None:
        kind, mav = msg.get_type(), self.mav
        if kind not in ("MISSION_REQUEST_LIST", "MISSION_REQUEST_INT", "MISSION_ACK"):
            return
        self.requests.append(kind)
        if kind == "MISSION_ACK":
            self.acked.append(msg.type)
            return
        key = f"{kind}:{getattr(msg, 'seq', '')}"
        self._seen[key] = self._seen.get(key, 0) + 1
        if self.silent or self._seen[key] <= self.drop:
            return
        if kind == "MISSION_REQUEST_LIST":
            send(mav.mission_count_encode(1, 191, self.items, FENCE))
        else:
            send(mav.mission_item_int_encode(
                1, 191, msg.seq, 0, 5003, 0, 0, 10.0 + msg.seq, 0, 0, 0, 470000000,
                80000000, 0, FENCE,
            ))  # fmt: skip


def download(ap: Autopilot, **kw):
    async def run():
        link = AutopilotLink(f"tcp:127.0.0.1:{ap.port}", rates={}, **kw)
        await link.start()
        try:
            await link.wait_connected(5)
            try:
                return await link.download(FENCE)
            except CommandError as exc:
                return exc
        finally:
            await link.close()

    return asyncio.run(run())


def test_lost_requests_are_repeated_and_every_item_comes_in_order():
    ap = Autopilot(items=3, drop=1)
    try:
        items = download(ap, command_timeout=0.3, command_retries=3)
    finally:
        ap.close()
    assert [m.seq for m in items] == [0, 1, 2] and [m.param1 for m in items] == [10, 11, 12]
    assert ap.requests.count("MISSION_REQUEST_LIST") == 2  # the first one was lost
    assert ap.requests.count("MISSION_REQUEST_INT") == 6  # each item asked twice
    assert ap.acked == [mavlink.MAV_MISSION_ACCEPTED]  # the download is closed, as QGC does


def test_a_silent_autopilot_is_given_up_after_the_retries_with_the_reason():
    ap = Autopilot(items=3, silent=True)
    try:
        err = download(ap, command_timeout=0.2, command_retries=2)
    finally:
        ap.close()
    assert isinstance(err, CommandError) and "no MISSION_COUNT" in str(err)
    assert ap.requests.count("MISSION_REQUEST_LIST") == 3  # the first and two retries


def sys_status(mv: int, ca: int, pct: int):
    return wire(lambda m: m.sys_status_encode(0, 0, 0, 150, mv, ca, pct, 0, 0, 0, 0, 0, 0))


def battery_status(cells: list[int], ca: int, mah: int, pct: int):
    return wire(lambda m: m.battery_status_encode(
        0, 0, 0, 32767, cells + [65535] * (10 - len(cells)), ca, mah, -1, pct, 0, 1, [0] * 4, 0, 0,
    ))  # fmt: skip


def test_battery_figures_come_in_volts_amperes_and_mah_and_unknown_fields_are_none():
    level = battery_level(sys_status(15120, 620, 71), battery_status([15100], 615, 690, 71), 2400)
    assert (level.voltage_v, level.current_a, level.consumed_mah) == (15.1, 6.15, 690.0)
    assert (level.remaining_pct, level.capacity_mah, level.left_mah) == (71.0, 2400, 1710.0)
    # SYS_STATUS only (no BATTERY_STATUS streamed): no consumed count, left from the percentage
    only = battery_level(sys_status(15120, 620, 71), None, 2400)
    assert (only.voltage_v, only.current_a, only.consumed_mah, only.left_mah) == (
        15.12, 6.2, None, 2400 * 0.71,
    )  # fmt: skip
    # a monitor that knows nothing: -1 and UINT16_MAX; no BATT_CAPACITY read
    blank = battery_level(sys_status(65535, -1, -1), battery_status([], -1, -1, -1), None)
    assert blank == type(blank)()
    for capacity in (0.0, float("nan"), -5.0):  # BATT_CAPACITY not set, or garbage
        level = battery_level(None, battery_status([15000], 100, 5, 99), capacity)
        assert level.capacity_mah is None and level.left_mah is None
    # per-cell voltages add up to the pack
    cells = battery_level(None, battery_status([3900, 3910, 3890, 3900], 100, 5, 99), 1000)
    assert cells.voltage_v == pytest.approx(15.6)


def test_drive_on_heading_with_a_negative_speed_drives_rover_astern_on_that_heading(sim):
    """Real MAVLink over loopback TCP to the simulated Rover in GUIDED: the velocity-and-yaw
    target (vx < 0) is its heading submode astern; the boat goes backwards, bow on 90."""
    s, url = sim

    async def main():
        link = AutopilotLink(url)
        await link.start()
        try:
            await link.wait_connected(10)
            await link.wait_ekf_position(30)
            await link.set_mode("GUIDED")
            await link.arm()
            x0, _ = s.position()
            for _ in range(10):  # 20 s simulated (x20), the target kept alive (GUID_TIMEOUT)
                assert link.drive_on_heading(-0.5, math.radians(90.0))
                await asyncio.sleep(0.1)
            return s.guidance.sub, s.guidance._att_target, s.position()[0] - x0
        finally:
            await link.close()

    sub, (yaw, speed, _), moved = asyncio.run(main())
    assert sub == "heading" and speed == -0.5 and yaw == pytest.approx(math.radians(90.0))
    assert moved < -0.5  # west, astern of a bow on east
