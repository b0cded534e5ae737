"""The fleet service over real Zenoh sessions (a router on loopback), with stand-in boats that
answer the boat's fleet verbs as the daemon does (distances, sample_add, fleet_lease): bad
input refused with nothing stored or sent, one fleet service per fleet, a boat gone losing its
unstarted stations to the others, and dropping them when it is back."""

from __future__ import annotations

import asyncio
import json
import math
import subprocess
import sys
import threading
import time

import pytest
import zenoh

from tests.bus_daemon import free_port
from usvd.bus import rpc_call, wait_for, zenoh_config
from usvd.claim import VesselIdClash
from usvd.config import ZenohConfig, load_config
from usvd.fleet.service import FleetService
from usvd.fleet.store import FleetStore
from usvd.geo import LocalFrame
from usvd.messages import FleetStatusMsg

FRAME = LocalFrame(47.0, 8.0)


def latlon(x: float, y: float) -> dict:
    lat, lon = FRAME.to_geodetic(x, y)
    return {"lat": float(lat), "lon": float(lon)}


class StandInBoat:
    """A boat's fleet verbs over its own Zenoh session: straight-line distances (None to the
    points in `unreachable`), a queue of fleet stations, the lease's drop rule; with `takes`, it
    takes a granted station when on none (and is then on it: `active`). With `energy` (a
    `usvd.mission.battery.Budget`'s figures) its lease answer tells its battery, and its
    distances the straight way home to where it started."""

    def __init__(self, name: str, ep: str, xy=(0.0, 0.0), chart="chart-a", unreachable=(),
                 takes=False, energy=None):  # fmt: skip
        self.name, self.xy, self.chart, self.unreachable = name, xy, chart, set(unreachable)
        self.energy = energy
        self.takes, self.taken = takes, None
        self.tasks: dict[str, dict] = {}
        self.leases: list[dict] = []
        self.session = zenoh.open(zenoh_config(ZenohConfig(mode="client", connect=[ep])))
        self.queryable = self.session.declare_queryable(f"usv/{name}/rpc/*", self._on_query)
        self.token = None
        self.up()

    def up(self) -> None:
        self.token = self.session.liveliness().declare_token(f"usv/{self.name}/alive")

    def down(self) -> None:
        self.token.undeclare()

    def _on_query(self, q: zenoh.Query) -> None:
        verb = str(q.key_expr).rpartition("/")[2]
        body = json.loads(q.payload.to_bytes()) if q.payload is not None else {}
        reply = {"schema": 1, "ok": True}
        if verb == "distances":
            pts = [(p["id"], FRAME.to_enu(p["lat"], p["lon"])) for p in body["points"]]
            allp = [("", self.xy), *pts]
            reply |= {"chart": self.chart, "refused": {}, "matrix": [
                [None if self.unreachable & {a, b} else math.dist(p, r) for b, r in allp]
                for a, p in allp]}  # fmt: skip
            if self.energy is not None:
                reply["home_m"] = [math.dist(p, self.xy) for _, p in allp]
        elif verb == "sample_add":
            self.tasks[body["task_id"]] = {"epoch": body["epoch"], "status": "queued"}
        elif verb == "fleet_lease":
            self.leases.append(body)
            for t, task in self.tasks.items():
                if task["status"] == "queued" and body["held"].get(t) != task["epoch"]:
                    task["status"] = "cancelled"
            on = [t for t, v in self.tasks.items() if v["status"] == "active"]
            for t, epoch in body["grants"].items():
                task = self.tasks.get(t)
                if self.takes and not on and task and task == {"epoch": epoch, "status": "queued"}:
                    task["status"], self.taken, on = "active", t, [t]
            tasks = [{"task_id": t, **v, "note": ""} for t, v in self.tasks.items()]
            reply |= {"tasks": tasks, "taken": self.taken, "state": "idle", "halted": False,
                      "chart": self.chart, "position": list(FRAME.to_geodetic(*self.xy)),
                      "bottles_left": None, "energy": self.energy}  # fmt: skip
        else:
            reply = {"schema": 1, "ok": False, "error": f"unknown rpc {verb!r}"}
        q.reply(str(q.key_expr), json.dumps(reply))
        q.drop()

    def queued(self) -> set[str]:
        return {t for t, v in self.tasks.items() if v["status"] == "queued"}

    def close(self) -> None:
        self.session.close()


