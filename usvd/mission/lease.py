"""The boat's side of a fleet campaign's exactly-once rule (`usvd.fleet`): a fleet station may
be started only while the fleet service's lease on it is fresh.

The fleet service puts each station it assigns to this boat with its assignment `epoch`
(`rpc/sample_add`) and renews the boat's lease every few seconds (`rpc/fleet_lease`): the
stations the boat may take next (`grants`, station id -> epoch) and every station it holds
(`held`). The boat takes (`commit`) its next station only inside a renewal, when it is on
none, and says so in the reply: so the fleet service knows of every station the boat may have
started. It starts the station taken only while the last renewal is less than `lease_s` old,
timed on its own monotonic clock from the moment it received the renewal, so no clock is
compared across machines. A boat cut off from shore finishes the station it is on and starts no
other fleet station; a queued fleet station the fleet no longer says the boat holds
(reassigned while it was away) is dropped at the next renewal.

Plain data, no Zenoh: the shore verbs feed it, the idle behaviour asks it.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field


@dataclass
class FleetLease:
    """The last renewal: what it granted and held, and when (this boat's monotonic clock)."""

    lease_s: float
    clock: Callable[[], float] = time.monotonic
    grants: dict[str, int] = field(default_factory=dict)
    held: dict[str, int] = field(default_factory=dict)
    renewed_at: float | None = None
    fleet: str = ""
    taken: tuple[str, int] | None = None  # the station committed to (id, epoch)

    def renew(self, fleet: str, grants: dict[str, int], held: dict[str, int]) -> None:
        """A renewal just received."""
        self.fleet, self.grants, self.held = fleet, dict(grants), {**held, **grants}
        self.renewed_at = self.clock()

    def age_s(self) -> float | None:
        """Seconds since the last renewal (None: never renewed in this run)."""
        return None if self.renewed_at is None else self.clock() - self.renewed_at

    def fresh(self) -> bool:
        age = self.age_s()
        return age is not None and age < self.lease_s

    def commit(self, head: tuple[str, int] | None, busy: bool) -> tuple[str, int] | None:
        """At a renewal: take the queue's next fleet station `head` (id, epoch) when it is
        granted and the boat is on no station (`busy`: a task active, or the station taken
        still to start); the station taken (told to the fleet service)."""
        if not busy and head is not None and self.grants.get(head[0]) == head[1]:
            self.taken = head
        elif self.taken is not None and self.held.get(self.taken[0]) != self.taken[1]:
            self.taken = None  # no longer ours
        return self.taken

    def may_start(self, task_id: str, epoch: int | None) -> str | None:
        """None when the task may start now; else why not. A task without an epoch is not a
        fleet station: always allowed."""
        if epoch is None:
            return None
        if self.taken != (task_id, epoch):
            return f"fleet station {task_id} (epoch {epoch}) is not taken under the fleet's lease"
        if not self.fresh():
            age = self.age_s()
            since = "never renewed" if age is None else f"renewed {age:.1f} s ago"
            return f"the fleet's lease is {since} (fleet.lease_s {self.lease_s:g})"
        return None

    def dropped(self, queued: dict[str, int]) -> list[str]:
        """Of the queued fleet stations (id -> epoch), those the last renewal does not hold at
        that epoch: reassigned elsewhere, to be dropped."""
        return sorted(t for t, e in queued.items() if self.held.get(t) != e)
