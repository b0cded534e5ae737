"""The bridge and its web server with real Zenoh sessions on loopback and real HTTP/WebSocket
clients (no browser): synthetic boats (`sim.fleet`, real ShoreBus sessions) in this process."""

from __future__ import annotations

import asyncio
import base64
import contextlib
import re
import socket
import time
import zlib

import aiohttp
import numpy as np
import pytest
import zenoh

from sim.fleet import SyntheticBoat
from sim.world import random_lake
from tests.bus_daemon import free_port
from usvd.bus import rpc_call, zenoh_config
from usvd.config import ZenohConfig, load_config
from usvd.dashboard.server import serve
from usvd.fleet.service import FleetService
from usvd.fleet.store import FleetStore

STALE_S = 1.0
CHART = random_lake(40, 5, resolution=2.0).chart.cells


def boat(port: int, vessel_id: str = "b1") -> SyntheticBoat:
    return SyntheticBoat(vessel_id, CHART, 2.0, {"listen": [f"tcp/127.0.0.1:{port}"],
                                                  "multicast_scouting": False})  # fmt: skip


@contextlib.asynccontextmanager
async def publishing(port: int):
    """A boat listening on `port`, publishing until `stop` is set; yields (boat, stop)."""
    b = await boat(port).start()
    stop = asyncio.Event()
    pub = asyncio.create_task(b.run(stop))
    try:
        yield b, stop
    finally:
        stop.set()
        await pub
        await b.close()


@contextlib.asynccontextmanager
async def dashboard(
    zenoh_port: int, http_port: int = 0, login: str | None = None, client_ssl=None, **serve_kw
):
    """`usvd shore serve` in this loop, connected to the boat's port; yields an HTTP client
    that loaded the page as a browser does (its token cookie and header, its Origin), with
    `login` ("user:password") as HTTP basic authentication, `client_ssl` its TLS context."""
    config = load_config(
        None, {"zenoh.connect": [f"tcp/127.0.0.1:{zenoh_port}"], "zenoh.multicast_scouting": False}
    )
    stop, urls = asyncio.Event(), []
    task = asyncio.create_task(
        serve(
            config,
            "127.0.0.1",
            http_port,
            stale_after_s=STALE_S,
            stop=stop,
            ready=urls.append,
            **serve_kw,
        )  # fmt: skip
    )
    try:
        await until(lambda: urls or task.done(), 20)
        if task.done():
            task.result()
        auth = {} if login is None else {"Authorization": basic(login)}
        async with page_client(urls[0], auth, client_ssl) as http:
            yield http
    finally:
        stop.set()
        await task


@contextlib.asynccontextmanager
async def page_client(url: str, headers: dict[str, str] | None = None, client_ssl=None):
    """An aiohttp client that got the page at `url`: its cookie, its token and its Origin (and
    `headers`) on every request."""
    headers = {"Origin": url.rstrip("/"), **(headers or {})}
    jar = aiohttp.CookieJar(unsafe=True)  # cookies from an IP address, as a browser keeps them
    connector = aiohttp.TCPConnector(ssl=client_ssl) if client_ssl else None
    async with aiohttp.ClientSession(
        url, cookie_jar=jar, headers=headers, connector=connector
    ) as http:
        async with http.get("/") as r:
            assert r.status == 200, await r.text()
            token = re.search(r'name="usvd-token" content="([^"]+)"', await r.text()).group(1)
        http.headers["X-Usvd-Token"] = token
        yield http


@contextlib.asynccontextmanager
async def charted(**serve_kw):
    """A boat (not publishing) and a dashboard in front of it that has the boat's map;
    yields (boat, http client)."""
    port = free_port()
    b = await boat(port).start()
    try:
        async with dashboard(port, **serve_kw) as http:
            await eventually(http, lambda vs: "b1" in vs and vs["b1"]["chart"])
            yield b, http
    finally:
        await b.close()


