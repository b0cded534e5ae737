"""`[[instruments]]`: the NMEA 0183 instruments a boat carries, each on a serial port or UDP.

One entry per instrument (a sonde, a depth sounder):

    [[instruments]]
    name = "sonde"
    url = "udp:127.0.0.1:10110"          # or "serial:/dev/ttyUSB0:9600"
    [instruments.xdr]                    # XDR transducer name -> quantity, unit, physical range
    PH = { quantity = "ph", unit = "pH", min = 0, max = 14 }
    DO = { quantity = "dissolved_oxygen", unit = "mg/L", min = 0, max = 25 }

A UDP listener on an address other than loopback is refused unless `senders` names the
addresses allowed to send to it: a sonde's reading is taken as a fact about the water, and
anyone on the boat's network could otherwise send false data that looks like it.
"""

from __future__ import annotations

import ipaddress
import re
from dataclasses import dataclass
from typing import Annotated

from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    field_validator,
    model_validator,
)

# Standard NMEA 0183 talker ids of instruments that may report water data (and integrated
# systems that relay them); a sentence from any other talker is dropped unless `talkers` says.
STANDARD_TALKERS = (
    "SD",  # depth sounder
    "SS",  # scanning sounder
    "YX",  # transducer
    "YC",  # transducer, temperature
    "WI",  # weather instrument
    "II",  # integrated instrumentation
    "IN",  # integrated navigation
    "VW",  # velocity sensor, water
    "EC",  # electronic chart system
)

_NAME = re.compile(r"^[A-Za-z0-9_.\-]+$")  # one Zenoh key chunk, as vessel ids are
_SERIAL = re.compile(r"^serial:(/\S+|COM\d+):(\d+)$")  # a device path or a udev link
_UDP = re.compile(r"^udp:(\[[0-9A-Fa-f:]+\]|[^:\s\[\]]+):(\d{1,5})$")
Finite = Annotated[float, Field(allow_inf_nan=False)]


@dataclass(frozen=True)
class SerialUrl:
    """`serial:DEVICE:BAUD`."""

    device: str
    baud: int


@dataclass(frozen=True)
class UdpUrl:
    """`udp:HOST:PORT`: the address a listener binds."""

    host: str
    port: int

    @property
    def loopback(self) -> bool:
        return is_loopback_host(self.host)


def is_loopback_host(host: str) -> bool:
    """Whether a host is this machine only (127.0.0.0/8, ::1, localhost)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def parse_url(url: str) -> SerialUrl | UdpUrl:
    """An instrument's url as plain data; ValueError says what form was expected."""
    if m := _SERIAL.match(url):
        baud = int(m.group(2))
        if baud <= 0:
            raise ValueError(f"baud rate must be positive in {url!r}")
        return SerialUrl(m.group(1), baud)
    if m := _UDP.match(url):
        port = int(m.group(2))
        if not 0 < port < 65536:
            raise ValueError(f"port must be 1-65535 in {url!r}")
        return UdpUrl(m.group(1).strip("[]"), port)
    raise ValueError(f"expected serial:/PATH/TO/DEVICE:BAUD or udp:HOST:PORT, got {url!r}")


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Range(_Model):
    """The physically possible values of a quantity; a reading outside is dropped."""

    min: Finite
    max: Finite

    @model_validator(mode="after")
    def _ordered(self) -> Range:
        if self.min >= self.max:
            raise ValueError(f"min ({self.min:g}) must be below max ({self.max:g})")
        return self

    def __contains__(self, value: float) -> bool:
        return self.min <= value <= self.max


class XdrQuantity(Range):
    """What one XDR transducer name measures: the quantity, its unit, its physical range."""

    quantity: str = Field(pattern=_NAME.pattern, description="e.g. ph, dissolved_oxygen")
    unit: str = Field(min_length=1, description="e.g. pH, mg/L, uS/cm, NTU")
    nmea_unit: str | None = Field(
        None, description="the XDR units field expected (a different one is dropped); any if unset"
    )


DEFAULT_DEPTH = Range(min=0.0, max=1000.0)  # metres below the transducer
DEFAULT_TEMPERATURE = Range(min=-5.0, max=50.0)  # deg C, liquid water on a lake or sea


