"""`usvd fleet serve`: one campaign for several boats, each station sampled once.

A shore process with its own Zenoh session and SQLite store (`usvd.fleet.store`):

- `usv/<fleet.name>/rpc/load` (a campaign, as `rpc/campaign_load` takes it, and optionally the
  `boats` to use), `rpc/status`, `rpc/cancel` (`{"name": ...}`), `rpc/release` (`{"campaign":
  ..., "station": ...}`: a station in doubt put back for reassignment); only operators may
  query them (`[zenoh.access]`, as on a router: scope `usv/*`). Replies `{"ok": true, ...}` or
  `{"ok": false, "error": ...}`, like the boats'.
- Boats are found by their `usv/<v>/alive` token (only `fleet.vessels`, when listed). Their
  distances over water come from their own planners (`rpc/distances`); a boat whose chart hash
  differs from the others' is left out (`chart_differs`). The allocation
  (`usvd.fleet.allocate`) runs in an executor, each boat's bottles and battery (what its last
  lease's answer said it has left: `bottles_left`, `energy`) and its way home (`home_m` of its
  distances) as constraints; each boat's stations go to its queue with `rpc/sample_add`, marked
  with the campaign and the station's assignment epoch, and a priority that keeps the fleet's
  order (-(rank + 1): below a boat's own points). Stations no boat has the bottles or battery
  for stay unassigned with the reason (their note, an `unallocated` event when it changes) and
  are tried again when a boat has more room (a rack reset, a fresh battery) or the boats or
  the stations to share change.
- Every `fleet.renew_s` each boat's lease is renewed (`rpc/fleet_lease`, `usvd.mission.lease`)
  and its answer kept: outcomes, the station it took, its health. A boat gone (no token, no
  answer for `lease_s + lease_margin_s + rpc_timeout_s` since the last lease it answered),
  failed (mission fault), halted (full rack, low battery, rtl/abort), with no bottle left, or
  that finished nothing for `fleet.reassign_after_s`, loses the stations it has not taken to
  the other boats. A station it took stays its own until it says how it went, or until it has
  been gone for `fleet.in_doubt_after_s`: then the station fails, in doubt (event `in_doubt`),
  and is not reassigned, since a boat only cut off may still sample it; its report wins if it
  comes back, and only an operator can say it is lost for good (`rpc/release`).
- One fleet service per fleet: it claims `usv/<fleet.name>/claim/<zid>` as a daemon claims its
  vessel id (`usvd.claim`); a second one exits with status 3.
- After `kill -9` it starts from its store as if it had just sent every boat a lease: nothing
  is reassigned before a lease could have run out.
- What a fleet map shows is published on `usv/<fleet.name>/status` after every round and every
  change an rpc makes, and answered by a queryable there (`FleetStatusMsg`,
  `usvd.fleet.progress`): each boat's stations in visiting order, what is done or failed, the
  campaigns' progress, each boat's time left and the fleet's ETA, the store's last events (a
  reassignment among them). Viewers may read it, as they read a boat's `status`.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import math
import time
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import zenoh

from usvd.bus import open_session_retrying, rpc_call, zenoh_config
from usvd.claim import VesselClaim
from usvd.config import LOOPBACK_LISTEN, Config
from usvd.fleet.allocate import Allocation, Boat, Station, allocate
from usvd.fleet.progress import Legs, fleet_status
from usvd.fleet.store import FleetStation, FleetStore, FleetStoreError
from usvd.messages import (
    CampaignCommand,
    CommandRejected,
    FleetReleaseCommand,
    RpcReply,
    keys,
    parse_command,
)
from usvd.mission.battery import Budget

log = logging.getLogger("usvd.fleet")

FLEET_VERBS = ("load", "status", "cancel", "release")
LOAD_TIMEOUT_S = 60.0
UNANSWERED = ("no daemon answered", "no reply from")  # rpc_call's errors of its own
FRESH_MAH_PCT = 5.0  # more usable charge than this % of the capacity: a fresh battery
STORE_NAME = "fleet.sqlite3"
EVENTS_SHOWN = 20  # the store's last events in each status message


class FleetLoad(CampaignCommand):
    """Payload of `usv/<fleet>/rpc/load`: a campaign, and the boats to put it to (default:
    every boat of the fleet alive)."""

    boats: list[str] | None = None


@dataclass
class BoatView:
    """What the service knows of one boat (monotonic times of this machine)."""

    name: str
    alive: bool = False
    last_ok: float | None = None  # the last lease it answered
    failures: int = 0  # leases unanswered in a row
    reply: dict[str, Any] = field(default_factory=dict)
    unhealthy: str | None = None  # why it loses its stations
    progress: tuple = ()
    progress_at: float = 0.0


def _busy(reply: dict) -> bool:
    """The boat's last answer says it is on a fleet station (active, or taken and not done)."""
    status = {t["task_id"]: t.get("status") for t in reply.get("tasks") or []}
    taken = reply.get("taken")
    return "active" in status.values() or status.get(taken) in ("queued", "active")