class Running:
    """A FleetService on a loop of its own (thread), like `usvd fleet serve`."""

    def __init__(self, cfg, path) -> None:
        self.store = FleetStore(path)
        self.service = FleetService(cfg, self.store)
        self.loop = asyncio.new_event_loop()
        self.stop = asyncio.Event()
        self.error: BaseException | None = None
        self.started = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()
        assert self.started.wait(60)

    def _run(self) -> None:
        asyncio.set_event_loop(self.loop)

        async def main():
            try:
                await self.service.start()
            except BaseException as e:  # noqa: BLE001 - the test looks at it
                self.error = e
                self.started.set()
                return
            self.started.set()
            try:
                await self.service.run(self.stop)
            finally:
                await self.service.close()

        self.loop.run_until_complete(main())

    def close(self) -> None:
        self.loop.call_soon_threadsafe(self.stop.set)
        self.thread.join(20)
        self.store.close()


@pytest.fixture
def net(tmp_path):
    """A router on loopback; factories for stand-in boats and fleet services; a shore."""
    ep = f"tcp/127.0.0.1:{free_port()}"
    router = zenoh.open(zenoh_config(ZenohConfig(mode="router", listen=[ep])))
    made: list = []

    def boat(name, **kw) -> StandInBoat:
        made.append(StandInBoat(name, ep, **kw))
        return made[-1]

    def fleet(name="f.sqlite3", **keys) -> Running:
        cfg = load_config(None, {"zenoh.mode": "client", "zenoh.connect": [ep],
                                 "fleet.renew_s": 0.3, "fleet.lease_s": 1.5,
                                 "fleet.lease_margin_s": 0.5, "fleet.rpc_timeout_s": 1.0,
                                 "fleet.allocate_time_s": 0.3, **keys})  # fmt: skip
        made.append(Running(cfg, tmp_path / name))
        return made[-1]

    shore = zenoh.open(zenoh_config(ZenohConfig(mode="client", connect=[ep])))

    def rpc(verb, payload=None, timeout_s=20.0):
        return rpc_call(shore, "fleet", verb, payload, timeout_s)

    rpc.ep = ep

    yield boat, fleet, rpc
    shore.close()
    for m in reversed(made):
        m.close()
    router.close()


def campaign(name="c1", n=4, **kw) -> dict:
    pts = [latlon(20.0 * i, 0.0) for i in range(n)]
    return {"name": name, "stations": [{"task_id": f"{name}-{i}", **p} for i, p in
                                       enumerate(pts)], **kw}  # fmt: skip


def shore_campaign(rpc, *args: str, timeout_s: float = 20) -> subprocess.CompletedProcess:
    """`usvd shore campaign ARGS` against the net's router, as a user runs it."""
    cmd = [sys.executable, "-m", "usvd.cli", "shore", "--connect", rpc.ep, "--mode", "client",
           "--timeout", str(timeout_s), "campaign", *args]  # fmt: skip
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120)


def alive(rpc, *names) -> bool:
    boats = rpc("status").get("boats") or {}
    return all((boats.get(n) or {}).get("position") for n in names)


