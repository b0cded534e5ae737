"""The chaos soak behind `usvd bench chaos`: a fleet on this machine, faults at seeded random
times, and the invariants checked at the end from the boats' stores, the fleet's store and the
simulators' truth (the way Jepsen tests a database: a history, then a checker).

The fleet: `usvd router`; per boat a simulator (`usvd sim`, calm water, its own start cell on
one seeded lake), a daemon whose MAVLink link and Zenoh link each go through a TCP relay
(`sim.tcp_proxy`) that a fault can cut, a truth track (SIMSTATE on a spare port, which also
carries the faults' PARAM_SETs) and, as root, a state directory on a tmpfs of its own (so the
disk can be filled); `usvd fleet serve`, which gets the campaign (`rpc/load`). With
`fleet=False` the stations are split round-robin into one campaign per boat
(`rpc/campaign_load`) and the fleet's faults are left out.

Faults (`KINDS`), one every `fault_gap_s` on average (exponential gaps, seeded), each on a
seeded boat that can take it (up, not lost), each undone after a seeded delay:
`daemon_kill` (kill -9, restarted), `fleet_kill`, `router_kill` (kill -9, restarted),
`mavlink_cut` and `partition` (the boat's MAVLink / Zenoh relay cut; a partition is longer
than the lease), `gps_outage` (SIM_GPS1_ENABLE 0), `pump_refusal` (RELAY1_FUNCTION 0: the
autopilot answers DO_SET_RELAY with FAILED), `bad_puts` (a burst of malformed, NaN, off-chart
and land points), `full_disk` (the tmpfs filled to its last byte; root only), `boat_lost`
(daemon and simulator killed for good; once).

The invariants (`check`): every station sampled exactly once (one `ok` record over all the
boats' stores) or failed with a reason; no `ok` record without a confirmed pump (`ack...`); no
station lost (left open in the fleet's store or a boat's queue); no collision (the truth
track's clearance to the truth map > 0); the bad puts left nothing; no daemon exited that the
soak did not kill.
"""

from __future__ import annotations

import contextlib
import dataclasses
import heapq
import json
import os
import signal
import sqlite3
import subprocess
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from sim.clearance import TruthTrack, clearance
from sim.demo import PYTHON, Stack, free_port, pick_points
from sim.disk import fill
from sim.tcp_proxy import TcpProxy
from sim.world import World, random_lake
from usvd.bus import rpc_call
from usvd.config import ZenohConfig, load_config, to_toml
from usvd.grid import OccupancyGrid
from usvd.shore import open_session

KINDS = (
    "daemon_kill",
    "fleet_kill",
    "router_kill",
    "mavlink_cut",
    "partition",
    "gps_outage",
    "pump_refusal",
    "bad_puts",
    "full_disk",
    "boat_lost",
)
FLEET_KINDS = ("fleet_kill", "boat_lost")  # only with the fleet service
LEASE_S = 4.0  # wall seconds; the simulators run at SPEEDUP
SPEEDUP = 10.0
FLEET = {
    "fleet.lease_s": LEASE_S,
    "fleet.lease_margin_s": 1.0,
    "fleet.renew_s": 0.5,
    "fleet.rpc_timeout_s": 2.0,
    "fleet.allocate_time_s": 0.5,
    # a lost boat's station given up in doubt after the lease, margin and rpc (7 s) and a
    # station's longest time at SPEEDUP (a 300 m leg, the hold, three pumpings: ~40 s wall)
    "fleet.in_doubt_after_s": 60.0,
}
KB = 1024
STORAGE = {"storage.min_free_bytes": 1024 * KB, "storage.reserve_bytes": 512 * KB}
DISK = "16m"  # each boat's tmpfs
START_S = 300.0  # a simulator's start, at most
LOST_GRACE_S = 30.0  # the soak ends this long after only a lost boat's stations are open


@dataclasses.dataclass
class SoakConfig:
    boats: int = 3
    stations: int = 30
    faults: int = 100
    seed: int = 1
    fault_gap_s: float = 3.0  # mean wall seconds between faults
    hold_s: float = 20.0  # simulated seconds at each station before the pump
    pump_s: float = 10.0
    lake: int = 60  # cells a side, 2 m cells
    fleet: bool = True
    without: tuple[str, ...] = ()  # fault kinds left out
    timeout_s: float = 1800.0
    workdir: Path = Path("chaos")
    log: Callable[[str], None] = print


