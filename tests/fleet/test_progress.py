"""What a fleet map shows: each boat's stations in visiting order, the campaigns' progress, each
boat's time left (over water where its planner measured it) and the fleet's ETA."""

from __future__ import annotations

import numpy as np
import pytest

from usvd.fleet.progress import Legs, fleet_status, remaining_s, visiting_order
from usvd.fleet.store import FleetStation
from usvd.geo import LocalFrame

FRAME = LocalFrame(47.0, 8.0)


def st(sid, x, status="assigned", boat="a", rank=0, started=False, granted=False, seq=0):
    lat, lon = FRAME.to_geodetic(x, 0.0)
    return FleetStation("c1", sid, seq, float(lat), float(lon), None, None, None, status, boat,
                        1, rank, granted, started, "")  # fmt: skip


def at(x: float) -> list[float]:
    return [float(v) for v in FRAME.to_geodetic(x, 0.0)]


def test_a_boat_goes_first_to_the_station_it_took_then_those_granted_then_by_rank():
    route = visiting_order([st("s0", 0, rank=0), st("s1", 10, rank=1, granted=True),
                            st("s2", 20, rank=5, started=True), st("s3", 30, rank=2, boat="b"),
                            st("s4", 40, status="done", rank=0)])  # fmt: skip
    assert [s.station_id for s in route["a"]] == ["s2", "s1", "s0"]
    assert [s.station_id for s in route["b"]] == ["s3"]


def test_time_left_drives_from_where_the_boat_is_and_over_water_where_it_was_measured():
    route = [st("s1", 100.0), st("s2", 200.0), st("s3", 300.0)]
    service = lambda s: 30.0  # noqa: E731
    straight = remaining_s(at(0.0), route, None, 2.0, service)
    assert straight == pytest.approx(300.0 / 2.0 + 90.0, abs=0.01)
    # the planner measured s1 -> s2 round an island (250 m); s2 -> s3 it did not (a station
    # allocated later): the straight line stands in for it
    m = np.full((3, 3), np.inf)
    m[1, 2] = 250.0
    legs = Legs({"s1": 1, "s2": 2}, m)
    water = remaining_s(at(0.0), route, legs, 2.0, service)
    assert water == pytest.approx((100.0 + 250.0 + 100.0) / 2.0 + 90.0, abs=0.01)
    assert remaining_s(None, route, None, 2.0, service) == pytest.approx(200.0 / 2 + 90, abs=0.01)
    assert remaining_s(at(0.0), [], legs, 2.0, service) == 0.0


def test_the_status_numbers_each_boats_stations_counts_outcomes_and_takes_the_longest_boat():
    stations = [st("s0", 50.0, rank=0, seq=0), st("s1", 100.0, rank=1, seq=1),
                st("s2", 400.0, boat="b", seq=2), st("s3", 10.0, status="done", seq=3),
                st("s4", 20.0, status="failed", seq=4), st("s5", 30.0, status="unassigned",
                                                           boat=None, seq=5)]  # fmt: skip
    boats = {"a": {"alive": True, "unfit": None, "state": "transit", "position": at(0.0)},
             "b": {"alive": False, "unfit": "gone", "state": None, "position": at(400.0)},
             "c": {"alive": True, "unfit": None, "state": "idle", "position": None}}  # fmt: skip
    events = [{"seq": 7, "utc": 1.0, "kind": "reassigned", "campaign": "c1", "station": "s2",
               "boat": "b", "message": "s2 -> b (epoch 3), was a"}]  # fmt: skip
    msg = fleet_status("fleet", [{"name": "c1", "status": "active", "file": "", "loaded": 0.0}],
                       stations, boats, {}, 1.0, lambda s: 10.0, events)  # fmt: skip
    order = {s.station_id: s.order for s in msg.stations}
    assert order == {"s0": 1, "s1": 2, "s2": 1, "s3": None, "s4": None, "s5": None}
    c = msg.campaigns[0]
    assert (c.stations, c.done, c.failed) == (6, 1, 1)
    a, b = msg.boats["a"], msg.boats["b"]
    assert a.remaining == 2 and a.remaining_s == pytest.approx(100.0 + 20.0, abs=0.1)
    assert b.remaining == 1 and b.remaining_s == pytest.approx(10.0, abs=0.1)
    assert msg.boats["c"].remaining == 0 and msg.boats["c"].remaining_s == 0.0
    assert msg.eta_s == a.remaining_s
    assert msg.events[0].kind == "reassigned"
    again = type(msg).model_validate_json(msg.to_json())  # what the dashboard parses
    assert again.stations == msg.stations and again.eta_s == msg.eta_s
