"""The shore link over Eclipse Zenoh: publishers, command subscriber, queryables, liveliness.

Knows nothing of MAVLink or planning. The daemon gives `ShoreBus` a `BusHandlers` (what to do
with each validated command, where the map snapshot comes from) and calls `publish_*` from its
asyncio loop.

Threading: Zenoh runs callbacks on its own threads. They never block: each sample or query is
handed to the asyncio loop (`call_soon_threadsafe`) into one queue, drained in arrival order by
one task, so a PUT then DELETE of the same task are handled in that order. Reads (`map`,
`rpc/samples`, `rpc/tasks`, `rpc/water`) have a queue and a task of their own, so a viewer
flooding reads never delays an operator's command: each sender is rate-limited on the Zenoh
thread already (`READ_RATE_HZ`, `READ_BURST`; the sender is the querier's source id when its
query carries one, as `rpc_call`'s do - Zenoh does not authenticate it - else one shared
"anonymous" bucket; and all senders together to `READS_TOTAL_HZ`, so forged ids cannot load the
loop either), and a read refused (rate, a full read queue, a bad payload) gets an error reply
and is counted (`reads_refused`, in status `links.shore_reads_refused`), never an event.
Handlers run on the loop (a handler may be a coroutine function; the store commit it awaits in
an executor happens before the rpc reply is sent, so an acknowledged task is durable). A query
is replied from the loop after the handler decided; zenoh-python allows replying from any
thread while the Query object is alive, and `drop()` finalises it. The status queryable answers
on the Zenoh thread from the latest published bytes.

A command that is malformed, not JSON, NaN, has bad fields, an unknown verb, or that a handler
rejects (`CommandRejected`, e.g. off the chart or unknown task) changes nothing and produces an
`events` entry (`kind="command_rejected"`, naming the key and the reason); through `rpc/` the
same reason is the reply `{"schema":1,"ok":false,"error":...}`.
"""

from __future__ import annotations

import asyncio
import contextlib
import inspect
import itertools
import json
import logging
import time
import uuid
from collections.abc import Awaitable, Callable, Sequence
from dataclasses import dataclass
from typing import Any

import zenoh
from pydantic import BaseModel

from usvd.access import access_control
from usvd.claim import VesselClaim, VesselIdClash, describe
from usvd.config import LOOPBACK_LISTEN, Config, ZenohConfig
from usvd.messages import (
    FLEET_VERBS,
    READ_VERBS,
    RPC_VERBS,
    SCHEMA,
    TASK_ID,
    VERBS,
    CampaignCommand,
    CancelCommand,
    CommandRejected,
    DistancesCommand,
    EmptyCommand,
    EventMsg,
    FleetLeaseCommand,
    MapDelta,
    MapSnapshot,
    PathMsg,
    PoseMsg,
    RpcReply,
    SampleCommand,
    StatusMsg,
    VerbCommand,
    WaterMsg,
    WaterQuery,
    keys,
    parse_command,
)
from usvd.ratelimit import TokenBuckets
from usvd.waits import in_daemon_thread

log = logging.getLogger(__name__)

Result = dict[str, Any] | None
MaybeAsync = Awaitable[Result] | Result


@dataclass
class BusHandlers:
    """What the daemon does with commands. Each runs on the asyncio loop, may be sync or async,
    returns extra reply fields (or None), and raises CommandRejected(reason) to refuse."""

    on_sample: Callable[[SampleCommand], MaybeAsync]  # task_id always set
    on_cancel: Callable[[CancelCommand], MaybeAsync]
    on_command: Callable[[str, VerbCommand], MaybeAsync]  # verb in VERBS
    map_snapshot: Callable[[], MapSnapshot | None] | None = None
    samples: Callable[[], MaybeAsync] | None = None  # rpc/samples: e.g. {"samples": [...]}
    on_shore_presence: Callable[[int], None] | None = None  # number of shore tokens alive
    tasks: Callable[[], MaybeAsync] | None = None  # rpc/tasks: e.g. {"tasks": [...]}
    bottles_reset: Callable[[VerbCommand], MaybeAsync] | None = None  # rpc/bottles_reset
    on_campaign: Callable[[CampaignCommand], MaybeAsync] | None = None  # rpc/campaign_load
    fleet_lease: Callable[[FleetLeaseCommand], MaybeAsync] | None = None  # rpc/fleet_lease
    distances: Callable[[DistancesCommand], MaybeAsync] | None = None  # rpc/distances
    water: Callable[[WaterQuery], MaybeAsync] | None = None  # rpc/water: {"readings", "next"}


