"""The dashboard's web server refuses what a hostile page or network could send: real HTTP
and WebSocket clients against `usvd shore serve` in this process, a synthetic boat (real Zenoh
session) behind it."""

from __future__ import annotations

import asyncio
import os

import aiohttp
import pytest

from tests.bus_daemon import free_port
from tests.dashboard.test_bridge import charted, dashboard, run
from usvd.dashboard import passwords
from usvd.dashboard.guard import CSP, TOKEN_HEADER
from usvd.dashboard.server import main as serve_main


def test_a_rebinding_name_another_port_or_a_missing_token_reach_nothing():
    async def main():
        async with charted(allow_hosts=("boat-shore.lan",)) as (b, http):
            url = str(http._base_url).rstrip("/")
            http_port = int(url.rsplit(":", 1)[1])
            before, state = dict(b.tasks), b.state
            evil = {"Host": f"evil.test:{http_port}", "Origin": f"http://evil.test:{http_port}"}
            for path in ("/", "/api/fleet", "/static/app.js"):
                async with http.get(path, headers=evil) as r:
                    assert r.status == 421 and "evil.test" in (await r.json())["error"]
            async with http.post("/api/vessels/b1/rpc/hold", json={}, headers=evil) as r:
                assert r.status == 421
            with pytest.raises(aiohttp.WSServerHandshakeError) as e:
                await http.ws_connect("/ws", headers=evil)
            assert e.value.status == 421
            other_port = {"Origin": f"http://127.0.0.1:{http_port + 1}"}
            with pytest.raises(aiohttp.WSServerHandshakeError) as e:
                await http.ws_connect("/ws", headers=other_port)
            assert e.value.status == 403
            async with http.post("/api/vessels/b1/rpc/hold", json={}, headers=other_port) as r:
                assert r.status == 403
            async with http.post("/api/vessels/b1/rpc/hold", json={},
                                 headers={TOKEN_HEADER: "forged.0"}) as r:  # fmt: skip
                assert r.status == 403 and "page token" in (await r.json())["error"]
            # a client that never loaded the page has no cookie: no feed, no action
            async with aiohttp.ClientSession(url, headers={"Origin": url}) as bare:
                with pytest.raises(aiohttp.WSServerHandshakeError) as e:
                    await bare.ws_connect("/ws")
                assert e.value.status == 403
                async with bare.post("/api/vessels/b1/rpc/hold", json={}) as r:
                    assert r.status == 403 and "reload the page" in (await r.json())["error"]
            await asyncio.sleep(0.5)
            assert b.tasks == before and b.state == state  # nothing reached the boat
            # an allowed name works, the page and its feed too
            named = {"Host": f"boat-shore.lan:{http_port}"}
            async with http.get("/", headers=named) as r:
                assert r.status == 200
                assert r.headers["Content-Security-Policy"] == CSP
            async with http.get("/static/app.js") as r:
                assert r.status == 200 and r.headers["Content-Security-Policy"] == CSP
            ws = await http.ws_connect("/ws")
            assert (await ws.receive_json(timeout=10))["type"] == "snapshot"
            await ws.close()
            async with http.post("/api/vessels/b1/rpc/hold", json={}) as r:
                assert r.status == 200 and (await r.json())["ok"] is True

    run(main())


def test_the_page_has_no_inline_script_or_style():
    from usvd.dashboard.server import STATIC

    html = (STATIC / "index.html").read_text()
    assert "<style" not in html and " style=" not in html and "onclick" not in html
    assert html.count("<script") == html.count('<script src="/static/')


def test_numbers_the_boat_cannot_use_are_400_and_nothing_is_sent():
    async def main():
        async with charted() as (b, http):
            before = dict(b.tasks)
            for body in (b'{"x": 1e300, "y": 0}', b'{"x": 1e999, "y": 0}',
                         b'{"lat": 1e999, "lon": 8}', b'{"x": 1, "y": -Infinity}'):  # fmt: skip
                async with http.post("/api/vessels/b1/rpc/sample_add", data=body) as r:
                    assert r.status == 400, (body, await r.text())
            assert b.tasks == before

    run(main())