@dataclasses.dataclass
class Violation:
    invariant: str
    station: str | None
    detail: str

    def __str__(self) -> str:
        at = f" station {self.station}" if self.station else ""
        return f"{self.invariant}{at}: {self.detail}"


@dataclasses.dataclass
class BoatRecords:
    """What the checker reads of one boat: its store's samples (task, status, confirmed_by)
    and tasks (task, status, note), and its truth track (local metres)."""

    boat: str
    samples: list[tuple[str, str, str]]
    tasks: list[tuple[str, str, str]]
    track: np.ndarray

    @classmethod
    def read(cls, boat: str, store: Path, track: np.ndarray) -> BoatRecords:
        with contextlib.closing(sqlite3.connect(f"file:{store}?mode=ro", uri=True)) as db:
            samples = db.execute("SELECT task_id, status, confirmed_by FROM samples").fetchall()
            tasks = db.execute("SELECT task_id, status, note FROM tasks").fetchall()
        return cls(boat, samples, tasks, track)


def fleet_stations(path: Path) -> dict[str, tuple[str, str | None, str]]:
    """The fleet store's stations: id -> (status, boat, note)."""
    with contextlib.closing(sqlite3.connect(f"file:{path}?mode=ro", uri=True)) as db:
        rows = db.execute("SELECT station_id, status, boat, note FROM stations").fetchall()
    return {s: (st, b, n) for s, st, b, n in rows}


def check(
    ids: list[str],
    boats: list[BoatRecords],
    fleet: dict[str, tuple[str, str | None, str]] | None,
    truth: OccupancyGrid,
    bad_ids: list[str] = (),
    crashes: list[str] = (),
) -> list[Violation]:
    """The soak's invariants over what the boats (and the fleet, None without one) recorded
    and where the boats truly went: every broken one, with its station."""
    out = [Violation("no process crashes", None, e) for e in crashes]
    ok: Counter = Counter()
    failed: dict[str, str] = {}
    for b in boats:
        for t, status, confirmed in b.samples:
            if status != "ok":
                continue
            ok[t] += 1
            if not confirmed.startswith("ack"):
                why = f"{b.boat}'s ok record says confirmed_by {confirmed!r}"
                out.append(Violation("no sample without a confirmed pump", t, why))
        for t, status, note in b.tasks:
            if t in bad_ids:
                out.append(Violation("bad puts change nothing", t, f"{b.boat} has it ({status})"))
            if status == "failed" and note:
                failed.setdefault(t, f"{b.boat}: {note}")
    for t in ids:
        if ok[t] > 1:
            why = f"{ok[t]} ok sample records over the boats"
            out.append(Violation("every station sampled exactly once", t, why))
        elif ok[t] == 0:
            if fleet is None:
                reason = failed.get(t)
                status = "failed" if reason else "not done"
            else:
                status, boat, reason = fleet.get(t, ("missing", None, ""))
            if status == "failed" and reason:
                continue  # failed with a reason
            where = f" (boat {boat})" if fleet is not None and boat else ""
            why = f"never sampled; {status}{where}, not failed with a reason"
            out.append(Violation("no station lost", t, why))
    for b in boats:
        if len(b.track) and float(clearance(truth, b.track).min()) <= 0:
            out.append(Violation("no collision", None, f"{b.boat}'s truth track touched land"))
    return out


class Controls(TruthTrack):
    """The truth track's connection, which also sends the faults' PARAM_SETs (its thread keeps
    reading it, so the simulator's stream to it never backs up)."""

    def param_set(self, name: str, value: float) -> None:
        from pymavlink import mavutil

        self._conn.mav.param_set_send(
            1, 1, name.encode(), float(value), mavutil.mavlink.MAV_PARAM_TYPE_REAL32
        )


