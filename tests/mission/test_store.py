"""The durable task store: queue order, updates, cancels, samples, and surviving kill -9."""

from __future__ import annotations

import math
import os
import signal
import sqlite3
import subprocess
import sys
import textwrap

import pytest

from usvd.mission import store as store_module
from usvd.mission.store import (
    DB_NAME,
    MissionStore,
    PutResult,
    StoreError,
    TaskConflict,
    TaskStatus,
    UnknownTask,
)

COV = [[0.25, 0.0], [0.0, 0.25]]


@pytest.fixture
def store(tmp_path):
    with MissionStore.open(tmp_path) as s:
        yield s


def test_file_is_wal_under_the_state_dir(tmp_path):
    MissionStore.open(tmp_path / "state").close()
    db = sqlite3.connect(tmp_path / "state" / DB_NAME)
    assert db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"


def test_queue_order_priority_then_arrival(store):
    assert store.put_task("a", 1.0, 2.0) == PutResult.ADDED
    store.put_task("b", 1.0, 2.0)
    store.put_task("c", 1.0, 2.0, priority=5)
    assert [t.task_id for t in store.tasks()] == ["c", "a", "b"]
    assert store.next_task().task_id == "c"
    assert store.queue_length() == 3


def test_put_same_id_updates_queued_task_in_place(store):
    store.put_task("a", 1.0, 2.0)
    store.put_task("b", 1.0, 2.0)
    assert store.put_task("a", 1.5, 2.5, hold_s=20.0) == PutResult.UPDATED
    assert store.put_task("a", 1.5, 2.5, hold_s=20.0) == PutResult.UNCHANGED
    a = store.get_task("a")
    assert (a.lat, a.lon, a.hold_s, a.status) == (1.5, 2.5, 20.0, TaskStatus.QUEUED)
    assert [t.task_id for t in store.tasks()] == ["a", "b"]
    assert len(store.tasks()) == 2


def test_active_task_cannot_be_changed_but_can_be_cancelled(store):
    store.put_task("a", 1.0, 2.0)
    store.mark_active("a")
    with pytest.raises(TaskConflict, match="active"):
        store.put_task("a", 9.0, 9.0)
    assert store.get_task("a").lat == 1.0
    assert store.put_task("a", 1.0, 2.0) == PutResult.UNCHANGED
    assert store.cancel_task("a", "shore delete") == TaskStatus.ACTIVE
    assert store.get_task("a").status == TaskStatus.CANCELLED
    assert store.cancel_task("a") == TaskStatus.CANCELLED  # again: no-op
    assert store.next_task() is None


def test_cancel_unknown_and_done(store):
    with pytest.raises(UnknownTask):
        store.cancel_task("nope")
    store.put_task("a", 1.0, 2.0)
    store.mark_active("a")
    sid = store.begin_sample("a", lat=1.0, lon=2.0, x=0.0, y=0.0, cov=COV)
    store.finish_sample(sid, True, "pump ran 30 s")
    with pytest.raises(TaskConflict, match="done"):
        store.cancel_task("a")
    with pytest.raises(TaskConflict, match="done"):
        store.put_task("a", 1.0, 2.0)


def test_cancelled_task_put_again_is_requeued_at_the_back(store):
    store.put_task("a", 1.0, 2.0)
    store.put_task("b", 1.0, 2.0)
    store.cancel_task("a")
    assert store.put_task("a", 1.0, 2.0) == PutResult.REQUEUED
    assert [t.task_id for t in store.tasks(TaskStatus.QUEUED)] == ["b", "a"]