def basic(login: str) -> str:
    """An HTTP basic Authorization header for "user:password"."""
    return "Basic " + base64.b64encode(login.encode()).decode()


async def until(predicate, timeout_s: float, step_s: float = 0.05):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if predicate():
            return True
        await asyncio.sleep(step_s)
    return predicate()


async def fleet(http: aiohttp.ClientSession) -> dict:
    async with http.get("/api/fleet") as r:
        return {v["vessel_id"]: v for v in (await r.json())["vessels"]}


async def eventually(http, check, timeout_s: float = 20.0) -> dict:
    """Poll /api/fleet until `check(vessels)`; the vessels."""
    end = time.monotonic() + timeout_s
    while True:
        vessels = await fleet(http)
        if check(vessels) or time.monotonic() > end:
            assert check(vessels), vessels
            return vessels
        await asyncio.sleep(0.1)


def run(coro):
    return asyncio.run(asyncio.wait_for(coro, 120))


def test_a_boat_is_seen_live_with_its_status_track_and_its_own_map():
    async def main():
        port = free_port()
        async with publishing(port) as (b, _), dashboard(port) as http:
            vs = await eventually(
                http, lambda vs: "b1" in vs and vs["b1"]["chart"] and len(vs["b1"]["track"]) > 3
            )
            v = vs["b1"]
            assert v["link"] == "live" and v["status"]["mission_state"] == "transit"
            assert v["pose"]["vessel_id"] == "b1" and v["tasks"] == [] and v["samples"] == []
            rows, cols = np.nonzero(b.known == 2)
            b.change(rows[:5], cols[:5], 1)  # the sensor found rocks in unknown water
            await eventually(http, lambda vs: vs["b1"]["chart"]["version"] == b.version)
            async with http.get("/api/vessels/b1/chart") as r:
                chart = await r.json()
            layers = np.frombuffer(zlib.decompress(base64.b64decode(chart["layers"])), np.uint8)
            layers = layers.reshape(chart["rows"], chart["cols"])
            assert np.array_equal(layers & 3, b.known)
            assert np.array_equal(layers >> 2, (b.known != b.chart).astype(np.uint8))
            async with http.get("/api/vessels/nobody/chart") as r:
                assert r.status == 404

    run(main())


def test_actions_go_through_rpc_and_every_page_hears_the_reply():
    async def main():
        async with charted() as (b, http):
            pages = [await http.ws_connect("/ws") for _ in range(2)]
            for ws in pages:
                first = await ws.receive_json(timeout=10)
                assert first["type"] == "snapshot" and first["vessels"][0]["vessel_id"] == "b1"
            point = {"x": 30.0, "y": 20.0, "hold_s": 4, "pump_s": 6, "priority": 2}
            async with http.post("/api/vessels/b1/rpc/sample_add", json=point) as r:
                reply = await r.json()
            assert reply["ok"] and reply["result"] == "added", reply
            task = b.tasks[reply["task_id"]]  # the boat got lat/lon from the boat's datum
            assert b.frame.to_enu(task["lat"], task["lon"]) == pytest.approx((30.0, 20.0))
            assert (task["hold_s"], task["pump_s"], task["priority"]) == (4, 6, 2)
            for ws in pages:  # both pages: the reply, then the queue with the point
                seen = await feed_until(ws, lambda m: m["type"] == "tasks" and m["data"])
                [action] = [m for m in seen if m["type"] == "action"]
                assert action["reply"] == reply
                assert seen[-1]["data"][0]["task_id"] == reply["task_id"]
                await ws.close()
            async with http.post("/api/vessels/b1/rpc/resume", json={}) as r:
                refused = await r.json()
            assert r.status == 200 and refused["ok"] is False
            assert refused["error"] == "nothing to resume in transit"
            before = dict(b.tasks)
            bad = [
                (b"{nope", 400, "payload is not JSON"),
                (b'{"x": 1}', 400, "x and y must both be finite"),
                (b'{"x": NaN, "y": 1}', 400, "NaN is not valid JSON"),
            ]
            for body, status, error in bad:
                async with http.post("/api/vessels/b1/rpc/sample_add", data=body) as r:
                    assert r.status == status and error in (await r.json())["error"]
            async with http.post("/api/vessels/b1/rpc/launch", json={}) as r:
                assert r.status == 404 and "unknown verb 'launch'" in (await r.json())["error"]
            evil = {"Origin": "http://elsewhere.example"}
            async with http.post("/api/vessels/b1/rpc/abort", json={}, headers=evil) as r:
                assert r.status == 403
            assert b.tasks == before and b.state == "transit"  # none of those reached it

    run(main())


