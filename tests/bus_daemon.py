"""A bus-only boat for tests: ShoreBus + a real MissionStore, in its own process.

    python tests/bus_daemon.py --state-dir DIR --listen|--connect tcp/127.0.0.1:PORT
        [--mode peer|client] [--vessel-id V] [--config usvd.toml]

Prints one JSON line per handler call (`{"call": ...}`) so a test sees exactly what reached the
daemon, "READY" once declared, "CLOSED" after SIGTERM's clean shutdown, and "CLASH ..." (exit 3)
when another daemon holds the vessel id. It stands in for the daemon's chart check with a rule
of its own: latitudes above 60 are "on land".
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

from usvd.bus import BusHandlers, ShoreBus, wait_for
from usvd.charts import SITL_HOME
from usvd.claim import VesselIdClash
from usvd.clocks import Clocks
from usvd.config import load_config
from usvd.messages import (
    CancelCommand,
    CommandRejected,
    LinkHealth,
    MapSnapshot,
    SampleCommand,
    StatusMsg,
    VerbCommand,
)
from usvd.mission.store import MissionStore
from usvd.services.water import WaterService
from usvd.water.store import WaterStore


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Boat:
    """This script as a process (for tests), and what it printed."""

    def __init__(
        self,
        state_dir: Path,
        port: int,
        vessel_id: str,
        mode: str = "peer",
        connect: bool = False,
        *,
        proto: str = "tcp",
        config: Path | None = None,
    ) -> None:
        """The boat listens on `port` (or, with `connect`, connects to it) in `mode`, over
        `proto` (tcp or tls), with the rest of its config from `config` if given."""
        self.state_dir = state_dir
        self.lines: list = []
        self.proc = subprocess.Popen(
            [
                sys.executable,
                __file__,
                "--state-dir",
                str(state_dir),
                "--connect" if connect else "--listen",
                f"{proto}/127.0.0.1:{port}",
                "--vessel-id",
                vessel_id,
                "--mode",
                mode,
                *(["--config", str(config)] if config else []),
            ],
            stdout=subprocess.PIPE,
            text=True,
        )
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            line = line.strip()
            item = json.loads(line) if line.startswith("{") else line
            self.lines.append(item)

    def wait_line(self, want, timeout: float = 20.0):
        return wait_for(lambda: any(want(x) for x in self.lines), timeout)

    def calls(self, kind: str) -> list[dict]:
        return [x for x in self.lines if isinstance(x, dict) and x.get("call") == kind]

    def call(self, kind: str, match, timeout: float = 10.0) -> dict:
        """The first `kind` call for which `match(call)` holds, once its line is read: the
        reply or event can come over Zenoh before this process reads the line on a busy
        machine."""
        assert wait_for(lambda: any(match(c) for c in self.calls(kind)), timeout), self.lines[-5:]
        return next(c for c in self.calls(kind) if match(c))

    def stop(self) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        return self.proc.returncode


def say(obj) -> None:
    print(json.dumps(obj) if not isinstance(obj, str) else obj, flush=True)


async def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--state-dir", required=True)
    p.add_argument("--listen", action="append", default=[])
    p.add_argument("--connect", action="append", default=[])
    p.add_argument("--mode", default="peer")
    p.add_argument("--vessel-id", default="t1")
    p.add_argument("--config", help="a usvd.toml (e.g. TLS and [zenoh.access]); flags override")
    args = p.parse_args(argv)
    overrides = {"vessel_id": args.vessel_id, "zenoh.mode": args.mode}
    if args.listen:
        overrides["zenoh.listen"] = args.listen
    if args.connect:
        overrides["zenoh.connect"] = args.connect
    config = load_config(args.config, overrides)
    loop = asyncio.get_running_loop()
    store = MissionStore.open(args.state_dir)

    async def on_sample(cmd: SampleCommand):
        say({"call": "sample", "cmd": cmd.model_dump(by_alias=True)})
        if cmd.lat > 60:
            raise CommandRejected(f"({cmd.lat}, {cmd.lon}) is on land")
        result = await loop.run_in_executor(
            None,
            lambda: store.put_task(
                cmd.task_id, cmd.lat, cmd.lon, hold_s=cmd.hold_s, priority=cmd.priority
            ),
        )
        return {"result": result.value}

    async def on_cancel(cmd: CancelCommand):
        say({"call": "cancel", "task_id": cmd.task_id})
        was = await loop.run_in_executor(None, store.cancel_task, cmd.task_id, cmd.reason or "")
        return {"was": was.value}

    def on_command(verb: str, cmd: VerbCommand):
        say({"call": "verb", "verb": verb, "reason": cmd.reason})
        return {"verb": verb}

    cells = np.zeros((20, 30), dtype=np.uint8)
    cells[5, 7] = 1

    def snapshot():
        return MapSnapshot.from_cells(
            cells,
            vessel_id=config.vessel_id,
            version=3,
            resolution_m=1.0,
            origin_x_m=0.0,
            origin_y_m=0.0,
            datum_lat=(config.chart.datum or SITL_HOME)[0],
            datum_lon=(config.chart.datum or SITL_HOME)[1],
        )

    def samples():
        return {"tasks": [t.task_id for t in store.tasks()]}

    def tasks():
        return {"tasks": [{"task_id": t.task_id, "status": t.status.value} for t in store.tasks()]}

    def shore(n: int) -> None:
        say({"call": "shore", "present": n})

    water = WaterService(config, Clocks(), WaterStore.open(args.state_dir))  # what is in it

    def water_page(q):
        return water.page(q.since, q.until, q.quantity, q.limit, q.after)

    handlers = BusHandlers(on_sample, on_cancel, on_command, snapshot, samples, shore, tasks)
    handlers.water = water_page
    stop = asyncio.Event()
    loop.add_signal_handler(signal.SIGTERM, stop.set)
    bus = ShoreBus(config, handlers)
    try:
        await bus.start()
    except VesselIdClash as e:
        say(f"CLASH {e}")
        store.close()
        return 3
    try:
        bus.publish_status(
            StatusMsg(vessel_id=config.vessel_id, mission_state="idle", queue_length=-1)
        )
        say("READY")
        while not stop.is_set():
            n = await loop.run_in_executor(None, store.queue_length)
            bus.publish_status(
                StatusMsg(
                    vessel_id=config.vessel_id,
                    time=time.time(),
                    mission_state="idle",
                    queue_length=n,
                    links=LinkHealth(shore_reads_refused=bus.reads_refused),
                )
            )
            with contextlib.suppress(asyncio.TimeoutError):
                await asyncio.wait_for(stop.wait(), 0.2)
    finally:
        await bus.close()
    await water.close()
    store.close()
    say("CLOSED")
    return 0


if __name__ == "__main__":
    sys.exit(asyncio.run(main(sys.argv[1:])))