def test_bad_loads_are_refused_and_store_or_send_nothing(net):
    boat, fleet, rpc = net
    a, b = boat("a", xy=(0.0, 0.0)), boat("b", xy=(60.0, 0.0), unreachable={"c1-3"})
    f = fleet()
    assert wait_for(lambda: alive(rpc, "a", "b"), 30, step_s=0.2)
    reply = rpc("load", campaign(boats=["a", "zz"]))
    assert not reply["ok"] and "no boat zz in the fleet" in reply["error"]
    a.unreachable.add("c1-3")  # now nobody reaches c1-3
    reply = rpc("load", campaign())
    assert not reply["ok"] and "c1-3: no boat can reach it over water" in reply["error"]
    assert reply["refused"][0]["task_id"] == "c1-3"
    assert f.store.campaigns() == [] and a.tasks == {} and b.tasks == {}
    a.unreachable.clear()
    reply = rpc("load", campaign())
    assert reply["ok"], reply
    assert "c1-3" in reply["routes"]["a"]  # only a reaches it
    twice = rpc("load", campaign(n=2))
    assert not twice["ok"] and "already loaded" in twice["error"]
    other = rpc("load", {"name": "c2", "stations": campaign()["stations"][:1]})
    assert not other["ok"] and "c1-0 (campaign c1)" in other["error"]
    assert [c["name"] for c in f.store.campaigns()] == ["c1"]
    assert len(f.store.stations()) == 4 and len(a.tasks) + len(b.tasks) == 4


def test_a_boat_whose_chart_differs_is_left_out_and_said_so(net):
    boat, fleet, rpc = net
    boat("a"), boat("b", xy=(50.0, 0.0))
    odd = boat("odd", xy=(30.0, 0.0), chart="chart-b")
    f = fleet()
    assert wait_for(lambda: alive(rpc, "a", "b", "odd"), 30, step_s=0.2)
    reply = rpc("load", campaign(n=6))
    assert reply["ok"], reply
    assert "differs" in reply["left_out"]["odd"] and "odd" not in reply["routes"]
    assert odd.tasks == {}
    assert any(e["kind"] in ("chart_differs", "boat_unfit") and "chart" in e["message"]
               for e in f.store.events())  # fmt: skip


def test_a_second_fleet_service_for_the_same_fleet_refuses_to_start(net):
    boat, fleet, rpc = net
    fleet("one.sqlite3")
    second = fleet("two.sqlite3")
    assert isinstance(second.error, VesselIdClash)
    assert rpc("status")["ok"]  # the first one goes on


def test_a_gone_boat_loses_its_unstarted_stations_after_the_lease_and_drops_them_when_back(net):
    boat, fleet, rpc = net
    a, b = boat("a", xy=(0.0, 0.0)), boat("b", xy=(60.0, 0.0))
    f = fleet()
    assert wait_for(lambda: alive(rpc, "a", "b"), 30, step_s=0.2)
    reply = rpc("load", campaign(n=4))
    assert reply["ok"] and reply["routes"]["a"] and reply["routes"]["b"], reply
    mine = set(reply["routes"]["a"])
    assert wait_for(lambda: a.queued() == mine, 10)
    cut_at = time.time() + 1.5 + 0.5  # not released before the lease and its margin ran out
    a.queryable.undeclare()  # cut off: no answer, no token
    a.down()
    # a renewal in flight at the cut may have granted it one: that one stays a's (it may be
    # on it), the others go to b
    limbo = {s.station_id for s in f.store.stations() if s.boat == "a" and s.granted}
    moved = mine - limbo
    assert len(limbo) <= 1 and moved
    assert wait_for(lambda: b.queued() >= moved, 20), (b.tasks, f.store.events()[-5:])
    st = {s.station_id: s for s in f.store.stations()}
    assert all(st[i].boat == "b" and st[i].epoch > reply["epochs"][i] for i in moved)
    assert not any(e["kind"] == "released" and e["station"] in moved and e["utc"] < cut_at
                   for e in f.store.events())  # fmt: skip
    a.queryable = a.session.declare_queryable("usv/a/rpc/*", a._on_query)
    a.up()
    assert wait_for(lambda: a.queued() == limbo, 20), a.tasks  # dropped: held elsewhere now
    assert {v["status"] for t, v in a.tasks.items() if t in moved} == {"cancelled"}


