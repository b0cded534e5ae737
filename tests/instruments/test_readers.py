"""Instrument readers: lines from a real UDP socket on loopback and a real pty serial port.

The serial port is a pseudo-terminal pair; pyserial opens the slave through a symlink, as
udev's /dev/serial/by-id names a USB adapter, so the port can go away (the master closed, the
link removed) and come back (a new pair behind the same name) as a pulled adapter does.
"""

import asyncio
import os
import socket
import time

import pytest

from tests.instruments.test_nmea import RECORDED, XDR, nmea
from usvd.instruments.config import InstrumentConfig
from usvd.instruments.nmea import NmeaInstrument
from usvd.instruments.readers import LineSplitter, SerialReader, UdpReader, open_reader
from usvd.instruments.readings import Drops

DPT, MTW = nmea("SDDPT,12.4,0.5"), nmea("YXMTW,17.3,C")


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


async def until(condition, timeout: float = 5.0) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, "timed out"
        await asyncio.sleep(0.01)


class Collected:
    """An NMEA instrument fed by a reader, keeping its readings and the arrival times."""

    def __init__(self, config: InstrumentConfig) -> None:
        self.instrument = NmeaInstrument(config)
        self.readings = []
        self.arrivals = []
        self.reader = open_reader(config, self.line, self.instrument.drops)

    def line(self, line: bytes, arrival: float) -> None:
        self.arrivals.append(arrival)
        self.readings += self.instrument.line(line, arrival)

    def quantities(self) -> list[tuple[str, float]]:
        return [(r.quantity, r.value) for r in self.readings]


def test_line_splitter_joins_chunks_and_cuts_long_lines_to_one_byte_over():
    split = LineSplitter(max_line=10)
    assert split.feed(b"$AB") == []
    assert split.feed(b"C\r\n$DEF\n0123456789ABCDEF") == [b"$ABC", b"$DEF"]
    assert split.feed(b"GHIJ" * 1000 + b"\nxy") == [b"0123456789A"]
    assert split.flush() == [b"xy"]
    assert split.flush() == []


def udp_config(port: int, **kw) -> InstrumentConfig:
    return InstrumentConfig(name="sonde", url=f"udp:127.0.0.1:{port}", xdr=XDR, **kw)


def test_udp_datagrams_on_loopback_are_read_line_by_line_with_bad_ones_counted():
    port = free_udp_port()

    async def scenario():
        got = Collected(udp_config(port))
        await got.reader.start()
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
            before = time.monotonic()
            tx.sendto(b"", ("127.0.0.1", port))  # an empty datagram is nothing
            tx.sendto(f"{DPT}\r\n".encode(), ("127.0.0.1", port))
            tx.sendto(f"{MTW}\r\n{nmea('YXXDR,P,7.5,,PH')}\r\n".encode(), ("127.0.0.1", port))
            tx.sendto(nmea("YXXDR," + ",".join(["P,7.0,,PH"] * 1000)).encode(), ("127.0.0.1", port))
            tx.sendto(os.urandom(300).replace(b"\n", b"") + b"\x00", ("127.0.0.1", port))
            tx.sendto(DPT[:-1].encode() + b"0\r\n", ("127.0.0.1", port))  # a bad checksum
            await until(lambda: sum(got.instrument.drops.counts.values()) >= 3)
        assert got.quantities() == [("depth", 12.4), ("temperature", 17.3), ("ph", 7.5)]
        assert all(before <= t <= time.monotonic() for t in got.arrivals)
        assert got.instrument.drops.as_dict() == {"too_long": 1, "not_text": 1, "checksum": 1}
        assert got.reader.health()["connected"]
        await got.reader.close()

    asyncio.run(scenario())