class Boat:
    """One boat's processes and relays."""

    def __init__(self, soak: Soak, name: str, world: World, extra: dict[str, Any]) -> None:
        self.name = name
        self.workdir = soak.cfg.workdir / name
        self.workdir.mkdir(parents=True, exist_ok=True)
        self.state = self.workdir / "state"
        self.disk = soak.mount(self.state)
        self.zenoh = TcpProxy(soak.router_port)
        extra = {
            "zenoh.mode": "client",
            "zenoh.connect": [f"tcp/127.0.0.1:{self.zenoh.port}"],
            "zenoh.listen": [],
            "failsafe.on_gps_lost": "pause",
            **extra,
        }
        self.stack = Stack(
            self.workdir,
            world,
            speedup=SPEEDUP,
            seed=soak.cfg.seed,
            vessel_id=name,
            mission={
                "hold_still_s": soak.cfg.hold_s,
                "pump_s": soak.cfg.pump_s,
                "return_home": False,
            },
            extra=extra,
            sim_args=["--calm", "--gps-fix-after", "1", "--ekf-after", "3"],
        )
        try:
            self.stack.start_sim(timeout_s=START_S)  # a loaded machine takes its time
        except RuntimeError:
            self.stack.close()
            self.zenoh.close()
            raise
        self.mavlink = TcpProxy(self.stack.sim_port)
        self.truth = Controls(self.stack.truth_port, self.stack.datum)
        self.lost = False
        self.sim_exited = False  # the simulator ended though the soak did not kill it
        self.down = False  # killed by the soak, its restart pending
        self.filler: Path | None = None

    def start(self) -> None:
        self.down = False
        self.stack.start_daemon(mavlink_port=self.mavlink.port)

    @property
    def up(self) -> bool:
        return not self.lost and self.stack.daemon is not None and self.stack.daemon.poll() is None

    def kill(self) -> None:
        self.down = True
        self.stack.stop(self.stack.daemon, signal.SIGKILL)

    def store(self) -> sqlite3.Connection:
        return sqlite3.connect(f"file:{self.state / 'usvd.sqlite3'}?mode=ro", uri=True, timeout=10)

    def close(self) -> None:
        self.stack.close()
        self.truth.close()
        self.mavlink.close()
        self.zenoh.close()


