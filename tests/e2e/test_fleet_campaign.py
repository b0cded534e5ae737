"""One campaign for three boats: `usvd router`, three simulated boats whose daemons are its
clients, and `usvd fleet serve` putting a 12-station campaign to them. One boat is killed for
good midway: the others do its unstarted stations. One boat's Zenoh link is cut (a TCP relay)
for longer than the lease while it works: it finishes its station and starts no other, the
others take its stations, and when it is back nothing is sampled twice."""

from __future__ import annotations

import contextlib
import dataclasses
import signal
import sqlite3
import subprocess
import sys
import time
from collections import Counter

import pytest

from sim.world import from_art
from tests.bus_daemon import free_port
from tests.e2e.conftest import new_stack
from tests.e2e.tcp_proxy import TcpProxy
from tests.test_access import write_config
from tests.test_router import Router
from usvd.bus import rpc_call, wait_for
from usvd.config import ZenohConfig
from usvd.shore import open_session

pytestmark = pytest.mark.alone  # three boats, a router and the fleet service

VESSELS = ("f1", "f2", "f3")
LEASE_S = 10.0  # wall seconds (the boats' monotonic clocks); the sim runs at x10
FLEET = {"fleet.lease_s": LEASE_S, "fleet.lease_margin_s": 1.0, "fleet.renew_s": 1.0,
         "fleet.rpc_timeout_s": 5.0, "fleet.allocate_time_s": 0.5}  # fmt: skip
MISSION = {"hold_still_s": 10.0, "pump_s": 10.0}  # 2 s of wall time at each station
# an open pond, 60 m across: this test is about the fleet, not about planning
POND = from_art("pond", "\n".join(
    ["#" * 30, *["#" + "." * 28 + "#"] * 12, "#" + "." * 13 + "S" + "." * 14 + "#",
     *["#" + "." * 28 + "#"] * 14, "#" + "." * 27 + "G" + "#", "#" * 30]
), resolution=2.0)  # fmt: skip
STARTS = {"f1": (4, 4), "f2": (15, 14), "f3": (25, 25)}
STATIONS = [(r, c) for r in (5, 12, 19, 26) for c in (6, 15, 24)]  # 12 cells, ~14-18 m apart


