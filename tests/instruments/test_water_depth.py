"""WATER_DEPTH as Rover sends it, packed by pymavlink to MAVLink 2 bytes and parsed back.

Rover's fields: the send time in time_boot_ms, the sensor instance in id, healthy 0/1, the
AHRS position and attitude, the beam distance, the temperature (0 when the sensor has none).
"""

import math

from usvd.autopilot import mavlink
from usvd.clocks import SourceClock
from usvd.instruments.config import WaterDepthConfig
from usvd.instruments.water_depth import WaterDepth

LAT, LNG = int(47.3977 * 1e7), int(8.5456 * 1e7)


class Rover:
    """An autopilot (1, 1) sending WATER_DEPTH; every message goes through its bytes."""

    def __init__(self) -> None:
        self.tx = mavlink.MAVLink(None, 1, 1)
        self.rx = mavlink.MAVLink(None)

    def water_depth(
        self,
        boot_ms: int,
        distance: float,
        temperature: float = 0.0,
        *,
        healthy: int = 1,
        sensor: int = 0,
    ):
        msg = self.tx.water_depth_encode(
            boot_ms, sensor, healthy, LAT, LNG, 1.5, 0.02, -0.01, 1.2, distance, temperature
        )
        data = msg.pack(self.tx)
        (parsed,) = self.rx.parse_buffer(data)
        assert parsed.get_msgId() == mavlink.MAVLINK_MSG_ID_WATER_DEPTH == 11038
        return parsed


def test_healthy_messages_give_depth_and_temperature_at_the_send_time_on_the_mission_clock():
    rover, clock, depth = Rover(), SourceClock(), WaterDepth()
    readings = []
    for boot_ms, distance, temperature in [(10_000, 4.2, 18.5), (10_200, 4.3, 18.25)]:
        msg = rover.water_depth(boot_ms, distance, temperature)
        readings += depth.message(msg, clock.ms(msg.time_boot_ms))
    got = [
        (r.quantity, round(r.value, 3), r.unit, r.instrument, round(r.time, 6)) for r in readings
    ]
    assert got == [
        ("depth", 4.2, "m", "echosounder.0", 10.0),
        ("temperature", 18.5, "degC", "echosounder.0", 10.0),
        ("depth", 4.3, "m", "echosounder.0", 10.2),
        ("temperature", 18.25, "degC", "echosounder.0", 10.2),
    ]
    assert depth.health() == {
        "name": "echosounder",
        "readings": 4,
        "dropped": {},
        "no_temperature": 0,
        "healthy": True,
    }


def test_unhealthy_messages_are_counted_and_give_no_reading_at_all():
    rover, depth = Rover(), WaterDepth()
    assert depth.message(rover.water_depth(1000, 4.2, 18.5, healthy=0), 1.0) == []
    assert depth.message(rover.water_depth(1200, 0.0, 0.0, healthy=0), 1.2) == []
    assert [r.quantity for r in depth.message(rover.water_depth(1400, 4.1, 18.4), 1.4)] == [
        "depth",
        "temperature",
    ]
    assert depth.drops.as_dict() == {"unhealthy": 2}
    assert depth.readings == 2


def test_a_sensor_without_temperature_gives_depth_only_and_each_instance_is_its_own():
    rover, depth = Rover(), WaterDepth(WaterDepthConfig(name="sounder"))
    first = depth.message(rover.water_depth(1000, 6.0, 0.0, sensor=0), 1.0)
    second = depth.message(rover.water_depth(1100, 6.5, 0.0, sensor=1), 1.1)
    assert [(r.quantity, r.instrument) for r in first + second] == [
        ("depth", "sounder.0"),
        ("depth", "sounder.1"),
    ]
    assert depth.no_temperature == 2
    assert depth.drops.as_dict() == {}


def test_values_that_cannot_be_true_are_counted_by_reason():
    rover = Rover()
    depth = WaterDepth(WaterDepthConfig(depth={"min": 0, "max": 50}))
    cases = [
        (math.nan, 18.0, {"not_finite": 1}),
        (math.inf, math.nan, {"not_finite": 2}),
        (-1.0, 18.0, {"negative_depth": 1}),
        (80.0, 18.0, {"out_of_range": 1}),
        (5.0, 120.0, {"out_of_range": 1}),
    ]
    kept = []
    for distance, temperature, reasons in cases:
        before = dict(depth.drops.counts)
        kept += depth.message(rover.water_depth(1000, distance, temperature), 1.0)
        after = {k: v - before.get(k, 0) for k, v in depth.drops.counts.items()}
        assert {k: v for k, v in after.items() if v} == reasons, (distance, temperature)
    # what was true in those messages is kept: the temperatures beside bad depths, one depth
    assert [(r.quantity, r.value) for r in kept] == [
        ("temperature", 18.0),
        ("temperature", 18.0),
        ("temperature", 18.0),
        ("depth", 5.0),
    ]
