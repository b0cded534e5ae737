"""The Zenoh bus between two processes over TCP on loopback: a bus-only boat
(`tests/bus_daemon.py`, ShoreBus + a real SQLite store) and a shore session in the test."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest
import zenoh

from tests.bus_daemon import Boat, free_port
from usvd.bus import rpc_call, wait_for, zenoh_config
from usvd.config import ZenohConfig
from usvd.messages import MapSnapshot, keys
from usvd.mission.store import MissionStore, TaskStatus

V = "t1"
K = keys(V)


class Shore:
    """A shore session connected to the boat; collects events and liveliness changes."""

    def __init__(self, port: int) -> None:
        zc = ZenohConfig(connect=[f"tcp/127.0.0.1:{port}"], multicast_scouting=False)
        self.session = zenoh.open(zenoh_config(zc))
        self.events: list[dict] = []
        self.alive: list[tuple[str, str]] = []
        self._subs = [
            self.session.declare_subscriber(
                K.events, lambda s: self.events.append(json.loads(s.payload.to_bytes()))
            ),
            self.session.liveliness().declare_subscriber(
                K.alive,
                lambda s: self.alive.append((str(s.key_expr), str(s.kind))),
                history=True,
            ),
        ]

    def rejected(self, key: str) -> list[dict]:
        return [e for e in self.events if e["kind"] == "command_rejected" and e["key"] == key]

    def accepted(self, key: str) -> list[dict]:
        return [e for e in self.events if e["kind"] == "command_accepted" and e["key"] == key]

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()
        self.session.close()


@pytest.fixture(scope="module")
def link(tmp_path_factory):
    port = free_port()
    state = tmp_path_factory.mktemp("boat")
    boat = Boat(state, port, V)
    boat.port = port
    shore = None
    try:
        assert boat.wait_line(lambda x: x == "READY"), boat.lines
        shore = Shore(port)
        assert wait_for(lambda: shore.alive, 10), "boat liveliness token not seen"
        yield boat, shore
    finally:
        if shore is not None:
            shore.close()
        boat.stop()


def stored(boat: Boat) -> dict[str, TaskStatus]:
    with MissionStore.open(boat.state_dir, recover=False) as s:
        return {t.task_id: t.status for t in s.tasks()}


def test_liveliness_token_is_seen(link):
    _, shore = link
    assert (K.alive, "SampleKind.PUT") in shore.alive


def test_put_sample_reaches_handler_validated_and_is_stored(link):
    boat, shore = link
    shore.session.put(K.sample("p1"), json.dumps({"schema": 1, "lat": 47.5, "lon": 8.25}))
    assert wait_for(lambda: shore.accepted(K.sample("p1")), 10), shore.events
    call = boat.call("sample", lambda c: c["cmd"]["task_id"] == "p1")
    assert len([c for c in boat.calls("sample") if c["cmd"]["task_id"] == "p1"]) == 1
    assert call["cmd"] == {
        "schema": 1,
        "task_id": "p1",
        "lat": 47.5,
        "lon": 8.25,
        "depth_m": None,
        "hold_s": None,
        "pump_s": None,
        "priority": 0,
        "campaign": None,
        "epoch": None,
    }
    assert shore.accepted(K.sample("p1"))[0]["data"]["result"] == {
        "task_id": "p1",
        "result": "added",
    }
    assert stored(boat)["p1"] == TaskStatus.QUEUED


BAD_PUTS = [
    (K.sample("b1"), b"not json at all", "not JSON"),
    (K.sample("b2"), b'{"lat": NaN, "lon": 8.0}', "NaN is not valid JSON"),
    (K.sample("b3"), b'{"lat": 47.0}', "lon: Field required"),
    (K.sample("b4"), b'{"lat": "47.0", "lon": 8.0}', "lat: Input should be a valid number"),
    (K.sample("b5"), b'{"lat": 95.0, "lon": 8.0}', "lat: Input should be less than"),
    (K.sample("b6"), b'{"lat": 47.0, "lon": 8.0, "colour": 1}', "colour: unknown field"),
    (K.sample("b7"), b"\xff\xfe", "not UTF-8"),
    (K.sample("b8"), b"[1, 2]", "must be a JSON object"),
    (K.sample("b9"), b'{"lat": 47.0, "lon": 8.0, "schema": 2}', "schema: Input should be 1"),
    (K.cmd("explode"), b"{}", "unknown command 'explode'"),
    (K.prefix + "/cmd/sample/a/b", b'{"lat": 1.0, "lon": 1.0}', "expected cmd/sample/<task_id>"),
    (K.cmd("pause"), b'{"reason": 5}', "reason: Input should be a valid string"),
]


def test_bad_puts_are_rejected_with_key_and_reason_and_change_nothing(link):
    boat, shore = link
    before = stored(boat)
    n_calls = len(boat.calls("sample")) + len(boat.calls("verb"))
    for key, payload, _ in BAD_PUTS:
        shore.session.put(key, payload)
    assert wait_for(lambda: all(shore.rejected(k) for k, _, _ in BAD_PUTS), 10), shore.events
    for key, _, reason in BAD_PUTS:
        [ev] = shore.rejected(key)
        assert reason in ev["reason"], (key, ev)
        assert ev["severity"] == "warning" and ev["schema"] == 1 and ev["vessel_id"] == V
    assert len(boat.calls("sample")) + len(boat.calls("verb")) == n_calls  # no handler saw them
    assert stored(boat) == before


def test_handler_rejections_become_events(link):
    boat, shore = link
    before = stored(boat)
    shore.session.put(K.sample("land1"), b'{"lat": 61.0, "lon": 8.0}')  # the daemon's chart hook
    shore.session.delete(K.sample("never-added"))  # the store's unknown task
    assert wait_for(lambda: shore.rejected(K.sample("land1")), 10)
    assert wait_for(lambda: shore.rejected(K.sample("never-added")), 10)
    assert shore.rejected(K.sample("land1"))[0]["reason"] == "(61.0, 8.0) is on land"
    assert shore.rejected(K.sample("never-added"))[0]["reason"] == "no task never-added"
    assert stored(boat) == before


def test_put_then_delete_are_handled_in_order(link):
    boat, shore = link
    shore.session.put(K.sample("quick"), b'{"lat": 10.0, "lon": 10.0}')
    shore.session.delete(K.sample("quick"))
    assert wait_for(lambda: len(shore.accepted(K.sample("quick"))) == 2, 10), shore.events
    assert stored(boat)["quick"] == TaskStatus.CANCELLED


def test_verbs_reach_the_handler(link):
    boat, shore = link
    shore.session.put(K.cmd("hold"), b"")
    shore.session.put(K.cmd("rtl"), b'{"schema": 1, "reason": "storm"}')
    assert wait_for(lambda: len(boat.calls("verb")) >= 2, 10)
    verbs = [(c["verb"], c["reason"]) for c in boat.calls("verb")]
    assert ("hold", None) in verbs and ("rtl", "storm") in verbs


def test_rpc_replies_after_the_store_committed(link):
    boat, shore = link
    r = rpc_call(shore.session, V, "sample_add", {"task_id": "r1", "lat": 1.0, "lon": 2.0})
    assert r == {"schema": 1, "ok": True, "task_id": "r1", "result": "added"}
    assert stored(boat)["r1"] == TaskStatus.QUEUED  # durable when acknowledged
    r = rpc_call(shore.session, V, "sample_add", {"lat": 1.0, "lon": 2.0})
    assert r["ok"] and len(r["task_id"]) == 12 and r["task_id"] in stored(boat)
    r = rpc_call(shore.session, V, "sample_cancel", {"task_id": "r1"})
    assert r == {"schema": 1, "ok": True, "task_id": "r1", "was": "queued"}
    assert rpc_call(shore.session, V, "pause") == {"schema": 1, "ok": True, "verb": "pause"}
    r = rpc_call(shore.session, V, "samples")
    assert r["ok"] and "r1" in r["tasks"]
    r = rpc_call(shore.session, V, "tasks")
    assert r["ok"] and {"task_id": "r1", "status": "cancelled"} in r["tasks"]
    assert not shore.accepted(K.rpc("tasks"))  # reading announces nothing


@pytest.mark.parametrize(
    "verb,payload,error",
    [
        ("sample_add", {"lat": float("nan"), "lon": 2.0}, "NaN is not valid JSON"),
        ("sample_add", {"lat": 61.0, "lon": 2.0}, "(61.0, 2.0) is on land"),
        ("sample_add", {"task_id": "no/slash", "lat": 1.0, "lon": 2.0}, "task_id: String"),
        ("sample_cancel", {"task_id": "ghost"}, "no task ghost"),
        ("sample_cancel", {}, "task_id: Field required"),
        ("launch", {}, "unknown rpc 'launch'"),
    ],
)
def test_rpc_errors_are_replies_and_events(link, verb, payload, error):
    boat, shore = link
    before = stored(boat)
    r = rpc_call(shore.session, V, verb, payload)
    assert r["ok"] is False and error in r["error"], r
    assert r["schema"] == 1
    key = K.rpc(verb)
    assert wait_for(lambda: any(error in e["reason"] for e in shore.rejected(key)), 10)
    assert stored(boat) == before


def test_wildcard_query_is_answered_without_side_effects(link):
    boat, shore = link
    before = stored(boat)
    replies = list(shore.session.get(K.prefix + "/*", timeout=5.0))
    ok = sorted(str(r.ok.key_expr) for r in replies if r.ok is not None)
    assert ok == [K.map, K.status]  # the status and map queryables answer
    errs = [json.loads(r.err.payload.to_bytes()) for r in replies if r.err is not None]
    assert errs == []  # usv/t1/* does not reach rpc/<verb>
    replies = list(shore.session.get(K.prefix + "/rpc/*", timeout=5.0))
    [err] = [json.loads(r.err.payload.to_bytes()) for r in replies]
    assert err["ok"] is False and "must name one verb" in err["error"]
    assert stored(boat) == before


def test_status_queryable_returns_the_latest(link):
    boat, shore = link
    shore.session.put(K.sample("s1"), b'{"lat": 3.0, "lon": 3.0}')
    assert wait_for(lambda: shore.accepted(K.sample("s1")), 10)
    n = sum(1 for s in stored(boat).values() if s in (TaskStatus.QUEUED, TaskStatus.ACTIVE))

    def latest():
        replies = list(shore.session.get(K.status, timeout=5.0))
        return json.loads(replies[0].ok.payload.to_bytes())

    assert wait_for(lambda: latest()["queue_length"] == n, 10)
    st = latest()
    assert st["schema"] == 1 and st["vessel_id"] == V and st["mission_state"] == "idle"


def test_map_queryable_returns_the_snapshot(link):
    _, shore = link
    [reply] = list(shore.session.get(K.map, timeout=5.0))
    snap = MapSnapshot.model_validate_json(reply.ok.payload.to_bytes())
    cells = snap.to_cells()
    assert cells.shape == (20, 30) and cells[5, 7] == 1 and int(cells.sum()) == 1
    assert snap.version == 3 and np.all(np.delete(cells.ravel(), 5 * 30 + 7) == 0)


def test_events_are_numbered_in_order(link):
    _, shore = link
    seqs = [e["seq"] for e in shore.events]
    assert seqs == sorted(seqs) and len(seqs) == len(set(seqs))


def test_shore_presence_is_reported(link):
    boat, shore = link
    token = shore.session.liveliness().declare_token(K.shore("pytest"))
    assert boat.wait_line(lambda x: isinstance(x, dict) and x.get("present") == 1, 10)
    token.undeclare()
    assert boat.wait_line(
        lambda x: isinstance(x, dict) and x.get("call") == "shore" and x["present"] == 0, 10
    )


def test_clean_shutdown_removes_the_token(tmp_path):
    port = free_port()
    boat = Boat(tmp_path, port, V)
    shore = None
    try:
        assert boat.wait_line(lambda x: x == "READY")
        shore = Shore(port)
        assert wait_for(lambda: shore.alive, 10)
        t0 = time.monotonic()
        assert boat.stop() == 0
        assert "CLOSED" in boat.lines
        # the token goes with the undeclare, well before the 10 s lease would expire it
        assert wait_for(lambda: (K.alive, "SampleKind.DELETE") in shore.alive, 8)
        assert time.monotonic() - t0 < 9
    finally:
        if shore is not None:
            shore.close()
        boat.stop()


def open_router(port: int) -> zenoh.Session:
    zc = ZenohConfig(mode="router", listen=[f"tcp/127.0.0.1:{port}"], multicast_scouting=False)
    return zenoh.open(zenoh_config(zc))


def open_client(port: int) -> zenoh.Session:
    return zenoh.open(zenoh_config(ZenohConfig(mode="client", connect=[f"tcp/127.0.0.1:{port}"])))


def test_boat_and_shore_as_clients_of_a_router(tmp_path):
    """No peer-to-peer link: both connect to a Zenoh router (here a router-mode session)."""
    port = free_port()
    router = open_router(port)
    boat = Boat(tmp_path, port, "r1", mode="client", connect=True)
    shore = None
    try:
        assert boat.wait_line(lambda x: x == "READY"), boat.lines
        shore = open_client(port)
        r = rpc_call(shore, "r1", "sample_add", {"task_id": "via-router", "lat": 1.0, "lon": 1.0})
        assert r == {"schema": 1, "ok": True, "task_id": "via-router", "result": "added"}
        assert stored(boat) == {"via-router": TaskStatus.QUEUED}
    finally:
        if shore is not None:
            shore.close()
        boat.stop()
        router.close()


def test_a_client_whose_router_is_not_up_waits_for_it_and_then_serves(tmp_path):
    """A boat started before its router (a router restarted, the boat rebooted first) does
    not exit: it retries, and once the router is up it serves the shore through it."""
    port = free_port()
    boat = Boat(tmp_path, port, "late", mode="client", connect=True)
    router = shore = None
    try:
        time.sleep(3.0)
        assert boat.proc.poll() is None, "the boat exited without its router"
        assert "READY" not in boat.lines
        router = open_router(port)
        assert boat.wait_line(lambda x: x == "READY", 30), boat.lines
        shore = open_client(port)
        r = rpc_call(shore, "late", "sample_add", {"task_id": "late", "lat": 1.0, "lon": 1.0})
        assert r["ok"], r
    finally:
        if shore is not None:
            shore.close()
        boat.stop()
        if router is not None:
            router.close()


def test_zenoh_config_maps_every_setting(tmp_path):
    pem, pw, dic = (tmp_path / n for n in ("ca.pem", "pw", "dict"))
    pem.write_text("x")
    pw.write_text("s3cret\n")
    dic.write_text("shore:pw\n")
    zc = ZenohConfig(
        mode="client",
        connect=["tls/boat.local:7447"],
        listen=["tcp/0.0.0.0:7447"],
        multicast_scouting=False,
        lease_s=2.5,
        tls_root_ca_certificate=str(pem),
        tls_enable_mtls=True,
        user="boat",
        password_file=str(pw),
        dictionary_file=str(dic),
    )
    c = zenoh_config(zc)
    assert json.loads(c.get_json("mode")) == "client"
    assert json.loads(c.get_json("connect/endpoints")) == ["tls/boat.local:7447"]
    assert json.loads(c.get_json("listen/endpoints")) == ["tcp/0.0.0.0:7447"]
    assert json.loads(c.get_json("scouting/multicast/enabled")) is False
    assert json.loads(c.get_json("transport/link/tx/lease")) == 2500
    assert json.loads(c.get_json("transport/link/tls/root_ca_certificate")) == str(pem)
    assert json.loads(c.get_json("transport/link/tls/enable_mtls")) is True
    assert json.loads(c.get_json("transport/auth/usrpwd/user")) == "boat"
    assert json.loads(c.get_json("transport/auth/usrpwd/password")) == "s3cret"
    assert json.loads(c.get_json("transport/auth/usrpwd/dictionary_file")) == str(dic)


def test_an_empty_listen_list_is_loopback_or_nowhere_never_every_interface():
    def listen(zc: ZenohConfig, **kw) -> list[str]:
        return json.loads(zenoh_config(zc, **kw).get_json("listen/endpoints"))

    loopback = ["tcp/127.0.0.1:7447"]
    assert listen(ZenohConfig(), default_listen=loopback) == loopback  # the daemon, a router
    assert listen(ZenohConfig()) == []  # a shore tool
    assert listen(ZenohConfig(mode="client"), default_listen=loopback) == []
    assert listen(ZenohConfig(listen=["tcp/127.0.0.1:9"]), default_listen=loopback) == [
        "tcp/127.0.0.1:9"
    ]


def test_access_control_is_on_the_boat_session_only_when_asked():
    acl = json.loads(zenoh_config(ZenohConfig(), access_scope="usv/b").get_json("access_control"))
    assert acl["enabled"] and acl["default_permission"] == "deny"
    assert json.loads(zenoh_config(ZenohConfig()).get_json("access_control/enabled")) is False


def test_a_flood_of_reads_is_rate_limited_counted_and_never_delays_a_command(link):
    """A viewer floods reads (no source id); the operator's verbs and her own reads (rpc_call
    gives her source id) are answered meanwhile; refusals are counted in status, not events."""
    import threading

    from sim.flood import flood_reads, timed_verbs

    boat, shore = link
    viewer = Shore(boat.port)
    stop = threading.Event()
    result = {}
    events_before = len(shore.events)
    flood = threading.Thread(target=lambda: result.update(f=flood_reads(viewer.session, V, stop)))
    flood.start()
    try:
        time.sleep(1.0)  # the flood is on
        timed = timed_verbs(shore.session, V, ["pause", "resume", "pause", "resume"], 0.2)
        mine = rpc_call(shore.session, V, "tasks")
    finally:
        stop.set()
        flood.join(30)
        viewer.close()
    f = result["f"]
    assert f.sent > 200 and f.refused > 0, f
    assert f.ok < f.sent and "too many reads" in " ".join(f.errors), f
    assert all(reply["ok"] for _, _, reply in timed), timed
    seconds = sorted(dt for _, dt, _ in timed)
    assert seconds[len(seconds) // 2] < 1.0 and seconds[-1] < 3.0, timed  # as tests/e2e/test_reads
    assert mine["ok"], mine  # her own reads have a bucket of their own
    # every verb is an event; no refused read is
    time.sleep(0.5)
    new = shore.events[events_before:]
    assert not [
        e
        for e in new
        if "rpc/samples" in (e.get("key") or "")
        or "rpc/tasks" in (e.get("key") or "")
        or (e.get("key") or "").endswith("/map")
    ]
    [reply] = list(shore.session.get(K.status, timeout=5.0))
    refused = json.loads(reply.ok.payload.to_bytes())["links"]["shore_reads_refused"]
    assert refused >= f.refused - 64, (refused, f)  # (the last replies may be in flight)


def test_rpc_water_pages_the_stored_readings_on_the_read_path(tmp_path):
    """A boat whose water store holds 25 readings: a time range and a quantity, in pages,
    every row whole; a bad query is an error reply and no event."""
    from usvd.water.placed import PlacedReading
    from usvd.water.store import WaterStore

    with WaterStore.open(tmp_path) as store:
        store.append(
            [
                PlacedReading(10.0 + k, q, k + 0.5, unit, "sonde", k, -k, 47.0, 8.0, 1.0, 0, 1.0)
                for k in range(25)
                for q, unit in (("ph", "pH"), ("temperature", "degC"))
                if q == "ph" or k < 5
            ]
        )
    port = free_port()
    boat = Boat(tmp_path, port, "w1")
    shore = None
    try:
        assert boat.wait_line(lambda x: x == "READY"), boat.lines
        shore = Shore(port)
        pages, after = [], None
        while True:
            q = {"since": 12.0, "until": 30.0, "quantity": "ph", "limit": 8, "after": after}
            reply = rpc_call(shore.session, "w1", "water", q)
            assert reply["ok"], reply
            pages.append(reply["readings"])
            after = reply.get("next")  # absent on the last page
            if after is None:
                break
        assert [len(p) for p in pages] == [8, 8, 3]
        rows = [r for p in pages for r in p]
        assert [r["time"] for r in rows] == [float(t) for t in range(12, 31)]
        assert {r["quantity"] for r in rows} == {"ph"}
        assert rows[0]["value"] == 2.5 and rows[0]["x"] == 2.0 and rows[0]["cov_yy"] == 1.0
        everything = rpc_call(shore.session, "w1", "water")
        assert everything["ok"] and len(everything["readings"]) == 30
        for bad, why in (({"limit": 0}, "limit"), ({"since": "soon"}, "since"),
                         ({"what": 1}, "unknown field")):  # fmt: skip
            reply = rpc_call(shore.session, "w1", "water", bad)
            assert not reply["ok"] and why in reply["error"], reply
        time.sleep(0.3)
        assert not [e for e in shore.events if "rpc/water" in (e.get("key") or "")]
    finally:
        if shore is not None:
            shore.close()
        boat.stop()