def _budget(boat: str, energy: object) -> Budget | None:
    """A boat's `energy` (its lease answer: `usvd.mission.battery.Budget`'s figures) as a
    Budget; None when it says none (charge not known) or says it wrong (logged: its battery
    then limits nothing here, and the boat's own check before each station still holds)."""
    if energy is None:
        return None
    try:
        b = Budget(**{k: float(energy[k]) for k in Budget.__dataclass_fields__})
    except (TypeError, KeyError, ValueError) as exc:
        log.warning("boat %s: its battery figures %r are not understood (%s)", boat, energy, exc)
        return None
    if not all(math.isfinite(v) for v in (b.usable_mah, b.per_m_mah, b.per_s_mah)):
        log.warning("boat %s: its battery figures are not finite: %r", boat, energy)
        return None
    return b


class _OffLoop:
    """The store's methods as coroutines, run one at a time in a thread of their own."""

    def __init__(self, store: FleetStore) -> None:
        self._store = store
        self._executor = ThreadPoolExecutor(1, thread_name_prefix="usvd-fleet-store")

    def __getattr__(self, name: str):
        fn = getattr(self._store, name)

        async def call(*args, **kwargs):
            loop = asyncio.get_running_loop()
            return await loop.run_in_executor(self._executor, lambda: fn(*args, **kwargs))

        return call

    def shutdown(self) -> None:
        self._executor.shutdown(wait=True)


