"""Lines from an instrument's serial or UDP port, handed to the asyncio loop, never blocking it.

- UDP (`udp:HOST:PORT`): an asyncio datagram endpoint; each datagram is one or more lines.
  Off loopback only the `senders` named are heard (the config refuses a listener off loopback
  without them): a sonde's numbers are taken as facts about the water, and a datagram anyone
  on the network can send would be false data that looks true. A socket that fails is bound
  again with back-off.
- Serial (`serial:DEVICE:BAUD`): a reader thread with pyserial (reads with a timeout, so it
  can stop), handing batches of lines to the loop with `call_soon_threadsafe`; a port that
  disappears (a USB adapter pulled, an error) is closed and opened again with back-off
  (`reopen_min_s` doubling to `reopen_max_s`, reset once the port gives data).

Both cut a line longer than `max_line` to `max_line + 1` bytes (the parser then counts it
`too_long`, and memory stays bounded), and take at most `max_rate` lines/s on average (a
burst of one second's worth): the rest is counted `too_fast` in the instrument's `Drops`, so
a sonde that sends faster than the loop costs the loop almost nothing. A serial batch the
loop has not taken yet grows to one second's worth at most; beyond that lines are counted
`overflow`. The callback gets each line and its arrival time (`time.monotonic()`).
"""

from __future__ import annotations

import asyncio
import contextlib
import ipaddress
import logging
import math
import random
import threading
import time
from collections.abc import Callable

import serial

from usvd.instruments.config import InstrumentConfig, SerialUrl, UdpUrl
from usvd.instruments.readings import Drops

log = logging.getLogger(__name__)

OnLine = Callable[[bytes, float], None]  # a line (no line end) and its time.monotonic() arrival


class LineSplitter:
    """Bytes into lines ending in LF (CR LF, CR stripped); a long line cut to `max_line + 1`."""

    def __init__(self, max_line: int) -> None:
        self.max_line = max_line
        self._part = bytearray()
        self._cut = False  # the current line is already longer than max_line

    def feed(self, chunk: bytes) -> list[bytes]:
        lines = []
        *complete, rest = chunk.split(b"\n")
        for piece in complete:
            self._add(piece)
            lines.append(bytes(self._part).rstrip(b"\r"))
            self._part.clear()
            self._cut = False
        self._add(rest)
        return lines

    def flush(self) -> list[bytes]:
        """The unfinished line as a line (a datagram's last), if any."""
        return self.feed(b"\n") if self._part else []

    def _add(self, piece: bytes) -> None:
        if not self._cut:
            self._part += piece[: self.max_line + 1 - len(self._part)]
            self._cut = len(self._part) > self.max_line


class _Sink:
    """Lines onto the callback on the loop, at most `max_rate` a second (token bucket).

    Over the rate, each line is taken with the chance max_rate / the rate lines come in (over
    about a second): the first line after each refill would otherwise always be the one
    taken, and a sonde that repeats a cycle of sentences could lose one quantity entirely.
    """

    def __init__(self, config: InstrumentConfig, on_line: OnLine, drops: Drops) -> None:
        self.on_line = on_line
        self.drops = drops
        self.rate = config.max_rate
        self._tokens = config.max_rate
        self._incoming = 0.0  # lines in the last second or so (exponentially weighted)
        self._last = time.monotonic()
        self._chance = random.Random(config.name).random

    def deliver(self, lines: list[bytes], arrival: float) -> None:
        if not lines:  # an empty datagram
            return
        now = time.monotonic()
        dt, self._last = now - self._last, now
        self._tokens = min(self.rate, self._tokens + dt * self.rate)
        self._incoming = self._incoming * math.exp(-dt) + len(lines)
        share = self.rate / self._incoming
        for line in lines:
            if self._tokens < 1 or (share < 1 and self._chance() >= share):
                self.drops.drop("too_fast", f"more than {self.rate:g} lines/s")
                continue
            self._tokens -= 1
            try:
                self.on_line(line, arrival)
            except Exception:  # a consumer's bug must not stop the reader
                log.exception("%s: line handler failed", self.drops.instrument)


class _Backoff:
    def __init__(self, config: InstrumentConfig) -> None:
        self.first, self.longest = config.reopen_min_s, config.reopen_max_s
        self.next = self.first

    def wait(self) -> float:
        delay, self.next = self.next, min(self.next * 2, self.longest)
        return delay

    def reset(self) -> None:
        self.next = self.first


class _PortState:
    """What status shows of a port: open or not, opens, losses, the last error."""

    def __init__(self, url: str) -> None:
        self.url = url
        self.connected = False
        self.opens = 0
        self.losses = 0
        self.last_error = ""

    def lost(self, name: str, error: BaseException) -> None:
        if self.connected or not self.last_error:
            log.warning("%s: %s lost: %s", name, self.url, error)
        self.connected = False
        self.losses += 1
        self.last_error = str(error)

    def health(self) -> dict:
        return {
            "url": self.url,
            "connected": self.connected,
            "opens": self.opens,
            "losses": self.losses,
            "last_error": self.last_error,
        }


class _Reader:
    """What both readers have: the config, the port's state, the sink and the back-off."""

    def __init__(self, config: InstrumentConfig, on_line: OnLine, drops: Drops) -> None:
        self.config = config
        self.state = _PortState(config.url)
        self._sink = _Sink(config, on_line, drops)
        self._backoff = _Backoff(config)

    def health(self) -> dict:
        return self.state.health()


