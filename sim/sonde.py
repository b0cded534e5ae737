"""A simulated multi-parameter sonde: NMEA 0183 over UDP, as a sonde behind a serial-to-UDP
bridge sends it (`usvd sim --nmea udp:HOST:PORT`).

Every 1/`rate_hz` simulated seconds (1.5 Hz: a sonde's 1-2 Hz) it measures the lake
(`sim.water.LakeFields`) where the boat truly is and sends three sentences, one datagram
each, rendered with their checksums by pynmea2: `$YXMTW` (water temperature), `$SDDPT` (depth)
and `$YXXDR` (pH, dissolved oxygen, conductivity: generic transducers named PH, DO, COND,
mapped by the daemon's `[instruments.xdr]`, see `SONDE_XDR`). Like a real port it is not clean:
about one sentence in 25 has a wrong checksum and one round in 40 is followed by a line of
garbage. Values carry each instrument's noise (`sim.water.QUANTITIES`).
"""

from __future__ import annotations

import socket

import numpy as np
import pynmea2

from sim.water import LakeFields
from usvd.instruments.config import InstrumentConfig, UdpUrl, parse_url

RATE_HZ = 1.5
BAD_CHECKSUM_CHANCE = 1 / 25
GARBAGE_CHANCE = 1 / 40
# what the daemon's config maps the sonde's XDR names to (`[instruments.xdr]`)
SONDE_XDR = {
    "PH": {"quantity": "ph", "unit": "pH", "min": 0, "max": 14},
    "DO": {"quantity": "dissolved_oxygen", "unit": "mg/L", "min": 0, "max": 25},
    "COND": {"quantity": "conductivity", "unit": "uS/cm", "min": 0, "max": 100000},
}


def free_udp_url() -> str:
    """`udp:127.0.0.1:PORT` on a port free now: where a daemon's sonde listener can bind."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return f"udp:127.0.0.1:{s.getsockname()[1]}"


def sonde_instrument(url: str, speedup: float = 1.0, name: str = "sonde") -> dict:
    """The daemon's `[[instruments]]` entry for a sonde listening at `url` (`udp:HOST:PORT`),
    its `max_rate` (lines/s of wall time) scaled with the simulator's speed-up as its time is."""
    max_rate = InstrumentConfig.model_fields["max_rate"].default * speedup
    return {"name": name, "url": url, "xdr": SONDE_XDR, "max_rate": max_rate}


class Sonde:
    """Sends the lake's water, measured at the boat, to `url` (`udp:HOST:PORT`)."""

    def __init__(self, url: str, fields: LakeFields, seed: int = 0, rate_hz: float = RATE_HZ):
        where = parse_url(url)
        if not isinstance(where, UdpUrl):
            raise ValueError(f"the simulated sonde sends over UDP only, got {url!r}")
        self.to = (where.host, where.port)
        self.fields = fields
        self.period = 1.0 / rate_hz
        self._rng = np.random.default_rng(seed + 4242)
        self._sock = socket.socket(
            socket.AF_INET6 if ":" in where.host else socket.AF_INET, socket.SOCK_DGRAM
        )
        self._sock.setblocking(False)
        self._next = 0.0
        self.sent = 0  # sentences sent (bad ones included)
        self.bad = 0  # with a wrong checksum
        self.garbage = 0  # lines of garbage

    def _measured(self, quantity: str, x: float, y: float) -> float:
        value = self.fields.at(quantity, x, y)
        return value + self._rng.normal(0.0, self.fields.noise(quantity, value))

    def sentences(self, x: float, y: float) -> list[str]:
        """The three sentences for the water at (x, y), with correct checksums."""
        m = {q: self._measured(q, x, y) for q in ("temperature", "depth", "ph",
                                                   "dissolved_oxygen", "conductivity")}  # fmt: skip
        return [
            str(pynmea2.MTW("YX", "MTW", (f"{m['temperature']:.2f}", "C"))),
            str(pynmea2.DPT("SD", "DPT", (f"{max(m['depth'], 0.0):.2f}", "0.0"))),
            str(pynmea2.XDR("YX", "XDR", (
                "G", f"{m['ph']:.3f}", "", "PH",
                "G", f"{m['dissolved_oxygen']:.3f}", "", "DO",
                "G", f"{m['conductivity']:.1f}", "", "COND",
            ))),
        ]  # fmt: skip

    def step(self, t: float, x: float, y: float) -> None:
        """Send a round when one is due at simulated time `t` (the boat at (x, y))."""
        if t + 1e-9 < self._next:
            return
        self._next = max(self._next + self.period, t)
        lines = self.sentences(x, y)
        for k, line in enumerate(lines):
            if self._rng.random() < BAD_CHECKSUM_CHANCE:
                good = int(line[-2:], 16)
                lines[k] = f"{line[:-2]}{(good + 1 + int(self._rng.integers(254))) % 256:02X}"
                self.bad += 1
        if self._rng.random() < GARBAGE_CHANCE:
            n = int(self._rng.integers(5, 60))
            lines.append(self._rng.integers(0, 256, n, dtype=np.uint8).tobytes().hex()[:n])
            self.garbage += 1
        for line in lines:
            self._send(line.encode() + b"\r\n")

    def _send(self, data: bytes) -> None:
        try:
            self._sock.sendto(data, self.to)
            self.sent += 1
        except OSError:  # nobody listening yet (ICMP refused), a full buffer: as UDP is
            pass

    def close(self) -> None:
        self._sock.close()