def test_a_login_is_needed_when_a_password_file_is_given(tmp_path):
    file = tmp_path / "users"
    passwords.set_password(file, "alice", "correct horse")
    users = passwords.load(file)

    async def main():
        port = free_port()
        async with (
            dashboard(port, users=users, login="alice:correct horse") as http,
            http.get("/api/fleet") as r,  # the page loaded (page_client checks)
        ):
            assert r.status == 200
        for login in ("alice:wrong one", "mallory:correct horse", "alice"):
            with pytest.raises(AssertionError, match="login required"):
                async with dashboard(port, users=users, login=login):
                    pass
        with pytest.raises(AssertionError, match="login required"):
            async with dashboard(port, users=users):
                pass

    run(main())


def test_the_password_file_is_hashed_private_and_checked(tmp_path):
    file = tmp_path / "users"
    passwords.set_password(file, "alice", "correct horse")
    passwords.set_password(file, "bob", "battery staple")
    passwords.set_password(file, "alice", "new password")  # replaces her line
    assert oct(file.stat().st_mode & 0o777) == "0o600"
    text = file.read_text()
    assert "new password" not in text and text.count("alice:scrypt$") == 1
    users = passwords.load(file)
    assert passwords.verify_password("new password", users["alice"])
    assert not passwords.verify_password("correct horse", users["alice"])
    assert passwords.verify_password("battery staple", users["bob"])
    with pytest.raises(passwords.PasswordFileError, match="at least 8"):
        passwords.set_password(file, "carol", "short")
    os.chmod(file, 0o644)
    with pytest.raises(passwords.PasswordFileError, match="readable by group or others"):
        passwords.load(file)


def test_a_page_beyond_loopback_without_a_login_is_refused_at_start(capsys, tmp_path):
    assert serve_main(["--no-multicast-scouting", "--http", "0.0.0.0:8765"]) == 1
    assert "--http-auth" in capsys.readouterr().err
    bad = tmp_path / "users"
    bad.write_text("alice:plain\n")
    bad.chmod(0o600)
    assert serve_main(["--http", "0.0.0.0:8765", "--http-auth", str(bad)]) == 1
    assert "line 1: expected USER:scrypt$" in capsys.readouterr().err


def test_mutual_tls_admits_the_fleets_certificates_and_refuses_a_revoked_one(tmp_path):
    import ssl

    from usvd.certs import init_ca, issue, revoke
    from usvd.dashboard.guard import https_context

    ca = tmp_path / "pki"
    init_ca(ca)
    issue(ca, "shore-laptop", "router")  # serves TLS (server authentication), SAN localhost
    for name in ("alice", "carol"):
        issue(ca, name, "operator")
    revoke(ca, "carol")
    server = https_context(str(ca / "shore-laptop.crt"), str(ca / "shore-laptop.key"),
                           str(ca / "ca.crt"), str(ca / "ca.crl"))  # fmt: skip

    def client(name: str | None) -> ssl.SSLContext:
        ctx = ssl.create_default_context(cafile=str(ca / "ca.crt"))
        if name:
            ctx.load_cert_chain(ca / f"{name}.crt", ca / f"{name}.key")
        return ctx

    async def main():
        port = free_port()
        async with dashboard(port, tls=server, client_ssl=client("alice")) as http:
            assert str(http._base_url).startswith("https://127.0.0.1:")
            async with http.get("/api/fleet") as r:
                assert r.status == 200
        for who in ("carol", None):  # revoked; no certificate
            with pytest.raises(aiohttp.ClientError):
                async with dashboard(port, tls=server, client_ssl=client(who)):
                    pass

    run(main())
    with pytest.raises(ValueError, match="needs the client CA"):
        https_context(str(ca / "shore-laptop.crt"), str(ca / "shore-laptop.key"), None, "x.crl")
