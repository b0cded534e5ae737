"""`usvd shore serve`: the dashboard's web server (aiohttp) in front of one `Bridge`.

    usvd shore serve [--connect ENDPOINT ...] [--listen ENDPOINT ...] [--mode peer|client]
        [--no-multicast-scouting] [--config FILE] --http HOST:PORT [--allow-host NAME ...]
        [--http-auth PASSWORD_FILE] [--http-cert FILE --http-key FILE
        [--http-client-ca FILE [--http-crl FILE]]]

Routes: `/` the page (and `/static/`), `/ws` the feed (first a snapshot of the whole fleet,
then every change; a browser too far behind is dropped and reconnects to a fresh snapshot),
`/api/fleet` the same snapshot once (the boats, and the fleet service's status and events for the
fleet's map: `fleet.name` of the config), `/api/token` the page's token (after a restart),
`/api/vessels/<v>/chart` a boat's map for the page, `/api/vessels/<v>/water?quantity=Q&from=N`
a water layer's readings (from the Nth the page holds; `usvd.dashboard.water`) and
`/api/vessels/<v>/water/surface?quantity=Q` its interpolated surface over the map, and `POST
/api/vessels/<v>/rpc/<verb>` the page's actions: the JSON body goes to the boat's `rpc/<verb>`
and the boat's reply comes back (a sampling point may be given in chart metres, `x`/`y`,
converted here with the boat's own datum). A body that is not a JSON object, has a non-finite
number, or a verb the boats do not have, is refused here (400 / 404) and nothing is sent.

Every request passes `usvd.dashboard.guard` first: Host and Origin on the allowlist, the page
token on every POST and on the feed, a Content-Security-Policy on every response, and the login
when `--http-auth` is given (required for an address beyond loopback: refused at start).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import math
import signal
import ssl
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import zenoh
from aiohttp import WSCloseCode, WSMsgType, web

from usvd.config import Config, ConfigError
from usvd.dashboard.bridge import Bridge
from usvd.dashboard.guard import TOKEN_COOKIE, Guard, https_context, is_loopback
from usvd.dashboard.passwords import PasswordFileError
from usvd.dashboard.passwords import load as load_passwords
from usvd.dashboard.state import Fleet, pack_layers
from usvd.dashboard.water import surface
from usvd.messages import RPC_VERBS, CommandRejected, parse_json
from usvd.shore import add_session_args, open_session, shore_config
from usvd.water.surface import SurfaceError

STATIC = Path(__file__).with_name("static")
FEED_BEHIND_MAX = 5000  # feed messages a browser may lag before it is dropped
BRIDGE = web.AppKey("bridge", Bridge)
CHARTS = web.AppKey("charts", dict)
GUARD = web.AppKey("guard", Guard)
TOKEN_SLOT = "{{usvd-token}}"
NEEDS_LOGIN = "--http-auth PASSWORD_FILE (usvd shore passwd FILE USER) or --http-client-ca"
MAX_METRES = 1e7  # a point given in chart metres beyond this (10,000 km) is refused


def _error(status: int, text: str) -> web.Response:
    return web.json_response({"schema": 1, "ok": False, "error": text}, status=status)


def _page_token(request: web.Request, response: web.Response) -> str:
    """The browser's token (`usvd.dashboard.guard`), in the response's cookie: a new one unless
    its cookie has a valid one (so that a second tab does not void the first one's)."""
    guard = request.app[GUARD]
    token = request.cookies.get(TOKEN_COOKIE)
    if not guard.token_ok(token):
        token = guard.new_token()
    guard.set_token(response, token)
    response.headers["Cache-Control"] = "no-store"
    return token


async def _index(request: web.Request) -> web.Response:
    """The page, with its token in it and in its cookie."""
    response = web.Response(content_type="text/html")
    response.text = (
        (STATIC / "index.html").read_text().replace(TOKEN_SLOT, _page_token(request, response))
    )
    return response


async def _token(request: web.Request) -> web.Response:
    """The token again, for a page whose server restarted (its old token is void)."""
    response = web.Response(content_type="application/json")
    response.text = json.dumps({"schema": 1, "token": _page_token(request, response)})
    return response


async def _fleet(request: web.Request) -> web.Response:
    return web.json_response(request.app[BRIDGE].fleet.snapshot())


async def _chart(request: web.Request) -> web.Response:
    """A boat's map for the page; packed off the loop, once per version."""
    vessel_id = request.match_info["vessel"]
    v = request.app[BRIDGE].fleet.vessels.get(vessel_id)
    if v is None or v.chart is None:
        return _error(404, f"no map of {vessel_id!r} yet")
    c, cache = v.chart, request.app[CHARTS]
    hit = cache.get(vessel_id)
    if hit is None or hit[0] != c.version:
        # a copy now: the loop may change the map while the pool packs it
        header, cells, revealed = c.header(), c.cells.copy(), c.revealed.copy()
        loop = asyncio.get_running_loop()
        layers = await loop.run_in_executor(None, pack_layers, cells, revealed)
        hit = cache[vessel_id] = (header["version"], json.dumps({**header, "layers": layers}))
    return web.Response(text=hit[1], content_type="application/json")


def _quantity(request: web.Request) -> str:
    q = request.query.get("quantity", "")
    if not (0 < len(q) <= 64):
        raise web.HTTPBadRequest(text="quantity=Q (1 to 64 characters) is needed")
    return q


async def _history(request: web.Request):
    """The boat's water history of ?quantity, brought up to date (a 502 when the boat cannot)."""
    vessel_id = request.match_info["vessel"]
    bridge = request.app[BRIDGE]
    if vessel_id not in bridge.fleet.vessels:
        raise web.HTTPNotFound(text=f"no vessel {vessel_id!r}")
    try:
        return await bridge.water_history(vessel_id, _quantity(request))
    except (RuntimeError, zenoh.ZError) as e:
        raise web.HTTPBadGateway(text=f"rpc/water of {vessel_id}: {e}") from None


async def _water(request: web.Request) -> web.Response:
    """A water layer's readings, from the page's `from` index on, packed off the loop."""
    try:
        start = int(request.query.get("from", "0"))
    except ValueError:
        return _error(400, "from must be an integer index")
    h = await _history(request)
    loop = asyncio.get_running_loop()
    packed = await loop.run_in_executor(None, h.packed, start)
    return web.json_response({"schema": 1, "ok": True, **packed})


async def _surface(request: web.Request) -> web.Response:
    """The interpolated surface of a quantity over the boat's map (computed off the loop)."""
    h = await _history(request)
    v = request.app[BRIDGE].fleet.vessels[request.match_info["vessel"]]
    if v.chart is None:
        return _error(404, "no map of the boat yet to lay the surface on")
    cells, geometry = v.chart.cells.copy(), dict(v.chart.geometry)
    try:
        s = await asyncio.get_running_loop().run_in_executor(None, surface, h, cells, geometry)
    except SurfaceError as e:
        return _error(404, str(e))
    return web.json_response({"schema": 1, "ok": True, **s})


def _to_latlon(bridge: Bridge, vessel_id: str, payload: dict[str, Any]) -> None:
    """A point given in chart metres (`x`, `y`) -> `lat`, `lon` with the boat's datum."""
    x, y = payload.pop("x", None), payload.pop("y", None)
    if not all(isinstance(a, (int, float)) and math.isfinite(a) for a in (x, y)):
        raise CommandRejected("x and y must both be finite numbers (metres east, north)")
    if max(abs(x), abs(y)) > MAX_METRES:
        raise CommandRejected(f"x and y must be within {MAX_METRES:g} m of the chart's datum")
    v = bridge.fleet.vessels.get(vessel_id)
    if v is None or v.chart is None:
        raise CommandRejected(f"no map of {vessel_id!r} yet to place x, y on")
    payload["lat"], payload["lon"] = v.chart.frame.to_geodetic(float(x), float(y))


def _finite(value: Any, where: str = "payload") -> None:
    """Refuse a number JSON can carry but the boat cannot use (1e999 parses to inf)."""
    if isinstance(value, float) and not math.isfinite(value):
        raise CommandRejected(f"{where}: numbers must be finite")
    if isinstance(value, dict):
        for k, v in value.items():
            _finite(v, str(k))
    elif isinstance(value, list):
        for v in value:
            _finite(v, where)


async def _action(request: web.Request) -> web.Response:
    vessel_id, verb = request.match_info["vessel"], request.match_info["verb"]
    if verb not in RPC_VERBS:
        return _error(404, f"unknown verb {verb!r} (known: {', '.join(RPC_VERBS)})")
    bridge = request.app[BRIDGE]
    try:
        payload = parse_json(await request.read(), allow_empty=True)
        _finite(payload)
        if verb == "sample_add" and ("x" in payload or "y" in payload):
            _to_latlon(bridge, vessel_id, payload)
    except CommandRejected as e:
        return _error(400, e.reason)
    return web.json_response(await bridge.rpc(vessel_id, verb, payload))


async def _feed(request: web.Request) -> web.WebSocketResponse:
    """The snapshot, then every feed message, until the browser goes (or lags too far)."""
    bridge = request.app[BRIDGE]
    ws = web.WebSocketResponse(heartbeat=10.0)
    await ws.prepare(request)
    queue: asyncio.Queue[str] = asyncio.Queue(FEED_BEHIND_MAX)
    lagging = asyncio.Event()

    def put(text: str) -> None:
        try:
            queue.put_nowait(text)
        except asyncio.QueueFull:
            lagging.set()

    # snapshot and listener in one step of the loop: nothing falls between them
    first = json.dumps(bridge.fleet.snapshot(), allow_nan=False)
    unlisten = bridge.listen(put)

    async def send() -> None:
        await ws.send_str(first)
        while not lagging.is_set():
            await ws.send_str(await queue.get())
        await ws.close(code=WSCloseCode.TRY_AGAIN_LATER, message=b"too far behind: reconnect")

    sender = asyncio.create_task(send())
    try:
        async for msg in ws:  # the page sends nothing we need; this notices it leaving
            if msg.type == WSMsgType.ERROR:
                break
    finally:
        unlisten()
        sender.cancel()
        with contextlib.suppress(asyncio.CancelledError, ConnectionError):
            await sender
    return ws


def make_app(bridge: Bridge, guard: Guard) -> web.Application:
    """The aiohttp application serving `bridge`'s fleet behind `guard`."""
    app = web.Application(middlewares=[guard.middleware])
    app[BRIDGE] = bridge
    app[GUARD] = guard
    app[CHARTS] = {}
    app.router.add_get("/", _index)
    app.router.add_static("/static/", STATIC)
    app.router.add_get("/ws", _feed)
    app.router.add_get("/api/fleet", _fleet)
    app.router.add_get("/api/token", _token)
    app.router.add_get("/api/vessels/{vessel}/chart", _chart)
    app.router.add_get("/api/vessels/{vessel}/water", _water)
    app.router.add_get("/api/vessels/{vessel}/water/surface", _surface)
    app.router.add_post("/api/vessels/{vessel}/rpc/{verb}", _action)
    return app


def parse_http(text: str) -> tuple[str, int]:
    """HOST:PORT (IPv6 as [ADDR]:PORT; port 0 = any free one)."""
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise argparse.ArgumentTypeError(f"expected HOST:PORT, got {text!r}")
    return host.strip("[]"), int(port)


async def serve(
    config: Config,
    host: str,
    port: int,
    *,
    stale_after_s: float = 3.0,
    rpc_timeout_s: float = 10.0,
    stop: asyncio.Event | None = None,
    ready: Callable[[str], None] | None = None,
    allow_hosts: tuple[str, ...] = (),
    users: dict[str, str] | None = None,
    tls: ssl.SSLContext | None = None,
) -> None:
    """Open the Zenoh session, serve until `stop` is set; `ready(url)` once listening.
    `allow_hosts`, `users` (a password file's) and `tls` (`https_context`) as in
    `usvd.dashboard.guard`."""
    mutual = tls is not None and tls.verify_mode == ssl.CERT_REQUIRED
    if users is None and not mutual and not is_loopback(host):
        raise ValueError(f"--http {host} is beyond loopback: it needs {NEEDS_LOGIN}")
    loop = asyncio.get_running_loop()
    stop = stop or asyncio.Event()
    session = await loop.run_in_executor(None, open_session, config.zenoh)
    fleet = Fleet(stale_after_s, fleet_name=config.fleet.name)
    bridge = Bridge(session, fleet, rpc_timeout_s=rpc_timeout_s)
    runner = web.AppRunner(make_app(bridge, Guard(host, port, allow_hosts, users)),
                           access_log=None)  # fmt: skip
    try:
        await bridge.start()
        await runner.setup()
        site = web.TCPSite(runner, host, port, ssl_context=tls)
        await site.start()
        bound = runner.addresses[0]
        if port == 0:  # the guard checks the port browsers name: the one we got
            runner.app[GUARD].port = bound[1]
        shown = f"[{bound[0]}]" if ":" in bound[0] else bound[0]
        if ready is not None:
            ready(f"{'https' if tls else 'http'}://{shown}:{bound[1]}/")
        await stop.wait()
    finally:
        await runner.cleanup()
        await bridge.close()
        await loop.run_in_executor(None, session.close)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="usvd shore serve",
        description="The shore dashboard: a live web page for the fleet, bridged from Zenoh.",
    )
    add_session_args(p)
    p.add_argument(
        "--http",
        required=True,
        type=parse_http,
        metavar="HOST:PORT",
        help="serve the page here (port 0: any free one); beyond loopback needs --http-auth",
    )
    p.add_argument(
        "--allow-host",
        action="append",
        default=[],
        metavar="NAME",
        help="a name browsers may reach the page by, besides the bound address and localhost "
        "(repeat); any other Host or Origin is refused (DNS rebinding)",
    )
    p.add_argument(
        "--http-auth",
        metavar="PASSWORD_FILE",
        help="HTTP basic login against this file (usvd shore passwd FILE USER)",
    )
    p.add_argument("--http-cert", metavar="FILE", help="serve HTTPS with this certificate (PEM)")
    p.add_argument("--http-key", metavar="FILE", help="... and this private key")
    p.add_argument(
        "--http-client-ca",
        metavar="FILE",
        help="mutual TLS: browsers must present a certificate this CA signed (the fleet's "
        "ca.crt: operators' and viewers' certificates)",
    )
    p.add_argument("--http-crl", metavar="FILE", help="refuse the certificates this CRL revokes "
                   "(usvd certs revoke writes the fleet's ca.crl)")  # fmt: skip
    p.add_argument(
        "--stale-after", type=float, default=3.0, help="a boat silent this long is stale (s)"
    )
    p.add_argument("--rpc-timeout", type=float, default=10.0, help="seconds to wait for a boat")
    return p


