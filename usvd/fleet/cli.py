"""`usvd fleet serve --config F`: the fleet service, until SIGINT / SIGTERM.

Exit status: 0 stopped, 2 a config error, 1 the Zenoh session would not open (a bad
certificate, a port in use), 3 another fleet service holds the fleet (`usv/<fleet.name>/claim`).
A router that does not answer (not up yet, restarting) is waited for with back-off, each
attempt logged (`usvd.bus.open_session_retrying`), as a service under systemd should.
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import signal
import sys

import zenoh

from usvd.claim import VesselIdClash
from usvd.config import ConfigError, add_override_args, load_config, overrides_from_args
from usvd.fleet.service import STORE_NAME, FleetService
from usvd.fleet.store import FleetStore


async def serve(cfg) -> int:
    store = FleetStore(cfg.fleet.store or cfg.state_path() / STORE_NAME)
    service = FleetService(cfg, store)
    try:
        await service.start()
    except VesselIdClash:
        print(f"usvd fleet: another fleet service holds usv/{cfg.fleet.name}: not starting",
              file=sys.stderr)  # fmt: skip
        return 3
    except zenoh.ZError as e:
        print(f"usvd fleet: cannot open the Zenoh session: {e}", file=sys.stderr)
        return 1
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    print(f"fleet service {cfg.fleet.name} serving usv/{cfg.fleet.name}/rpc/* "
          f"(store {store.path})", flush=True)  # fmt: skip
    try:
        await service.run(stop)
    finally:
        await service.close()
        store.close()
    return 0


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="usvd fleet", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("serve", help="run the fleet service")
    p.add_argument("--config", metavar="FILE", help="usvd.toml: [fleet], [zenoh], [mission]")
    add_override_args(p)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    try:
        cfg = load_config(args.config, overrides_from_args(args))
    except ConfigError as e:
        print(e, file=sys.stderr)
        return 2
    return asyncio.run(serve(cfg))