async def feed_until(ws, predicate, timeout_s: float = 10.0) -> list[dict]:
    """Feed messages until one satisfies `predicate`; all of them."""
    seen = []
    end = time.monotonic() + timeout_s
    while not seen or not predicate(seen[-1]):
        seen.append(await ws.receive_json(timeout=max(0.1, end - time.monotonic())))
    return seen


def test_a_point_put_by_another_shore_client_appears():
    async def main():
        port = free_port()
        b = await boat(port).start()
        other = zenoh.open(zenoh_config(ZenohConfig(connect=[f"tcp/127.0.0.1:{port}"],
                                                    multicast_scouting=False)))  # fmt: skip
        try:
            async with dashboard(port) as http:
                await eventually(http, lambda vs: "b1" in vs)
                lat, lon = b.frame.to_geodetic(10.0, 12.0)
                loop = asyncio.get_running_loop()
                reply = await loop.run_in_executor(
                    None,
                    rpc_call,
                    other,
                    "b1",
                    "sample_add",
                    {"task_id": "cli1", "lat": lat, "lon": lon},  # fmt: skip
                )
                assert reply["ok"], reply
                vs = await eventually(http, lambda vs: [t["task_id"] for t in vs["b1"]["tasks"]])
                [t] = vs["b1"]["tasks"]
                assert t["task_id"] == "cli1" and (t["x"], t["y"]) == pytest.approx((10.0, 12.0))
        finally:
            other.close()
            await b.close()

    run(main())


def test_a_silent_boat_turns_stale_a_closed_one_gone_and_a_restarted_one_live():
    async def main():
        port = free_port()
        async with dashboard(port) as http:
            async with publishing(port) as (b, stop):
                await eventually(http, lambda vs: vs.get("b1", {}).get("link") == "live")
                stop.set()  # silent, its token still up
                t0 = time.monotonic()
                await eventually(http, lambda vs: vs["b1"]["link"] == "stale", 10)
                assert time.monotonic() - t0 < STALE_S + 1.5
            await eventually(http, lambda vs: vs["b1"]["link"] == "gone", 10)
            async with publishing(port):  # the same boat, restarted
                await eventually(http, lambda vs: vs["b1"]["link"] == "live", 30)

    run(main())


def test_a_restarted_bridge_sees_the_boat_again():
    async def main():
        port, http_port = free_port(), free_port()
        async with publishing(port):
            async with dashboard(port, http_port) as http:
                await eventually(http, lambda vs: "b1" in vs and vs["b1"]["chart"])
            async with dashboard(port, http_port) as http:  # same address, fresh state
                vs = await eventually(http, lambda vs: "b1" in vs and vs["b1"]["chart"])
                assert vs["b1"]["link"] == "live"

    run(main())


def test_serve_says_why_it_cannot_start(capsys):
    from usvd.dashboard.server import main

    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        assert main(["--no-multicast-scouting", "--http", f"127.0.0.1:{port}"]) == 1
    assert f"cannot serve on 127.0.0.1:{port}" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--http", "no-port"])
    assert "expected HOST:PORT, got 'no-port'" in capsys.readouterr().err