def main(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)
    try:
        config = shore_config(args)
    except ConfigError as e:
        print(e, file=sys.stderr)
        return 1
    host, port = args.http
    users = None
    if args.http_auth:
        try:
            users = load_passwords(args.http_auth)
        except PasswordFileError as e:
            print(f"usvd shore serve: --http-auth: {e}", file=sys.stderr)
            return 1
    tls = None
    if args.http_cert or args.http_key or args.http_client_ca or args.http_crl:
        if not (args.http_cert and args.http_key):
            print("usvd shore serve: HTTPS needs --http-cert and --http-key", file=sys.stderr)
            return 1
        try:
            tls = https_context(args.http_cert, args.http_key, args.http_client_ca, args.http_crl)
        except (OSError, ssl.SSLError, ValueError) as e:
            print(f"usvd shore serve: HTTPS: {e}", file=sys.stderr)
            return 1
    if users is None and not args.http_client_ca and not is_loopback(host):
        print(f"usvd shore serve: --http {host}:{port} is beyond loopback and has no login: "
              f"give {NEEDS_LOGIN}", file=sys.stderr)  # fmt: skip
        return 1

    async def run() -> None:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop.set)
        await serve(
            config,
            host,
            port,
            stale_after_s=args.stale_after,
            rpc_timeout_s=args.rpc_timeout,
            stop=stop,
            ready=lambda url: print(f"dashboard on {url}", flush=True),
            allow_hosts=tuple(args.allow_host),
            users=users,
            tls=tls,
        )

    try:
        asyncio.run(run())
    except (ValueError, zenoh.ZError) as e:
        print(f"usvd shore serve: cannot open the Zenoh session: {e}", file=sys.stderr)
        return 1
    except OSError as e:
        where = f"{host}:{port}"
        print(f"usvd shore serve: cannot serve on {where}: {e}", file=sys.stderr)
        return 1
    return 0
