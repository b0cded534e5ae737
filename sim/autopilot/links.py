"""The autopilot's MAVLink channels: a TCP server serving one client at a time (the SITL
convention) or a UDP endpoint, each with its own parser / encoder, signing and message schedule.

Apart from the vehicle so that the transport (sockets, buffering, who the peer is) is one
thing and what is said on it another; `sim.routing` forwards between these channels.
"""

from __future__ import annotations

import errno
import socket

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from usvd import mavsign

MAX_OUT_BUFFER = 256 * 1024  # bytes queued per link before stream messages are dropped


class Link:
    """One MAVLink channel: a socket, its own parser/encoder and its own message intervals."""

    def __init__(self, url: str, sysid: int, compid: int) -> None:
        self.url = url
        self.signing_key: bytes | None = None  # MAVLink 2 signing (usvd.mavsign)
        self.rejected = 0  # frames dropped for a missing / invalid signature, earlier parsers
        self.mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.new_parser()
        self.out = bytearray()
        self.intervals: dict[str, float] = {}  # message name -> seconds (0 = off)
        self.next_due: dict[str, float] = {}
        self.stream_rates: dict[int, float] = {}

    def new_parser(self) -> None:
        """A fresh parser/encoder (a new TCP client), signing with our key if we have one."""
        if self.signing_key is not None:
            self.rejected += mavsign.rejected(self.mav)
        self.mav = mavlink.MAVLink(None, self.mav.srcSystem, self.mav.srcComponent)
        self.mav.robust_parsing = True
        if self.signing_key is not None:
            mavsign.enable(self.mav, self.signing_key)

    # the transport: subclasses
    def fileno(self) -> int:
        raise NotImplementedError

    def connected(self) -> bool:
        raise NotImplementedError

    def read(self) -> bytes:
        raise NotImplementedError

    def flush(self) -> None:
        raise NotImplementedError

    def close(self) -> None:
        raise NotImplementedError

    def has_room(self, droppable: bool = False) -> bool:
        """Connected, and for telemetry that may be dropped, the peer is keeping up (else it
        is dropped, as on a full UART)."""
        return self.connected() and not (droppable and len(self.out) > MAX_OUT_BUFFER)

    def send(self, msg: mavlink.MAVLink_message, droppable: bool = False) -> None:
        if self.has_room(droppable):
            self.send_bytes(msg.pack(self.mav))

    def send_bytes(self, data: bytes, droppable: bool = False) -> None:
        """Write a packed message (a forwarded one keeps its sender's ids and sequence)."""
        if not self.has_room(droppable):
            return
        self.out += data
        if len(self.out) > 4 * MAX_OUT_BUFFER:
            self.out.clear()

    def wants_write(self) -> bool:
        return bool(self.out) and self.connected()


class TcpServerLink(Link):
    """`tcp:HOST:PORT`: a listening socket serving one client at a time (the SITL convention)."""

    def __init__(self, host: str, port: int, sysid: int, compid: int) -> None:
        self.server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.server.bind((host, port))
        self.server.listen(1)
        self.server.setblocking(False)
        self.host, self.port = self.server.getsockname()[:2]
        super().__init__(f"tcp:{self.host}:{self.port}", sysid, compid)
        self.client: socket.socket | None = None

    def fileno(self) -> int:
        return self.client.fileno() if self.client else self.server.fileno()

    def connected(self) -> bool:
        return self.client is not None

    def read(self) -> bytes:
        if self.client is None:
            try:
                self.client, _ = self.server.accept()
            except OSError:
                return b""
            self.client.setblocking(False)
            self.client.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self.out.clear()
            self.new_parser()
            return b""
        try:
            data = self.client.recv(65536)
        except BlockingIOError:
            return b""
        except OSError:
            data = b""
        if not data:
            self._drop_client()
        return data

    def _drop_client(self) -> None:
        if self.client is not None:
            self.client.close()
        self.client = None
        self.out.clear()

    def flush(self) -> None:
        if self.client is None or not self.out:
            return
        try:
            sent = self.client.send(self.out)
        except BlockingIOError:
            return
        except OSError:
            self._drop_client()
            return
        del self.out[:sent]

    def close(self) -> None:
        self._drop_client()
        self.server.close()


class UdpLink(Link):
    """`udpin:HOST:PORT` waits for a peer and answers the last sender; `udp:`/`udpout:`
    sends to HOST:PORT from an ephemeral port (the SITL `--out` convention)."""

    def __init__(self, kind: str, host: str, port: int, sysid: int, compid: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        if kind == "udpin":
            self.sock.bind((host, port))
            self.peer: tuple[str, int] | None = None
            self.host, self.port = self.sock.getsockname()[:2]
        else:
            self.sock.bind(("0.0.0.0" if host not in ("127.0.0.1", "localhost") else host, 0))
            self.peer = (host, port)
            self.host, self.port = host, port
        super().__init__(f"{kind}:{self.host}:{self.port}", sysid, compid)
        self.kind = kind

    def fileno(self) -> int:
        return self.sock.fileno()

    def connected(self) -> bool:
        return self.peer is not None

    def read(self) -> bytes:
        chunks = []
        while True:
            try:
                data, addr = self.sock.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # ICMP port unreachable from a peer that went away
                break
            if self.kind == "udpin":
                self.peer = addr[:2]
            chunks.append(data)
        return b"".join(chunks)

    def flush(self) -> None:
        """Datagrams go out as they are sent: nothing is queued."""

    def send_bytes(self, data: bytes, droppable: bool = False) -> None:
        if self.peer is None:
            return
        try:
            self.sock.sendto(data, self.peer)
        except BlockingIOError:
            pass  # datagram dropped, as on a busy radio
        except OSError as exc:
            if exc.errno not in (errno.ECONNREFUSED, errno.EHOSTUNREACH):
                raise

    def close(self) -> None:
        self.sock.close()


def open_link(url: str, sysid: int = 1, compid: int = 1) -> Link:
    """Open `tcp:HOST:PORT`, `udpin:HOST:PORT`, `udp:HOST:PORT` or `udpout:HOST:PORT`."""
    try:
        kind, host, port_s = url.split(":")
        port = int(port_s)
    except ValueError:
        raise ValueError(
            f"bad link {url!r}: use tcp:HOST:PORT, udpin:HOST:PORT or udp:HOST:PORT"
        ) from None
    if not 0 <= port <= 65535:
        raise ValueError(f"bad port in {url!r}")
    if kind in ("tcp", "tcpin"):
        return TcpServerLink(host, port, sysid, compid)
    if kind in ("udpin", "udp", "udpout"):
        return UdpLink("udpin" if kind == "udpin" else "udp", host, port, sysid, compid)
    raise ValueError(f"bad link {url!r}: use tcp:, udpin: or udp:")