class InstrumentConfig(_Model):
    """One NMEA 0183 instrument (see the module docstring)."""

    name: str = Field(pattern=_NAME.pattern, description="the instrument's name in data/status")
    url: str = Field(description="serial:/PATH/TO/DEVICE:BAUD or udp:HOST:PORT")
    senders: list[str] = Field(
        default_factory=list,
        description="UDP: source addresses accepted (required off loopback; empty: any local)",
    )
    talkers: list[str] = Field(
        default_factory=list, description="talker ids accepted; empty: STANDARD_TALKERS"
    )
    require_checksum: bool = Field(True, description="drop sentences without a *hh checksum")
    max_line: int = Field(512, ge=82, le=4096, description="longest line read (bytes)")
    max_rate: float = Field(
        50.0, gt=0, allow_inf_nan=False, description="lines/s taken; more are counted, dropped"
    )
    reopen_min_s: float = Field(0.5, gt=0, allow_inf_nan=False, description="first reopen wait")
    reopen_max_s: float = Field(30.0, gt=0, allow_inf_nan=False, description="longest wait")
    stale_s: float = Field(5.0, gt=0, allow_inf_nan=False, description="no reading: stale")
    depth: Range = Field(DEFAULT_DEPTH, description="DPT/DBT depth range, metres")
    temperature: Range = Field(DEFAULT_TEMPERATURE, description="MTW range, deg C")
    xdr: dict[str, XdrQuantity] = Field(
        default_factory=dict, description="XDR transducer name -> quantity"
    )

    @field_validator("url")
    @classmethod
    def _url(cls, url: str) -> str:
        parse_url(url)
        return url

    @field_validator("senders")
    @classmethod
    def _senders(cls, senders: list[str]) -> list[str]:
        for s in senders:
            ipaddress.ip_address(s)  # ValueError names the bad address
        return senders

    @field_validator("talkers")
    @classmethod
    def _talkers(cls, talkers: list[str]) -> list[str]:
        bad = [t for t in talkers if not re.fullmatch(r"[A-Z0-9]{2}", t)]
        if bad:
            raise ValueError(f"talker ids are two capitals or digits, got {bad}")
        return talkers

    @model_validator(mode="after")
    def _checks(self) -> InstrumentConfig:
        where = parse_url(self.url)
        if isinstance(where, UdpUrl) and not where.loopback and not self.senders:
            raise ValueError(
                f"{self.url!r} listens off loopback: name the allowed sources in `senders` "
                "(anyone on the network could otherwise send false water data)"
            )
        if isinstance(where, SerialUrl) and self.senders:
            raise ValueError("`senders` is for UDP instruments only")
        if self.reopen_min_s > self.reopen_max_s:
            raise ValueError("reopen_min_s must not exceed reopen_max_s")
        return self

    @property
    def where(self) -> SerialUrl | UdpUrl:
        return parse_url(self.url)

    @property
    def accepted_talkers(self) -> frozenset[str]:
        return frozenset(self.talkers or STANDARD_TALKERS)


def check_unique(instruments: list[InstrumentConfig]) -> list[InstrumentConfig]:
    """The `[[instruments]]` list, refused if two share a name or a url."""
    for key in ("name", "url"):
        values = [getattr(i, key) for i in instruments]
        dup = sorted({v for v in values if values.count(v) > 1})
        if dup:
            raise ValueError(f"instruments share a {key}: {', '.join(dup)}")
    return instruments


# `instruments: InstrumentList = Field(default_factory=list)` in the root config: the
# `[[instruments]]` array of tables, each validated, none sharing a name or url with another.
InstrumentList = Annotated[list[InstrumentConfig], AfterValidator(check_unique)]


class WaterDepthConfig(_Model):
    """The autopilot's WATER_DEPTH (a boat's downward rangefinder): its name, ranges, staleness."""

    name: str = Field(
        "echosounder", pattern=_NAME.pattern, description="readings are NAME.ID (sensor id)"
    )
    stale_s: float = Field(5.0, gt=0, allow_inf_nan=False, description="no reading: stale")
    depth: Range = Field(DEFAULT_DEPTH, description="distance range, metres")
    temperature: Range = Field(DEFAULT_TEMPERATURE, description="temperature range, deg C")
