"""Zenoh -> the dashboard's fleet state: one session for every boat, and the page's actions.

Follows the liveliness tokens `usv/*/alive` (with history, so boats already up are seen at
once). For each boat seen it subscribes to `usv/<v>/{status,pose,path,events,map/delta}` - one
boat's keys, not `usv/*/...`: a boat's access control grants a shore its own vessel's keys
only (`usvd.access`) - and declares a shore liveliness token (`usv/<v>/shore/dashboard-...`),
as `usvd shore watch` does, so the boat knows a shore is watching. It fetches the boat's `map`
queryable once, then follows `map/delta` (fetching again on a gap), and asks `rpc/tasks` and
`rpc/samples` when the boat says its queue or samples moved (`Vessel.wants`). A water layer's
readings (`water_history`) are asked of `rpc/water` when a page wants them, the pages after
the last reading held (`usvd.dashboard.water`).

The fleet service's status (`usv/<fleet.name>/status`) is followed too, and asked of its
queryable at start and every `FLEET_RETRY_S` until one is held (a dashboard started before the
fleet service, or with none).

Threading: Zenoh calls back on its own threads; each sample is handed to the asyncio loop
(`call_soon_threadsafe`) and applied there in arrival order. Queries block, so they run in a
small thread pool, one at a time per boat and kind (a request that comes while one is out runs
once more after it). Every change becomes feed messages, serialised once and given to every
listener (the server's WebSockets).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import os
import socket
import time
import uuid
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import zenoh

from usvd.bus import rpc_call, source_info
from usvd.dashboard.state import Fleet
from usvd.dashboard.water import QuantityHistory
from usvd.messages import MapSnapshot, keys

log = logging.getLogger(__name__)

WATER_PAGE = 10_000  # readings asked per rpc/water page (the boat's most)
SUBSCRIBED = ("status", "pose", "path", "events", "map/delta", "water")
TICK_S = 0.25  # how often presence (live / stale) is re-evaluated
RETRY_S = 2.0  # a failed fetch is tried again after this
FETCH_TIMEOUT_S = 15.0  # a background fetch (nobody waits on it) may take a busy boat longer
FLEET_RETRY_S = 5.0  # the fleet service's status is asked this often until one is held


class Bridge:
    """The fleet as one Zenoh session sees it. `await start()`, `listen(fn)`, `await close()`.

    The session belongs to the caller (opened with `usvd.shore.open_session`)."""

    def __init__(
        self,
        session: zenoh.Session,
        fleet: Fleet | None = None,
        *,
        rpc_timeout_s: float = 10.0,
        name: str | None = None,
    ) -> None:
        self.session = session
        self.fleet = fleet or Fleet()
        self.rpc_timeout_s = rpc_timeout_s
        self.name = name or f"dashboard-{socket.gethostname()}-{os.getpid()}-{uuid.uuid4().hex[:6]}"
        self._loop: asyncio.AbstractEventLoop | None = None
        # background fetches and the page's actions wait in separate pools: a silent boat's
        # fetches never hold up an action
        self._pool = ThreadPoolExecutor(4, thread_name_prefix="dashboard-fetch")
        self._actions = ThreadPoolExecutor(4, thread_name_prefix="dashboard-action")
        self._declared: list[Any] = []
        self._boats: dict[str, list[Any]] = {}  # vessel id -> its subscribers and our token
        self._listeners: set[Callable[[str], None]] = set()
        self._inflight: dict[tuple[str, str], asyncio.Task] = {}
        self._again: set[tuple[str, str]] = set()
        self._failed_at: dict[tuple[str, str], float] = {}
        self._ticker: asyncio.Task | None = None
        self._closing = False
        self._water: dict[tuple[str, str], asyncio.Lock] = {}
        self.received = 0  # messages handed over from Zenoh (for the benchmark)
        self._fleet_asked: asyncio.Future | None = None
        self._fleet_asked_at = -FLEET_RETRY_S

    async def start(self) -> Bridge:
        self._loop = asyncio.get_running_loop()
        self._declared.append(
            self.session.liveliness().declare_subscriber(
                "usv/*/alive", self._on_alive, history=True
            )
        )
        fleet_key = keys(self.fleet.plan.name).status
        self._declared.append(self.session.declare_subscriber(fleet_key, self._on_fleet))
        self._ask_fleet()
        self._ticker = self._loop.create_task(self._tick(), name="dashboard-tick")
        return self

    async def close(self) -> None:
        self._closing = True
        if self._ticker is not None:
            self._ticker.cancel()
        for d in [*(d for ds in self._boats.values() for d in ds), *reversed(self._declared)]:
            with contextlib.suppress(Exception):
                d.undeclare()
        self._boats.clear()
        self._declared.clear()
        for t in list(self._inflight.values()):
            t.cancel()
        for pool in (self._pool, self._actions):
            pool.shutdown(wait=False, cancel_futures=True)

    # --- listeners ---------------------------------------------------------------------------
    def listen(self, fn: Callable[[str], None]) -> Callable[[], None]:
        """Call `fn(json_text)` with every feed message from now on; returns the unlisten."""
        self._listeners.add(fn)
        return lambda: self._listeners.discard(fn)

    def _send(self, messages: list[dict[str, Any]]) -> None:
        for m in messages:
            text = json.dumps(m, allow_nan=False, separators=(",", ":"))
            for fn in list(self._listeners):
                fn(text)

    # --- Zenoh threads -----------------------------------------------------------------------
    def _hand(self, fn: Callable[..., None], *args: Any) -> None:
        loop = self._loop
        if self._closing or loop is None or loop.is_closed():
            return
        with contextlib.suppress(RuntimeError):  # the loop closed meanwhile
            loop.call_soon_threadsafe(fn, *args)

    def _on_sample(self, kind: str, sample: zenoh.Sample) -> None:
        parts = str(sample.key_expr).split("/")
        if sample.kind != zenoh.SampleKind.PUT or len(parts) < 3:
            return
        self._hand(self._apply, kind, parts[1], sample.payload.to_bytes())

    def _on_fleet(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            self._hand(self._apply_fleet, sample.payload.to_bytes())

    def _on_alive(self, sample: zenoh.Sample) -> None:
        parts = str(sample.key_expr).split("/")
        if len(parts) == 3:
            self._hand(self._alive, parts[1], sample.kind == zenoh.SampleKind.PUT)

    # --- the loop ----------------------------------------------------------------------------
    def _apply(self, kind: str, vessel_id: str, payload: bytes) -> None:
        self.received += 1
        self._send(self.fleet.apply(kind, vessel_id, payload))
        self._follow(vessel_id)

    def _apply_fleet(self, payload: bytes) -> None:
        self.received += 1
        self._send(self.fleet.apply_fleet(payload))

    def _ask_fleet(self) -> None:
        """The fleet service's status from its queryable (one question at a time)."""
        if self._fleet_asked is not None and not self._fleet_asked.done():
            return
        self._fleet_asked_at = time.monotonic()
        self._fleet_asked = self._loop.run_in_executor(self._pool, self._query_fleet)

    def _query_fleet(self) -> None:
        """Blocking (pool thread): each reply handed to the loop as a publication is."""
        key = keys(self.fleet.plan.name).status
        try:
            for reply in self.session.get(key, timeout=FETCH_TIMEOUT_S,
                                          source_info=source_info(self.session)):  # fmt: skip
                if reply.ok is not None:
                    self._hand(self._apply_fleet, reply.ok.payload.to_bytes())
        except zenoh.ZError as e:  # closing, or no route: asked again later
            log.info("asking %s: %s", key, e)

    def _alive(self, vessel_id: str, alive: bool) -> None:
        if alive:  # a boat restarted: what failed before may work now
            for key in [k for k in self._failed_at if k[0] == vessel_id]:
                del self._failed_at[key]
        self._send(self.fleet.set_alive(vessel_id, alive))
        self._follow(vessel_id)

    def _declare(self, vessel_id: str) -> list[Any]:
        """Subscribers to a new boat's messages and our shore token on it."""
        k, s = keys(vessel_id), self.session
        try:
            declared = [
                s.declare_subscriber(
                    f"{k.prefix}/{kind}", lambda x, kind=kind: self._on_sample(kind, x)
                )
                for kind in SUBSCRIBED
            ]
            declared.append(s.liveliness().declare_token(k.shore(self.name)))
        except zenoh.ZError as e:  # e.g. an id that is no key chunk
            log.warning("cannot follow %r: %s", vessel_id, e)
            return []
        return declared

    def _follow(self, vessel_id: str) -> None:
        """Subscribe to a new boat; fetch what its state wants."""
        if vessel_id not in self._boats and not self._closing:
            self._boats[vessel_id] = self._declare(vessel_id)
        v = self.fleet.vessels[vessel_id]
        if v.alive is False:
            return  # its token is gone: nobody to ask until it is back
        now = time.monotonic()
        for what in sorted(v.wants):
            key = (vessel_id, what)
            if now - self._failed_at.get(key, -RETRY_S) < RETRY_S:
                continue
            v.wants.discard(what)
            self.fetch(vessel_id, what)

    def fetch(self, vessel_id: str, what: str) -> None:
        """Ask the boat for its `map`, `tasks` or `samples` (single flight per kind)."""
        key = (vessel_id, what)
        if key in self._inflight:
            self._again.add(key)
            return
        self._inflight[key] = self._loop.create_task(self._fetch(key), name=f"fetch {key}")

    async def _fetch(self, key: tuple[str, str]) -> None:
        vessel_id, what = key
        try:
            while True:
                self._again.discard(key)
                try:
                    result = await self._loop.run_in_executor(self._pool, self._query, *key)
                except Exception as e:  # noqa: BLE001 - no answer now; a later event retries
                    log.info("fetching %s of %s: %s", what, vessel_id, e)
                    self._failed_at[key] = time.monotonic()
                    self.fleet.vessels[vessel_id].wants.add(what)
                    return
                self._failed_at.pop(key, None)
                if what == "map":
                    self._send(self.fleet.set_chart(vessel_id, result))
                elif what == "tasks":
                    self._send(self.fleet.set_tasks(vessel_id, result))
                else:
                    self._send(self.fleet.set_samples(vessel_id, result))
                if key not in self._again:
                    return
        finally:
            del self._inflight[key]

    def _query(self, vessel_id: str, what: str) -> Any:
        """Blocking (pool thread): the boat's map snapshot, task list or sample list."""
        if what == "map":
            replies = self.session.get(
                keys(vessel_id).map, timeout=FETCH_TIMEOUT_S, source_info=source_info(self.session)
            )
            for reply in replies:
                if reply.ok is None:
                    raise RuntimeError(reply.err.payload.to_string())
                return MapSnapshot.model_validate_json(reply.ok.payload.to_bytes())
            raise RuntimeError("no map reply")
        reply = rpc_call(self.session, vessel_id, what, timeout_s=FETCH_TIMEOUT_S)
        if not reply.get("ok"):
            raise RuntimeError(reply.get("error"))
        rows = reply.get(what)
        if not isinstance(rows, list):
            raise RuntimeError(f"rpc/{what} reply without a {what} list")
        return rows

    async def _tick(self) -> None:
        while True:
            await asyncio.sleep(TICK_S)
            self._send(self.fleet.tick())
            if self.fleet.plan.status is None and (
                time.monotonic() - self._fleet_asked_at > FLEET_RETRY_S
            ):
                self._ask_fleet()
            for vessel_id, v in list(self.fleet.vessels.items()):
                if v.wants:
                    self._follow(vessel_id)

    # --- water layers ------------------------------------------------------------------------
    async def water_history(self, vessel_id: str, quantity: str) -> QuantityHistory:
        """The boat's placed readings of `quantity`, brought up to date with its `rpc/water`
        pages after the last one held (one fetch at a time per boat and quantity)."""
        v = self.fleet.vessel(vessel_id)
        h = v.histories.get(quantity)
        if h is None:
            h = v.histories[quantity] = QuantityHistory(quantity)
        lock = self._water.setdefault((vessel_id, quantity), asyncio.Lock())
        async with lock:
            while True:
                query = {"quantity": quantity, "limit": WATER_PAGE, "after": h.cursor}
                done = await self._loop.run_in_executor(
                    self._pool, self._water_page, vessel_id, query, h
                )
                if done:
                    return h

    def _water_page(self, vessel_id: str, query: dict[str, Any], h: QuantityHistory) -> bool:
        """Blocking (pool thread): one rpc/water page into `h`; whether it was the last."""
        reply = rpc_call(self.session, vessel_id, "water", query, FETCH_TIMEOUT_S)
        if not reply.get("ok"):
            raise RuntimeError(reply.get("error") or "rpc/water refused")
        rows = reply.get("readings")
        if not isinstance(rows, list):
            raise RuntimeError("rpc/water reply without a readings list")
        h.add_page(rows)
        return reply.get("next") is None or not rows

    # --- the page's actions ------------------------------------------------------------------
    async def rpc(self, vessel_id: str, verb: str, payload: dict[str, Any]) -> dict[str, Any]:
        """`usv/<v>/rpc/<verb>` with `payload`; the boat's reply (every browser is told)."""
        reply = await self._loop.run_in_executor(
            self._actions, rpc_call, self.session, vessel_id, verb, payload, self.rpc_timeout_s
        )
        self._send(self.fleet.action(vessel_id, verb, payload, reply))
        if verb in ("sample_add", "sample_cancel"):
            self.fetch(vessel_id, "tasks")  # sooner than the boat's task event
        return reply
