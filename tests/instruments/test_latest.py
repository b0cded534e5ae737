"""Latest values per instrument and quantity, and the status entry: stale, unhealthy, counts."""

from tests.instruments.test_nmea import nmea, sonde
from tests.instruments.test_water_depth import Rover
from usvd.instruments.latest import Latest
from usvd.instruments.water_depth import WaterDepth


def test_latest_value_per_quantity_and_a_late_older_reading_does_not_replace_it():
    inst, latest = sonde(), Latest()
    latest.add(inst.line(nmea("YXMTW,17.0,C"), 10.0))
    latest.add(inst.line(nmea("YXXDR,P,7.5,,PH"), 10.5))
    latest.add(inst.line(nmea("YXMTW,17.4,C"), 11.0))
    latest.add(inst.line(nmea("YXMTW,16.0,C"), 9.0))  # arrived late, measured earlier
    assert [(v["quantity"], v["value"], v["time"]) for v in latest.values()] == [
        ("ph", 7.5, 10.5),
        ("temperature", 17.4, 11.0),
    ]


def test_status_says_stale_after_stale_s_and_unhealthy_when_the_port_is_closed():
    inst, latest = sonde(), Latest()
    assert latest.status(inst, 0.0, 5.0)["stale"]  # nothing yet
    latest.add(inst.line(nmea("SDDPT,12.4,0.5"), 100.0))
    inst.line("garbage", 100.0)
    port = {"url": "udp:127.0.0.1:10110", "connected": True}
    fresh = latest.status(inst, 103.0, 5.0, port)
    assert (fresh["age_s"], fresh["stale"], fresh["unhealthy"]) == (3.0, False, False)
    assert fresh["dropped"] == {"garbage": 1} and fresh["readings"] == 1
    assert [v["value"] for v in fresh["latest"]] == [12.4]
    old = latest.status(inst, 106.0, 5.0, {**port, "connected": False})
    assert (old["stale"], old["unhealthy"]) == (True, True)


def test_water_depth_sensors_are_one_instrument_and_an_unhealthy_last_message_marks_it():
    rover, depth, latest = Rover(), WaterDepth(), Latest()
    latest.add(depth.message(rover.water_depth(1000, 4.0, 18.0, sensor=0), 1.0))
    latest.add(depth.message(rover.water_depth(1100, 4.5, 0.0, sensor=1), 1.1))
    status = latest.status(depth, 2.0, 5.0)
    assert [(v["instrument"], v["quantity"]) for v in status["latest"]] == [
        ("echosounder.0", "depth"),
        ("echosounder.0", "temperature"),
        ("echosounder.1", "depth"),
    ]
    assert (status["age_s"], status["unhealthy"]) == (0.9, False)
    depth.message(rover.water_depth(1200, 4.4, 18.0, healthy=0), 1.2)
    assert latest.status(depth, 2.0, 5.0)["unhealthy"]