def test_usvd_shore_campaign_load_and_status_with_fleet(net, tmp_path):
    boat, fleet, rpc = net
    a, b = boat("a"), boat("b", xy=(60.0, 0.0))
    fleet()
    assert wait_for(lambda: alive(rpc, "a", "b"), 30, step_s=0.2)
    csv = tmp_path / "pond.csv"
    rows = [f"p{i},{p['lat']:.7f},{p['lon']:.7f}" for i, p in
            enumerate(latlon(15.0 * i, 5.0) for i in range(5))]  # fmt: skip
    csv.write_text("id,lat,lon\n" + "\n".join(rows) + "\n")

    def shore(*args):
        return shore_campaign(rpc, *args, timeout_s=60)

    r = shore("load", str(csv), "--fleet")
    assert r.returncode == 0, r.stderr
    reply = json.loads(r.stdout)
    assert sorted(t for route in reply["routes"].values() for t in route) == [
        f"p{i}" for i in range(5)]  # fmt: skip
    assert len(a.tasks) + len(b.tasks) == 5
    r = shore("status", "--fleet")
    assert r.returncode == 0 and "p4" in r.stdout and "boat a " in r.stdout, r.stdout
    again = shore("load", str(csv), "--fleet")
    assert again.returncode == 1 and "already loaded" in again.stderr
    r = shore("cancel", "pond", "--fleet")
    assert r.returncode == 0 and json.loads(r.stdout)["campaign"] == "pond"


def cut(boat: StandInBoat) -> None:
    """No answer, no token: killed, or cut off from shore."""
    boat.queryable.undeclare()
    boat.down()


def back(boat: StandInBoat) -> None:
    boat.queryable = boat.session.declare_queryable(f"usv/{boat.name}/rpc/*", boat._on_query)
    boat.up()


IN_DOUBT_S = 4.0  # > lease_s + lease_margin_s + rpc_timeout_s of `net` (3 s)


def station(f: Running, sid: str):
    return next(s for s in f.store.stations() if s.station_id == sid)


def lost_on_its_station(net):
    """a takes c1-0 (the one station, beside it) and is lost: b, alive and fit, never gets it."""
    boat, fleet, rpc = net
    a, b = boat("a", xy=(0.0, 0.0), takes=True), boat("b", xy=(500.0, 0.0))
    f = fleet(**{"fleet.in_doubt_after_s": IN_DOUBT_S})
    assert wait_for(lambda: alive(rpc, "a", "b"), 30, step_s=0.2)
    reply = rpc("load", campaign(n=1))
    assert reply["ok"] and reply["routes"]["a"] == ["c1-0"], reply
    assert wait_for(lambda: station(f, "c1-0").started, 20), f.store.stations()
    assert a.tasks["c1-0"]["status"] == "active"
    lost_at = time.monotonic()
    cut(a)
    assert wait_for(lambda: station(f, "c1-0").status == "failed", 30), f.store.events()[-5:]
    assert time.monotonic() - lost_at > IN_DOUBT_S - 0.5  # not given up before the bound
    st = station(f, "c1-0")
    assert st.in_doubt and (st.boat, st.epoch) == ("a", reply["epochs"]["c1-0"])
    assert st.note == ("boat a lost while holding it: outcome unknown, not reassigned so it"
                       " cannot be sampled twice")  # fmt: skip
    assert f.store.campaigns()[0]["status"] == "done"
    events = rpc("status")["events"]
    assert any(e["kind"] == "in_doubt" and e["station"] == "c1-0" for e in events)
    assert b.tasks == {}
    return a, b, f, rpc, reply["epochs"]["c1-0"]


def test_a_boat_lost_on_its_station_leaves_it_failed_in_doubt_and_its_report_wins_when_back(net):
    a, b, f, rpc, epoch = lost_on_its_station(net)
    time.sleep(1.0)  # rounds go on: nothing reassigns it
    assert b.tasks == {} and station(f, "c1-0").status == "failed"
    a.tasks["c1-0"]["status"] = "done"  # it was only cut off, and finished it
    back(a)
    assert wait_for(lambda: station(f, "c1-0").status == "done", 20), f.store.events()[-5:]
    assert not station(f, "c1-0").in_doubt and b.tasks == {}
    settled = [e for e in f.store.events() if e["kind"] == "in_doubt_settled"]
    assert len(settled) == 1 and "c1-0 done by a" in settled[0]["message"]


