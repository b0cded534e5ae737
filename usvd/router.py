"""`usvd router`: the shore-side Zenoh router a fleet's boats and shore tools connect to.

    usvd router --listen tls/0.0.0.0:7447 --config /etc/usvd/router.toml

A Zenoh session in router mode with the `[zenoh]` keys of a usvd.toml (TLS files, mutual TLS,
user/password, `insecure`, lease), closed by default like the daemon: no listen endpoint given
means loopback only, a plain link off the machine is a config error unless `zenoh.insecure`.
Its `[zenoh.access]` is enforced for every vessel (`usvd.access`, scope `usv/*`): operators and
viewers by certificate common name or user name, each boat under `vessels` confined to its own
`usv/<name>/**`. Boats connect as clients (`zenoh.mode = "client"`, `connect` = the router),
each under its own `usv/<vessel_id>/`. It prints one line when a boat's `alive` token comes or
goes, and runs until SIGINT / SIGTERM. `zenohd` with the same settings does the same job;
`--print-config` prints them as Zenoh JSON5 for it.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from datetime import datetime

import zenoh

from usvd.bus import zenoh_config
from usvd.config import LOOPBACK_LISTEN, ConfigError, ZenohConfig, load_config

SCOPE = "usv/*"


def router_config(file: str | None, listen: list[str] | None, insecure: bool) -> ZenohConfig:
    """The file's `[zenoh]` in router mode, `--listen` replacing its endpoints."""
    overrides: dict[str, object] = {"zenoh.mode": "router"}
    if listen:
        overrides["zenoh.listen"] = [e for v in listen for e in v.split(",") if e]
    if insecure:
        overrides["zenoh.insecure"] = True
    return load_config(file, overrides).zenoh


def open_router(zc: ZenohConfig) -> zenoh.Session:
    """Open the router session (raises zenoh.ZError, e.g. when the port is taken)."""
    return zenoh.open(zenoh_config(zc, default_listen=[LOOPBACK_LISTEN], access_scope=SCOPE))


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="usvd router", description=__doc__.splitlines()[0])
    parser.add_argument(
        "--listen",
        action="append",
        metavar="ENDPOINT",
        help=f"e.g. tls/0.0.0.0:7447 (repeat; default: the file's, else {LOOPBACK_LISTEN})",
    )
    parser.add_argument("--config", metavar="FILE", help="usvd.toml whose [zenoh] to use")
    parser.add_argument("--insecure", action="store_true", help="zenoh.insecure = true")
    parser.add_argument(
        "--print-config", action="store_true", help="print the Zenoh config (JSON5) and exit"
    )
    args = parser.parse_args(argv)
    try:
        zc = router_config(args.config, args.listen, args.insecure)
    except ConfigError as e:
        print(e, file=sys.stderr)
        return 2
    if args.print_config:
        print(zenoh_config(zc, default_listen=[LOOPBACK_LISTEN], access_scope=SCOPE))
        return 0
    try:
        session = open_router(zc)
    except zenoh.ZError as e:
        print(f"usvd router: cannot open the Zenoh router: {e}", file=sys.stderr)
        return 1
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())

    def on_alive(sample: zenoh.Sample) -> None:
        up = "up" if sample.kind == zenoh.SampleKind.PUT else "down"
        vessel = str(sample.key_expr).split("/")[1]
        print(f"{datetime.now().isoformat(timespec='seconds')} vessel {vessel} {up}", flush=True)

    watch = session.liveliness().declare_subscriber("usv/*/alive", on_alive, history=True)
    print(f"router {session.zid()} listening on {', '.join(zc.listen or [LOOPBACK_LISTEN])}",
          flush=True)  # fmt: skip
    try:
        stop.wait()
    finally:
        watch.undeclare()
        session.close()
    return 0
