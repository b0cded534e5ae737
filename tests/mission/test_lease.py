"""The boat's side of the fleet's exactly-once rule: a fleet station starts only when the boat
took it inside a renewal, and while the last renewal is younger than lease_s (its own clock)."""

from __future__ import annotations

from usvd.mission.lease import FleetLease


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_a_station_starts_only_once_taken_under_a_fresh_lease():
    clock = Clock()
    lease = FleetLease(10.0, clock)
    assert "never renewed" in lease.may_start("s1", 3) or "not taken" in lease.may_start("s1", 3)
    lease.renew("fleet", {"s1": 3}, {"s2": 4})
    assert lease.may_start("s1", 3) is not None  # granted, not yet taken
    assert lease.commit(("s1", 3), busy=False) == ("s1", 3)
    assert lease.may_start("s1", 3) is None
    assert lease.may_start("s1", 2) is not None  # an older epoch of it is not ours
    assert lease.may_start("s2", 4) is not None  # held, not granted
    assert lease.may_start("local", None) is None  # not a fleet station
    clock.t += 10.0
    assert "renewed 10.0 s ago" in lease.may_start("s1", 3)


def test_a_busy_boat_takes_nothing_new_and_keeps_what_it_took():
    lease = FleetLease(10.0, Clock())
    lease.renew("fleet", {"s1": 1}, {})
    lease.commit(("s1", 1), busy=False)
    lease.renew("fleet", {"s2": 2}, {"s1": 1})
    assert lease.commit(("s2", 2), busy=True) == ("s1", 1)
    lease.renew("fleet", {}, {"s2": 2})  # s1 no longer ours: reassigned
    assert lease.commit(("s2", 2), busy=True) is None


def test_queued_fleet_stations_the_renewal_does_not_hold_at_their_epoch_are_dropped():
    lease = FleetLease(10.0, Clock())
    lease.renew("fleet", {"a": 1}, {"b": 2, "c": 5})
    assert lease.dropped({"a": 1, "b": 2, "c": 4, "d": 7}) == ["c", "d"]