@pytest.mark.parametrize(
    ("host", "named", "refused", "heard"),
    [
        # off loopback: only the named 127.0.0.2 is heard, 127.0.0.1 is not
        ("0.0.0.0", "127.0.0.2", (socket.AF_INET, "127.0.0.1"), (socket.AF_INET, "127.0.0.2")),
        # dual stack: a named IPv4 sender arrives as ::ffff:127.0.0.1 and is still known
        ("[::]", "127.0.0.1", (socket.AF_INET6, "::1"), (socket.AF_INET, "127.0.0.1")),
    ],
)
def test_udp_off_loopback_hears_only_the_named_senders(host, named, refused, heard):
    port = free_udp_port()
    config = InstrumentConfig(name="sonde", url=f"udp:{host}:{port}", senders=[named])

    async def scenario():
        got = Collected(config)
        await got.reader.start()
        for family, source in (refused, heard):
            with socket.socket(family, socket.SOCK_DGRAM) as tx:
                tx.bind((source, 0))
                tx.sendto(f"{MTW}\r\n".encode(), (source, port))
        await until(lambda: got.readings and got.instrument.drops.counts)
        assert got.quantities() == [("temperature", 17.3)]
        assert got.instrument.drops.as_dict() == {"unknown_sender": 1}
        await got.reader.close()

    asyncio.run(scenario())


def test_a_sonde_sending_faster_than_max_rate_is_counted_too_fast():
    port = free_udp_port()

    async def scenario():
        got = Collected(udp_config(port, max_rate=5))
        await got.reader.start()
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
            for _ in range(200):
                tx.sendto(f"{DPT}\r\n".encode(), ("127.0.0.1", port))
        counts = got.instrument.drops.counts
        await until(lambda: len(got.readings) + counts["too_fast"] >= 200)
        assert 5 <= len(got.readings) < 20  # a second's burst, and what refilled meanwhile
        assert counts["too_fast"] == 200 - len(got.readings)
        await got.reader.close()

    asyncio.run(scenario())


def test_udp_port_in_use_is_bound_again_with_back_off_once_free():
    port = free_udp_port()
    blocker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    blocker.bind(("127.0.0.1", port))

    async def scenario():
        got = Collected(udp_config(port, reopen_min_s=0.05, reopen_max_s=0.2))
        await got.reader.start()
        health = got.reader.health()
        assert not health["connected"] and health["losses"] == 1
        assert "in use" in health["last_error"]
        await asyncio.sleep(0.3)
        assert got.reader.health()["losses"] >= 2  # tried again, still taken
        blocker.close()
        await until(lambda: got.reader.health()["connected"])
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
            tx.sendto(f"{DPT}\r\n".encode(), ("127.0.0.1", port))
        await until(lambda: got.readings)
        assert got.quantities() == [("depth", 12.4)]
        await got.reader.close()

    asyncio.run(scenario())


class Pty:
    """A pseudo-terminal whose slave is reachable at `link` (a udev-like name)."""

    def __init__(self, link: str) -> None:
        self.link = link
        self.master, slave = os.openpty()
        os.symlink(os.ttyname(slave), link)
        os.close(slave)

    def write(self, data: bytes) -> None:
        os.write(self.master, data)

    def pull(self) -> None:
        """The adapter pulled: the device gone, its name too."""
        os.close(self.master)
        os.unlink(self.link)


@pytest.mark.timeout(30)
def test_serial_lines_from_a_pty_and_the_port_reopened_after_it_went_away(tmp_path):
    link = str(tmp_path / "ttyUSB0")
    config = InstrumentConfig(
        name="sounder", url=f"serial:{link}:9600", reopen_min_s=0.05, reopen_max_s=0.2
    )

    async def scenario():
        pty = Pty(link)
        got = Collected(config)
        assert isinstance(got.reader, SerialReader)
        await got.reader.start()
        await until(lambda: got.reader.health()["connected"])
        pty.write(f"{DPT}\r\n{MTW[:9]}".encode())  # a line and a half
        pty.write(f"{MTW[9:]}\r\n\x00\xff\xfe\r\n".encode())
        await until(lambda: len(got.readings) == 2 and got.instrument.drops.counts)
        assert got.quantities() == [("depth", 12.4), ("temperature", 17.3)]
        assert got.instrument.drops.as_dict() == {"not_text": 1}

        pty.pull()
        await until(lambda: not got.reader.health()["connected"])
        await asyncio.sleep(0.5)  # reopening fails while the name is missing, with back-off
        lost = got.reader.health()
        assert lost["losses"] >= 2 and lost["opens"] == 1

        pty = Pty(link)  # plugged in again
        await until(lambda: got.reader.health()["connected"])
        pty.write(f"{nmea('SDDPT,3.5,0')}\r\n".encode())
        await until(lambda: len(got.readings) == 3)
        assert got.quantities()[-1] == ("depth", 3.5)
        assert got.reader.health()["opens"] == 2
        await got.reader.close()
        assert not got.reader.health()["connected"]
        os.close(pty.master)

    asyncio.run(scenario())


