"""The fleet's store: campaigns all or nothing, epochs handed out once, outcomes kept."""

from __future__ import annotations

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