def zenoh_config(
    zc: ZenohConfig, *, default_listen: Sequence[str] = (), access_scope: str | None = None
) -> zenoh.Config:
    """Our `[zenoh]` section as a zenoh.Config (keys as in Zenoh's DEFAULT_CONFIG.json5).

    An empty `listen` means `default_listen` for a peer or router (the daemon and the router:
    loopback only; shore tools: nowhere) and nowhere for a client, never Zenoh's own
    every-interface default. With `access_scope` (the key prefix the session serves)
    `[zenoh.access]` becomes Zenoh's access control there.
    """
    c = zenoh.Config()

    def put(key: str, value: Any) -> None:
        c.insert_json5(key, json.dumps(value))

    put("mode", zc.mode)
    if zc.connect:
        put("connect/endpoints", zc.connect)
    put("listen/endpoints", list(zc.listen or (default_listen if zc.mode != "client" else ())))
    acl = access_control(zc, access_scope) if access_scope is not None else None
    if acl is not None:
        put("access_control", acl)
    put("scouting/multicast/enabled", zc.multicast_scouting)
    put("transport/link/tx/lease", int(zc.lease_s * 1000))
    tls = {
        "root_ca_certificate": zc.tls_root_ca_certificate,
        "connect_certificate": zc.tls_connect_certificate,
        "connect_private_key": zc.tls_connect_private_key,
        "listen_certificate": zc.tls_listen_certificate,
        "listen_private_key": zc.tls_listen_private_key,
    }
    for name, path in tls.items():
        if path:
            put(f"transport/link/tls/{name}", path)
    if zc.tls_enable_mtls:
        put("transport/link/tls/enable_mtls", True)
    if zc.user:
        put("transport/auth/usrpwd/user", zc.user)
        put("transport/auth/usrpwd/password", zc.password())
    if zc.dictionary_file:
        put("transport/auth/usrpwd/dictionary_file", zc.dictionary_file)
    return c


UNREACHABLE = "Unable to connect"  # Zenoh's words when no endpoint of `connect` answers
RETRY_MAX_S = 30.0


async def open_session_retrying(zc: zenoh.Config, what: str) -> zenoh.Session:
    """Open a Zenoh session, retrying with back-off (1 s doubling to RETRY_MAX_S) while none
    of its `connect` endpoints answers: a client whose router is down or not up yet (a
    router restarted, a boat rebooted first) waits for it rather than exiting. Any other
    error (a bad certificate, a port in use) is raised at once."""
    loop = asyncio.get_running_loop()
    delay = 1.0
    while True:
        try:
            return await loop.run_in_executor(None, zenoh.open, zc)
        except zenoh.ZError as exc:
            if UNREACHABLE not in str(exc):
                raise
            log.warning("%s: %s: retrying in %.0f s", what, str(exc).split("!")[0], delay)
        await asyncio.sleep(delay)
        delay = min(2 * delay, RETRY_MAX_S)


_QUERIES = ("rpc", "map", "read")  # hand-over kinds that carry a Query to reply to
_READS = ("map", "read")  # ... and go to the read queue
ANONYMOUS = "anonymous"  # the read bucket of queriers that give no source id


def _payload(x: zenoh.Sample | zenoh.Query) -> bytes:
    p = x.payload
    return p.to_bytes() if p is not None else b""


