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
import sys
import time

from usvd import mavsign
from usvd.config import Config, ConfigError, add_override_args, load_config, overrides_from_args

TIMEOUT_S = 3.0


def switch_off(cfg: Config, timeout_s: float = TIMEOUT_S) -> str:
    """DO_SET_RELAY off to the autopilot at `mavlink.url`; what came of it, in words."""
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    mavutil.set_dialect("ardupilotmega")
    mav = mavutil.mavlink
    m, relay = cfg.mavlink, cfg.mission.pump_relay
    deadline = time.monotonic() + timeout_s
    try:
        conn = mavutil.mavlink_connection(
            m.url, baud=m.baud, source_system=m.source_system,
            source_component=m.source_component, retries=0, autoreconnect=False,
        )  # fmt: skip
    except OSError as exc:
        return f"no autopilot link yet ({exc}): the daemon switches it off once there is one"
    state = None
    try:
        if m.signing_key_file:
            cfg.state_path().mkdir(parents=True, exist_ok=True)
            state = mavsign.SigningState(cfg.state_path() / mavsign.STATE_FILE)
            mavsign.enable(conn.mav, mavsign.signing_key(m.signing_key_file), state=state)
        while (left := deadline - time.monotonic()) > 0:
            hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=left)
            if hb is not None and hb.autopilot != mav.MAV_AUTOPILOT_INVALID:
                break
        else:
            return "no autopilot heartbeat yet: the daemon switches it off once there is one"
        for attempt in range(3):
            conn.mav.command_long_send(
                hb.get_srcSystem(), hb.get_srcComponent(), mav.MAV_CMD_DO_SET_RELAY, attempt,
                relay, 0, 0, 0, 0, 0, 0,
            )  # fmt: skip
            ack = conn.recv_match(
                type="COMMAND_ACK",
                blocking=True,
                timeout=min(1.0, max(deadline - time.monotonic(), 0.1)),
                condition=f"COMMAND_ACK.command == {mav.MAV_CMD_DO_SET_RELAY}",
            )
            if ack is not None:
                result = mav.enums["MAV_RESULT"][ack.result].name
                return f"pump relay {relay} off: {result}"
        return f"pump relay {relay} off: no COMMAND_ACK (the daemon tries again)"
    except OSError as exc:
        return f"autopilot link failed ({exc}): the daemon switches it off once there is one"
    finally:
        if state is not None:
            state.sync(conn.mav)
            state.close()
        conn.close()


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