class Fleet:
    """Router, boats and the fleet service as processes; a shore session to the router."""

    def __init__(self, tmp_path, cut: str | None = None) -> None:
        self.tmp = tmp_path
        self.port = free_port()
        self.ep = f"tcp/127.0.0.1:{self.port}"
        self.router = Router("--listen", self.ep)
        assert self.router.saw("listening on tcp/"), self.router.lines
        self.proxy = TcpProxy(self.port) if cut else None
        self.stacks = {}
        for v in VESSELS:
            via = self.proxy.port if v == cut else self.port
            extra = {"zenoh.mode": "client", "zenoh.connect": [f"tcp/127.0.0.1:{via}"],
                     "zenoh.listen": [], **FLEET}  # fmt: skip
            world = dataclasses.replace(POND, start=STARTS[v])
            self.stacks[v] = new_stack(
                tmp_path / v, world, vessel_id=v, extra=extra, mission=MISSION,
                sim_args=["--gps-fix-after", "1", "--ekf-after", "3"],
            )  # fmt: skip
            self.stacks[v].start_sim()
        for v in VESSELS:
            self.stacks[v].start_daemon()
        cfg = write_config(
            tmp_path / "fleet.toml", state_dir=str(tmp_path / "fleet"),
            **{"zenoh.mode": "client", "zenoh.connect": [self.ep], "zenoh.listen": [], **FLEET,
               **{f"mission.{k}": x for k, x in MISSION.items()},
               "mission.cruise_speed_m_s": 2.0},
        )  # fmt: skip
        self.fleet_log = open(tmp_path / "fleet.log", "ab")  # noqa: SIM115 - closed in close()
        self.fleet = subprocess.Popen(
            [sys.executable, "-m", "usvd.cli", "fleet", "serve", "--config", str(cfg)],
            stdout=self.fleet_log, stderr=subprocess.STDOUT,
        )  # fmt: skip
        self.session = open_session(ZenohConfig(mode="client", connect=[self.ep]))

    def rpc(self, verb: str, payload: dict | None = None, timeout_s: float = 10.0) -> dict:
        return rpc_call(self.session, "fleet", verb, payload, timeout_s)

    def status(self) -> dict:
        return self.rpc("status")

    def stations(self) -> dict[str, dict]:
        return {s["station_id"]: s for s in self.status().get("stations") or []}

    def ready(self) -> bool:
        boats = self.status().get("boats") or {}
        return all((boats.get(v) or {}).get("position") for v in VESSELS)

    def load(self) -> dict:
        pts = [self.stacks["f1"].cell_latlon(c) for c in STATIONS]
        stations = [{"task_id": f"s{i:02d}", "lat": la, "lon": lo} for i, (la, lo) in
                    enumerate(pts)]  # fmt: skip
        return self.rpc("load", {"name": "pond12", "stations": stations}, timeout_s=60)

    def sampled(self) -> dict[str, list[str]]:
        """Each boat's sample records with a confirmed pump (status ok), from its own store."""
        out = {}
        for v, st in self.stacks.items():
            db = sqlite3.connect(f"file:{st.workdir / 'state' / 'usvd.sqlite3'}?mode=ro", uri=True)
            with contextlib.closing(db):
                out[v] = [r[0] for r in db.execute("SELECT task_id FROM samples WHERE status='ok'")]
        return out

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.session.close()
        if self.fleet.poll() is None:
            self.fleet.send_signal(signal.SIGTERM)
            try:
                self.fleet.wait(10)
            except subprocess.TimeoutExpired:
                self.fleet.kill()
        self.fleet_log.close()
        for st in self.stacks.values():
            st.close()
        if self.proxy is not None:
            self.proxy.close()
        self.router.stop()


def once_each(fleet: Fleet, ids: list[str]) -> Counter:
    counts = Counter(t for got in fleet.sampled().values() for t in got)
    assert all(n == 1 for n in counts.values()), counts
    return counts


@pytest.fixture
def fleet_of(tmp_path):
    made: list[Fleet] = []

    def make(**kw) -> Fleet:
        made.append(Fleet(tmp_path, **kw))
        return made[-1]

    yield make
    for f in made:
        f.close()


@pytest.mark.timeout(600)
def test_a_boat_killed_for_good_midway_its_unstarted_stations_are_done_by_the_others(fleet_of):
    fleet = fleet_of()
    assert wait_for(fleet.ready, 240, step_s=1.0), fleet.status()
    reply = fleet.load()
    assert reply["ok"], reply
    ids = sorted(i for r in reply["routes"].values() for i in r)
    assert ids == [f"s{i:02d}" for i in range(12)]  # every station to one boat
    assert all(len(r) >= 2 for r in reply["routes"].values()), reply["routes"]  # all three work
    victim = max(reply["routes"], key=lambda v: len(reply["routes"][v]))
    mine = reply["routes"][victim]

    def victim_done_one() -> bool:
        st = fleet.stations()
        return any(st[i]["status"] == "done" for i in mine)

    assert wait_for(victim_done_one, 120, step_s=0.5), fleet.stations()
    stack = fleet.stacks[victim]
    stack.stop(stack.daemon, signal.SIGKILL)
    stack.stop(stack.sim, signal.SIGKILL)
    at_kill = fleet.stations()
    unstarted = [i for i in mine
                 if at_kill[i]["status"] == "assigned" and not at_kill[i]["started"]]  # fmt: skip
    assert unstarted, at_kill  # it had stations it never took

    def settled() -> bool:
        st = fleet.stations()
        open_ = [s for s in st.values() if s["status"] not in ("done", "failed")]
        # what is left is at most the station the victim was on, or was granted in a renewal
        # whose answer was lost: it may be on it, so its outcome is the boat's to tell
        return all(s["boat"] == victim and (s["started"] or s["granted"]) for s in open_)

    assert wait_for(settled, 240, step_s=1.0), fleet.stations()
    final = fleet.stations()
    # the station it was on when killed (or granted in a renewal whose answer was lost): the
    # fleet cannot know how it went (a boat cut off would finish it), so nobody else samples it
    lost = [i for i in ids if final[i]["status"] != "done"]
    assert len(lost) <= 1, lost
    moved = [i for i in unstarted if i not in lost]
    assert moved, (unstarted, lost)
    for i in moved:  # done by another boat, at a newer epoch
        assert final[i]["status"] == "done" and final[i]["boat"] != victim, final[i]
        assert final[i]["epoch"] > at_kill[i]["epoch"]
    counts = once_each(fleet, ids)  # no station sampled twice, by anyone
    sampled = fleet.sampled()
    others = {t for v, got in sampled.items() if v != victim for t in got}
    assert not others & set(lost), (lost, sampled)
    assert all(counts[i] == 1 for i in ids if i not in lost), counts
    kinds = Counter(e["kind"] for e in fleet.status()["events"])
    assert kinds["released"] >= len(moved) and kinds["reassigned"] >= len(moved)


