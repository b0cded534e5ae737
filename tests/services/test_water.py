"""The water service: a sonde over real UDP and WATER_DEPTH as pymavlink packs it, stamped on
the mission clock, placed with the pose history, written to a real water store in batches."""

import asyncio
import socket

import pytest

from tests.estimation.test_history import estimate
from tests.instruments.test_nmea import XDR, nmea
from tests.instruments.test_readers import free_udp_port, until
from tests.instruments.test_water_depth import Rover
from tests.test_autopilot import TcpAutopilot
from usvd.autopilot import DEFAULT_RATES, AutopilotLink, mavlink
from usvd.clocks import Clocks
from usvd.config import load_config
from usvd.services import water as water_service
from usvd.services.water import WaterService
from usvd.water.store import WaterStore


def service(tmp_path, port: int | None = None, clocks: Clocks | None = None, **water_depth):
    """The service with a sonde on UDP `port` (if given), on `clocks` (else its own, whose
    autopilot is (1, 1), the Rover of test_water_depth)."""
    instruments = []
    if port is not None:
        instruments = [{"name": "sonde", "url": f"udp:127.0.0.1:{port}", "xdr": XDR}]
    cfg = load_config(overrides={"instruments": instruments, "water_depth": water_depth})
    if clocks is None:
        clocks = Clocks()
        clocks.set_autopilot(1, 1)
    return WaterService(cfg, clocks, WaterStore.open(tmp_path)), clocks


def advance(svc: WaterService, clocks: Clocks, boot_s: float, x: float, t: float = 0.0):
    """The autopilot's clock at `boot_s`, the boat at (x, 0) then, one loop tick."""
    clocks.autopilot.ms(int(round(boot_s * 1000)))
    svc.tick(t, estimate(boot_s, x, 0.0), boot_s)


def test_sonde_lines_over_udp_are_stored_at_their_arrival_with_the_pose_then(tmp_path):
    async def run():
        port = free_udp_port()
        svc, clocks = service(tmp_path, port)
        await svc.start()
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        advance(svc, clocks, 100.0, 0.0)
        clocks.autopilot.ms(100_050)  # a line arrives half way to the next estimate
        lines = [
            nmea("YXMTW,17.3,C"),
            nmea("YXXDR,P,7.82,,PH,G,8.91,M,DO")[:-2] + "00",  # a bad checksum
            "garbage, not nmea",
            "\x01\x02\xfe binary noise",
            nmea("YXXDR,P,7.82,,PH,G,8.91,M,DO"),
        ]
        for line in lines:
            tx.sendto(line.encode() + b"\r\n", ("127.0.0.1", port))
        await until(lambda: len(svc.latest.values()) == 3)
        advance(svc, clocks, 100.1, 0.2, t=10.0)  # the history now covers 100.05: written
        await until(lambda: svc.stored == 3)
        tx.close()
        (status,) = svc.status(100.1)
        await svc.close()
        return status

    status = asyncio.run(run())
    assert status["readings"] == 3 and not status["stale"] and not status["unhealthy"]
    assert status["dropped"] == {"checksum": 1, "garbage": 1, "not_text": 1}
    assert status["port"]["connected"] is True and status["port"]["url"].startswith("udp:")
    with WaterStore.open(tmp_path) as store:
        rows, _ = store.readings()
    got = {(r.quantity, r.value, r.unit, r.instrument, r.time) for r in rows}
    assert got == {
        ("temperature", 17.3, "degC", "sonde", 100.05),
        ("ph", 7.82, "pH", "sonde", 100.05),
        ("dissolved_oxygen", 8.91, "mg/L", "sonde", 100.05),
    }
    for r in rows:
        assert r.x == pytest.approx(0.1, abs=1e-3) and r.y == pytest.approx(0.0, abs=1e-3)
        assert r.cov_xx == pytest.approx(0.25) and r.cov_yy == pytest.approx(1.0)


def test_water_depth_healthy_readings_at_their_send_time_unhealthy_ones_counted(tmp_path):
    async def run():
        svc, clocks = service(tmp_path, depth={"min": 0, "max": 50})
        rover = Rover()
        advance(svc, clocks, 20.0, 0.0)
        svc.on_mavlink(rover.water_depth(20_100, 4.5, 18.5))
        svc.on_mavlink(rover.water_depth(20_200, 4.4, healthy=0))
        svc.on_mavlink(rover.water_depth(20_300, 77.0, 18.6))  # deeper than depth.max
        svc.on_mavlink(rover.water_depth(20_400, float("nan"), 18.7))
        status_then = svc.status(20.4)
        advance(svc, clocks, 20.5, 1.0, t=5.0)
        await svc.flush()
        await svc.close()
        return status_then

    status = asyncio.run(run())
    (echo,) = status
    assert echo["name"] == "echosounder" and echo["port"] is None
    assert echo["dropped"] == {"unhealthy": 1, "out_of_range": 1, "not_finite": 1}
    assert echo["healthy"] is True and echo["unhealthy"] is False  # the last message was healthy
    with WaterStore.open(tmp_path) as store:
        rows, _ = store.readings()
    got = sorted((r.time, r.quantity, r.value, r.instrument, round(r.x, 3)) for r in rows)
    assert got == [
        (20.1, "depth", pytest.approx(4.5), "echosounder.0", 0.2),
        (20.1, "temperature", pytest.approx(18.5), "echosounder.0", 0.2),
        (20.3, "temperature", pytest.approx(18.6), "echosounder.0", 0.6),
        (20.4, "temperature", pytest.approx(18.7), "echosounder.0", 0.8),
    ]