def test_an_operator_releases_a_station_in_doubt_and_only_then_it_is_reassigned(net):
    a, b, f, rpc, epoch = lost_on_its_station(net)
    for bad, why in [({"campaign": "c1", "station": "zz"}, "no station 'zz' in campaign 'c1'"),
                     ({"campaign": "c1"}, "station"), (None, "")]:  # fmt: skip
        reply = rpc("release", bad)
        assert not reply["ok"] and why in reply["error"], reply
    assert station(f, "c1-0").status == "failed" and b.tasks == {}

    def shore(*args):
        return shore_campaign(rpc, *args)

    r = shore("release", "c1", "c1-0", "--fleet")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert (out["campaign"], out["station"], out["was"]) == ("c1", "c1-0", "a")
    assert wait_for(lambda: "c1-0" in b.queued(), 20), (b.tasks, f.store.events()[-5:])
    st = station(f, "c1-0")
    assert (st.status, st.boat, st.in_doubt) == ("assigned", "b", False) and st.epoch > epoch
    assert f.store.campaigns()[0]["status"] == "active"
    again = shore("release", "c1", "c1-0", "--fleet")
    assert again.returncode == 1 and "is not in doubt" in again.stderr


def test_the_fleets_status_is_published_with_each_boats_stations_in_order_and_reassignments(net):
    boat, fleet, rpc = net
    a, _ = boat("a", xy=(0.0, 0.0)), boat("b", xy=(60.0, 0.0))
    f = fleet()
    viewer = zenoh.open(zenoh_config(ZenohConfig(mode="client", connect=[rpc.ep])))
    heard: list[FleetStatusMsg] = []
    sub = viewer.declare_subscriber(
        "usv/fleet/status", lambda s: heard.append(FleetStatusMsg.model_validate_json(
            s.payload.to_bytes())))  # fmt: skip
    try:
        assert wait_for(lambda: alive(rpc, "a", "b"), 30, step_s=0.2)
        reply = rpc("load", campaign(n=6))
        assert reply["ok"], reply
        routes = reply["routes"]

        def order(msg: FleetStatusMsg) -> dict[str, list[str]]:
            out: dict[str, list[str]] = {}
            for s in sorted((s for s in msg.stations if s.order), key=lambda s: s.order):
                out.setdefault(s.boat, []).append(s.station_id)
            return out

        assert wait_for(lambda: heard and order(heard[-1]) == {k: v for k, v in routes.items()
                                                              if v}, 10)  # fmt: skip
        msg = heard[-1]
        assert msg.fleet == "fleet" and msg.campaigns[0].stations == 6
        assert msg.boats["a"].alive and msg.boats["a"].remaining == len(routes["a"])
        assert msg.eta_s == max(b.remaining_s for b in msg.boats.values()) and msg.eta_s > 0
        # a dashboard that joins now asks the queryable
        got = [r.ok.payload.to_bytes() for r in viewer.get("usv/fleet/status", timeout=5)]
        assert FleetStatusMsg.model_validate_json(got[0]).stations == msg.stations
        cut(a)
        limbo = {s.station_id for s in f.store.stations() if s.boat == "a" and s.granted}
        moved = set(routes["a"]) - limbo

        def reassigned(m: FleetStatusMsg) -> set[str]:
            return {e.station for e in m.events if e.kind == "reassigned" and e.boat == "b"}

        assert wait_for(lambda: reassigned(heard[-1]) >= moved, 20), heard[-1].events
        last = heard[-1]
        assert set(order(last)["b"]) >= moved and not last.boats["a"].alive
        assert sorted(s.order for s in last.stations if s.boat == "b" and s.order) == list(
            range(1, len(order(last)["b"]) + 1))  # fmt: skip
    finally:
        sub.undeclare()
        viewer.close()


def battery(usable_mah: float) -> dict:
    """A battery's figures as the boat tells them: 1 mAh a metre, holding free."""
    return {"usable_mah": usable_mah, "per_m_mah": 1.0, "per_s_mah": 0.0, "capacity_mah": 1000.0}