@pytest.mark.parametrize(
    "kw,msg",
    [
        ({"lat": math.nan, "lon": 0.0}, "lat must be a finite"),
        ({"lat": 0.0, "lon": math.inf}, "lon must be a finite"),
        ({"lat": 91.0, "lon": 0.0}, "out of range"),
        ({"lat": 0.0, "lon": 0.0, "hold_s": -1.0}, "hold_s"),
        ({"lat": 0.0, "lon": 0.0, "priority": 1.5}, "priority"),
        ({"lat": 0.0, "lon": 0.0, "priority": 2**63}, "priority .* 64-bit"),  # SQLite overflow
    ],
)
def test_bad_values_are_refused_and_change_nothing(store, kw, msg):
    with pytest.raises(StoreError, match=msg):
        store.put_task("x", **kw)
    assert store.tasks() == []


def test_one_active_task_at_a_time(store):
    store.put_task("a", 1.0, 2.0)
    store.put_task("b", 1.0, 2.0)
    store.mark_active("a")
    with pytest.raises(TaskConflict, match="a is already active"):
        store.mark_active("b")
    assert store.next_task().task_id == "a"


def test_sample_record_and_task_done_together(store):
    store.put_task("a", 10.0, 20.0, depth_m=0.5)
    store.mark_active("a")
    sid = store.begin_sample("a", lat=10.0, lon=20.0, x=3.0, y=4.0, cov=COV, depth_m=0.5)
    [rec] = store.samples()
    assert (rec.sample_id, rec.status, rec.ended, rec.cov) == (sid, "pumping", None, COV)
    done = store.finish_sample(sid, True, "relay 0 on for 30.0 s")
    assert done.status == "ok" and done.ended is not None and done.x == 3.0
    assert store.get_task("a").status == TaskStatus.DONE
    assert store.queue_length() == 0
    with pytest.raises(TaskConflict):
        store.finish_sample(sid, True, "twice")


def test_a_sample_record_says_how_the_pump_was_confirmed(store):
    store.put_task("a", 10.0, 20.0)
    store.mark_active("a")
    store.begin_sample(
        "a", lat=10.0, lon=20.0, x=0.0, y=0.0, cov=COV, confirmed_by="ack+relay_status"
    )
    assert [r.confirmed_by for r in store.samples()] == ["ack+relay_status"]


def old_store(path, migrations: int) -> None:
    """A store file of an older usvd (the schema and its first `migrations`) with one task
    'old', done, and its sample 's0'."""
    db = sqlite3.connect(path / DB_NAME)
    db.executescript(store_module._SCHEMA)
    for stmt in store_module._MIGRATIONS[:migrations]:
        db.execute(stmt)
    db.execute(f"PRAGMA user_version = {migrations}")
    db.execute(
        "INSERT INTO tasks (task_id, lat, lon, seq, status, created, updated)"
        " VALUES ('old', 1.0, 2.0, 1, 'done', 0, 0)"
    )
    db.execute(
        "INSERT INTO samples (sample_id, task_id, lat, lon, x, y, cov, started, ended, status,"
        " pump_result) VALUES ('s0', 'old', 1.0, 2.0, 0, 0, '[[1,0],[0,1]]', 5, 35, 'ok', 'x')"
    )
    db.commit()
    db.close()


def test_a_store_from_before_confirmation_was_kept_is_migrated(tmp_path):
    """A file with the first schema (no samples.confirmed_by): opened, its records are kept
    and say 'unconfirmed'; new records say how they were confirmed; reopening changes nothing."""
    old_store(tmp_path, migrations=0)
    for _ in range(2):
        with MissionStore.open(tmp_path) as s:
            [old] = s.samples("old")
            assert (old.sample_id, old.status, old.confirmed_by) == ("s0", "ok", "unconfirmed")
    with MissionStore.open(tmp_path) as s:
        s.put_task("new", 1.0, 2.0)
        s.mark_active("new")
        s.begin_sample("new", lat=1.0, lon=2.0, x=0.0, y=0.0, cov=COV, confirmed_by="ack")
        assert [r.confirmed_by for r in s.samples()] == ["unconfirmed", "ack"]
    db = sqlite3.connect(tmp_path / DB_NAME)
    assert db.execute("PRAGMA user_version").fetchone()[0] == len(store_module._MIGRATIONS)


