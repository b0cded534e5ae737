"""Who may use the dashboard's web server: the checks in front of every route.

- DNS rebinding: a page served from a name that re-resolves to our address is "same origin"
  to the browser, so the Host header is checked against an allowlist (the bound address,
  localhost, 127.0.0.1, [::1], and the names given with `--allow-host`), and so is the Origin
  (same names, our port) whenever a browser sends one - always on a WebSocket and a POST.
- A per-page token: the page (`/`) is served with a token (fresh unless the browser's cookie
  has one) in an HttpOnly, SameSite=Strict cookie and in a `<meta name="usvd-token">`; every
  POST must carry the cookie and the same token in the `X-Usvd-Token` header, and the feed
  (`/ws`) the cookie. Tokens are HMACs under a key made at start, so nothing is stored; after
  a restart the page asks `/api/token` (same origin only: nobody else can read the answer).
- A Content-Security-Policy allowing nothing but this origin's own script, style and
  connections: no inline script, no foreign origin, no framing.
- Optional HTTP basic authentication (`--http-auth FILE`, `usvd.dashboard.passwords`), or
  mutual TLS (`--http-client-ca`, e.g. the fleet CA, with its `ca.crl` as `--http-crl`): one of
  them is required when the server listens beyond loopback. A checked password is remembered
  (as an HMAC of the header) so scrypt runs once per login, off the loop.
"""

from __future__ import annotations

import asyncio
import base64
import binascii
import hashlib
import hmac
import ipaddress
import secrets
import ssl
from collections.abc import Callable, Iterable
from urllib.parse import urlsplit

from aiohttp import web

from usvd.dashboard.passwords import verify_password

TOKEN_COOKIE = "usvd_token"
TOKEN_HEADER = "X-Usvd-Token"
LOOPBACK_NAMES = ("localhost", "127.0.0.1", "::1")
CSP = (
    "default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self' data:; "
    "connect-src 'self'; base-uri 'none'; form-action 'none'; frame-ancestors 'none'"
)
HEADERS = {
    "Content-Security-Policy": CSP,
    "X-Content-Type-Options": "nosniff",
    "X-Frame-Options": "DENY",
    "Referrer-Policy": "no-referrer",
    "Cross-Origin-Opener-Policy": "same-origin",
    "Cross-Origin-Resource-Policy": "same-origin",
}
_AUTH_CACHE_MAX = 256


def is_loopback(host: str) -> bool:
    """True for localhost and loopback addresses (what needs no login)."""
    if host.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def https_context(
    cert: str, key: str, client_ca: str | None = None, crl: str | None = None
) -> ssl.SSLContext:
    """The server's TLS: its certificate and key; with `client_ca`, browsers must present a
    certificate it signed (mutual TLS) and, with `crl`, one it has not revoked."""
    ctx = ssl.create_default_context(ssl.Purpose.CLIENT_AUTH)
    ctx.minimum_version = ssl.TLSVersion.TLSv1_2
    ctx.load_cert_chain(cert, key)
    if client_ca:
        ctx.verify_mode = ssl.CERT_REQUIRED
        ctx.load_verify_locations(cafile=client_ca)
        if crl:
            ctx.load_verify_locations(cafile=crl)
            ctx.verify_flags |= ssl.VERIFY_CRL_CHECK_LEAF
    elif crl:
        raise ValueError("a CRL (--http-crl) needs the client CA (--http-client-ca)")
    return ctx


def _refuse(status: int, text: str, headers: dict[str, str] | None = None) -> web.Response:
    body = {"schema": 1, "ok": False, "error": text}
    return web.json_response(body, status=status, headers={**HEADERS, **(headers or {})})


def _split_host(value: str) -> tuple[str, int | None]:
    """`name[:port]` or `[v6][:port]` -> (lowercase name, port or None); ValueError if not."""
    parts = urlsplit(f"//{value}")
    host, port = parts.hostname, parts.port  # .port raises ValueError on a bad one
    if not host:
        raise ValueError(value)
    return host.lower(), port


