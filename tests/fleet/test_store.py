"""The fleet's store: campaigns all or nothing, epochs handed out once, outcomes kept."""

from __future__ import annotations

import sqlite3

import pytest

from usvd.fleet.store import FleetStore, FleetStoreError


def stations(*ids):
    return [{"task_id": s, "lat": 47.0, "lon": 8.0 + i * 1e-4} for i, s in enumerate(ids)]


def test_a_duplicate_campaign_or_station_id_is_refused_and_changes_nothing(tmp_path):
    store = FleetStore(tmp_path / "f.sqlite3")
    store.add_campaign("c1", "", {}, stations("a", "b"))
    with pytest.raises(FleetStoreError, match="already loaded"):
        store.add_campaign("c1", "", {}, stations("x"))
    with pytest.raises(FleetStoreError, match="b \\(campaign c1\\)"):
        store.add_campaign("c2", "", {}, stations("z", "b"))
    assert [c["name"] for c in store.campaigns()] == ["c1"]
    assert sorted(s.station_id for s in store.stations()) == ["a", "b"]


def test_epochs_are_new_for_each_assignment_and_survive_a_reopen(tmp_path):
    path = tmp_path / "f.sqlite3"
    store = FleetStore(path)
    store.add_campaign("c1", "", {}, stations("a", "b", "c"))
    first = store.assign({"b1": ["a", "b"], "b2": ["c"]})
    assert sorted(first.values()) == [1, 2, 3]
    assert store.assign({"b1": ["b", "a"]}) == {"b": first["b"], "a": first["a"]}  # same boat
    store.release(["a"], "b1 gone")
    store.close()
    store = FleetStore(path)  # a restart
    again = store.assign({"b2": ["a"]})
    assert again["a"] == 4
    a = next(s for s in store.stations() if s.station_id == "a")
    assert (a.boat, a.status, a.epoch) == ("b2", "assigned", 4)
    kinds = [e["kind"] for e in store.events()]
    assert kinds.count("assigned") == 3 and "released" in kinds and "reassigned" in kinds


def test_a_report_at_an_old_epoch_changes_nothing_and_outcomes_end_the_campaign(tmp_path):
    store = FleetStore(tmp_path / "f.sqlite3")
    store.add_campaign("c1", "", {}, stations("a", "b"))
    ep = store.assign({"b1": ["a", "b"]})
    store.grant("b1", ["a"])
    store.report("b1", [{"task_id": "a", "epoch": ep["a"] - 1, "status": "done"}], None, ["a"])
    a = next(s for s in store.stations() if s.station_id == "a")
    assert a.status == "assigned" and not a.granted  # granted, not taken: no longer granted
    store.report("b1", [{"task_id": "a", "epoch": ep["a"], "status": "active"}], "a", [])
    assert next(s for s in store.stations() if s.station_id == "a").started
    store.report("b1", [{"task_id": "a", "epoch": ep["a"], "status": "done"},
                        {"task_id": "b", "epoch": ep["b"], "status": "failed", "note": "pump"}],
                 None, [])  # fmt: skip
    assert {s.station_id: s.status for s in store.stations()} == {"a": "done", "b": "failed"}
    assert store.campaigns()[0]["status"] == "done"


def by_id(store: FleetStore) -> dict:
    return {s.station_id: s for s in store.stations()}