class ShoreBus:
    """The boat's Zenoh session. `await start()`, publish from the loop, `await close()`."""

    QUEUE_MAX = 1000
    READS_MAX = 64  # reads waiting for the loop; more are refused (counted)
    READ_RATE_HZ = 20.0  # reads per second per sender, after a burst of
    READ_BURST = 40
    READS_TOTAL_HZ = 100.0  # and of all senders together (source ids are not authenticated)
    CLOSE_WAIT_S = 5.0

    def __init__(
        self,
        config: Config,
        handlers: BusHandlers,
        loop: asyncio.AbstractEventLoop | None = None,
    ) -> None:
        self.config = config
        self.vessel_id = config.vessel_id
        self.keys = keys(config.vessel_id)
        self.handlers = handlers
        self._loop = loop
        self._session: zenoh.Session | None = None
        self._declared: list[Any] = []  # subscribers / queryables / token, undeclared first
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._queue: asyncio.Queue | None = None
        self._worker: asyncio.Task | None = None
        self._reads: asyncio.Queue | None = None
        self._reader: asyncio.Task | None = None
        self._read_buckets = TokenBuckets(self.READ_RATE_HZ, self.READ_BURST)
        self._all_reads = TokenBuckets(self.READS_TOTAL_HZ, self.READS_TOTAL_HZ, 1)
        self._too_many = [  # a flood's refusals, serialised once
            RpcReply(ok=False, error=text).to_json()
            for text in (f"too many reads: {self.READ_RATE_HZ:g} a second per sender",
                         f"daemon busy: {self.READS_TOTAL_HZ:g} reads a second in all")
        ]  # fmt: skip
        self.reads_refused = 0  # reads refused: rate, full read queue, bad payload
        self._read_keys = {self.keys.rpc(v) for v in READ_VERBS}
        self._pending: set[zenoh.Query] = set()
        self._status: bytes | None = None
        self._event_seq = 0
        self._shore_tokens: set[str] = set()
        self._closing = False
        self._claim: VesselClaim | None = None

    # --- lifecycle -----------------------------------------------------------------------------
    async def start(self) -> ShoreBus:
        """Open the session (in an executor: it may take a moment) and declare everything."""
        self._loop = self._loop or asyncio.get_running_loop()
        self._queue = asyncio.Queue(self.QUEUE_MAX)
        self._reads = asyncio.Queue(self.READS_MAX)
        zc = zenoh_config(
            self.config.zenoh, default_listen=[LOOPBACK_LISTEN], access_scope=self.keys.prefix
        )
        self._session = await open_session_retrying(zc, "shore bus")
        self._claim = VesselClaim(
            self._session, self.keys, self.config.zenoh.lease_s + 2.0,
            connects=bool(self.config.zenoh.connect),
        )  # fmt: skip
        try:
            # a daemon thread: a SIGTERM during the wait for an older claim need not wait for it
            await in_daemon_thread(lambda: self._claim.acquire(self._newcomer))
        except VesselIdClash:
            session, self._session = self._session, None
            await self._loop.run_in_executor(None, session.close)
            raise
        s, k = self._session, self.keys
        for key in (k.status, k.pose, k.path, k.map_delta, k.events, k.water):
            self._publishers[key] = s.declare_publisher(key)
        self._declared += [
            s.declare_subscriber(k.cmd_all, self._on_sample),
            s.declare_queryable(k.rpc_all, self._on_rpc_query),
            s.declare_queryable(k.status, self._on_status_query),
            s.declare_queryable(k.map, self._on_map_query),
            s.liveliness().declare_subscriber(k.shore_all, self._on_shore, history=True),
            s.liveliness().declare_token(k.alive),
        ]
        self._worker = self._loop.create_task(self._drain(), name="shore-bus")
        self._reader = self._loop.create_task(self._drain_reads(), name="shore-bus-reads")
        return self

    async def close(self) -> None:
        """Undeclare everything, answer pending queries, then close the session."""
        if self._session is None or self._closing:
            return
        self._closing = True
        for d in reversed(self._declared):
            with contextlib.suppress(Exception):
                d.undeclare()
        self._declared.clear()
        if self._worker is not None:
            # commands already handed over are finished (their stores committed) first
            if self._queue.full():
                self._worker.cancel()
            else:
                self._queue.put_nowait(None)
            try:
                await asyncio.wait_for(asyncio.shield(self._worker), self.CLOSE_WAIT_S)
            except (asyncio.TimeoutError, asyncio.CancelledError):
                self._worker.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await self._worker
        if self._reader is not None:
            self._reader.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._reader
        for q in (self._queue, self._reads):
            while q is not None and not q.empty():
                item = q.get_nowait()
                if item is None:
                    continue
                kind, key, obj = item
                if kind in _QUERIES:
                    self._reply(obj, key, RpcReply(ok=False, error="daemon shutting down"))
        for q in list(self._pending):
            self._reply(q, str(q.key_expr), RpcReply(ok=False, error="daemon shutting down"))
        for p in self._publishers.values():
            with contextlib.suppress(Exception):
                p.undeclare()
        self._publishers.clear()
        if self._claim is not None:
            with contextlib.suppress(Exception):
                self._claim.release()
        session, self._session = self._session, None
        await self._loop.run_in_executor(None, session.close)

    async def __aenter__(self) -> ShoreBus:
        return await self.start()

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    @property
    def session(self) -> zenoh.Session:
        assert self._session is not None, "ShoreBus.start() first"
        return self._session

    @property
    def shore_present(self) -> int:
        """Shore clients whose liveliness token (`usv/<v>/shore/<name>`) is alive."""
        return len(self._shore_tokens)

    # --- publishing (call from the loop) --------------------------------------------------------
    def _put(self, key: str, payload: bytes) -> None:
        pub = self._publishers.get(key)
        if pub is None:  # closed
            return
        pub.put(payload, encoding="application/json")

    def publish_status(self, msg: StatusMsg) -> None:
        """Publish status; also the answer of the status queryable from now on."""
        data = msg.to_json()
        self._status = data
        self._put(self.keys.status, data)

    def publish_pose(self, msg: PoseMsg) -> None:
        self._put(self.keys.pose, msg.to_json())

    def publish_path(self, msg: PathMsg) -> None:
        self._put(self.keys.path, msg.to_json())

    def publish_map_delta(self, msg: MapDelta) -> None:
        self._put(self.keys.map_delta, msg.to_json())

    def publish_water(self, msg: WaterMsg) -> None:
        self._put(self.keys.water, msg.to_json())

    def publish_event(
        self,
        kind: str,
        message: str = "",
        *,
        severity: str = "info",
        key: str | None = None,
        reason: str | None = None,
        task_id: str | None = None,
        **data: Any,
    ) -> EventMsg:
        """Publish an `events` entry (numbered in order) and return it."""
        self._event_seq += 1
        ev = EventMsg(
            vessel_id=self.vessel_id,
            seq=self._event_seq,
            kind=kind,
            severity=severity,
            message=message,
            key=key,
            reason=reason,
            task_id=task_id,
            data=data,
        )
        self._put(self.keys.events, ev.to_json())
        return ev

    # --- Zenoh threads: hand everything to the loop ---------------------------------------------
    def _hand_over(self, kind: str, key: str, obj: Any) -> None:
        loop = self._loop
        if self._closing or loop is None or loop.is_closed():
            if kind in _QUERIES:
                obj.drop()
            return
        try:
            loop.call_soon_threadsafe(self._enqueue, kind, key, obj)
        except RuntimeError:  # loop closed between the check and the call
            if kind in _QUERIES:
                obj.drop()

    def _on_sample(self, sample: zenoh.Sample) -> None:
        kind = "delete" if sample.kind == zenoh.SampleKind.DELETE else "put"
        self._hand_over(kind, str(sample.key_expr), _payload(sample))

    def _on_rpc_query(self, query: zenoh.Query) -> None:
        key = str(query.key_expr)
        if key in self._read_keys:
            self._on_read("read", key, query)
        else:
            self._hand_over("rpc", key, query)

    def _on_map_query(self, query: zenoh.Query) -> None:
        self._on_read("map", str(query.key_expr), query)

    def _on_read(self, kind: str, key: str, query: zenoh.Query) -> None:
        """A read: refused here when its sender is over its rate, else to the read queue."""
        info = query.source_info
        sender = ANONYMOUS if info is None else str(info.source_id.zid)
        if not self._read_buckets.allow(sender):
            why = self._too_many[0]
        elif not self._all_reads.allow("all"):
            why = self._too_many[1]
        else:
            self._hand_over(kind, key, query)
            return
        self.reads_refused += 1  # a lost count (two Zenoh threads at once) is harmless
        with contextlib.suppress(Exception), query:  # querier gone: nothing to tell
            if key == self.keys.map or key in self._read_keys:
                query.reply(key, why, encoding="application/json")
            else:  # a wildcard key: the error leg
                query.reply_err(why, encoding="application/json")

    def _on_status_query(self, query: zenoh.Query) -> None:
        with query:
            status = self._status
            if status is None:
                query.reply_err(RpcReply(ok=False, error="no status published yet").to_json())
            else:
                query.reply(self.keys.status, status, encoding="application/json")

    def _newcomer(self, key: str) -> None:
        """Another daemon claims our vessel id (Zenoh thread); it will refuse - say so."""
        if self._loop is not None and not self._loop.is_closed():
            with contextlib.suppress(RuntimeError):
                self._loop.call_soon_threadsafe(
                    lambda: self.publish_event(
                        "vessel_id_clash",
                        f"another daemon claims this vessel id ({describe(key)}); it must not "
                        "start",
                        severity="warning",
                        key=key,
                    )
                )

    def _on_shore(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        alive = sample.kind == zenoh.SampleKind.PUT
        if self._loop is not None and not self._loop.is_closed():
            with contextlib.suppress(RuntimeError):
                self._loop.call_soon_threadsafe(self._shore_change, key, alive)

    # --- the loop side ---------------------------------------------------------------------------
    def _shore_change(self, key: str, alive: bool) -> None:
        (self._shore_tokens.add if alive else self._shore_tokens.discard)(key)
        if self.handlers.on_shore_presence is not None:
            self.handlers.on_shore_presence(len(self._shore_tokens))

    def _enqueue(self, kind: str, key: str, obj: Any) -> None:
        if self._closing:
            # handed over just before close() began, run after its last drain: answer now,
            # or the query would wait for its timeout on a closed session
            if kind in _QUERIES:
                self._reply(obj, key, RpcReply(ok=False, error="daemon shutting down"))
            return
        if kind in _QUERIES:
            self._pending.add(obj)
        if kind in _READS:
            try:
                self._reads.put_nowait((kind, key, obj))
            except asyncio.QueueFull:
                self.reads_refused += 1
                self._reply(obj, key, RpcReply(ok=False, error="daemon busy: read queue full"))
            return
        try:
            self._queue.put_nowait((kind, key, obj))
        except asyncio.QueueFull:
            self._reject(key, "daemon busy: command queue full", obj if kind in _QUERIES else None)

    async def _drain(self) -> None:
        while True:
            item = await self._queue.get()
            if item is None:  # close() sentinel
                return
            kind, key, obj = item
            try:
                if kind == "rpc":
                    await self._handle_rpc(key, obj)
                else:
                    await self._handle_cmd(kind, key, obj)
            except Exception:  # noqa: BLE001 - a bug in one command must not stop the bus
                log.exception("handling %s %s", kind, key)

    async def _drain_reads(self) -> None:
        """The read queue, one at a time, beside the commands' (`_drain`)."""
        while True:
            kind, key, query = await self._reads.get()
            try:
                if kind == "map":
                    await self._reply_map(query)
                else:
                    await self._handle_read(key, query)
            except Exception:  # noqa: BLE001 - a bug in one read must not stop the reads
                log.exception("handling read %s", key)
                self._reply(query, key, RpcReply(ok=False, error="internal error"))
            await asyncio.sleep(0)  # a full read queue must not hold the loop: let it run

    async def _handle_read(self, key: str, query: zenoh.Query) -> None:
        """`rpc/samples`, `rpc/tasks` (the listing) or `rpc/water` (a page of readings), or
        an error reply counted (no event)."""
        verb = key.rpartition("/")[2]
        h = self.handlers
        try:
            if verb == "water":
                args: tuple = (parse_command(WaterQuery, _payload(query), allow_empty=True),)
                read = h.water
            else:
                parse_command(EmptyCommand, _payload(query), allow_empty=True)
                args, read = (), h.samples if verb == "samples" else h.tasks
            if read is None:
                raise CommandRejected(f"{verb} listing not available")
            result = await self._call(read, *args)
        except CommandRejected as e:
            self.reads_refused += 1
            self._reply(query, key, RpcReply(ok=False, error=e.reason))
            return
        self._reply(query, key, RpcReply(ok=True, **result))

    async def _call(self, fn: Callable[..., MaybeAsync], *args: Any) -> dict[str, Any]:
        out = fn(*args)
        if inspect.isawaitable(out):
            out = await out
        return dict(out or {})

    async def _settle(
        self,
        key: str,
        work: Awaitable[dict[str, Any]],
        what: str,
        query: zenoh.Query | None = None,
        quiet: bool = False,
    ) -> None:
        """Await a command's validation and handler; publish the event (accepted or rejected,
        naming key and reason; `quiet`: no accepted event, for the fleet service's every few
        seconds) and, for an rpc, send the reply."""
        try:
            result = await work
        except CommandRejected as e:
            self._reject(key, e.reason, query, **e.data)
            return
        except Exception as e:  # noqa: BLE001 - handler bug: tell shore, keep running
            log.exception("handler failed for %s", key)
            self._reject(key, f"internal error: {type(e).__name__}: {e}", query)
            return
        if not quiet:
            self.publish_event(
                "command_accepted", what, key=key, task_id=result.get("task_id"), result=result
            )
        if query is not None:
            self._reply(query, key, RpcReply(ok=True, **result))

    async def _handle_cmd(self, kind: str, key: str, payload: bytes) -> None:
        """A put / delete on `cmd/**`: validate, call the handler, event either way."""
        await self._settle(key, self._dispatch_cmd(kind, key, payload), f"{kind} {key}")

    async def _dispatch_cmd(self, kind: str, key: str, payload: bytes) -> dict[str, Any]:
        rest = key[len(self.keys.prefix) + len("/cmd/") :]
        parts = rest.split("/")
        if parts[0] == "sample":
            if len(parts) != 2 or not TASK_ID.match(parts[1]):
                raise CommandRejected(
                    "expected cmd/sample/<task_id> with a task id of 1-64 letters, digits, "
                    "'_', '.', '-'"
                )
            task_id = parts[1]
            if kind == "delete":
                cmd = CancelCommand(task_id=task_id, reason="shore delete")
                return {"task_id": task_id, **await self._call(self.handlers.on_cancel, cmd)}
            cmd = parse_command(SampleCommand, payload)
            if cmd.task_id is not None and cmd.task_id != task_id:
                raise CommandRejected(f"task_id {cmd.task_id!r} does not match the key")
            cmd = cmd.model_copy(update={"task_id": task_id})
            return {"task_id": task_id, **await self._call(self.handlers.on_sample, cmd)}
        if len(parts) != 1 or parts[0] not in VERBS:
            raise CommandRejected(
                f"unknown command {rest!r} (known: sample/<task_id>, {', '.join(VERBS)})"
            )
        if kind == "delete":
            raise CommandRejected("delete is only meaningful on cmd/sample/<task_id>")
        cmd = parse_command(VerbCommand, payload, allow_empty=True)
        return await self._call(self.handlers.on_command, parts[0], cmd)

    async def _handle_rpc(self, key: str, query: zenoh.Query) -> None:
        """A get on `rpc/<verb>` (not a read): validate, call the handler, reply and event."""
        verb = key[len(self.keys.prefix) + len("/rpc/") :]
        work = self._dispatch_rpc(key, verb, _payload(query))
        await self._settle(key, work, f"rpc {verb}", query, quiet=verb in FLEET_VERBS)

    async def _dispatch_rpc(self, key: str, verb: str, payload: bytes) -> dict[str, Any]:
        if not key.startswith(f"{self.keys.prefix}/rpc/") or any(c in key for c in "*$"):
            raise CommandRejected("an rpc query must name one verb: usv/<v>/rpc/<verb>")
        if verb not in RPC_VERBS:
            raise CommandRejected(f"unknown rpc {verb!r} (known: {', '.join(RPC_VERBS)})")
        h = self.handlers
        if verb == "sample_add":
            cmd = parse_command(SampleCommand, payload)
            if cmd.task_id is None:
                cmd = cmd.model_copy(update={"task_id": uuid.uuid4().hex[:12]})
            return {"task_id": cmd.task_id, **await self._call(h.on_sample, cmd)}
        if verb == "campaign_load":
            if h.on_campaign is None:
                raise CommandRejected("campaigns are not handled by this daemon")
            return await self._call(h.on_campaign, parse_command(CampaignCommand, payload))
        if verb in FLEET_VERBS:
            handler = h.fleet_lease if verb == "fleet_lease" else h.distances
            if handler is None:
                raise CommandRejected(f"{verb} is not handled by this daemon")
            model = FleetLeaseCommand if verb == "fleet_lease" else DistancesCommand
            return await self._call(handler, parse_command(model, payload))
        if verb == "sample_cancel":
            cmd = parse_command(CancelCommand, payload)
            return {"task_id": cmd.task_id, **await self._call(h.on_cancel, cmd)}
        if verb == "bottles_reset":
            cmd = parse_command(VerbCommand, payload, allow_empty=True)
            if h.bottles_reset is None:
                raise CommandRejected("bottles reset not available")
            return await self._call(h.bottles_reset, cmd)
        cmd = parse_command(VerbCommand, payload, allow_empty=True)
        return await self._call(h.on_command, verb, cmd)

    async def _reply_map(self, query: zenoh.Query) -> None:
        fn = self.handlers.map_snapshot
        snap = fn() if fn is not None else None
        if snap is None:
            self._reply(query, None, RpcReply(ok=False, error="no map available"))
        else:
            self._reply(query, self.keys.map, snap)

    def _reject(self, key: str, reason: str, query: zenoh.Query | None = None, **data: Any) -> None:
        """A refused command: an `events` entry naming key and reason (and `data`); the rpc
        error reply with them."""
        self.publish_event(
            "command_rejected",
            f"{key}: {reason}",
            severity="warning",
            key=key,
            reason=reason,
            **data,
        )
        if query is not None:
            self._reply(query, key, RpcReply(ok=False, error=reason, **data))

    def _reply(self, query: zenoh.Query, key: str | None, msg: BaseModel) -> None:
        """Reply on `key` (rpc errors too: an RpcReply with ok=false), then drop the query.
        Without a concrete key (a wildcard query) the reply goes on the error leg."""
        data = msg.to_json()  # type: ignore[attr-defined]
        try:
            if key is None or "*" in key or "$" in key:
                query.reply_err(data, encoding="application/json")
            else:
                query.reply(key, data, encoding="application/json")
        except Exception:  # noqa: BLE001 - querier gone / session closing
            log.debug("reply to %s failed", key, exc_info=True)
        finally:
            self._pending.discard(query)
            with contextlib.suppress(Exception):
                query.drop()


# --- the shore side (used by `usvd shore` and tests) ---------------------------------------------
_SOURCE_IDS: dict[str, zenoh.EntityGlobalId] = {}
_SOURCE_SN = itertools.count(1)


def source_info(session: zenoh.Session) -> zenoh.SourceInfo:
    """This session's source id for a query, so the boat rate-limits its reads apart from
    others' (`ShoreBus._on_read`); Zenoh sends one only when the querier gives it."""
    zid = str(session.zid())
    sid = _SOURCE_IDS.get(zid)
    if sid is None:
        querier = session.declare_querier("usv/_source")  # only for an entity id of ours
        sid = _SOURCE_IDS[zid] = querier.id
        querier.undeclare()
    return zenoh.SourceInfo(sid, next(_SOURCE_SN))


def rpc_call(
    session: zenoh.Session,
    vessel_id: str,
    verb: str,
    payload: dict[str, Any] | None = None,
    timeout_s: float = 5.0,
) -> dict[str, Any]:
    """Query `usv/<v>/rpc/<verb>` and return the reply as a dict (`{"ok": ...}`).

    While no daemon's queryable is known (it is starting, or the link is coming up) the query
    is repeated until `timeout_s`; a timeout gives `{"ok": False, "error": ...}`. Blocking:
    shore side only. Every rpc is safe to repeat (task ids make sample_add idempotent).
    """
    body = json.dumps({"schema": SCHEMA, **(payload or {})}, allow_nan=True)
    key = keys(vessel_id).rpc(verb)
    deadline = time.monotonic() + timeout_s
    while True:
        left = deadline - time.monotonic()
        replies = session.get(
            key, payload=body, timeout=max(left, 0.05), source_info=source_info(session)
        )
        for reply in replies:
            if reply.ok is not None:
                return json.loads(reply.ok.payload.to_bytes())
            err = reply.err.payload.to_bytes()
            try:
                return json.loads(err)
            except ValueError:
                text = err.decode(errors="replace")
                return {"ok": False, "error": f"no reply from {key}: {text}"}
        if time.monotonic() + 0.1 >= deadline:
            return {"ok": False, "error": f"no daemon answered {key} within {timeout_s} s"}
        time.sleep(0.1)


def wait_for(predicate: Callable[[], bool], timeout_s: float, step_s: float = 0.02) -> bool:
    """Poll `predicate` until true or timeout (shore side / tests; blocking)."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(step_s)
    return predicate()