class Guard:
    """The checks for one server bound to `host:port`; `middleware` goes first in the app."""

    def __init__(
        self,
        host: str,
        port: int,
        allow_hosts: Iterable[str] = (),
        users: dict[str, str] | None = None,
    ) -> None:
        self.port = port
        bound = [] if host in ("", "0.0.0.0", "::") else [host.strip("[]").lower()]
        self.names = {*LOOPBACK_NAMES, *bound, *(h.strip("[]").lower() for h in allow_hosts)}
        self.users = users
        self._key = secrets.token_bytes(32)
        self._logged_in: dict[bytes, str] = {}

    # --- page tokens -------------------------------------------------------------------------
    def new_token(self) -> str:
        nonce = secrets.token_urlsafe(18)
        return f"{nonce}.{self._mac(nonce)}"

    def _mac(self, nonce: str) -> str:
        return hmac.new(self._key, nonce.encode(), hashlib.sha256).hexdigest()[:32]

    def token_ok(self, token: str | None) -> bool:
        if not token:
            return False
        nonce, _, mac = token.partition(".")
        return hmac.compare_digest(mac, self._mac(nonce))

    def set_token(self, response: web.StreamResponse, token: str) -> None:
        response.set_cookie(TOKEN_COOKIE, token, httponly=True, samesite="Strict", path="/")

    # --- the checks --------------------------------------------------------------------------
    def _host_ok(self, value: str | None) -> bool:
        if not value:
            return False
        try:
            name, port = _split_host(value)
        except ValueError:
            return False
        return name in self.names and port in (None, self.port)

    def _origin_ok(self, origin: str) -> bool:
        parts = urlsplit(origin)
        if parts.scheme not in ("http", "https"):
            return False
        try:
            port = parts.port or (443 if parts.scheme == "https" else 80)
        except ValueError:
            return False
        return (parts.hostname or "").lower() in self.names and port == self.port

    async def _login(self, request: web.Request) -> str | None:
        """The user a basic Authorization header names with the right password, else None."""
        header = request.headers.get("Authorization", "")
        scheme, _, blob = header.partition(" ")
        if scheme.lower() != "basic" or not blob:
            return None
        key = hmac.new(self._key, header.encode(), hashlib.sha256).digest()
        if key in self._logged_in:
            return self._logged_in[key]
        try:
            user, _, password = base64.b64decode(blob, validate=True).decode().partition(":")
        except (binascii.Error, UnicodeDecodeError):
            return None
        stored = self.users.get(user) if self.users else None
        if stored is None:
            return None
        loop = asyncio.get_running_loop()
        if not await loop.run_in_executor(None, verify_password, password, stored):
            return None
        if len(self._logged_in) >= _AUTH_CACHE_MAX:
            self._logged_in.clear()
        self._logged_in[key] = user
        return user

    @web.middleware
    async def middleware(self, request: web.Request, handler: Callable) -> web.StreamResponse:
        host = request.headers.get("Host")
        if not self._host_ok(host):
            return _refuse(421, f"host {host!r} is not served here (see --allow-host)")
        origin = request.headers.get("Origin")
        if origin is not None and not self._origin_ok(origin):
            return _refuse(403, f"request from origin {origin} refused")
        if self.users is not None and await self._login(request) is None:
            return _refuse(401, "login required", {"WWW-Authenticate": 'Basic realm="usvd"'})
        ws = request.headers.get("Upgrade", "").lower() == "websocket"
        if request.method == "POST" or ws:
            if origin is None and ws:
                return _refuse(403, "a WebSocket without an Origin is refused")
            cookie = request.cookies.get(TOKEN_COOKIE)
            if not self.token_ok(cookie):
                return _refuse(403, "no page token: reload the page")
            if request.method == "POST" and request.headers.get(TOKEN_HEADER) != cookie:
                return _refuse(403, f"the {TOKEN_HEADER} header does not match the page token")
        response = await handler(request)
        if not response.prepared:  # a WebSocket is already on its way
            response.headers.update(HEADERS)
        return response