class UdpReader(_Reader, asyncio.DatagramProtocol):
    """An instrument's lines from UDP datagrams (see the module docstring)."""

    def __init__(self, config: InstrumentConfig, on_line: OnLine, drops: Drops) -> None:
        super().__init__(config, on_line, drops)
        assert isinstance(config.where, UdpUrl)
        self.where = config.where
        self.senders = frozenset(ipaddress.ip_address(a) for a in config.senders)
        self._transport: asyncio.DatagramTransport | None = None
        self._retry: asyncio.TimerHandle | None = None
        self._task: asyncio.Task | None = None
        self._closing = False

    async def start(self) -> None:
        """Bind (or schedule binding again, with back-off, if the port cannot be had now)."""
        self._retry = None
        loop = asyncio.get_running_loop()
        try:
            await loop.create_datagram_endpoint(
                lambda: self, local_addr=(self.where.host, self.where.port)
            )
        except OSError as e:
            self.state.lost(self.config.name, e)
            self._again()

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self._transport = transport  # type: ignore[assignment]
        self.state.connected = True
        self.state.opens += 1
        self._backoff.reset()

    def datagram_received(self, data: bytes, addr: tuple) -> None:
        arrival = time.monotonic()
        if self.senders and _address(addr[0]) not in self.senders:
            self._sink.drops.drop("unknown_sender", f"from {addr[0]}")
            return
        split = LineSplitter(self.config.max_line)
        self._sink.deliver(split.feed(data) + split.flush(), arrival)

    def error_received(self, exc: Exception) -> None:
        log.warning("%s: %s: %s", self.config.name, self.config.url, exc)

    def connection_lost(self, exc: Exception | None) -> None:
        self._transport = None
        if not self._closing:
            self.state.lost(self.config.name, exc or ConnectionError("socket closed"))
            self._again()

    def _again(self) -> None:
        if self._closing:
            return
        self._retry = asyncio.get_running_loop().call_later(self._backoff.wait(), self._rebind)

    def _rebind(self) -> None:
        self._task = asyncio.get_running_loop().create_task(self.start())  # kept: not collected

    async def close(self) -> None:
        self._closing = True
        for pending in (self._retry, self._task):
            if pending is not None:
                pending.cancel()
        if self._transport is not None:
            self._transport.close()
        self.state.connected = False


class SerialReader(_Reader):
    """An instrument's lines from a serial port, read in a thread (see the module docstring)."""

    READ_TIMEOUT_S = 0.2  # how long one read waits, so the thread sees `close()` soon

    def __init__(self, config: InstrumentConfig, on_line: OnLine, drops: Drops) -> None:
        super().__init__(config, on_line, drops)
        assert isinstance(config.where, SerialUrl)
        self.where = config.where
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._pending: list[tuple[bytes, float]] = []
        self._overflow = 0
        self._scheduled = False
        self._thread: threading.Thread | None = None
        self._loop: asyncio.AbstractEventLoop | None = None

    async def start(self) -> None:
        self._loop = asyncio.get_running_loop()
        self._thread = threading.Thread(
            target=self._run, name=f"serial-{self.config.name}", daemon=True
        )
        self._thread.start()

    async def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            await asyncio.get_running_loop().run_in_executor(None, self._thread.join)

    # the reader thread
    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                # exclusive: a second reader on the same port would take half of every line
                port = serial.Serial(
                    self.where.device, self.where.baud, timeout=self.READ_TIMEOUT_S, exclusive=True
                )
            except (serial.SerialException, OSError, ValueError) as e:
                self.state.lost(self.config.name, e)
                self._stop.wait(self._backoff.wait())
                continue
            self.state.connected = True
            self.state.opens += 1
            split = LineSplitter(self.config.max_line)
            try:
                while not self._stop.is_set():
                    chunk = port.read(max(1, port.in_waiting))
                    if chunk:  # data, not just an open that fails at once, resets the back-off
                        self._backoff.reset()
                        self._hand(split.feed(chunk), time.monotonic())
            except (serial.SerialException, OSError) as e:
                self.state.lost(self.config.name, e)
            finally:
                with contextlib.suppress(serial.SerialException, OSError):
                    port.close()
            if not self._stop.is_set():
                self._stop.wait(self._backoff.wait())
        self.state.connected = False

    def _hand(self, lines: list[bytes], arrival: float) -> None:
        if not lines:
            return
        with self._lock:
            room = max(0, int(self.config.max_rate) + 1 - len(self._pending))
            self._pending.extend((line, arrival) for line in lines[:room])
            self._overflow += max(0, len(lines) - room)
            if self._scheduled:
                return
            self._scheduled = True
        with contextlib.suppress(RuntimeError):  # the loop has closed: nobody to hand to
            self._loop.call_soon_threadsafe(self._drain)

    # on the loop
    def _drain(self) -> None:
        with self._lock:
            pending, self._pending = self._pending, []
            overflow, self._overflow = self._overflow, 0
            self._scheduled = False
        if overflow:
            self._sink.drops.drop("overflow", "the loop did not take the lines in time", overflow)
        for line, arrival in pending:
            self._sink.deliver([line], arrival)


def _address(host: str) -> ipaddress.IPv4Address | ipaddress.IPv6Address:
    """A datagram's source address; an IPv4 sender seen by a dual-stack socket as IPv4."""
    ip = ipaddress.ip_address(host.split("%", 1)[0])
    if isinstance(ip, ipaddress.IPv6Address) and ip.ipv4_mapped:
        return ip.ipv4_mapped
    return ip


def open_reader(config: InstrumentConfig, on_line: OnLine, drops: Drops):
    """The reader for an instrument's url (not started: `await reader.start()`)."""
    if isinstance(config.where, UdpUrl):
        return UdpReader(config, on_line, drops)
    return SerialReader(config, on_line, drops)