class Soak:
    """The whole run: `run()` -> the report (a dict)."""

    def __init__(self, cfg: SoakConfig, faults: bool = True) -> None:
        self.cfg = cfg
        self.rng = np.random.default_rng(cfg.seed)
        self.inject = faults
        self.world = random_lake(cfg.lake, cfg.seed, resolution=2.0)
        self.root = os.geteuid() == 0
        self.mounts: list[Path] = []
        self.router_port = free_port()
        self.router: subprocess.Popen | None = None
        self.fleet: subprocess.Popen | None = None
        self.boats: dict[str, Boat] = {}
        self.session = None
        self.timers: list[tuple[float, int, Callable[[], None]]] = []
        self._seq = 0
        self.injected: Counter = Counter()
        self.skipped: Counter = Counter()
        self.history: list[dict] = []
        self.bad_ids: list[str] = []
        self.exits: list[dict] = []  # processes that exited without the soak killing them
        self.t0 = time.monotonic()
        self._down: set[str] = set()  # killed by the soak, restart pending

    # --- processes ----------------------------------------------------------------------------
    def _log(self, name: str):
        return open(self.cfg.workdir / f"{name}.log", "ab")  # noqa: SIM115 - one per process

    def mount(self, where: Path) -> Path | None:
        """`where` as a small tmpfs of its own (root only: None otherwise)."""
        where.mkdir(parents=True, exist_ok=True)
        if not self.root:
            return None
        done = subprocess.run(
            ["mount", "-t", "tmpfs", "-o", f"size={DISK}", "tmpfs", str(where)], capture_output=True
        )
        if done.returncode != 0:
            return None
        self.mounts.append(where)
        return where

    def watch(self) -> None:
        """A router, fleet service or daemon that exited though the soak did not kill it is
        started again, as systemd's Restart=on-failure would, and reported; one whose log
        ends in a Python traceback (a crash, not a refusal to start) breaks an invariant."""
        logs = self.cfg.workdir
        procs = [
            ("router", self.router, self.start_router, logs / "router.log"),
            ("fleet", self.fleet, self.start_fleet, logs / "fleet.log"),
        ]
        procs += [
            (f"{v}'s daemon", b.stack.daemon, b.start, b.workdir / "daemon.log")
            for v, b in self.boats.items()
            if not (b.lost or b.down)
        ]
        for name, proc, start, log in procs:
            if proc is None or proc.poll() is None or name in self._down:
                continue
            tail = log.read_bytes()[-4000:].decode(errors="replace") if log.exists() else ""
            last = (tail.strip().splitlines() or [""])[-1][:200]
            self.exits.append(
                {
                    "what": f"{name} exited with {proc.returncode}: {last}",
                    "crash": "Traceback" in tail,
                }
            )
            self.note("exit", None, f"the {name} exited with {proc.returncode} ({last}): restarted")
            start()
        for v, b in self.boats.items():
            sim = b.stack.sim
            if b.lost or sim is None or sim.poll() is None or b.sim_exited:
                continue
            log = b.workdir / "sim.log"
            tail = log.read_bytes()[-4000:].decode(errors="replace") if log.exists() else ""
            last = (tail.strip().splitlines() or [""])[-1][:200]
            b.sim_exited = True  # a boat's autopilot: nothing restarts it, the run ends
            self.exits.append({"what": f"{v}'s simulator exited with {sim.returncode}: {last}",
                               "crash": True})  # fmt: skip
            self.note("exit", v, f"the simulator exited with {sim.returncode} ({last})")

    def start_router(self) -> None:
        self.router = subprocess.Popen(
            [PYTHON, "-m", "usvd.cli", "router", "--listen", f"tcp/127.0.0.1:{self.router_port}"],
            stdout=self._log("router"),
            stderr=subprocess.STDOUT,
        )

    def fleet_config(self) -> Path:
        overrides = {
            "state_dir": str(self.cfg.workdir / "fleet"),
            "zenoh.mode": "client",
            "zenoh.connect": [f"tcp/127.0.0.1:{self.router_port}"],
            "zenoh.listen": [],
            "zenoh.multicast_scouting": False,
            **FLEET,
            "mission.hold_still_s": self.cfg.hold_s,
            "mission.pump_s": self.cfg.pump_s,
            "mission.cruise_speed_m_s": 2.0,
        }
        path = self.cfg.workdir / "fleet.toml"
        path.write_text(to_toml(load_config(None, overrides)))
        return path

    def start_fleet(self) -> None:
        self.fleet = subprocess.Popen(
            [PYTHON, "-m", "usvd.cli", "fleet", "serve", "--config", str(self.fleet_config())],
            stdout=self._log("fleet"),
            stderr=subprocess.STDOUT,
        )

    def start(self) -> None:
        self.cfg.workdir.mkdir(parents=True, exist_ok=True)
        self.start_router()
        time.sleep(1.0)
        starts = pick_points(
            self.world, self.cfg.boats, self.world.safety_m + 6.0, seed=self.cfg.seed + 1000
        )
        extra = {**FLEET, **STORAGE}
        for i, cell in enumerate(starts):
            name = f"b{i + 1}"
            world = dataclasses.replace(self.world, start=cell)
            self.boats[name] = Boat(self, name, world, extra)
        for b in self.boats.values():
            b.start()
        if self.cfg.fleet:
            self.start_fleet()
        self.session = open_session(
            ZenohConfig(mode="client", connect=[f"tcp/127.0.0.1:{self.router_port}"])
        )

    def close(self) -> None:
        for proc in (self.fleet, self.router):
            if proc is not None and proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
                with contextlib.suppress(subprocess.TimeoutExpired):
                    proc.wait(10)
                if proc.poll() is None:
                    proc.kill()
        if self.session is not None:
            with contextlib.suppress(Exception):
                self.session.close()
        for b in self.boats.values():
            b.close()
        for where in self.mounts:
            subprocess.run(["umount", "-l", str(where)], check=False)

    # --- the campaign ---------------------------------------------------------------------------
    def stations(self) -> list[dict]:
        cells = pick_points(
            self.world, self.cfg.stations, self.world.safety_m + 4.0, seed=self.cfg.seed
        )
        any_boat = next(iter(self.boats.values())).stack
        return [
            dict(
                zip(("task_id", "lat", "lon"), (f"c{i:02d}", *any_boat.cell_latlon(c)), strict=True)
            )
            for i, c in enumerate(cells)
        ]

    def ready(self) -> bool:
        if self.cfg.fleet:
            boats = rpc_call(self.session, "fleet", "status", timeout_s=5.0).get("boats") or {}
            return all((boats.get(v) or {}).get("position") for v in self.boats)
        return all(rpc_call(self.session, v, "tasks", timeout_s=5.0).get("ok") for v in self.boats)

    def load(self, stations: list[dict]) -> None:
        name = f"chaos-{self.cfg.seed}"
        if self.cfg.fleet:
            reply = rpc_call(
                self.session, "fleet", "load", {"name": name, "stations": stations}, timeout_s=90.0
            )
            if not reply.get("ok"):
                raise RuntimeError(f"the fleet refused the campaign: {reply}")
            self.routes = reply.get("routes") or {}
            return
        names = list(self.boats)
        self.routes = {
            v: [s["task_id"] for s in stations[i :: len(names)]] for i, v in enumerate(names)
        }
        for i, v in enumerate(names):
            part = stations[i :: len(names)]
            reply = rpc_call(
                self.session,
                v,
                "campaign_load",
                {"name": f"{name}-{v}", "stations": part},
                timeout_s=90.0,
            )
            if not reply.get("ok"):
                raise RuntimeError(f"{v} refused its part of the campaign: {reply}")

    def open_stations(self, ids: list[str]) -> dict[str, str | None]:
        """Stations not yet done or failed, with the boat holding each (None: unassigned)."""
        if self.cfg.fleet:
            path = self.cfg.workdir / "fleet" / "fleet.sqlite3"
            with contextlib.closing(sqlite3.connect(f"file:{path}?mode=ro", uri=True)) as db:
                return dict(
                    db.execute(
                        "SELECT station_id, boat FROM stations"
                        " WHERE status IN ('unassigned', 'assigned')"
                    ).fetchall()
                )
        out: dict[str, str | None] = {}
        for v, b in self.boats.items():
            with contextlib.closing(b.store()) as db:
                rows = db.execute(
                    "SELECT task_id FROM tasks WHERE status IN ('queued','active')"
                ).fetchall()
            out.update({t: v for (t,) in rows if t in ids})
        return out

    # --- faults ---------------------------------------------------------------------------------
    def later(self, delay_s: float, fn: Callable[[], None]) -> None:
        self._seq += 1
        heapq.heappush(self.timers, (time.monotonic() + delay_s, self._seq, fn))

    def _run_due(self) -> None:
        while self.timers and self.timers[0][0] <= time.monotonic():
            _, _, fn = heapq.heappop(self.timers)
            try:
                fn()
            except Exception as exc:  # noqa: BLE001 - a restore that failed is in the history
                self.note("restore_failed", None, repr(exc))

    def note(self, kind: str, boat: str | None, what: str) -> None:
        t = round(time.monotonic() - self.t0, 1)
        self.history.append({"t": t, "kind": kind, "boat": boat, "what": what})
        line = f"  {t:7.1f} s  {kind:<13} {boat or '':<4} {what}"
        self.cfg.log(line)
        with open(self.cfg.workdir / "history.txt", "a") as f:
            f.write(line + "\n")

    def kinds(self) -> list[str]:
        kinds = [
            k
            for k in KINDS
            if (self.cfg.fleet or k not in FLEET_KINDS) and k not in self.cfg.without
        ]
        if not self.root and "full_disk" in kinds:
            kinds.remove("full_disk")
        return kinds

    def fault(self) -> None:
        """Inject one fault of a seeded kind on a seeded boat that can take it."""
        kinds = self.kinds()
        for _ in range(20):
            kind = str(self.rng.choice(kinds))
            up = [v for v, b in self.boats.items() if b.up]
            if not up:
                break
            boat = self.boats[str(self.rng.choice(up))]
            delay = float(self.rng.uniform(1.0, 5.0))
            if getattr(self, f"_{kind}")(boat, delay) is not False:
                self.injected[kind] += 1
                return
        self.skipped["no target"] += 1

    def _daemon_kill(self, b: Boat, delay: float) -> None:
        b.kill()
        self.note("daemon_kill", b.name, f"kill -9; restarted in {delay:.1f} s")
        self.later(delay, lambda: None if b.lost else self._restart_daemon(b))

    def _restart_daemon(self, b: Boat) -> None:
        b.start()
        self.note("restart", b.name, "daemon started again")

    def _fleet_kill(self, b: Boat, delay: float) -> bool | None:
        return self._kill_service("fleet", "the fleet service", self.start_fleet, delay)

    def _router_kill(self, b: Boat, delay: float) -> bool | None:
        return self._kill_service("router", "the router", self.start_router, delay)

    def _kill_service(
        self, name: str, what: str, start: Callable[[], None], delay: float
    ) -> bool | None:
        """kill -9 of the shore process `name` (self.<name>), started again after `delay`."""
        proc = getattr(self, name)
        if proc is None or proc.poll() is not None:
            return False
        proc.kill()
        proc.wait()
        self._down.add(name)
        self.note(f"{name}_kill", None, f"kill -9 of {what}; restarted in {delay:.1f} s")
        self.later(delay, lambda: self._restart(name, start))
        return None

    def _undo(self, b: Boat, kind: str, fn: Callable[..., None], *args: Any) -> None:
        """A fault's end (unless its boat is lost meanwhile), in the history."""
        if not b.lost:
            fn(*args)
            self.note("undone", b.name, kind)

    def _restart(self, name: str, start: Callable[[], None]) -> None:
        self._down.discard(name)
        start()
        self.note("restart", None, f"the {name} started again")

    def _mavlink_cut(self, b: Boat, delay: float) -> bool | None:
        if not b.mavlink.up.is_set():
            return False
        b.mavlink.cut()
        self.note("mavlink_cut", b.name, f"MAVLink relay cut for {delay:.1f} s")
        self.later(delay, lambda: self._undo(b, "mavlink_cut", b.mavlink.restore))
        return None

    def _partition(self, b: Boat, delay: float) -> bool | None:
        if not b.zenoh.up.is_set():
            return False
        span = LEASE_S + FLEET["fleet.lease_margin_s"] + delay
        b.zenoh.cut()
        self.note("partition", b.name, f"Zenoh relay cut for {span:.1f} s (lease {LEASE_S} s)")
        self.later(span, lambda: self._undo(b, "partition", b.zenoh.restore))
        return None

    def _gps_outage(self, b: Boat, delay: float) -> None:
        b.truth.param_set("SIM_GPS1_ENABLE", 0)
        self.note("gps_outage", b.name, f"SIM_GPS1_ENABLE 0 for {delay:.1f} s")
        self.later(
            delay, lambda: self._undo(b, "gps_outage", b.truth.param_set, "SIM_GPS1_ENABLE", 1)
        )

    def _pump_refusal(self, b: Boat, delay: float) -> None:
        b.truth.param_set("RELAY1_FUNCTION", 0)
        self.note("pump_refusal", b.name, f"RELAY1_FUNCTION 0 for {delay:.1f} s")
        self.later(
            delay, lambda: self._undo(b, "pump_refusal", b.truth.param_set, "RELAY1_FUNCTION", 1)
        )

    def _bad_puts(self, b: Boat, delay: float) -> None:
        n = len(self.bad_ids)
        ids = [f"bad-{n + i}" for i in range(6)]
        self.bad_ids += ids
        key = f"usv/{b.name}/cmd/sample"
        land = np.argwhere(self.world.truth.cells == 1)[0]
        lat, lon = b.stack.cell_latlon((int(land[0]), int(land[1])))
        for payload in (
            b"not json",
            b'{"lat": NaN, "lon": 8.0}',
            b"\xff" * 64,
            json.dumps({"schema": 1, "lat": 91.0, "lon": 8.0}).encode(),
            json.dumps({"schema": 1, "lat": 0.0, "lon": 0.0}).encode(),
            json.dumps({"schema": 1, "lat": lat, "lon": lon}).encode(),
        ):
            self.session.put(f"{key}/{ids.pop()}", payload)
        self.note("bad_puts", b.name, "6 malformed / NaN / off-chart / on-land puts")

    def _full_disk(self, b: Boat, delay: float) -> bool | None:
        if b.disk is None or b.filler is not None:
            return False
        b.filler = fill(b.disk)
        self.note("full_disk", b.name, f"state directory filled for {delay:.1f} s")

        def free() -> None:
            if b.filler is not None:
                b.filler.unlink()
                b.filler = None

        self.later(delay, lambda: self._undo(b, "full_disk", free))
        return None

    def _boat_lost(self, b: Boat, delay: float) -> bool | None:
        if any(x.lost for x in self.boats.values()) or len(self.boats) < 2:
            return False
        b.lost = True
        b.truth.close()  # its track so far is kept; a dead simulator's socket is not read
        b.kill()
        b.stack.stop(b.stack.sim, signal.SIGKILL)
        self.note("boat_lost", b.name, "daemon and simulator killed for good")
        return None

    # --- the run --------------------------------------------------------------------------------
    def run(self) -> dict:
        cfg = self.cfg
        self.start()
        deadline = time.monotonic() + 300.0
        while not self.ready():
            if time.monotonic() > deadline:
                raise RuntimeError("the fleet never came up (every boat with a position)")
            time.sleep(1.0)
        stations = self.stations()
        ids = [s["task_id"] for s in stations]
        self.load(stations)
        t_load = time.monotonic()
        self.note("load", None, f"{len(ids)} stations: {self.routes}")
        next_fault = t_load + float(self.rng.exponential(cfg.fault_gap_s))
        only_lost_since: float | None = None
        ended = "timeout"
        while time.monotonic() - t_load < cfg.timeout_s:
            self._run_due()
            self.watch()
            now = time.monotonic()
            faults_left = self.inject and sum(self.injected.values()) < cfg.faults
            if faults_left and now >= next_fault:
                self.fault()
                next_fault = now + float(self.rng.exponential(cfg.fault_gap_s))
            try:
                left = self.open_stations(ids)
            except sqlite3.Error:
                left = {"?": None}  # a store being created or restarted: look again
            lost = {v for v, b in self.boats.items() if b.lost}
            if left and all(v in lost for v in left.values()):
                only_lost_since = only_lost_since or now
            else:
                only_lost_since = None
            settled = not left or (
                only_lost_since is not None and now - only_lost_since > LOST_GRACE_S
            )
            if settled and not self.timers:
                ended = "settled"
                break
            if any(b.sim_exited for b in self.boats.values()):
                ended = "a simulator exited"
                break
            time.sleep(0.3)
        campaign_s = time.monotonic() - t_load
        if self.inject and sum(self.injected.values()) < cfg.faults:
            self.skipped["campaign ended first"] += cfg.faults - sum(self.injected.values())
        violations = self.check(ids)
        return {
            "boats": cfg.boats,
            "stations": cfg.stations,
            "seed": cfg.seed,
            "fleet": cfg.fleet,
            "ended": ended,
            "campaign_s": round(campaign_s, 1),
            "faults_requested": cfg.faults if self.inject else 0,
            "faults": dict(self.injected),
            "skipped": dict(self.skipped),
            "routes": self.routes,
            "history": self.history,
            "violations": [dataclasses.asdict(v) for v in violations],
            "min_clearance_m": self.min_clearance,
            "open_in_fleet": self.open_in_fleet,
            "exits": self.exits,
            "samples": self.sample_counts,
        }

    # --- the checker ----------------------------------------------------------------------------
    def check(self, ids: list[str]) -> list[Violation]:
        records = [
            BoatRecords.read(v, b.state / "usvd.sqlite3", b.truth.points())
            for v, b in self.boats.items()
        ]
        fleet = (
            fleet_stations(self.cfg.workdir / "fleet" / "fleet.sqlite3") if self.cfg.fleet else None
        )
        crashes = [e["what"] for e in self.exits if e["crash"]]
        found = check(ids, records, fleet, self.world.truth, self.bad_ids, crashes)
        # sampled (or failed) by the boats' own records, yet never closed in the fleet's store
        # (a boat lost after its sample, before it could report): said, not an invariant
        self.open_in_fleet = {
            t: f"{st} to {boat}"
            for t, (st, boat, _) in (fleet or {}).items()
            if st in ("unassigned", "assigned")
        }
        self.sample_counts = {
            r.boat: sum(1 for _, st, _ in r.samples if st == "ok") for r in records
        }
        self.min_clearance = {
            r.boat: round(float(clearance(self.world.truth, r.track).min()), 2)
            for r in records
            if len(r.track)
        }
        return found


def soak(cfg: SoakConfig, faults: bool = True) -> dict:
    """One soak run (processes stopped at the end whatever happens)."""
    s = Soak(cfg, faults)
    try:
        return s.run()
    finally:
        s.close()


def fmt_clearance(report: dict) -> str:
    c = report.get("min_clearance_m") or {}
    return ", ".join(f"{v} {m:.2f} m" for v, m in c.items()) if c else "no track"