@pytest.mark.parametrize(
    "kw,msg",
    [
        ({"confirmed_by": ""}, "confirmed_by must be a non-empty string"),
        ({"cov": [[math.nan, 0.0], [0.0, 1.0]]}, "cov must be finite"),
        ({"cov": 3.0}, "cov must be a matrix"),
        ({"x": math.inf}, "x must be a finite"),
        ({"depth_m": math.nan}, "depth_m must be a finite"),
    ],
)
def test_bad_sample_position_is_refused_and_records_nothing(store, kw, msg):
    store.put_task("a", 10.0, 20.0)
    store.mark_active("a")
    args = {"lat": 10.0, "lon": 20.0, "x": 3.0, "y": 4.0, "cov": COV} | kw
    with pytest.raises(StoreError, match=msg):
        store.begin_sample("a", **args)
    assert store.samples() == []


def test_failed_pump_keeps_task_active_for_retry(store):
    store.put_task("a", 10.0, 20.0)
    store.mark_active("a")
    s1 = store.begin_sample("a", lat=10.0, lon=20.0, x=0.0, y=0.0, cov=COV)
    store.finish_sample(s1, False, "relay command refused")
    assert store.get_task("a").status == TaskStatus.ACTIVE
    s2 = store.begin_sample("a", lat=10.0, lon=20.0, x=0.0, y=0.0, cov=COV)
    store.finish_sample(s2, True, "ok")
    assert [r.status for r in store.samples("a")] == ["failed", "ok"]
    assert s1 != s2


def test_recover_puts_active_task_at_front_and_interrupts_pumping(tmp_path):
    with MissionStore.open(tmp_path) as s:
        for t in ("a", "b", "c"):
            s.put_task(t, 1.0, 2.0)
        s.put_task("hi", 1.0, 2.0, priority=9)
        s.mark_active("b")
        s.begin_sample("b", lat=1.0, lon=2.0, x=0.0, y=0.0, cov=COV)
    with MissionStore.open(tmp_path) as s:
        assert [t.task_id for t in s.tasks()] == ["b", "hi", "a", "c"]
        b = s.get_task("b")
        assert b.status == TaskStatus.QUEUED and b.note == "resumed after restart"
        assert [r.status for r in s.samples()] == ["interrupted"]
        assert s.mark_active("b").attempts == 2


# --- kill -9 of a writer process ---------------------------------------------------------------
WRITER = textwrap.dedent(
    """
    import sys
    from usvd.mission.store import MissionStore
    s = MissionStore.open(sys.argv[1])
    s.put_task("active-one", 1.0, 2.0, priority=100)
    s.mark_active("active-one")
    s.begin_sample("active-one", lat=1.0, lon=2.0, x=0.0, y=0.0, cov=[[1, 0], [0, 1]])
    print("ACTIVE", flush=True)
    i = 0
    while True:
        s.put_task(f"t{i}", 1.0, 2.0)
        print(f"ACK t{i}", flush=True)  # acknowledged only after the commit returned
        i += 1
    """
)


def test_kill_9_loses_nothing_acknowledged(tmp_path):
    proc = subprocess.Popen(
        [sys.executable, "-c", WRITER, str(tmp_path)],
        stdout=subprocess.PIPE,
        text=True,
    )
    acked: list[str] = []
    try:
        assert proc.stdout.readline().strip() == "ACTIVE"
        while len(acked) < 200:
            acked.append(proc.stdout.readline().split()[1])
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
        proc.stdout.close()
    assert proc.returncode == -signal.SIGKILL
    with MissionStore.open(tmp_path) as s:
        tasks = s.tasks()
        ids = [t.task_id for t in tasks]
        assert len(ids) == len(set(ids))  # no duplicates
        assert set(acked) <= set(ids)  # every acknowledged task is there
        assert ids[0] == "active-one" and tasks[0].status == TaskStatus.QUEUED
        assert all(t.status == TaskStatus.QUEUED for t in tasks)
        assert [r.status for r in s.samples()] == ["interrupted"]
        queued = [t for t in ids if t != "active-one"]
        assert queued == sorted(queued, key=lambda t: int(t[1:]))  # arrival order kept