class FleetService:
    """The service; `await start()`, `await run(stop)`, `await close()`."""

    def __init__(self, cfg: Config, store: FleetStore) -> None:
        self.cfg, self.fc, self.store = cfg, cfg.fleet, store
        self.db = _OffLoop(store)  # the store's calls (each commit an fsync) off the loop
        self.keys = keys(self.fc.name)
        self.boats: dict[str, BoatView] = {}
        self.plan_finish: dict[str, float] = {}
        self.session: zenoh.Session | None = None
        self._claim: VesselClaim | None = None
        self._declared: list[Any] = []
        self._loop: asyncio.AbstractEventLoop | None = None
        self._lock = asyncio.Lock()  # one allocation at a time
        self._started = time.monotonic()
        self._usable_seen: set[str] = set()  # boats fit to take stations at the last round
        self.plan_need: dict[str, float] = {}  # mAh each boat's route needs, home included
        # the stations left unassigned by the last allocation, each boat's room then, and the
        # boats that had stations then
        self._tried: tuple[frozenset[str], dict[str, tuple], set[str]] | None = None
        self.legs: dict[str, Legs] = {}  # each boat's metres over water, from its last solve
        self._status_pub: Any = None
        self._status: bytes = b""  # the last status published (the queryable's answer)
        self._publishing = asyncio.Lock()

    # --- lifecycle ---------------------------------------------------------------------------
    async def start(self) -> FleetService:
        """Open the session (waiting for a router that is not up yet), claim the fleet
        (VesselIdClash if another service holds it)."""
        self._loop = asyncio.get_running_loop()
        zc = zenoh_config(self.cfg.zenoh, default_listen=[LOOPBACK_LISTEN], access_scope="usv/*")
        self.session = await open_session_retrying(zc, "usvd fleet")
        self._claim = VesselClaim(self.session, self.keys, self.cfg.zenoh.lease_s + 2.0,
                                  connects=bool(self.cfg.zenoh.connect))  # fmt: skip
        try:
            await self._loop.run_in_executor(None, self._claim.acquire, self._rival)
        except Exception:
            await self._loop.run_in_executor(None, self.session.close)
            raise
        now = time.monotonic()
        self._started = now
        for st in await self.db.stations("assigned"):
            # as if a lease had just been sent: none is reassigned before it could run out
            self.boats.setdefault(st.boat, BoatView(st.boat, last_ok=now, progress_at=now))
        s = self.session
        self._declared += [
            s.declare_queryable(f"{self.keys.prefix}/rpc/*", self._on_query),
            s.liveliness().declare_subscriber("usv/*/alive", self._on_alive, history=True),
            s.declare_queryable(self.keys.status, self._on_status_query),
        ]
        self._status_pub = s.declare_publisher(self.keys.status)
        self._declared.append(self._status_pub)
        await self.publish()
        return self

    async def close(self) -> None:
        for d in reversed(self._declared):
            with contextlib.suppress(Exception):
                d.undeclare()
        if self._claim is not None:
            with contextlib.suppress(Exception):
                self._claim.release()
        if self.session is not None:
            session, self.session = self.session, None
            await asyncio.get_running_loop().run_in_executor(None, session.close)
        self.db.shutdown()

    async def run(self, stop: asyncio.Event) -> None:
        """Renew every boat's lease and re-allocate, every `fleet.renew_s`, until `stop`."""
        while not stop.is_set():
            try:
                await self.tick()
            except Exception:  # noqa: BLE001 - one bad round must not stop the fleet
                log.exception("fleet round failed")
            with contextlib.suppress(asyncio.TimeoutError):
                await asyncio.wait_for(stop.wait(), self.fc.renew_s)

    # --- Zenoh threads -------------------------------------------------------------------------
    def _in_fleet(self, name: str) -> bool:
        return name != self.fc.name and (not self.fc.vessels or name in self.fc.vessels)

    def _on_alive(self, sample: zenoh.Sample) -> None:
        name = str(sample.key_expr).split("/")[1]
        up = sample.kind == zenoh.SampleKind.PUT
        if self._in_fleet(name) and self._loop is not None:
            self._loop.call_soon_threadsafe(self._alive, name, up)

    def _alive(self, name: str, up: bool) -> None:
        view = self.boats.setdefault(name, BoatView(name, progress_at=time.monotonic()))
        if view.alive != up:
            log.info("boat %s %s", name, "up" if up else "down")
        view.alive = up

    def _on_status_query(self, query: zenoh.Query) -> None:
        with contextlib.suppress(Exception), query:
            if self._status:
                query.reply(self.keys.status, self._status, encoding="application/json")

    def _rival(self, key: str) -> None:
        log.warning("another fleet service claims %s: it must not start", self.keys.prefix)

    def _on_query(self, query: zenoh.Query) -> None:
        if self._loop is None:
            query.drop()
            return
        self._loop.call_soon_threadsafe(lambda: self._loop.create_task(self._answer(query)))

    async def _answer(self, query: zenoh.Query) -> None:
        key = str(query.key_expr)
        verb = key.rpartition("/")[2]
        payload = query.payload.to_bytes() if query.payload is not None else b""
        try:
            if verb not in FLEET_VERBS:
                raise CommandRejected(f"unknown rpc {verb!r} (known: {', '.join(FLEET_VERBS)})")
            if verb == "load":
                result = await self.load(parse_command(FleetLoad, payload))
            elif verb == "cancel":
                result = await self.cancel(json.loads(payload or b"{}").get("name", ""))
            elif verb == "release":
                result = await self.release(parse_command(FleetReleaseCommand, payload))
            else:
                result = await self.status()
            reply = RpcReply(ok=True, **result)
        except CommandRejected as e:
            reply = RpcReply(ok=False, error=e.reason, **e.data)
        except FleetStoreError as e:
            reply = RpcReply(ok=False, error=str(e))
        except Exception as e:  # noqa: BLE001 - tell the sender, keep serving
            log.exception("rpc %s", verb)
            reply = RpcReply(ok=False, error=f"internal error: {type(e).__name__}: {e}")
        if not reply.ok:
            await self.db.event("rpc_refused", f"{verb}: {reply.error}")
        with contextlib.suppress(Exception), query:
            query.reply(key, reply.to_json(), encoding="application/json")
        if verb != "status":
            await self.publish()  # what it changed (or the refusal's event) on the map now

    # --- boats -------------------------------------------------------------------------------
    async def _rpc(self, boat: str, verb: str, payload: dict, timeout_s: float | None = None):
        t = timeout_s or self.fc.rpc_timeout_s
        return await self._loop.run_in_executor(
            None, lambda: rpc_call(self.session, boat, verb, payload, timeout_s=t)
        )

    def _usable(self, view: BoatView) -> bool:
        return view.alive and view.unhealthy is None and view.failures == 0

    async def renew(self, view: BoatView) -> None:
        """`view`'s boat's lease renewed, its answer kept; stations it does not have put
        again. A boat on no station is granted its next ones, and renewed again at once when
        its answer says it is free (so it does not wait a round to take a station)."""
        if not view.alive:
            view.failures += 1
            return
        for _ in range(2):
            mine = [s for s in await self.db.stations("assigned") if s.boat == view.name]
            grants: dict[str, int] = {}
            if self._usable(view) and not _busy(view.reply):
                # one it took first (back after a restart, it must take it again), then by rank
                free = sorted(mine, key=lambda s: (not s.started, s.rank))
                grants = {s.station_id: s.epoch for s in free[: self.fc.lease_stations]}
            await self.db.grant(view.name, list(grants))  # on disk before the boat can hear of it
            held = {s.station_id: s.epoch for s in mine}
            payload = {"fleet": self.fc.name, "grants": grants, "held": held}
            reply = await self._rpc(view.name, "fleet_lease", payload)
            if not reply.get("ok"):
                view.failures += 1
                if view.failures == 1:
                    log.warning("boat %s: lease not answered: %s", view.name, reply.get("error"))
                return
            view.failures, view.last_ok, view.reply = 0, time.monotonic(), reply
            await self.db.report(view.name, reply.get("tasks") or [], reply.get("taken"),
                              list(grants))  # fmt: skip
            await self._health(view)
            have = {t["task_id"]: t.get("epoch") for t in reply.get("tasks") or []}
            missing = [s for s in mine if have.get(s.station_id) != s.epoch]
            if missing:
                await self._put(view.name, missing)
            if grants or _busy(reply) or not any(not s.started for s in mine):
                return

    async def _health(self, view: BoatView) -> None:
        r, now = view.reply, time.monotonic()
        why = None
        if r.get("state") == "fault":
            why = "its mission failed (fault)"
        elif r.get("halted"):
            why = f"it is halted ({r.get('state')}: full rack, low battery, rtl or abort)"
        elif r.get("bottles_left") == 0:
            why = "no bottle left"
        charts = Counter(v.reply.get("chart") for v in self.boats.values() if v.reply)
        # only a chart fewer boats have than another: in a tie (two boats heard so far, one
        # of each) neither is known to be the odd one, and marking one would be a coin toss
        if charts and charts[r.get("chart")] < charts.most_common(1)[0][1]:
            why = f"its chart ({str(r.get('chart'))[:12]}) differs from the other boats'"
        mark = (r.get("taken"), tuple(sorted(t["task_id"] for t in r.get("tasks") or []
                                            if t.get("status") in ("done", "failed"))))  # fmt: skip
        if mark != view.progress:
            view.progress, view.progress_at = mark, now
        holds = any(t.get("status") in ("queued", "active") for t in r.get("tasks") or [])
        if why is None and holds and now - view.progress_at > self.fc.reassign_after_s:
            why = f"stuck: no station finished or taken for {self.fc.reassign_after_s:g} s"
        if why != view.unhealthy:
            if why:
                await self.db.event("boat_unfit", f"{view.name}: {why}", boat=view.name)
                log.warning("boat %s loses its stations: %s", view.name, why)
            view.unhealthy = why

    def _gone(self, view: BoatView, now: float) -> bool:
        """Its lease has run out (none answered for lease_s + margin + rpc timeout) and its
        token is gone, or it has answered none for `reassign_after_s` (alive but stuck)."""
        limit = self.fc.lease_s + self.fc.lease_margin_s + self.fc.rpc_timeout_s
        last = view.last_ok if view.last_ok is not None else self._started
        return now - last > (limit if not view.alive else max(limit, self.fc.reassign_after_s))

    async def releases(self, now: float) -> None:
        """The stations boats lose: never taken (not granted unanswered, not started) by a
        boat that is gone or unfit; and those it took, given up in doubt once it has been gone
        for `in_doubt_after_s`."""
        for st in await self.db.stations("assigned"):
            view = self.boats.setdefault(st.boat, BoatView(st.boat, progress_at=now))
            if st.started or st.granted:
                await self._in_doubt(st, view, now)
                continue
            if view.unhealthy is not None and view.failures == 0:
                await self.db.release([st.station_id], f"{st.boat} {view.unhealthy}")
            elif self._gone(view, now):
                await self.db.release([st.station_id], f"{st.boat} gone: its lease ran out")
                log.warning("%s: %s gone, its lease ran out: released", st.station_id, st.boat)

    async def _in_doubt(self, st: FleetStation, view: BoatView, now: float) -> None:
        last = view.last_ok if view.last_ok is not None else self._started
        if not self._gone(view, now) or now - last <= self.fc.in_doubt_after_s:
            return
        why = (f"boat {st.boat} lost while holding it: outcome unknown, not reassigned so it"
               " cannot be sampled twice")  # fmt: skip
        if await self.db.give_up(st.station_id, why):
            log.warning("%s: %s (no lease answered for %.0f s)", st.station_id, why, now - last)

    async def tick(self) -> None:
        """A round: every boat's lease, the releases, an allocation of what is unassigned."""
        held = {s.boat for s in await self.db.stations("assigned")}
        views = [v for v in self.boats.values() if v.alive or v.name in held]
        await asyncio.gather(*(self.renew(v) for v in views))
        await self.releases(time.monotonic())
        assigned = await self.db.stations("assigned")
        usable = {b for b, v in self.boats.items() if self._usable(v) and v.reply}
        joined, self._usable_seen = usable - self._usable_seen, usable
        holding = {s.boat for s in assigned}
        idle = joined - holding
        unassigned = await self.db.stations("unassigned")
        # what is unassigned (unless the last allocation left it so on the same boats and none
        # has more room since), and a boat fit again with nothing to do (back, or new): re-shared
        if (unassigned and self._worth_trying(unassigned, usable, holding)) or (idle and assigned):
            async with self._lock:
                await self.reallocate()
        await self.publish()

    async def publish(self) -> None:
        """The fleet's status (`usvd.fleet.progress`, built off the loop: a thousand stations'
        rows) on `usv/<fleet>/status`."""
        async with self._publishing:  # one at a time: an older status never goes out last
            boats = {b: {"alive": v.alive, "unfit": v.unhealthy, "state": v.reply.get("state"),
                         "position": v.reply.get("position")} for b, v in self.boats.items()}
            args = (self.fc.name, await self.db.campaigns(), await self.db.stations(), boats,
                    dict(self.legs), self.cfg.mission.cruise_speed_m_s, self._service_s,
                    await self.db.recent_events(EVENTS_SHOWN))  # fmt: skip
            self._status = await self._loop.run_in_executor(
                None, lambda: fleet_status(*args).to_json()
            )
            if self._status_pub is not None:
                self._status_pub.put(self._status, encoding="application/json")

    def _room(self, boat: str) -> tuple[float, float, float]:
        """What `boat` said it has left: bottles and usable mAh (inf: no limit known), and
        its battery's capacity (0: not known)."""
        r = self.boats[boat].reply if boat in self.boats else {}
        bottles, budget = r.get("bottles_left"), _budget(boat, r.get("energy"))
        if budget is None:
            return (math.inf if bottles is None else float(bottles), math.inf, 0.0)
        return (math.inf if bottles is None else float(bottles), budget.usable_mah,
                budget.capacity_mah)  # fmt: skip

    def _worth_trying(
        self, unassigned: list[FleetStation], usable: set[str], holding: set[str]
    ) -> bool:
        """Unassigned stations are allocated again unless the last allocation left these very
        ones out over these very boats and no boat has more room since: a bottle more (a rack
        reset), `FRESH_MAH_PCT` of its capacity more usable charge (a fresh battery), or its
        stations all done (its battery as it is now, with what it learned it uses)."""
        if self._tried is None:
            return True
        ids, room, held = self._tried
        if {s.station_id for s in unassigned} != ids or set(room) != usable:
            return True
        if (held & usable) - holding:
            return True
        for b in usable:
            (bottles, mah, capacity), (bottles0, mah0, _) = self._room(b), room[b]
            if bottles > bottles0 or mah > mah0 + FRESH_MAH_PCT / 100.0 * capacity:
                return True
        return False

    # --- allocation ------------------------------------------------------------------------------
    def _service_s(self, st: FleetStation) -> float:
        m = self.cfg.mission
        return (st.hold_s if st.hold_s is not None else m.hold_still_s) + (
            st.pump_s if st.pump_s is not None else m.pump_s
        )

    async def _matrices(self, boats: list[str], pts: list[dict]) -> tuple[dict, dict[str, str]]:
        """Each boat's distances (rpc/distances); boats left out -> why."""
        replies = await asyncio.gather(*(
            self._rpc(b, "distances", {"points": pts}, LOAD_TIMEOUT_S / 2) for b in boats
        ))  # fmt: skip
        got = {b: r for b, r in zip(boats, replies, strict=True) if r.get("ok")}
        out = {b: f"no distances: {r.get('error')}" for b, r in zip(boats, replies, strict=True)
               if not r.get("ok")}  # fmt: skip
        charts = Counter(r["chart"] for r in got.values())
        if len(charts) > 1:
            usual = charts.most_common(1)[0][0]
            for b, r in list(got.items()):
                if r["chart"] != usual:
                    why = f"its chart {r['chart'][:12]} differs from the others' {usual[:12]}"
                    out[b] = why
                    await self.db.event("chart_differs", f"{b}: {why}; left out", boat=b)
                    del got[b]
        return got, out

    def _boat(self, name: str, reply: dict, busy_s: float, only: frozenset[str]) -> Boat:
        """The solver's view of a boat: its distances and way home (`reply`, rpc/distances),
        its bottles and battery (its last lease's answer, as it said them)."""
        import numpy as np

        matrix = np.array([[math.inf if d is None else d for d in row] for row in reply["matrix"]])
        home, home_m = reply.get("home_m"), None
        if isinstance(home, list) and len(home) == len(matrix):  # else: no way home known
            home_m = np.array([math.inf if d is None else d for d in home], dtype=float)
        r = self.boats[name].reply if name in self.boats else {}
        return Boat(name, matrix, self.cfg.mission.cruise_speed_m_s, busy_s,
                    r.get("bottles_left"), _budget(name, r.get("energy")), home_m,
                    only)  # fmt: skip

    async def _solve(self, todo: list[FleetStation], names: list[str], pinned: dict[str, set]):
        pts = [{"id": s.station_id, "lat": s.lat, "lon": s.lon} for s in todo]
        got, left_out = await self._matrices(names, pts)
        if not got:
            return None, left_out, {}
        ids = {s.station_id: i + 1 for i, s in enumerate(todo)}
        stations = [Station(s.station_id, self._service_s(s)) for s in todo]
        taken = [s for s in await self.db.stations("assigned") if s.started]
        busy = {s.boat: self._service_s(s) for s in taken}
        boats = [self._boat(b, got[b], busy.get(b, 0.0), frozenset(pinned.get(b, ())))
                 for b in got]  # fmt: skip
        alloc = await self._loop.run_in_executor(
            None, allocate, stations, boats, self.fc.allocate_time_s
        )
        return alloc, left_out, {b.name: Legs(ids, b.matrix) for b in boats}

    def _adopt(self, alloc: Allocation, legs: dict[str, Legs]) -> None:
        """An allocation now assigned: its boats' finish times and mAh, and the metres it was
        solved on (each boat's time left in the fleet's status)."""
        self.plan_finish, self.plan_need = dict(alloc.finish_s), dict(alloc.need_mah)
        self.legs |= legs

    async def reallocate(self) -> None:
        """The unassigned stations, and the unstarted ungranted ones of usable boats, over the
        usable boats; each boat's stations put to it."""
        names = sorted(b for b, v in self.boats.items() if self._usable(v) and v.reply)
        if not names:
            return
        assigned = await self.db.stations("assigned")
        movable = [s for s in assigned if s.boat in names and not s.started]
        pinned: dict[str, set] = {}
        for s in movable:
            if s.granted:
                pinned.setdefault(s.boat, set()).add(s.station_id)
        todo = await self.db.stations("unassigned") + movable
        alloc, left_out, legs = await self._solve(todo, names, pinned)
        if alloc is None:
            return
        routes = {b: r for b, r in alloc.routes.items()}
        await self.db.assign(routes)
        await self.db.unallocated({**alloc.refused, **alloc.unallocated})
        self._adopt(alloc, legs)
        await self._tried_on(names, left_out)
        await self._put_routes(routes)

    async def _tried_on(self, names: list[str], left_out: dict[str, str]) -> None:
        """An allocation over the boats `names` is stored: what it left unassigned holds
        until `_worth_trying` (unless a boat gave no distances: then tried at the next round)."""
        if left_out:
            self._tried = None
            return
        left = frozenset(s.station_id for s in await self.db.stations("unassigned"))
        holding = {s.boat for s in await self.db.stations("assigned")}
        self._tried = (left, {b: self._room(b) for b in names}, holding)

    async def _put_routes(self, routes: dict[str, list[str]]) -> None:
        by_id = {s.station_id: s for s in await self.db.stations("assigned")}
        await asyncio.gather(*(
            self._put(b, [by_id[i] for i in ids if i in by_id]) for b, ids in routes.items()
        ))  # fmt: skip

    async def _put(self, boat: str, stations: list[FleetStation]) -> None:
        """Stations to a boat's queue (rpc/sample_add); a refused one is released, named."""
        for st in stations:
            point = {"task_id": st.station_id, "lat": st.lat, "lon": st.lon,
                     "campaign": st.campaign, "epoch": st.epoch,
                     "priority": -(st.rank + 1)}  # fmt: skip
            point |= {k: v for k in ("hold_s", "pump_s", "depth_m")
                      if (v := getattr(st, k)) is not None}  # fmt: skip
            reply = await self._rpc(boat, "sample_add", point)
            error = reply.get("error") or ""
            # no answer is not a refusal (it may have arrived): the next renewal says
            if not reply.get("ok") and not error.startswith(UNANSWERED):
                await self.db.release([st.station_id], f"{boat} refused it: {error}")

    # --- rpc -----------------------------------------------------------------------------------
    async def load(self, cmd: FleetLoad) -> dict:
        """A campaign put to the fleet: allocated over the boats, or refused with nothing
        stored (a duplicate name, a named boat that is not in the fleet, a station no boat can
        reach). Stations the boats' bottles and batteries leave out are loaded unassigned,
        each with its reason (`unallocated`), and allocated when a boat has room again."""
        if any(c["name"] == cmd.name for c in await self.db.campaigns()):
            raise CommandRejected(f"campaign {cmd.name!r} is already loaded on the fleet")
        ids = [s.task_id for s in cmd.stations]
        if len(set(ids)) != len(ids):
            raise CommandRejected("station ids given more than once")
        alive = sorted(b for b, v in self.boats.items() if v.alive)
        if cmd.boats is not None:
            unknown = [b for b in cmd.boats if b not in alive or not self._in_fleet(b)]
            if unknown:
                raise CommandRejected(
                    f"no boat {', '.join(unknown)} in the fleet"
                    f" (alive: {', '.join(alive) or 'none'})"
                )
        unfit = {b: self.boats[b].unhealthy for b in (cmd.boats or alive)
                 if self.boats[b].unhealthy is not None}  # fmt: skip
        names = [b for b in (cmd.boats or alive) if b not in unfit]
        if not names:
            raise CommandRejected("no boat of the fleet is alive and fit to take stations")
        spec = cmd.model_dump(exclude={"stations", "boats", "schema_version"})
        stations = [s.model_dump(exclude={"schema_version", "where", "campaign", "epoch"})
                    for s in cmd.stations]  # fmt: skip
        todo = [FleetStation(cmd.name, s["task_id"], i, s["lat"], s["lon"], s.get("hold_s"),
                             s.get("pump_s"), s.get("depth_m"), "unassigned", None, None, 0,
                             False, False, "") for i, s in enumerate(stations)]  # fmt: skip
        async with self._lock:
            alloc, left_out, legs = await self._solve(todo, names, {})
            if alloc is None:
                raise CommandRejected(
                    "no boat gave its distances: "
                    + "; ".join(f"{b}: {w}" for b, w in left_out.items())
                )
            if alloc.refused:
                where = {s.task_id: s.where for s in cmd.stations}
                rows = [{"task_id": t, "where": where[t], "reason": w}
                        for t, w in alloc.refused.items()]  # fmt: skip
                raise CommandRejected(
                    f"{len(rows)} of {len(stations)} stations refused, nothing loaded: "
                    + "; ".join(f"{r['where'] or r['task_id']}: {r['reason']}" for r in rows),
                    refused=rows,
                )
            await self.db.add_campaign(cmd.name, cmd.file, spec, stations)
            epochs = await self.db.assign(alloc.routes)
            await self.db.unallocated(alloc.unallocated)
            self._adopt(alloc, legs)
            await self._tried_on(names, left_out)
            await self._put_routes(alloc.routes)
        return {
            "campaign": cmd.name,
            "stations": len(stations),
            "routes": alloc.routes,
            "epochs": epochs,
            "makespan_s": alloc.makespan_s,
            "left_out": {**unfit, **left_out},
            "unallocated": alloc.unallocated,
        }

    async def release(self, cmd: FleetReleaseCommand) -> dict:
        """A station in doubt released by an operator (who knows its boat is lost for good):
        unassigned, allocated again at the next round."""
        st = await self.db.release_in_doubt(cmd.campaign, cmd.station)
        log.warning("%s released by an operator (was %s's, in doubt)", cmd.station, st.boat)
        return {"campaign": cmd.campaign, "station": cmd.station, "was": st.boat}

    async def cancel(self, name: str) -> dict:
        held = await self.db.cancel_campaign(name)
        return {"campaign": name, "held_by_boats": [s.station_id for s in held]}

    async def status(self) -> dict:
        now = time.monotonic()
        stations = await self.db.stations()
        counts = Counter(s.status for s in stations)
        return {
            "fleet": self.fc.name,
            "campaigns": await self.db.campaigns(),
            "stations": [s.__dict__ for s in stations],
            "counts": dict(counts),
            "boats": {
                b: {
                    "alive": v.alive,
                    "unfit": v.unhealthy,
                    "failures": v.failures,
                    "last_lease_s": None if v.last_ok is None else now - v.last_ok,
                    "state": v.reply.get("state"),
                    "position": v.reply.get("position"),
                    "planned_finish_s": self.plan_finish.get(b),
                    "energy": v.reply.get("energy"),
                    "planned_need_mah": self.plan_need.get(b),
                }
                for b, v in sorted(self.boats.items())
            },  # fmt: skip
            "events": await self.db.recent_events(50),
        }