def test_a_reading_no_pose_covers_is_kept_unplaced_and_stats_cover_the_pump_time(tmp_path):
    async def run():
        svc, clocks = service(tmp_path)
        rover = Rover()
        clocks.autopilot.ms(5_000)
        svc.on_mavlink(rover.water_depth(5_000, 3.0, 15.0))  # no estimate yet (no fix)
        svc.tick(0.0, None, 5.0)
        assert svc.stored == 0  # waiting for a pose
        clocks.autopilot.ms(8_000)
        svc.tick(1.0, None, 8.0)  # still none after PLACE_WAIT_S: stored unplaced
        await until(lambda: svc.stored == 2)
        for k in range(10):
            svc.on_mavlink(rover.water_depth(9_000 + 100 * k, 3.0 + 0.1 * k, 15.0))
        stats = await svc.stats(9.2, 9.6)
        await svc.close()
        return stats

    stats = asyncio.run(run())
    assert stats["depth"]["n"] == 5 and stats["depth"]["unit"] == "m"
    assert stats["depth"]["mean"] == pytest.approx(3.4)
    assert (stats["depth"]["min"], stats["depth"]["max"]) == pytest.approx((3.2, 3.6))
    with WaterStore.open(tmp_path) as store:
        rows, _ = store.readings(until=5.0)
    assert [(r.quantity, r.x, r.lat, r.cov_xx) for r in rows] == [
        ("depth", None, None, None),
        ("temperature", None, None, None),
    ]


def test_a_batch_the_store_cannot_write_is_tried_again_with_the_next(tmp_path, monkeypatch):
    async def run():
        svc, clocks = service(tmp_path)
        rover, real = Rover(), svc.store.append
        failures = [OSError("disk full")]

        def append(batch):
            if failures:
                raise failures.pop()
            real(batch)

        monkeypatch.setattr(svc.store, "append", append)
        advance(svc, clocks, 1.0, 0.0)
        svc.on_mavlink(rover.water_depth(1_000, 2.0, 14.0))
        advance(svc, clocks, 1.1, 0.0, t=water_service.FLUSH_S)
        await until(lambda: svc.store_errors == 1 and svc._writing is None)
        svc.on_mavlink(rover.water_depth(1_100, 2.1, 14.0))
        advance(svc, clocks, 1.2, 0.0, t=2 * water_service.FLUSH_S)
        await until(lambda: svc.stored == 4)
        await svc.close()

    asyncio.run(run())
    with WaterStore.open(tmp_path) as store:
        assert store.count() == 4


class TcpRover(TcpAutopilot):
    """A TCP autopilot that sends the WATER_DEPTH messages given (as pymavlink packs them)
    once the link asked for message 11038, acknowledging every command and recording the
    message intervals asked for."""

    def __init__(self, messages: list[tuple[int, float, float, int]]) -> None:
        self.messages = messages  # (time_boot_ms, distance, temperature, healthy)
        self.intervals: dict[int, float] = {}
        self._sent = False
        super().__init__()

    def handle(self, msg, send) -> None:
        if msg.get_type() == "COMMAND_LONG":
            if msg.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
                self.intervals[int(msg.param1)] = msg.param2
            send(self.mav.command_ack_encode(msg.command, mavlink.MAV_RESULT_ACCEPTED))

    def tick(self, send) -> None:
        if 11038 in self.intervals and not self._sent:
            self._sent = True
            for ms, distance, temperature, healthy in self.messages:
                send(self.mav.water_depth_encode(ms, 0, healthy, 473977000, 85456000, 1.0,
                                                 0.0, 0.0, 0.5, distance, temperature))  # fmt: skip


def test_water_depth_through_the_daemons_mavlink_input_path(tmp_path):
    """The link asks for WATER_DEPTH (id 11038, 2 Hz); what Rover sends comes through the
    link's subscribers: healthy readings stored at their send time, unhealthy ones counted."""
    rover = TcpRover([(30_000, 4.2, 17.5, 1), (30_500, 50.0, 17.5, 0), (31_000, 4.3, 0.0, 1)])

    async def run():
        link = AutopilotLink(f"tcp:127.0.0.1:{rover.port}")
        svc, _ = service(tmp_path, clocks=link.clocks)  # as the daemon wires it
        link.subscribe(svc.on_mavlink)
        await link.start()
        try:
            await until(lambda: svc.depth.readings + svc.depth.drops.counts["unhealthy"] == 4, 20)
            await svc.flush()
            return svc.status(31.0), link.clock.now()
        finally:
            await link.close()
            await svc.close()

    try:
        (echo,), now = asyncio.run(run())
    finally:
        rover.close()
    assert rover.intervals[11038] == pytest.approx(1e6 / DEFAULT_RATES["WATER_DEPTH"])
    assert echo["readings"] == 3 and echo["dropped"] == {"unhealthy": 1}
    assert echo["no_temperature"] == 1 and echo["healthy"] is True
    with WaterStore.open(tmp_path) as store:
        rows, _ = store.readings()
    assert sorted((r.time, r.quantity, round(r.value, 3)) for r in rows) == [
        (30.0, "depth", 4.2), (30.0, "temperature", 17.5), (31.0, "depth", 4.3),
    ]  # fmt: skip
    assert now >= 31.0
