"""`usvd router`: boats and shore tools as clients of one router, real processes on loopback.

Plain TCP first (nobody listed: loopback only), then mutual TLS with `[zenoh.access]` on the
router and on the boats: operators and viewers keep their roles through the router, and a boat
can only speak for its own vessel id.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from tests.bus_daemon import Boat, free_port
from tests.test_access import stored, tls_keys, write_config
from usvd.bus import rpc_call, wait_for
from usvd.certs import init_ca, issue, revoke
from usvd.config import ZenohConfig
from usvd.shore import open_session


class Router:
    """`usvd router` as a process, and what it printed."""

    def __init__(self, *args: str) -> None:
        self.lines: list[str] = []
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "usvd.cli", "router", *args],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line.strip())

    def saw(self, pattern: str, timeout: float = 20.0) -> bool:
        return wait_for(lambda: any(re.search(pattern, x) for x in self.lines), timeout)

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


@pytest.fixture
def processes():
    started: list = []
    yield started
    for p in reversed(started):
        p.stop()


def shore_cli(endpoint: str, vessel: str, *args: str, config: Path | None = None):
    cmd = [sys.executable, "-m", "usvd.cli", "shore", "--vessel-id", vessel, "--timeout", "5"]
    cmd += ["--config", str(config)] if config else ["--connect", endpoint, "--mode", "client"]
    return subprocess.run([*cmd, *args], capture_output=True, text=True, timeout=60)


def test_boats_behind_one_router_each_keep_their_own_queue(tmp_path, processes):
    port = free_port()
    router = Router("--listen", f"tcp/127.0.0.1:{port}")
    processes.append(router)
    assert router.saw("listening on tcp/127.0.0.1"), router.lines
    boats = {}
    for v in ("r1", "r2"):
        boats[v] = Boat(tmp_path / v, port, v, mode="client", connect=True)
        processes.append(boats[v])
    for v, b in boats.items():
        assert b.wait_line(lambda x: x == "READY"), b.lines
        assert router.saw(f"vessel {v} up"), router.lines
    ep = f"tcp/127.0.0.1:{port}"
    for v in boats:
        r = shore_cli(ep, v, "sample", "add", "--lat", "1", "--lon", "2", "--id", f"{v}-task")
        assert r.returncode == 0, r.stderr
    assert stored(boats["r1"]) == {"r1-task": "queued"}
    assert stored(boats["r2"]) == {"r2-task": "queued"}
    boats["r2"].stop()
    assert router.saw("vessel r2 down")


def test_a_second_daemon_with_the_same_vessel_id_refuses(tmp_path, processes):
    port = free_port()
    router = Router("--listen", f"tcp/127.0.0.1:{port}")
    processes.append(router)
    assert router.saw("listening on")
    cfg = write_config(tmp_path / "lease.toml", **{"zenoh.lease_s": 1.0})
    first = Boat(tmp_path / "a", port, "twin", mode="client", connect=True, config=cfg)
    processes.append(first)
    assert first.wait_line(lambda x: x == "READY"), first.lines
    session = open_session(ZenohConfig(mode="client", connect=[f"tcp/127.0.0.1:{port}"]))
    events: list[dict] = []
    sub = session.declare_subscriber(
        "usv/twin/events", lambda s: events.append(json.loads(s.payload.to_bytes()))
    )
    try:
        second = Boat(tmp_path / "b", port, "twin", mode="client", connect=True, config=cfg)
        processes.append(second)
        assert second.proc.wait(30) == 3
        [clash] = [x for x in second.lines if isinstance(x, str) and x.startswith("CLASH")]
        assert "vessel id 'twin' is already claimed by another daemon (Zenoh session" in clash
        assert "READY" not in second.lines
        assert wait_for(lambda: any(e["kind"] == "vessel_id_clash" for e in events), 10)
        # the holder carries on
        r = rpc_call(session, "twin", "sample_add", {"task_id": "t1", "lat": 1.0, "lon": 1.0})
        assert r["ok"] and stored(first) == {"t1": "queued"}
        first.stop()
        third = Boat(tmp_path / "c", port, "twin", mode="client", connect=True, config=cfg)
        processes.append(third)
        assert third.wait_line(lambda x: x == "READY"), third.lines  # the id is free again
    finally:
        sub.undeclare()
        session.close()


def test_an_open_router_is_refused_and_the_config_prints_for_zenohd(tmp_path):
    run = [sys.executable, "-m", "usvd.cli", "router"]
    r = subprocess.run([*run, "--listen", "tcp/0.0.0.0:7447"], capture_output=True, text=True)
    assert r.returncode == 2 and "zenoh.insecure = true" in r.stderr
    r = subprocess.run([*run, "--print-config"], capture_output=True, text=True, timeout=60)
    conf = json.loads(r.stdout)
    assert conf["mode"] == "router" and conf["listen"]["endpoints"] == ["tcp/127.0.0.1:7447"]
    assert conf["access_control"]["enabled"] and conf["scouting"]["multicast"]["enabled"] is False


# --- mutual TLS through the router -------------------------------------------------------
@pytest.fixture(scope="module")
def fleet_pki(tmp_path_factory) -> Path:
    ca = tmp_path_factory.mktemp("fleet-ca")
    init_ca(ca)
    for name, role in (("rt", "router"), ("b1", "vessel"), ("b2", "vessel"),
                       ("alice", "operator"), ("dash", "viewer"),
                       ("carol", "operator")):  # fmt: skip
        issue(ca, name, role)
    revoke(ca, "carol")  # still listed as an operator on the router
    return ca


def tls_router(ca: Path, tmp_path: Path, port: int) -> Router:
    cfg = write_config(
        tmp_path / "router.toml",
        **{
            "zenoh.tls_root_ca_certificate": str(ca / "ca.crt"),
            "zenoh.tls_listen_certificate": str(ca / "rt.crt"),
            "zenoh.tls_listen_private_key": str(ca / "rt.key"),
            "zenoh.tls_enable_mtls": True,
            "zenoh.access.vessels": ["b1", "b2"],
            "zenoh.access.operators": ["alice", "carol"],
            "zenoh.access.viewers": ["dash"],
            "zenoh.access.revoked_file": str(ca / "revoked.json"),
        },
    )
    return Router("--listen", f"tls/127.0.0.1:{port}", "--config", str(cfg))


def tls_boat(ca: Path, tmp_path: Path, port: int, cert: str, vessel: str) -> Boat:
    cfg = write_config(
        tmp_path / f"{cert}-as-{vessel}.toml",
        **{f"zenoh.{k}": v for k, v in tls_keys(ca, cert).items()},
        **{"zenoh.access.routers": ["rt"], "zenoh.lease_s": 2.0},
    )
    state = tmp_path / f"{cert}-{vessel}"
    return Boat(state, port, vessel, "client", True, proto="tls", config=cfg)


def test_roles_hold_through_a_tls_router_and_a_boat_speaks_only_for_itself(
    fleet_pki, tmp_path, processes
):
    port = free_port()
    router = tls_router(fleet_pki, tmp_path, port)
    processes.append(router)
    assert router.saw("listening on tls/"), router.lines
    b1 = tls_boat(fleet_pki, tmp_path, port, "b1", "b1")
    processes.append(b1)
    assert b1.wait_line(lambda x: x == "READY"), b1.lines
    assert router.saw("vessel b1 up")
    ep = f"tls/127.0.0.1:{port}"

    def session(name: str):
        return open_session(ZenohConfig(mode="client", connect=[ep], **tls_keys(fleet_pki, name)))

    alice, dash = session("alice"), session("dash")
    fleet: list[str] = []  # a dashboard's fleet-wide subscription, through the router
    sub = dash.declare_subscriber("usv/*/status", lambda x: fleet.append(str(x.key_expr)))
    try:
        assert wait_for(lambda: "usv/b1/status" in fleet, 15), "no fleet-wide status"
        r = rpc_call(alice, "b1", "sample_add", {"task_id": "a1", "lat": 1.0, "lon": 2.0})
        assert r["ok"], r
        replies = list(dash.get("usv/b1/status", timeout=5.0))
        assert [json.loads(x.ok.payload.to_bytes())["vessel_id"] for x in replies] == ["b1"]
        r = rpc_call(dash, "b1", "sample_add", {"task_id": "d1", "lat": 1.0, "lon": 2.0}, 2)
        assert r["ok"] is False and "no daemon answered" in r["error"]
        assert stored(b1) == {"a1": "queued"}
        # b2's certificate claiming to be b1: the router lets none of it through
        impostor = tls_boat(fleet_pki, tmp_path, port, "b2", "b1")
        processes.append(impostor)
        assert impostor.wait_line(lambda x: x == "READY" or str(x).startswith("CLASH"), 30)
        r = rpc_call(alice, "b1", "sample_add", {"task_id": "a2", "lat": 1.0, "lon": 2.0})
        assert r["ok"] and stored(b1) == {"a1": "queued", "a2": "queued"}
        assert stored(impostor) == {}  # nothing reached it
        replies = list(dash.get("usv/b1/status", timeout=5.0))
        assert len(replies) == 1  # only the real b1 answers
    finally:
        sub.undeclare()
        alice.close()
        dash.close()


def test_a_revoked_operator_gets_nothing_through_the_router(fleet_pki, tmp_path, processes):
    port = free_port()
    router = tls_router(fleet_pki, tmp_path, port)
    processes.append(router)
    assert router.saw("listening on tls/"), router.lines
    b1 = tls_boat(fleet_pki, tmp_path, port, "b1", "b1")
    processes.append(b1)
    assert b1.wait_line(lambda x: x == "READY"), b1.lines
    ep = f"tls/127.0.0.1:{port}"
    carol = open_session(ZenohConfig(mode="client", connect=[ep], **tls_keys(fleet_pki, "carol")))
    alice = open_session(ZenohConfig(mode="client", connect=[ep], **tls_keys(fleet_pki, "alice")))
    try:
        r = rpc_call(carol, "b1", "sample_add", {"task_id": "c1", "lat": 1.0, "lon": 2.0}, 3)
        assert r["ok"] is False and "no daemon answered" in r["error"]
        carol.put("usv/b1/cmd/sample/c2", b'{"lat": 1.0, "lon": 2.0}')
        assert list(carol.get("usv/b1/status", timeout=2.0)) == []
        assert rpc_call(alice, "b1", "sample_add", {"task_id": "a1", "lat": 1.0, "lon": 2.0})["ok"]
        assert stored(b1) == {"a1": "queued"}  # nothing of carol's reached the boat
    finally:
        carol.close()
        alice.close()
