"""One vessel id, one daemon: a liveliness claim under `usv/<vessel_id>/claim/`.

No wall clock decides who holds the id (a Raspberry Pi's clock can be years off at boot): the
daemon holding it wins, whenever it started. Before the daemon declares anything else:

1. it declares `usv/<v>/claim/wait-<zid>` (so a holder hears of it and says so in its log);
2. it asks which claims `usv/<v>/claim/<zid>` are alive. While one is, it waits up to `wait_s`
   - a daemon restarted after a crash may still see its old self until the router's lease
   drops it - and then refuses with `VesselIdClash` (logged), naming the session that holds
   the id;
3. when there is none it declares its own claim and asks once more: two daemons that started
   together both see each other then, and the one with the larger Zenoh session id gives way.

The holder never gives way: it logs each newcomer (`on_newcomer` tells the daemon too).
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

import zenoh

from usvd.messages import Keys

log = logging.getLogger(__name__)

WAITING = "wait-"  # the prefix of a newcomer's claim name: it does not hold the id
SETTLE_S = 2.0  # a neighbour's tokens come a moment after its link: look again for this long


class VesselIdClash(RuntimeError):
    """Another daemon holds this vessel id."""


def _name(key: str) -> str:
    return key.rsplit("/", 1)[-1]


def describe(key: str) -> str:
    """'Zenoh session ZID' (waiting for the id: 'Zenoh session ZID, waiting') for a claim key."""
    name = _name(key)
    if name.startswith(WAITING):
        return f"Zenoh session {name[len(WAITING) :]}, waiting for the id"
    return f"Zenoh session {name}"


class VesselClaim:
    """Our claim on `keys`' vessel id over `session` (blocking calls: run them off the loop)."""

    def __init__(
        self, session: zenoh.Session, keys: Keys, wait_s: float, connects: bool = False
    ) -> None:
        """`connects`: the session was told to connect somewhere (a router, a peer); it asks
        for claims only once it is connected, for at most `wait_s`."""
        self.session, self.keys, self.wait_s, self.connects = session, keys, wait_s, connects
        self.zid = str(session.zid())
        self.key = keys.claim(self.zid)
        self._token: zenoh.LivelinessToken | None = None
        self._watch: zenoh.Subscriber | None = None

    def _holders(self) -> list[str]:
        """Claims alive now, other than ours, of daemons that hold (not wait for) the id."""
        replies = self.session.liveliness().get(self.keys.claim_all, timeout=1.0)
        keys = (str(r.ok.key_expr) for r in replies if r.ok is not None)
        return sorted(k for k in keys if k != self.key and not _name(k).startswith(WAITING))

    def _first_holders(self) -> list[str]:
        """The holders seen on the first look. A session told to connect looks once it has a
        peer or a router, and again for SETTLE_S while it sees none: a query sent before the
        link is up, or before the neighbour's tokens arrived, hears no holder (seen under
        load: a newcomer took a held id beside its holder)."""
        if not self.connects:
            return self._holders()
        deadline = time.monotonic() + self.wait_s
        info = self.session.info
        while not (info.peers_zid() or info.routers_zid()) and time.monotonic() < deadline:
            threading.Event().wait(0.05)
        settled = time.monotonic() + min(self.wait_s, SETTLE_S)
        while not (holders := self._holders()) and time.monotonic() < settled:
            threading.Event().wait(0.1)
        return holders

    def _refuse(self, holder: str) -> VesselIdClash:
        self.release()
        v = self.keys.prefix.split("/", 1)[1]
        text = (
            f"vessel id {v!r} is already claimed by another daemon ({describe(holder)});"
            " refusing to start the mission: give each boat its own vessel_id"
        )
        log.error("%s", text)
        return VesselIdClash(text)

    def acquire(self, on_newcomer: Callable[[str], None] | None = None) -> None:
        """Hold the claim or raise VesselIdClash (after waiting `wait_s` for a holder)."""
        waiting = self.session.liveliness().declare_token(self.keys.claim(WAITING + self.zid))
        try:
            holders = self._first_holders()
            deadline = time.monotonic() + self.wait_s
            while holders:
                if time.monotonic() >= deadline:
                    raise self._refuse(holders[0])
                log.info("vessel id claimed by %s; waiting for it to go", describe(holders[0]))
                # (not time.sleep: under libfaketime, which the tests use to shift the wall
                # clock, its absolute monotonic deadline fails with EINVAL)
                threading.Event().wait(0.5)
                holders = self._holders()
            self._token = self.session.liveliness().declare_token(self.key)
            rivals = [k for k in self._holders() if _name(k) < self.zid]
            if rivals:  # started together with us: the smaller session id holds the id
                raise self._refuse(rivals[0])
        finally:
            waiting.undeclare()

        def seen(sample: zenoh.Sample) -> None:
            key = str(sample.key_expr)
            if sample.kind == zenoh.SampleKind.PUT and key != self.key:
                log.warning(
                    "vessel id clash: %s claims our vessel id; it must not start (we hold it)",
                    describe(key),
                )
                if on_newcomer is not None:
                    on_newcomer(key)

        self._watch = self.session.liveliness().declare_subscriber(self.keys.claim_all, seen)

    def release(self) -> None:
        """Undeclare the claim (and stop watching for newcomers)."""
        for d in (self._watch, self._token):
            if d is not None:
                d.undeclare()
        self._watch = self._token = None