@contextlib.asynccontextmanager
async def fleet_service(port: int, tmp_path):
    """`usvd fleet serve`'s service in this loop, connected to the boat's port, quick leases."""
    cfg = load_config(None, {"zenoh.mode": "client", "zenoh.connect": [f"tcp/127.0.0.1:{port}"],
                             "zenoh.multicast_scouting": False, "fleet.renew_s": 0.3,
                             "fleet.lease_s": 1.5, "fleet.lease_margin_s": 0.5,
                             "fleet.rpc_timeout_s": 1.0, "fleet.allocate_time_s": 0.3})  # fmt: skip
    store = FleetStore(tmp_path / "fleet.sqlite3")
    service = await FleetService(cfg, store).start()
    stop = asyncio.Event()
    task = asyncio.create_task(service.run(stop))
    try:
        yield service
    finally:
        stop.set()
        await task
        await service.close()
        store.close()


def test_the_fleet_services_status_reaches_the_pages_and_a_late_page_gets_its_events(tmp_path):
    async def main():
        port = free_port()  # a router, as on shore: the boat, the fleet service, the dashboard
        ep = f"tcp/127.0.0.1:{port}"
        router = zenoh.open(zenoh_config(ZenohConfig(mode="router", listen=[ep],
                                                     multicast_scouting=False)))  # fmt: skip
        b = await SyntheticBoat("b1", CHART, 2.0, {"connect": [ep], "multicast_scouting": False,
                                                   "listen": ["tcp/127.0.0.1:0"]}).start()
        stop = asyncio.Event()
        pub = asyncio.create_task(b.run(stop))
        try:
            await fleet_map(port, tmp_path, b)
        finally:
            stop.set()
            await pub
            await b.close()
            router.close()

    async def fleet_map(port, tmp_path, b):
        async with dashboard(port) as http, fleet_service(port, tmp_path) as service:
            await eventually(http, lambda vs: "b1" in vs and vs["b1"]["chart"])
            ws = await http.ws_connect("/ws")
            first = await ws.receive_json(timeout=10)
            assert first["type"] == "snapshot" and "fleet" in first
            pts = [b.frame.to_geodetic(20.0 + 10 * i, 30.0) for i in range(3)]
            load = {"name": "c1", "stations": [{"task_id": f"s{i}", "lat": la, "lon": lo}
                                               for i, (la, lo) in enumerate(pts)]}  # fmt: skip
            reply = await asyncio.get_running_loop().run_in_executor(
                None, rpc_call, service.session, "fleet", "load", load, 30.0)
            assert reply["ok"], reply
            seen = await feed_until(ws, lambda m: m["type"] == "fleet" and any(
                s["status"] == "assigned" for s in m["data"]["stations"]))  # fmt: skip
            status = seen[-1]["data"]
            assert {s["boat"] for s in status["stations"]} == {"b1"}
            route = sorted((s["order"], s["station_id"]) for s in status["stations"])
            assert [o for o, _ in route] == [1, 2, 3] and status["boats"]["b1"]["remaining"] == 3
            assert status["eta_s"] > 0 and status["campaigns"][0]["stations"] == 3
            events = [m for m in seen if m["type"] == "fleet_events"]
            assert any(e["kind"] == "assigned" for m in events for e in m["data"])
            await until(lambda: b.taken is not None, 10)
            done = b.finish()
            seen = await feed_until(ws, lambda m: m["type"] == "fleet" and
                                    m["data"]["campaigns"][0]["done"] == 1)  # fmt: skip
            [row] = [s for s in seen[-1]["data"]["stations"] if s["station_id"] == done]
            assert row["status"] == "done" and row["order"] is None
            await ws.close()
            async with http.get("/api/fleet") as r:  # a page that joins now
                snap = (await r.json())["fleet"]
            kinds = [e["kind"] for e in snap["events"]]
            assert kinds[:2] == ["campaign_loaded", "assigned"] and "done" in kinds
            assert snap["status"]["campaigns"][0]["done"] == 1

    run(main())