def test_a_station_no_battery_holds_stays_unassigned_with_its_reason_until_a_fresh_battery(net):
    boat, fleet, rpc = net
    a = boat("a", xy=(0.0, 0.0), energy=battery(200.0))
    b = boat("b", xy=(10.0, 0.0), energy=battery(60.0))
    f = fleet()
    assert wait_for(lambda: alive(rpc, "a", "b"), 30, step_s=0.2)
    stations = campaign(n=4)["stations"] + [{"task_id": "far", **latlon(300.0, 0.0)}]
    reply = rpc("load", {"name": "c1", "stations": stations})
    assert reply["ok"], reply
    why = reply["unallocated"]["far"]
    assert why.startswith("no boat's battery has room for it: a needs 600 mAh"), why
    assert sorted(t for r in reply["routes"].values() for t in r) == [f"c1-{i}" for i in range(4)]
    # b (60 mAh: 30 m out and home) takes only what is within 30 m of its start, home included
    assert all(i in ("c1-0", "c1-1", "c1-2") for i in reply["routes"]["b"]), reply["routes"]
    assert reply["routes"]["a"]  # a has the rest within its 200 mAh
    status = rpc("status")
    st = {s["station_id"]: s for s in status["stations"]}
    assert (st["far"]["status"], st["far"]["note"]) == ("unassigned", why)
    assert status["boats"]["a"]["planned_need_mah"] <= 200.0
    assert status["boats"]["b"]["energy"]["usable_mah"] == 60.0
    shown = shore_campaign(rpc, "status", "--fleet")
    assert shown.returncode == 0, shown.stderr
    assert f"far            unassigned boat=- epoch=None {why}" in shown.stdout, shown.stdout
    assert "battery 60 mAh usable, its route needs" in shown.stdout
    time.sleep(1.5)  # rounds go on (renew_s 0.3): the same boats, no more room: no new try
    said = [e for e in f.store.events() if e["kind"] == "unallocated"]
    assert len(said) == 1 and said[0]["station"] == "far" and why in said[0]["message"]
    assert "far" not in a.tasks and "far" not in b.tasks
    b.energy = battery(900.0)  # b's battery swapped: 900 mAh usable
    assert wait_for(lambda: "far" in b.queued(), 20), (b.tasks, f.store.events()[-5:])
    far = station(f, "far")
    assert (far.status, far.boat) == ("assigned", "b")
    assert [e for e in f.store.events() if e["kind"] == "unallocated"] == said


def test_a_boat_that_learned_it_uses_less_gets_the_station_left_out_once_its_own_are_done(net):
    boat, fleet, rpc = net
    a = boat("a", xy=(0.0, 0.0), energy=battery(200.0))
    f = fleet()
    assert wait_for(lambda: alive(rpc, "a"), 30, step_s=0.2)
    stations = campaign(n=2)["stations"] + [{"task_id": "far", **latlon(300.0, 0.0)}]
    reply = rpc("load", {"name": "c1", "stations": stations})
    assert reply["ok"] and list(reply["unallocated"]) == ["far"], reply
    assert wait_for(lambda: a.queued() == {"c1-0", "c1-1"}, 10), a.tasks
    a.energy = {**battery(200.0), "per_m_mah": 0.3}  # learned: 600 m is 180 mAh
    time.sleep(1.0)  # no more charge than before, and it is still busy: not tried again
    assert station(f, "far").status == "unassigned" and "far" not in a.tasks
    for t in ("c1-0", "c1-1"):
        a.tasks[t]["status"] = "done"
    assert wait_for(lambda: "far" in a.queued(), 20), (a.tasks, f.store.events()[-5:])
    assert f.store.campaigns()[0]["status"] == "active"


def test_battery_figures_a_boat_says_wrong_limit_nothing_and_are_logged(caplog):
    from usvd.fleet.service import _budget

    good = battery(200.0)
    assert _budget("a", good).usable_mah == 200.0 and _budget("a", None) is None
    for bad in ({**good, "usable_mah": float("nan")}, {**good, "per_m_mah": "lots"},
                {"usable_mah": 1.0}, "full", [1, 2]):  # fmt: skip
        assert _budget("a", bad) is None
    assert sum("boat a: its battery figures" in r.getMessage() for r in caplog.records) == 5