def recording() -> bytes:
    """A capture of a sonde on a bad cable: the recorded sentences, each followed by damage."""
    damaged = [b"\x00\x13\xff", b"$SDDPT,1", b"$YXMTW,17.3,C*00", b"x" * 5000]
    out = b""
    for i in range(40):
        out += RECORDED[i % len(RECORDED)].encode() + b"\r\n"
        out += damaged[i % len(damaged)] + b"\r\n"
    return out


def test_a_recording_sent_over_serial_in_odd_chunks_reads_as_its_lines_read_one_by_one(tmp_path):
    link = str(tmp_path / "ttyUSB0")
    config = InstrumentConfig(name="sonde", url=f"serial:{link}:115200", xdr=XDR, max_rate=1000)
    direct = NmeaInstrument(config)
    expected = [
        (r.quantity, r.value)
        for line in recording().split(b"\r\n")
        if line
        for r in direct.line(line, 0.0)
    ]

    async def scenario():
        pty = Pty(link)
        got = Collected(config)
        await got.reader.start()
        await until(lambda: got.reader.health()["connected"])
        data, i = recording(), 0
        for size in [1, 7, 83, 500, 3, 4096] * 100:  # as a UART and its driver cut it
            pty.write(data[i : i + size])
            i += size
            if i >= len(data):
                break
            await asyncio.sleep(0)
        await until(lambda: len(got.arrivals) == len(data.split(b"\r\n")) - 1)
        assert got.quantities() == expected
        assert got.instrument.drops.as_dict() == direct.drops.as_dict()
        await got.reader.close()
        os.close(pty.master)

    asyncio.run(scenario())
    assert direct.drops.as_dict() == {
        "not_text": 10,
        "no_checksum": 10,
        "checksum": 10,
        "too_long": 10,
    }
    assert len(expected) == 10 * 7


def test_a_second_reader_of_the_same_port_is_refused_while_the_first_reads(tmp_path):
    link = str(tmp_path / "ttyUSB0")
    config = InstrumentConfig(name="sounder", url=f"serial:{link}:9600", reopen_min_s=0.05)

    async def scenario():
        pty = Pty(link)
        first, second = Collected(config), Collected(config)
        await first.reader.start()
        await until(lambda: first.reader.health()["connected"])
        await second.reader.start()
        await until(lambda: second.reader.health()["losses"] >= 1)
        assert "lock" in second.reader.health()["last_error"]
        pty.write(f"{DPT}\r\n".encode())
        await until(lambda: first.readings)
        assert first.quantities() == [("depth", 12.4)] and not second.readings
        for reader in (first.reader, second.reader):
            await reader.close()
        os.close(pty.master)

    asyncio.run(scenario())


def test_the_serial_thread_never_blocks_the_loop_while_the_port_is_missing(tmp_path):
    config = InstrumentConfig(name="sounder", url=f"serial:{tmp_path}/none:9600")

    async def scenario():
        reader = SerialReader(config, lambda line, t: None, Drops("sounder"))
        await reader.start()
        ticks = []
        for _ in range(20):  # the loop keeps its 10 ms beat while the thread fails to open
            ticks.append(time.monotonic())
            await asyncio.sleep(0.01)
        assert max(b - a for a, b in zip(ticks, ticks[1:], strict=False)) < 0.1
        assert reader.health()["losses"] >= 1 and not reader.health()["connected"]
        await reader.close()

    asyncio.run(scenario())


def test_udp_reader_is_what_a_udp_url_opens():
    assert isinstance(open_reader(udp_config(10110), print, Drops("x")), UdpReader)