def test_two_processes_share_the_store(tmp_path):
    with MissionStore.open(tmp_path) as s:
        s.put_task("mine", 1.0, 2.0)
        code = (
            "import sys; from usvd.mission.store import MissionStore; "
            "s = MissionStore.open(sys.argv[1], recover=False); s.put_task('theirs', 3.0, 4.0)"
        )
        subprocess.run([sys.executable, "-c", code, str(tmp_path)], check=True, timeout=30)
        assert [t.task_id for t in s.tasks()] == ["mine", "theirs"]


def test_mark_failed_ends_the_task_and_the_queue_moves_on(store):
    store.put_task("a", 10.0, 20.0)
    store.put_task("b", 10.0, 20.0)
    store.mark_active("a")
    store.mark_failed("a", "no route")
    failed = store.get_task("a")
    assert failed.status == TaskStatus.FAILED and failed.note == "no route"
    assert store.next_task().task_id == "b"
    with pytest.raises(TaskConflict, match="task a is failed"):
        store.mark_failed("a", "again")


# --- the bottle rack --------------------------------------------------------------------------
def sample_into_next_bottle(store: MissionStore, task_id: str, ok: bool = True) -> str:
    store.put_task(task_id, 10.0, 20.0)
    store.mark_active(task_id)
    sid = store.begin_sample(task_id, lat=10.0, lon=20.0, x=0.0, y=0.0, cov=COV)
    store.finish_sample(sid, ok, "pumped")
    if not ok:
        store.mark_failed(task_id, "pump stopped")
    return sid


def test_each_sample_fills_the_racks_next_bottle_until_it_is_full(store):
    rack = store.fit_rack(3)
    assert (rack.bottles, rack.used, rack.left, rack.full) == (3, 0, 3, False)
    sample_into_next_bottle(store, "a")
    sample_into_next_bottle(store, "b", ok=False)  # a failed pump still wetted its bottle
    sample_into_next_bottle(store, "c")
    assert [(r.task_id, r.rack, r.bottle) for r in store.samples()] == [
        ("a", rack.rack, 1), ("b", rack.rack, 2), ("c", rack.rack, 3),
    ]  # fmt: skip
    assert store.rack().full and store.rack().left == 0
    store.put_task("d", 10.0, 20.0)
    store.mark_active("d")
    with pytest.raises(TaskConflict, match=r"the rack is full \(3 of 3 bottles\)"):
        store.begin_sample("d", lat=10.0, lon=20.0, x=0.0, y=0.0, cov=COV)
    assert len(store.samples()) == 3 and store.get_task("d").status == TaskStatus.ACTIVE


def test_a_fresh_rack_starts_at_bottle_one_and_the_records_keep_their_rack(store):
    first = store.fit_rack(2)
    sample_into_next_bottle(store, "a")
    sample_into_next_bottle(store, "b")
    second = store.reset_rack()
    assert (second.rack, second.bottles, second.used) == (first.rack + 1, 2, 0)
    sample_into_next_bottle(store, "c")
    assert [(r.rack, r.bottle) for r in store.samples()] == [
        (first.rack, 1), (first.rack, 2), (second.rack, 1),
    ]  # fmt: skip


def test_without_a_rack_samples_have_no_bottle_and_the_size_follows_the_config(tmp_path):
    with MissionStore.open(tmp_path) as s:
        assert s.fit_rack(0).full is False
        sample_into_next_bottle(s, "a")
        assert (s.samples()[0].rack, s.samples()[0].bottle) == (None, None)
    with MissionStore.open(tmp_path) as s:  # restarted with mission.bottles = 4
        rack = s.fit_rack(4)
        assert (rack.bottles, rack.used) == (4, 0)
        sample_into_next_bottle(s, "b")
    with MissionStore.open(tmp_path) as s:  # the count survives a restart
        assert s.fit_rack(4).used == 1
    with pytest.raises(StoreError, match="whole number"):
        MissionStore.open(tmp_path).fit_rack(-1)


