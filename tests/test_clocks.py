"""Per-source clocks: the autopilot's time is the mission clock, no other component moves it.

Messages are real MAVLink 2 bytes from pymavlink endpoints with their own (sysid, compid): the
autopilot (1, 1) and a forward scanner (1, 158), as a companion lidar driver connects.
"""

import logging
import math

import pytest

from usvd.autopilot import estimator_input, mavlink, obstacle_rays
from usvd.clocks import MAX_SKEW_S, Clocks, MissionClock, SourceClock
from usvd.estimation import Heading
from usvd.estimation.filter import PoseFilter
from usvd.geo import LocalFrame

UNIX_BOOT = 1_700_000_000.0  # the UNIX time at which the autopilot booted, seconds
AUTOPILOT, SCANNER = (1, 1), (1, mavlink.MAV_COMP_ID_PERIPHERAL)


class Wire:
    """One sender per component; every message is packed and parsed again from its bytes."""

    def __init__(self) -> None:
        self.tx: dict[tuple[int, int], mavlink.MAVLink] = {}
        self.rx = mavlink.MAVLink(None)

    def send(self, source: tuple[int, int], build):
        mav = self.tx.setdefault(source, mavlink.MAVLink(None, *source))
        (msg,) = self.rx.parse_buffer(build(mav).pack(mav))
        return msg

    def attitude(self, boot_s: float):
        return self.send(
            AUTOPILOT, lambda m: m.attitude_encode(int(boot_s * 1000), 0, 0, 0.3, 0, 0, 0)
        )

    def system_time(self, boot_s: float, unix_s: float | None):
        unix_us = 0 if unix_s is None else int(unix_s * 1e6)
        return self.send(
            AUTOPILOT, lambda m: m.system_time_encode(unix_us, int(round(boot_s * 1000)))
        )

    def scan(self, time_usec: int, source=SCANNER):
        d = [65535] * 72
        d[36] = 500
        return self.send(
            source,
            lambda m: m.obstacle_distance_encode(
                time_usec, 0, d, 0, 30, 3000, increment_f=1.25, angle_offset=-45.0, frame=12
            ),
        )


def vehicle() -> tuple[Clocks, Wire]:
    clocks = Clocks()
    clocks.set_autopilot(*AUTOPILOT)
    return clocks, Wire()


def test_the_autopilots_boot_time_is_the_mission_clock_and_survives_a_reboot():
    c = SourceClock()  # an autopilot's clock on a mission clock of its own
    assert c.ms(100_000) == pytest.approx(100.0)
    assert c.usec(100_500_000) == pytest.approx(100.5)
    after = c.ms(1_000)  # rebooted: its boot clock starts again
    assert after >= 100.5 and c.ms(2_000) == pytest.approx(after + 1.0)
    assert c.now() == pytest.approx(after + 1.0)
    assert c.stamps == 4 and not c.by_arrival


def test_unix_stamps_are_mapped_through_the_autopilots_system_time():
    clocks, wire = vehicle()
    msg = wire.system_time(50.0, UNIX_BOOT + 50.0)
    clocks.of(msg).system_time(msg.time_unix_usec, msg.time_boot_ms)
    assert clocks.mission.now() == pytest.approx(50.0)  # SYSTEM_TIME carries boot time too
    scan = wire.scan(int((UNIX_BOOT + 50.3) * 1e6))
    rays = obstacle_rays(scan, clocks.of(scan))
    assert rays.time == pytest.approx(50.3, abs=1e-3)
    assert clocks.mission.now() == pytest.approx(50.0)  # a scanner never moves it
    # the pair follows an autopilot reboot: mission time goes on, UNIX time maps onto it
    clocks.autopilot.ms(1_000)
    msg = wire.system_time(1.0, UNIX_BOOT + 200.0)
    clocks.of(msg).system_time(msg.time_unix_usec, msg.time_boot_ms)
    t = clocks.of(scan).usec(int((UNIX_BOOT + 200.2) * 1e6))
    assert t == pytest.approx(clocks.mission.now() + 0.2, abs=1e-3)


def test_unix_stamps_before_system_time_are_timed_by_arrival_and_counted(caplog):
    clocks, wire = vehicle()
    m = wire.attitude(12.0)
    estimator_input(m, clocks.of(m))
    msg = wire.system_time(12.0, None)  # ArduPilot: no UNIX time before its clock is set
    clocks.of(msg).system_time(msg.time_unix_usec, msg.time_boot_ms)
    with caplog.at_level(logging.WARNING, "usvd.clocks"):
        times = []
        for k in range(5):
            scan = wire.scan(int((UNIX_BOOT + 12.0 + 0.1 * k) * 1e6))
            times.append(obstacle_rays(scan, clocks.of(scan)).time)
    assert times == [12.0] * 5  # the arrival: the autopilot's latest time
    scanner = clocks.of(scan)
    assert scanner.by_arrival == {"unix_before_system_time": 5} and scanner.stamps == 0
    assert clocks.mission.now() == 12.0
    assert caplog.text.count("unix_before_system_time") == 1  # said once, then counted
    assert "1/158" in caplog.text


