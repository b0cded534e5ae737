"""One vessel id, one daemon: a liveliness claim under `usv/<vessel_id>/claim/`.

Before the daemon declares anything else it declares the liveliness token
`usv/<v>/claim/<start_ms>-<zid>` and asks which claims are alive. A claim that started earlier
(start time, then Zenoh session id) wins: the newcomer waits up to `wait_s` for it to go away -
a daemon restarted after a crash may still see its old self until the router's lease drops it -
and then refuses with `VesselIdClash`, naming the session that holds the id. Later claims are
the other side's problem: they refuse themselves; the holder is told through `on_newcomer`.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from datetime import datetime, timezone

import zenoh

from usvd.messages import Keys

log = logging.getLogger(__name__)


class VesselIdClash(RuntimeError):
    """Another daemon holds this vessel id."""


def _order(key: str) -> tuple[int, str]:
    """(start_ms, zid) from a claim key; malformed names sort last (they never win)."""
    name = key.rsplit("/", 1)[-1]
    ms, _, zid = name.partition("-")
    return (int(ms), zid) if ms.isdigit() else (2**63, name)


def describe(key: str) -> str:
    """'Zenoh session ZID, claimed at UTC time' for a claim key."""
    ms, zid = _order(key)
    if ms >= 2**63:
        return f"claim {key}"
    at = datetime.fromtimestamp(ms / 1000, tz=timezone.utc).isoformat(timespec="seconds")
    return f"Zenoh session {zid}, claimed at {at}"


class VesselClaim:
    """Our claim on `keys`' vessel id over `session` (blocking calls: run them off the loop)."""

    def __init__(self, session: zenoh.Session, keys: Keys, wait_s: float) -> None:
        self.session, self.keys, self.wait_s = session, keys, wait_s
        self.key = keys.claim(f"{int(time.time() * 1000)}-{session.zid()}")
        self._token: zenoh.LivelinessToken | None = None
        self._watch: zenoh.Subscriber | None = None

    def _alive(self) -> list[str]:
        replies = self.session.liveliness().get(self.keys.claim_all, timeout=1.0)
        return [str(r.ok.key_expr) for r in replies if r.ok is not None]

    def acquire(self, on_newcomer: Callable[[str], None] | None = None) -> None:
        """Hold the claim or raise VesselIdClash (after waiting `wait_s` for an older one)."""
        self._token = self.session.liveliness().declare_token(self.key)
        mine = _order(self.key)
        deadline = time.monotonic() + self.wait_s
        while True:
            older = sorted(k for k in self._alive() if k != self.key and _order(k) < mine)
            if not older:
                break
            if time.monotonic() >= deadline:
                self.release()
                v = self.keys.prefix.split("/", 1)[1]
                raise VesselIdClash(
                    f"vessel id {v!r} is already claimed by another daemon ({describe(older[0])});"
                    f" refusing to start the mission: give each boat its own vessel_id"
                )
            log.info("vessel id claimed by %s; waiting for it to go", describe(older[0]))
            time.sleep(0.5)
        if on_newcomer is not None:

            def seen(sample: zenoh.Sample) -> None:
                key = str(sample.key_expr)
                if sample.kind == zenoh.SampleKind.PUT and key != self.key:
                    on_newcomer(key)

            self._watch = self.session.liveliness().declare_subscriber(self.keys.claim_all, seen)

    def release(self) -> None:
        """Undeclare the claim (and stop watching for newcomers)."""
        for d in (self._watch, self._token):
            if d is not None:
                d.undeclare()
        self._watch = self._token = None