def test_a_store_from_before_racks_is_migrated_and_keeps_its_samples(tmp_path):
    """A file with the schema and first migration of an older usvd (confirmed_by, no racks):
    opened, its records are kept without a bottle, and new ones fill the rack's bottles."""
    db = sqlite3.connect(tmp_path / DB_NAME)
    db.executescript(store_module._SCHEMA)
    db.execute(store_module._MIGRATIONS[0])
    db.execute("PRAGMA user_version = 1")
    db.execute(
        "INSERT INTO tasks (task_id, lat, lon, seq, status, created, updated)"
        " VALUES ('old', 1.0, 2.0, 1, 'done', 0, 0)"
    )
    db.execute(
        "INSERT INTO samples (sample_id, task_id, lat, lon, x, y, cov, started, ended, status,"
        " pump_result, confirmed_by) VALUES ('s0', 'old', 1.0, 2.0, 0, 0, '[[1,0],[0,1]]', 5,"
        " 35, 'ok', 'x', 'ack')"
    )
    db.commit()
    db.close()
    with MissionStore.open(tmp_path) as s:
        [old] = s.samples()
        assert (old.sample_id, old.confirmed_by, old.rack, old.bottle) == ("s0", "ack", None, None)
        assert s.fit_rack(3).used == 0
        sample_into_next_bottle(s, "new")
        assert [r.bottle for r in s.samples()] == [None, 1]
    db = sqlite3.connect(tmp_path / DB_NAME)
    assert db.execute("PRAGMA user_version").fetchone()[0] == len(store_module._MIGRATIONS)


def test_a_campaign_is_put_whole_or_not_at_all_and_again_changes_nothing(tmp_path):
    from usvd.mission.store import CampaignRecord

    with MissionStore.open(tmp_path) as s:
        s.put_task("old", 1.0, 2.0)
        s.mark_active("old")
        camp = CampaignRecord("lake", 2.5, True, False, 3)
        tasks = [dict(task_id=t, lat=1.0, lon=2.0 + k) for k, t in enumerate(("a", "b", "old"))]
        with pytest.raises(StoreError, match="task old is active"):
            s.put_tasks(tasks, camp)  # "old" changes under an active task: none of them
        assert [t.task_id for t in s.tasks()] == ["old"] and s.campaigns() == []
        tasks[2] = dict(task_id="c", lat=1.0, lon=4.0)
        assert {r.value for r in s.put_tasks(tasks, camp, order=["c", "a", "b"])} == {"added"}
        assert [t.task_id for t in s.tasks()] == ["old", "c", "a", "b"]  # active, then the order
        assert s.get_task("a").cruise_speed_m_s == 2.5 and s.get_task("a").campaign == "lake"
        s.mark_failed("old", "x")
        s.mark_active("c")
        finish = s.begin_sample("c", lat=1.0, lon=4.0, x=0.0, y=0.0, cov=[[1, 0], [0, 1]])
        s.finish_sample(finish, True, "ok")
        before = s.tasks()
        assert {r.value for r in s.put_tasks(tasks, camp, order=["c", "a", "b"])} == {"unchanged"}
        assert s.tasks() == before  # done stays done, nothing moved
        s.set_order(["b", "a"])
        assert [t.task_id for t in s.tasks("queued")] == ["b", "a"]


class ShiftedClock:
    """A Pi's clocks: a wall clock the test sets and jumps, a monotonic clock and the mission
    clock (the autopilot's) that only go forward; the kernel says the wall clock is unsynced."""

    def __init__(self, wall: float) -> None:
        self.wall, self.mono = wall, 1000.0

    def advance(self, s: float) -> None:
        self.wall += s
        self.mono += s

    def timebase(self):
        from usvd.timebase import TimeBase

        return TimeBase(
            mission=lambda: self.mono - 900.0,
            wall=lambda: self.wall,
            mono=lambda: self.mono,
            synced=lambda: False,
        )