@pytest.mark.parametrize("skew_s", [-3.0, 3.0, 3600.0])
def test_a_scanner_whose_clock_is_off_never_moves_the_mission_clock(skew_s):
    """The field failure: a companion lidar stamping UNIX time a few seconds off the
    autopilot's GPS time made the estimator reset its clock again and again."""
    clocks, wire = vehicle()
    filt = PoseFilter(LocalFrame(47.0, 8.0))
    msg = wire.system_time(1.0, UNIX_BOOT + 1.0)
    clocks.of(msg).system_time(msg.time_unix_usec, msg.time_boot_ms)
    for k in range(40, 2000):  # 2 to 100 s of 20 Hz attitude, a 10 Hz scan every other one
        m = wire.attitude(k * 0.05)
        heading = estimator_input(m, clocks.of(m))
        assert isinstance(heading, Heading) and heading.t == pytest.approx(k * 0.05)
        filt.update(heading)
        if k % 2 == 0:
            scan = wire.scan(int((UNIX_BOOT + k * 0.05 + skew_s) * 1e6))
            assert obstacle_rays(scan, clocks.of(scan)).time == pytest.approx(k * 0.05)
    assert "clock" not in filt.counts()  # no clock_reset
    assert filt.counts()["heading"] == {"ok": 1960}
    assert clocks.mission.now() == pytest.approx(1999 * 0.05)
    assert clocks.of(scan).by_arrival == {"far_from_arrival": 980}


def test_a_scanner_stamping_the_autopilots_boot_time_is_used_and_its_own_boot_time_is_not():
    clocks, wire = vehicle()
    m = wire.attitude(300.0)
    estimator_input(m, clocks.of(m))
    good = wire.scan(300_040_000)  # 40 ms later on the autopilot's clock
    assert obstacle_rays(good, clocks.of(good)).time == pytest.approx(300.04)
    own = wire.scan(5_000_000, source=(1, 159))  # another driver, 5 s after its own start
    assert obstacle_rays(own, clocks.of(own)).time == 300.0
    assert clocks.of(own).by_arrival == {"far_from_arrival": 1}
    assert clocks.mission.now() == 300.0
    late = wire.scan(int((300.0 + MAX_SKEW_S + 0.01) * 1e6))
    assert obstacle_rays(late, clocks.of(late)).time == 300.0


def test_zero_stamps_are_not_an_autopilot_reboot():
    clocks, wire = vehicle()
    m = wire.attitude(30.0)
    estimator_input(m, clocks.of(m))
    gps = wire.send(AUTOPILOT, lambda m: m.gps_raw_int_encode(0, 3, 0, 0, 0, 65535, 65535, 0, 0, 0))
    assert estimator_input(gps, clocks.of(gps)).t == 30.0  # a fix stamped 0: arrival
    m = wire.attitude(30.05)
    assert estimator_input(m, clocks.of(m)).t == pytest.approx(30.05)  # no offset added
    assert clocks.autopilot.by_arrival == {"zero": 1}


def test_a_companions_system_time_is_not_the_vehicles():
    clocks, wire = vehicle()
    companion = wire.send(
        (1, mavlink.MAV_COMP_ID_ONBOARD_COMPUTER),
        lambda m: m.system_time_encode(int((UNIX_BOOT + 999.0) * 1e6), 5_000),
    )
    clocks.of(companion).system_time(companion.time_unix_usec, companion.time_boot_ms)
    assert clocks.mission.now() == 0.0 and clocks.mission.from_unix(UNIX_BOOT) is None


def test_clocks_are_kept_per_sysid_and_compid_and_reported():
    clocks, wire = vehicle()
    assert clocks.of(wire.attitude(1.0)) is clocks.autopilot
    a = wire.scan(1, source=SCANNER)
    b = wire.scan(1, source=(2, 158))  # another vehicle's scanner: another clock
    assert clocks.of(a) is clocks.of(wire.scan(2, source=SCANNER))
    assert clocks.of(a) is not clocks.of(b) and not clocks.is_autopilot(a)
    obstacle_rays(a, clocks.of(a))
    health = {h["source"]: h for h in clocks.health()}
    assert list(health) == ["1/1", "1/158", "2/158"]
    assert health["1/1"]["autopilot"] and not health["1/158"]["autopilot"]
    assert health["1/158"]["stamps"] == 1  # 1 us after boot, arrival 0: believed


def test_the_mission_clock_maps_unix_time_only_once_a_pair_is_known():
    mission = MissionClock()
    assert mission.from_unix(UNIX_BOOT) is None
    mission.system_time(0, 4_000)  # no UNIX time yet: boot time only
    assert mission.now() == 4.0 and mission.from_unix(UNIX_BOOT) is None
    mission.system_time(int((UNIX_BOOT + 5.0) * 1e6), 5_000)
    assert mission.from_unix(UNIX_BOOT + 6.5) == pytest.approx(6.5)
    assert math.isclose(mission.at_boot(7.0), 7.0) and mission.now() == 5.0
