"""`[zenoh.access]` enforced by Zenoh's own access control, over real sessions on loopback.

A bus-only boat (`tests/bus_daemon.py`: ShoreBus + a real SQLite store) listens with mutual TLS
and lists one operator and one viewer by certificate common name, or takes user/password links
and lists them by user name. Whatever access control refuses never reaches a handler: no
answer, no event, nothing stored.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest
import zenoh

from tests.bus_daemon import Boat, free_port
from usvd.access import access_control
from usvd.bus import rpc_call, wait_for
from usvd.certs import init_ca, issue, revoke
from usvd.config import ZenohConfig, load_config, to_toml
from usvd.messages import keys
from usvd.mission.store import MissionStore
from usvd.shore import open_session

V = "acl1"
K = keys(V)


def write_config(path: Path, **overrides) -> Path:
    path.write_text(to_toml(load_config(None, overrides)))
    return path


def tls_keys(ca: Path, name: str | None, root: Path | None = None) -> dict[str, str]:
    """The [zenoh] TLS keys of a party called `name` (None: no certificate of its own)."""
    out = {"tls_root_ca_certificate": str((root or ca) / "ca.crt")}
    if name:
        out |= {
            "tls_connect_certificate": str(ca / f"{name}.crt"),
            "tls_connect_private_key": str(ca / f"{name}.key"),
            "tls_enable_mtls": True,
        }
    return out


def stored(boat: Boat) -> dict[str, str]:
    with MissionStore.open(boat.state_dir, recover=False) as s:
        return {t.task_id: t.status.value for t in s.tasks()}


def status_replies(session: zenoh.Session) -> list[dict]:
    return [
        json.loads(r.ok.payload.to_bytes())
        for r in session.get(K.status, timeout=2.0)
        if r.ok is not None
    ]


@pytest.fixture(scope="module")
def pki(tmp_path_factory) -> dict[str, Path]:
    ca, other = tmp_path_factory.mktemp("ca"), tmp_path_factory.mktemp("other-ca")
    init_ca(ca)
    for name, role in (("boat", "vessel"), ("alice", "operator"), ("dash", "viewer"),
                       ("carol", "operator")):  # fmt: skip
        issue(ca, name, role)
    revoke(ca, "carol", "laptop lost")  # still listed as an operator on the boat
    init_ca(other)
    issue(other, "alice", "operator")  # the operator's name, from an authority we do not trust
    return {"ca": ca, "other": other}


@pytest.fixture(scope="module")
def tls_boat(tmp_path_factory, pki):
    ca = pki["ca"]
    work = tmp_path_factory.mktemp("tls-boat")
    cfg = write_config(
        work / "boat.toml",
        **{
            f"zenoh.{k}": v
            for k, v in {
                "tls_root_ca_certificate": str(ca / "ca.crt"),
                "tls_listen_certificate": str(ca / "boat.crt"),
                "tls_listen_private_key": str(ca / "boat.key"),
                "tls_enable_mtls": True,
                "access.operators": ["alice", "carol"],
                "access.viewers": ["dash"],
                "access.revoked_file": str(ca / "revoked.json"),
            }.items()
        },
    )
    port = free_port()
    boat = Boat(work / "state", port, V, proto="tls", config=cfg)
    try:
        assert boat.wait_line(lambda x: x == "READY"), boat.lines
        boat.endpoint = f"tls/127.0.0.1:{port}"
        yield boat
    finally:
        boat.stop()


def session_of(boat: Boat, tls: dict[str, str], mode: str = "client") -> zenoh.Session:
    return open_session(ZenohConfig(mode=mode, connect=[boat.endpoint], **tls))


def test_an_operator_certificate_adds_a_point(tls_boat, pki):
    s = session_of(tls_boat, tls_keys(pki["ca"], "alice"))
    try:
        r = rpc_call(s, V, "sample_add", {"task_id": "op1", "lat": 1.0, "lon": 2.0})
        assert r == {"schema": 1, "ok": True, "task_id": "op1", "result": "added"}
        s.put(K.sample("op2"), b'{"lat": 1.5, "lon": 2.5}')
        assert wait_for(lambda: "op2" in stored(tls_boat), 10)
        assert status_replies(s)[0]["vessel_id"] == V
    finally:
        s.close()
    assert stored(tls_boat) == {"op1": "queued", "op2": "queued"}


def test_a_viewer_reads_status_but_cannot_add(tls_boat, pki):
    s = session_of(tls_boat, tls_keys(pki["ca"], "dash"))
    seen: list[dict] = []  # fleet-wide, as the dashboard subscribes
    sub = s.declare_subscriber(
        "usv/*/status", lambda x: seen.append(json.loads(x.payload.to_bytes()))
    )
    try:
        before, calls = stored(tls_boat), len(tls_boat.calls("sample"))
        assert status_replies(s)[0]["vessel_id"] == V
        assert wait_for(lambda: len(seen) >= 2, 10), "viewer got no status publications"
        r = rpc_call(s, V, "sample_add", {"task_id": "v1", "lat": 1.0, "lon": 2.0}, timeout_s=2)
        assert r["ok"] is False and "no daemon answered" in r["error"]
        s.put(K.sample("v2"), b'{"lat": 1.0, "lon": 2.0}')
        s.put(K.cmd("abort"), b"{}")
        assert rpc_call(s, V, "rtl", timeout_s=2)["ok"] is False
        samples = rpc_call(s, V, "samples", timeout_s=5)  # a viewer may list the samples
        assert samples["ok"] and set(samples["tasks"]) == set(before)
        assert stored(tls_boat) == before
        assert len(tls_boat.calls("sample")) == calls and tls_boat.calls("verb") == []
    finally:
        sub.undeclare()
        s.close()


def test_a_revoked_operator_certificate_gets_nothing(tls_boat, pki):
    s = session_of(tls_boat, tls_keys(pki["ca"], "carol"))  # TLS accepts it: the CA signed it
    try:
        before, calls = stored(tls_boat), len(tls_boat.lines)
        assert status_replies(s) == []
        r = rpc_call(s, V, "sample_add", {"task_id": "c1", "lat": 1.0, "lon": 2.0}, timeout_s=2)
        assert r["ok"] is False and "no daemon answered" in r["error"]
        s.put(K.sample("c2"), b'{"lat": 1.0, "lon": 2.0}')
        assert rpc_call(s, V, "pause", timeout_s=2)["ok"] is False
        assert rpc_call(s, V, "samples", timeout_s=2)["ok"] is False
        token = s.liveliness().declare_token(K.shore("carol"))
        time.sleep(1.0)
        token.undeclare()
        assert stored(tls_boat) == before
        assert tls_boat.lines[calls:] == []  # no handler was called, no shore presence seen
    finally:
        s.close()


def test_only_an_operators_shore_token_is_shore_contact(tls_boat, pki):
    def presence() -> list[int]:
        return [c["present"] for c in tls_boat.calls("shore")]

    viewer = session_of(tls_boat, tls_keys(pki["ca"], "dash"))
    operator = session_of(tls_boat, tls_keys(pki["ca"], "alice"))
    try:
        seen = len(presence())
        token = viewer.liveliness().declare_token(K.shore("dash"))
        time.sleep(1.5)
        assert presence()[seen:] == []  # the viewer's token never reached the boat
        mine = operator.liveliness().declare_token(K.shore("alice"))
        assert wait_for(lambda: presence()[seen:] == [1], 10), presence()
        mine.undeclare()
        token.undeclare()
        assert wait_for(lambda: presence()[seen:] == [1, 0], 10), presence()
    finally:
        viewer.close()
        operator.close()


@pytest.mark.parametrize("who", ["no certificate", "another CA"])
def test_a_stranger_gets_no_answer_and_changes_nothing(tls_boat, pki, who):
    tls = tls_keys(pki["ca"], None) if who == "no certificate" else tls_keys(pki["other"], "alice")
    before = stored(tls_boat)
    with pytest.raises(zenoh.ZError):  # a client must reach its router/peer: it cannot
        session_of(tls_boat, tls)
    s = session_of(tls_boat, tls, mode="peer")  # a peer opens anyway, linked to nobody
    try:
        assert status_replies(s) == []
        s.put(K.sample("x1"), b'{"lat": 1.0, "lon": 2.0}')
        r = rpc_call(s, V, "sample_add", {"task_id": "x2", "lat": 1.0, "lon": 2.0}, timeout_s=2)
        assert r["ok"] is False and "no daemon answered" in r["error"]
    finally:
        s.close()
    assert stored(tls_boat) == before


def test_shore_cli_with_an_operator_certificate(tls_boat, pki, tmp_path):
    cfg = write_config(
        tmp_path / "alice.toml",
        vessel_id=V,
        **{f"zenoh.{k}": v for k, v in tls_keys(pki["ca"], "alice").items()},
        **{"zenoh.connect": [tls_boat.endpoint], "zenoh.mode": "client"},
    )
    cmd = [sys.executable, "-m", "usvd.cli", "shore", "--config", str(cfg), "--timeout", "5"]
    r = subprocess.run([*cmd, "sample", "add", "--lat", "3", "--lon", "4", "--id", "cli1"],
                       capture_output=True, text=True, timeout=60)  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["task_id"] == "cli1" and stored(tls_boat)["cli1"] == "queued"


# --- user/password -------------------------------------------------------------------------
@pytest.fixture(scope="module")
def pw_boat(tmp_path_factory):
    work = tmp_path_factory.mktemp("pw-boat")
    (work / "dictionary").write_text("bob:bob-secret\ncarol:carol-secret\n")
    cfg = write_config(
        work / "boat.toml",
        **{
            "zenoh.dictionary_file": str(work / "dictionary"),
            "zenoh.access.operators": ["bob"],
            "zenoh.access.viewers": ["carol"],
        },
    )
    port = free_port()
    boat = Boat(work / "state", port, V, config=cfg)
    try:
        assert boat.wait_line(lambda x: x == "READY"), boat.lines
        boat.endpoint = f"tcp/127.0.0.1:{port}"
        boat.work = work
        yield boat
    finally:
        boat.stop()


def shore_as(boat: Boat, user: str, password: str, *args: str) -> subprocess.CompletedProcess:
    (boat.work / f"{user}.pw").write_text(password + "\n")
    cfg = write_config(
        boat.work / f"{user}.toml",
        vessel_id=V,
        **{
            "zenoh.connect": [boat.endpoint],
            "zenoh.user": user,
            "zenoh.password_file": str(boat.work / f"{user}.pw"),
        },
    )
    cmd = [sys.executable, "-m", "usvd.cli", "shore", "--config", str(cfg), "--timeout", "3"]
    return subprocess.run([*cmd, *args], capture_output=True, text=True, timeout=60)


def test_a_user_password_shore_client_works_through_the_config(pw_boat):
    r = shore_as(pw_boat, "bob", "bob-secret", "sample", "add", "--lat", "1", "--lon", "2",
                 "--id", "pw1")  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout) == {"schema": 1, "ok": True, "task_id": "pw1", "result": "added"}
    assert stored(pw_boat) == {"pw1": "queued"}


def test_user_names_get_their_role_and_a_wrong_password_nothing(pw_boat):
    before = stored(pw_boat)
    r = shore_as(pw_boat, "carol", "carol-secret", "status")
    assert r.returncode == 0 and json.loads(r.stdout)["vessel_id"] == V, r.stderr
    r = shore_as(pw_boat, "carol", "carol-secret", "sample", "add", "--lat", "1", "--lon", "2")
    assert r.returncode == 1 and "does its [zenoh.access] allow" in r.stderr
    r = shore_as(pw_boat, "bob", "guess", "abort")
    assert r.returncode == 1
    assert stored(pw_boat) == before and pw_boat.calls("verb") == []


# --- the rules themselves ------------------------------------------------------------------
def test_nobody_listed_means_loopback_only_and_insecure_means_off():
    acl = access_control(ZenohConfig(), "usv/b1")
    assert acl["default_permission"] == "deny"
    assert acl["subjects"] == [{"id": "loopback", "interfaces": ["lo", "lo0"]}]
    assert acl["policies"] == [
        {"id": "loopback", "rules": ["relay", "relay-any"], "subjects": ["loopback"]}
    ]
    assert access_control(ZenohConfig(insecure=True), "usv/b1") is None
    listed = ZenohConfig(insecure=True, access={"operators": ["alice"]})
    assert access_control(listed, "usv/b1") is not None  # names are enforced even then


def test_each_name_is_a_certificate_or_a_user_and_vessels_keep_to_their_own_keys():
    acl = access_control(ZenohConfig(access={"viewers": ["dash"], "vessels": ["b1"]}), "usv/*")
    assert {"id": "viewers-cert", "cert_common_names": ["dash"]} in acl["subjects"]
    assert {"id": "viewers-user", "usernames": ["dash"]} in acl["subjects"]
    assert not any(s.get("interfaces") for s in acl["subjects"])  # listed: no loopback pass
    [vessel] = [r for r in acl["rules"] if r["id"] == "vessel-b1"]
    assert vessel["key_exprs"] == ["usv/b1/**"] and vessel["flows"] == ["ingress", "egress"]
    rules = {r["id"]: r for r in acl["rules"]}
    [viewers] = [p for p in acl["policies"] if p["id"] == "viewers"]
    granted = {k for rid in viewers["rules"] for k in rules[rid]["key_exprs"]
               if "ingress" in rules[rid]["flows"]}  # fmt: skip
    assert not any("/cmd/" in k for k in granted)
    assert granted >= {"usv/*/status", "usv/*/rpc/samples", "usv/*/rpc/tasks"}
    assert "usv/*/rpc/**" not in granted