@pytest.mark.parametrize("jump_s", [-2 * 365 * 86400.0, 86400.0])
def test_a_wall_clock_jump_mid_mission_leaves_samples_in_order_and_durations_right(
    tmp_path, jump_s
):
    """Two samples, the second pumping across a -2 year or +1 day jump of the system clock:
    listed in the order taken, each lasting what it pumped (30 s), every UTC flagged as the
    unsynced system clock; the jump itself is seen against the monotonic clock."""
    clock = ShiftedClock(wall=1_800_000_000.0)
    tb = clock.timebase()
    with MissionStore.open(tmp_path, clock=tb.now) as s:
        for task_id in ("a", "b"):
            s.put_task(task_id, 1.0, 2.0)
        durations = []
        for task_id in ("a", "b"):
            s.mark_active(task_id)
            sid = s.begin_sample(task_id, lat=1.0, lon=2.0, x=0.0, y=0.0, cov=COV)
            clock.advance(10.0)
            if task_id == "b":
                assert tb.check_jump() is None
                clock.wall += jump_s  # NTP or the GPS sets the clock mid-pump
                assert tb.check_jump() == pytest.approx(jump_s)
            clock.advance(20.0)
            durations.append(s.finish_sample(sid, True, "pumped").duration_s)
            clock.advance(60.0)
        records = s.samples()
        assert [r.task_id for r in records] == ["a", "b"]
        assert durations == [30.0, 30.0] and [r.duration_s for r in records] == [30.0, 30.0]
        assert {(r.started_source, r.ended_source) for r in records} == {
            ("system_unsynced", "system_unsynced")
        }
        assert records[1].started_mission - records[0].started_mission == 90.0
        assert records[1].ended - records[1].started == pytest.approx(30.0 + jump_s)
        [a, b] = s.tasks()
        assert (a.created_source, b.updated_source) == ("system_unsynced", "system_unsynced")
        assert b.updated_mission - a.created_mission == 120.0  # b ended 2 min after a came


def test_utc_comes_from_the_autopilots_gps_once_it_gave_one(tmp_path):
    """SYSTEM_TIME's UNIX time (ArduPilot's, from its GPS) is carried on by the monotonic
    clock: the wall clock's jumps do not move it."""
    clock = ShiftedClock(wall=1_000_000_000.0)  # 2001: a Pi that booted without a clock
    tb = clock.timebase()
    assert tb.now().utc_source == "system_unsynced"
    tb.gps_time(1_800_000_000.0)
    clock.advance(5.0)
    clock.wall += 3600.0
    t = tb.now()
    assert (t.utc, t.utc_source, t.mission_s) == (1_800_000_005.0, "gps", 105.0)


def test_a_sample_keeps_the_water_of_its_pump_time_and_older_records_have_none(tmp_path):
    """A store from before water statistics (every earlier migration): its records read with
    no water; a new sample keeps its statistics; a NaN or an unknown sample changes nothing."""
    old_store(tmp_path, migrations=len(store_module._MIGRATIONS) - 1)
    stats = {"temperature": {"mean": 17.2, "min": 17.0, "max": 17.5, "n": 30, "unit": "degC"}}
    with MissionStore.open(tmp_path) as s:
        assert s.samples()[0].water == {}
        sid = sample_into_next_bottle(s, "new")
        s.set_sample_water(sid, stats)
        bad = {"ph": {"mean": math.nan, "min": 7.0, "max": 7.1, "n": 2, "unit": "pH"}}
        with pytest.raises(StoreError, match="water.ph.mean"):
            s.set_sample_water(sid, bad)
        with pytest.raises(StoreError, match="no sample"):
            s.set_sample_water("nope", stats)
    with MissionStore.open(tmp_path) as s:
        assert [r.water for r in s.samples()] == [{}, stats]
