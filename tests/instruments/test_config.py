"""`[[instruments]]`: urls, the loopback rule for UDP listeners, XDR mappings, ranges, names."""

import sys

import pytest
from pydantic import BaseModel, ValidationError

from usvd.instruments.config import (
    STANDARD_TALKERS,
    InstrumentConfig,
    InstrumentList,
    SerialUrl,
    UdpUrl,
    WaterDepthConfig,
    parse_url,
)

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

TOML = """
[[instruments]]
name = "sonde"
url = "udp:127.0.0.1:10110"
[instruments.xdr]
PH = { quantity = "ph", unit = "pH", min = 0, max = 14 }
DO = { quantity = "dissolved_oxygen", unit = "mg/L", min = 0, max = 25 }
COND = { quantity = "conductivity", unit = "uS/cm", min = 0, max = 100000 }
TURB = { quantity = "turbidity", unit = "NTU", min = 0, max = 4000, nmea_unit = "N" }

[[instruments]]
name = "sounder"
url = "serial:/dev/ttyUSB0:4800"
depth = { min = 0, max = 120 }
"""


class Root(BaseModel):
    """How the daemon's config will hold the list."""

    instruments: InstrumentList = []


def test_the_documented_form_reads_into_instruments():
    sonde, sounder = Root.model_validate(tomllib.loads(TOML)).instruments
    assert sonde.where == UdpUrl("127.0.0.1", 10110) and sonde.where.loopback
    assert sonde.xdr["TURB"].quantity == "turbidity" and sonde.xdr["TURB"].nmea_unit == "N"
    assert (sonde.xdr["PH"].min, sonde.xdr["PH"].max) == (0, 14)
    assert sounder.where == SerialUrl("/dev/ttyUSB0", 4800)
    assert (sounder.depth.min, sounder.depth.max) == (0, 120)
    assert sounder.accepted_talkers == frozenset(STANDARD_TALKERS)


@pytest.mark.parametrize(
    ("url", "parsed"),
    [
        ("serial:/dev/ttyUSB0:9600", SerialUrl("/dev/ttyUSB0", 9600)),
        (
            "serial:/dev/serial/by-id/usb-FTDI_FT232R-if00:115200",
            SerialUrl("/dev/serial/by-id/usb-FTDI_FT232R-if00", 115200),
        ),
        ("udp:0.0.0.0:10110", UdpUrl("0.0.0.0", 10110)),
        ("udp:[::1]:10110", UdpUrl("::1", 10110)),
        ("udp:localhost:2000", UdpUrl("localhost", 2000)),
    ],
)
def test_urls(url, parsed):
    assert parse_url(url) == parsed


@pytest.mark.parametrize(
    "url",
    [
        "tcp:127.0.0.1:10110",
        "udp:127.0.0.1",
        "udp:127.0.0.1:70000",
        "serial:/dev/ttyS0",
        "serial:/dev/ttyS0:0",
        "/dev/ttyUSB0",
        "udp:127.0.0.1:0",
    ],
)
def test_bad_urls_are_config_errors(url):
    with pytest.raises(ValidationError, match="url"):
        InstrumentConfig(name="x", url=url)


def test_a_udp_listener_off_loopback_needs_its_senders_named():
    for url in ("udp:0.0.0.0:10110", "udp:192.168.2.2:10110", "udp:[::]:10110"):
        with pytest.raises(ValidationError, match="senders"):
            InstrumentConfig(name="sonde", url=url)
    named = InstrumentConfig(name="sonde", url="udp:0.0.0.0:10110", senders=["192.168.2.10"])
    assert not named.where.loopback and named.senders == ["192.168.2.10"]
    with pytest.raises(ValidationError, match="senders"):
        InstrumentConfig(name="s", url="udp:0.0.0.0:10110", senders=["bridge.local"])
    with pytest.raises(ValidationError, match="UDP"):
        InstrumentConfig(name="s", url="serial:/dev/ttyUSB0:9600", senders=["192.168.2.10"])


@pytest.mark.parametrize(
    "bad",
    [
        {"name": "a/b"},
        {"talkers": ["sd"]},
        {"max_line": 10_000},
        {"max_rate": float("nan")},
        {"reopen_min_s": 10, "reopen_max_s": 1},
        {"depth": {"min": 5, "max": 5}},
        {"temperature": {"min": 0, "max": float("inf")}},
        {"xdr": {"PH": {"quantity": "ph", "min": 0, "max": 14}}},  # no unit
        {"xdr": {"PH": {"quantity": "ph", "unit": "pH", "min": 14, "max": 0}}},
        {"baud": 9600},  # unknown key
    ],
)
def test_bad_values_are_config_errors(bad):
    with pytest.raises(ValidationError):
        InstrumentConfig(**{"name": "sonde", "url": "udp:127.0.0.1:10110", **bad})


def test_two_instruments_may_not_share_a_name_or_a_url():
    one = {"name": "sonde", "url": "udp:127.0.0.1:10110"}
    with pytest.raises(ValidationError, match="share a name: sonde"):
        Root(instruments=[one, {**one, "url": "udp:127.0.0.1:10111"}])
    with pytest.raises(ValidationError, match="share a url"):
        Root(instruments=[one, {**one, "name": "other"}])


def test_water_depth_defaults():
    config = WaterDepthConfig()
    assert config.name == "echosounder" and 0.0 in config.depth and -1.0 not in config.depth
