"""The chaos soak's checker on real stores (the daemon's SQLite task store, written through
`MissionStore`): each invariant broken once is reported with its station, and a clean record
passes."""

from __future__ import annotations

import numpy as np

from sim.chaos import BoatRecords, check
from sim.world import random_lake
from usvd.mission.store import MissionStore

WORLD = random_lake(40, 3, resolution=2.0)
WATER = np.argwhere(WORLD.truth.cells == 0)[0]  # a truth water cell: a track on it is clear
AT = np.array([[WATER[1] * 2.0, WATER[0] * 2.0]])


def boat(tmp_path, name: str, sampled=(), confirmed: str = "ack+relay_status", failed=()):
    """A boat's real store with `sampled` stations taken (pump confirmed as `confirmed`) and
    `failed` ones failed with a reason; its records as the checker reads them."""
    with MissionStore.open(tmp_path / name) as store:
        for t in (*sampled, *failed):
            store.put_task(t, 47.0, 8.0)
        for t in sampled:
            store.mark_active(t)
            sid = store.begin_sample(t, lat=47.0, lon=8.0, x=0.0, y=0.0, cov=[[1, 0], [0, 1]])
            store.confirm_sample(sid, confirmed)
            store.finish_sample(sid, True, "ok")
        for t in failed:
            store.mark_failed(t, "the autopilot refused the pump: MAV_RESULT_FAILED")
    return BoatRecords.read(name, tmp_path / name / "usvd.sqlite3", AT)


def kinds(found) -> list[tuple[str, str | None]]:
    return sorted((v.invariant, v.station) for v in found)


def test_a_clean_record_holds_every_invariant(tmp_path):
    boats = [boat(tmp_path, "b1", ["c0", "c1"]), boat(tmp_path, "b2", ["c2"], failed=["c3"])]
    assert check(["c0", "c1", "c2", "c3"], boats, None, WORLD.truth) == []
    fleet = {"c0": ("done", "b1", ""), "c1": ("done", "b1", ""), "c2": ("done", "b2", ""),
             "c3": ("failed", "b2", "pump refused")}  # fmt: skip
    assert check(["c0", "c1", "c2", "c3"], boats, fleet, WORLD.truth) == []


def test_each_broken_invariant_is_named_with_its_station(tmp_path):
    boats = [
        boat(tmp_path, "b1", ["c0", "c1"]),
        boat(tmp_path, "b2", ["c1"]),  # c1 twice
        boat(tmp_path, "b3", ["c2"], confirmed="pending"),  # never confirmed
    ]
    fleet = {"c0": ("done", "b1", ""), "c1": ("done", "b2", ""), "c2": ("done", "b3", ""),
             "c3": ("assigned", "b3", ""), "c4": ("failed", "b1", "")}  # fmt: skip
    found = check(["c0", "c1", "c2", "c3", "c4"], boats, fleet, WORLD.truth,
                  crashes=["router exited with 1"])  # fmt: skip
    assert kinds(found) == [
        ("every station sampled exactly once", "c1"),
        ("no process crashes", None),
        ("no sample without a confirmed pump", "c2"),
        ("no station lost", "c3"),  # left assigned
        ("no station lost", "c4"),  # failed without a reason
    ]
    assert "boat b3" in next(v.detail for v in found if v.station == "c3")


def test_a_track_through_land_and_a_bad_put_that_stuck_are_found(tmp_path):
    b = boat(tmp_path, "b1", ["c0"])
    land = np.argwhere(WORLD.truth.cells == 1)[0]
    b.track = np.vstack([AT, [[land[1] * 2.0, land[0] * 2.0]]])
    with MissionStore.open(tmp_path / "b2") as store:
        store.put_task("bad-3", 47.0, 8.0)
    bad = BoatRecords.read("b2", tmp_path / "b2" / "usvd.sqlite3", AT)
    found = check(["c0"], [b, bad], None, WORLD.truth, bad_ids=["bad-3"])
    assert kinds(found) == [("bad puts change nothing", "bad-3"), ("no collision", None)]
