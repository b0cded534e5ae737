"""`usvd run`: the pump relay off first, then the daemon.

ArduPilot keeps a relay as it was last set, whoever set it: after a crash or a power cut of the
companion computer, the pump may be running with nobody in control. The daemon switches it off
on its first heartbeat, but importing the daemon (numpy, scipy, numba, Zenoh) takes seconds
(2.5 s on an idle x86 core, more on a Pi or a busy machine). So `usvd run` first opens the
autopilot link with pymavlink alone (its signing too), switches the relay off and waits for the
COMMAND_ACK, closes the link and only then imports and starts the daemon, which switches the
relay off again and confirms it through RELAY_STATUS (`usvd.pump`). An autopilot that does not
answer within TIMEOUT_S is left to the daemon.
"""

from __future__ import annotations

import argparse
import os
import signal
import socket
import sys
import time

from usvd import mavsign
from usvd.config import Config, ConfigError, add_override_args, load_config, overrides_from_args

TIMEOUT_S = 3.0


class _Link:
    """The autopilot's link with the dialect alone: TCP or UDP sockets here, anything else
    (serial, tcpin, ...) through mavutil, whose import (numpy through mavextra) costs 3x more."""

    def __init__(self, cfg: Config, timeout_s: float) -> None:
        from pymavlink.dialects.v20 import ardupilotmega as mav

        m = cfg.mavlink
        kind, _, rest = m.url.partition(":")
        host, _, port = rest.rpartition(":")
        self.sock: socket.socket | None = None
        self.peer: tuple | None = None
        self.conn = None
        if kind == "tcp":
            self.sock = socket.create_connection((host, int(port)), timeout=timeout_s)
        elif kind in ("udpin", "udpout"):
            self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            if kind == "udpin":
                self.sock.bind((host, int(port)))
            else:
                self.peer = (host, int(port))
        else:
            from pymavlink import mavutil

            self.conn = mavutil.mavlink_connection(
                m.url, baud=m.baud, source_system=m.source_system,
                source_component=m.source_component, retries=0, autoreconnect=False,
            )  # fmt: skip
        if self.conn is not None:
            self.mav = self.conn.mav
        else:
            self.mav = mav.MAVLink(self, m.source_system, m.source_component)
            self.mav.robust_parsing = True

    def write(self, data: bytes) -> None:  # the MAVLink object's file
        if self.peer is not None:
            self.sock.sendto(data, self.peer)
        elif self.sock.type == socket.SOCK_STREAM:
            self.sock.sendall(data)

    def recv(self, type_: str, deadline: float):
        """The next message of `type_` before `deadline` (monotonic), else None."""
        while (left := deadline - time.monotonic()) > 0:
            if self.conn is not None:
                msg = self.conn.recv_match(type=type_, blocking=True, timeout=left)
                if msg is None or msg.get_type() == type_:
                    return msg
                continue
            self.sock.settimeout(left)
            try:
                data, peer = self.sock.recvfrom(4096)
            except TimeoutError:
                return None
            if self.peer is None and self.sock.type == socket.SOCK_DGRAM:
                self.peer = peer  # udpin: answer whoever spoke
            for msg in self.mav.parse_buffer(data) or []:
                if msg.get_type() == type_:
                    return msg
        return None

    def close(self) -> None:
        (self.conn or self.sock).close()


def switch_off(cfg: Config, timeout_s: float = TIMEOUT_S) -> str:
    """DO_SET_RELAY off to the autopilot at `mavlink.url`; what came of it, in words."""
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    m, relay = cfg.mavlink, cfg.mission.pump_relay
    deadline = time.monotonic() + timeout_s
    try:
        link = _Link(cfg, timeout_s)
    except OSError as exc:
        return f"no autopilot link yet ({exc}): the daemon switches it off once there is one"
    mav = link.mav
    state = None
    try:
        if m.signing_key_file:
            cfg.state_path().mkdir(parents=True, exist_ok=True)
            state = mavsign.SigningState(cfg.state_path() / mavsign.STATE_FILE)
            mavsign.enable(mav, mavsign.signing_key(m.signing_key_file), state=state)
        while (hb := link.recv("HEARTBEAT", deadline)) is not None:
            if hb.autopilot != mavlink.MAV_AUTOPILOT_INVALID:  # not a GCS or a companion
                break
        else:
            return "no autopilot heartbeat yet: the daemon switches it off once there is one"
        do_set_relay = mavlink.MAV_CMD_DO_SET_RELAY
        for attempt in range(3):
            mav.command_long_send(hb.get_srcSystem(), hb.get_srcComponent(), do_set_relay,
                                  attempt, relay, 0, 0, 0, 0, 0, 0)  # fmt: skip
            until = min(deadline, time.monotonic() + 1.0)
            while (ack := link.recv("COMMAND_ACK", until)) is not None:
                if ack.command == do_set_relay:
                    result = mavlink.enums["MAV_RESULT"][ack.result].name
                    return f"pump relay {relay} off: {result}"
        return f"pump relay {relay} off: no COMMAND_ACK (the daemon tries again)"
    except OSError as exc:
        return f"autopilot link failed ({exc}): the daemon switches it off once there is one"
    finally:
        if state is not None:
            state.sync(mav)
            state.close()
        link.close()


def main(argv: list[str]) -> int:
    """The relay off (said on stderr), then `usvd.daemon.main(argv)`."""
    parser = argparse.ArgumentParser(add_help=False)
    parser.add_argument("--config")
    add_override_args(parser)
    args, _ = parser.parse_known_args(argv)
    if not {"-h", "--help"} & set(argv):
        try:
            cfg = load_config(args.config, overrides_from_args(args))
        except ConfigError:
            cfg = None  # the daemon says what is wrong
        if cfg is not None:
            # SIGTERM meanwhile: a clean stop (the daemon's own handlers are not set yet)
            previous = signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
            print(f"usvd run: start-up, before the daemon: {switch_off(cfg)}", file=sys.stderr)
            signal.signal(signal.SIGTERM, previous)
    from usvd import daemon

    return daemon.main(argv)