def test_a_station_given_up_in_doubt_ends_the_campaign_and_the_boats_report_still_wins(tmp_path):
    store = FleetStore(tmp_path / "f.sqlite3")
    store.add_campaign("c1", "", {}, stations("a", "b"))
    ep = store.assign({"b1": ["a"], "b2": ["b"]})
    store.report("b2", [{"task_id": "b", "epoch": ep["b"], "status": "done"}], None, [])
    store.report("b1", [{"task_id": "a", "epoch": ep["a"], "status": "active"}], "a", [])
    assert store.give_up("a", "b1 lost while holding it")
    assert not store.give_up("a", "again")  # no longer assigned: nothing happens
    a = by_id(store)["a"]
    assert (a.status, a.in_doubt, a.boat, a.epoch) == ("failed", True, "b1", ep["a"])
    assert a.note == "b1 lost while holding it"
    assert store.campaigns()[0]["status"] == "done"  # no station left open
    # another boat's word on it, or b1's at another epoch, is not b1's report of that station
    store.report("b2", [{"task_id": "a", "epoch": ep["a"], "status": "done"}], None, [])
    store.report("b1", [{"task_id": "a", "epoch": ep["a"] + 7, "status": "done"}], None, [])
    assert by_id(store)["a"].status == "failed"
    store.report("b1", [{"task_id": "a", "epoch": ep["a"], "status": "done"}], None, [])
    a = by_id(store)["a"]
    assert (a.status, a.in_doubt) == ("done", False)
    kinds = [e["kind"] for e in store.events()]
    assert kinds.count("in_doubt") == 1 and kinds.count("in_doubt_settled") == 1


def test_only_a_station_in_doubt_is_released_by_an_operator_and_its_old_epoch_is_dead(tmp_path):
    path = tmp_path / "f.sqlite3"
    store = FleetStore(path)
    store.add_campaign("c1", "", {}, stations("a", "b"))
    ep = store.assign({"b1": ["a"], "b2": ["b"]})
    with pytest.raises(FleetStoreError, match="b is not in doubt \\(it is assigned\\)"):
        store.release_in_doubt("c1", "b")
    with pytest.raises(FleetStoreError, match="no station 'a' in campaign 'c9'"):
        store.release_in_doubt("c9", "a")
    store.report("b2", [{"task_id": "b", "epoch": ep["b"], "status": "done"}], None, [])
    store.give_up("a", "b1 lost")
    store.close()
    store = FleetStore(path)  # in doubt survives a restart
    assert by_id(store)["a"].in_doubt
    st = store.release_in_doubt("c1", "a")
    assert (st.status, st.in_doubt, st.boat) == ("unassigned", False, "b1")
    assert store.campaigns()[0]["status"] == "active"
    again = store.assign({"b2": ["a"]})
    assert again["a"] > ep["a"]
    store.report("b1", [{"task_id": "a", "epoch": ep["a"], "status": "done"}], None, [])
    assert by_id(store)["a"].status == "assigned"  # b1's old epoch: not its station any more
    with pytest.raises(FleetStoreError, match="not in doubt"):
        store.release_in_doubt("c1", "a")


def test_a_store_written_before_stations_could_be_in_doubt_opens_with_none_in_doubt(tmp_path):
    path = tmp_path / "f.sqlite3"
    store = FleetStore(path)
    store.add_campaign("c1", "", {}, stations("a"))
    store.close()
    db = sqlite3.connect(path)
    db.execute("ALTER TABLE stations DROP COLUMN in_doubt")
    db.commit()
    db.close()
    store = FleetStore(path)
    assert [(s.station_id, s.in_doubt) for s in store.stations()] == [("a", False)]
    store.assign({"b1": ["a"]})
    assert store.give_up("a", "b1 lost") and by_id(store)["a"].in_doubt


def test_stations_left_unallocated_keep_their_reason_said_once_and_a_granted_one_stays(tmp_path):
    store = FleetStore(tmp_path / "f.sqlite3")
    store.add_campaign("c1", "", {}, stations("a", "b", "c"))
    store.assign({"b1": ["b", "c"]})
    store.grant("b1", ["c"])
    why = "no boat's battery has room for it"
    assert store.unallocated({"a": why, "b": why, "c": why}) == ["a", "b"]
    st = {s.station_id: s for s in store.stations()}
    assert [(st[i].status, st[i].note) for i in "ab"] == [("unassigned", why)] * 2
    assert (st["c"].status, st["c"].boat, st["c"].granted) == ("assigned", "b1", True)
    assert store.unallocated({"a": why, "b": why}) == []  # the same reason: not said again
    assert store.unallocated({"a": "no boat has a bottle left for it"}) == ["a"]
    said = [e for e in store.events() if e["kind"] == "unallocated"]
    assert [(e["station"], e["boat"]) for e in said] == [("a", None), ("b", "b1"), ("a", None)]
    assert "(taken from b1)" in said[1]["message"]