@pytest.mark.timeout(600)
def test_a_boat_cut_off_longer_than_the_lease_finishes_its_station_and_starts_no_other(fleet_of):
    cut = "f2"
    fleet = fleet_of(cut=cut)
    assert wait_for(fleet.ready, 240, step_s=1.0), fleet.status()
    reply = fleet.load()
    assert reply["ok"], reply
    ids = sorted(i for r in reply["routes"].values() for i in r)

    def working() -> str | None:
        """The station the cut boat is on, while it still has unstarted ones."""
        st = [s for s in fleet.stations().values() if s["boat"] == cut]
        on = [s for s in st if s["status"] == "assigned" and s["started"]]
        rest = [s for s in st if s["status"] == "assigned" and not s["started"]]
        return on[0]["station_id"] if on and rest else None

    assert wait_for(lambda: working() is not None, 120, step_s=0.3), fleet.stations()
    current = working()
    fleet.proxy.cut()
    cut_at = time.time()
    before = fleet.stations()
    theirs = [i for i, s in before.items()
              if s["boat"] == cut and s["status"] == "assigned" and not s["started"]]  # fmt: skip

    def taken_over() -> bool:
        st = fleet.stations()
        return all(st[i]["boat"] != cut for i in theirs)

    assert wait_for(taken_over, 60, step_s=0.5), fleet.stations()
    assert time.time() - cut_at > LEASE_S  # not before its lease could have run out
    time.sleep(2.0)  # a while longer cut off, still working on its own
    fleet.proxy.restore()
    restored_at = time.time()

    def all_done() -> bool:
        return all(s["status"] == "done" for s in fleet.stations().values())

    assert wait_for(all_done, 240, step_s=1.0), fleet.stations()
    once_each(fleet, ids)
    assert sorted(t for got in fleet.sampled().values() for t in got) == ids  # each once
    assert current in fleet.sampled()[cut]  # it finished the station it was on
    db = sqlite3.connect(f"file:{fleet.stacks[cut].workdir / 'state' / 'usvd.sqlite3'}?mode=ro",
                         uri=True)  # fmt: skip
    with contextlib.closing(db):
        started = [(t, s) for t, s in db.execute("SELECT task_id, started FROM samples")]
        dropped = [t for (t,) in db.execute("SELECT task_id FROM tasks WHERE"
                                            " status='cancelled' AND note LIKE 'reassigned%'")]
    # no sample begun while it was cut off, after the station it was on
    assert not [t for t, s in started if cut_at + LEASE_S < s < restored_at and t != current]
    final = fleet.stations()
    # what the others took and kept it dropped. Any of them may come back to it once it is
    # back and nearest (in one CI run all three did, at newer epochs, sampled once each):
    # the take-over itself is `taken_over` above
    moved = [i for i in theirs if final[i]["boat"] != cut]
    assert sorted(dropped) == sorted(moved)
