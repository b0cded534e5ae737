"""The durable task queue and sample records: SQLite (WAL) under the state directory.

Every call is one committed transaction (`synchronous=FULL`): when a call returns, its change
survives `kill -9` and power loss, so a task is acknowledged to shore only after `put_task`
returned. Several processes may open the same file (SQLite's locking; `busy_timeout`).

Crash recovery (`recover()`, run by `open`): a task left `active` goes back to the front of
the queue; a sample left `pumping` is marked `interrupted` (the task will be sampled again,
and the interrupted record stays as evidence). `finish_sample` writes the record and marks
its task done in one transaction, so a sample is never taken twice for one task.

Times (`usvd.timebase`): each of `created`, `updated`, `started`, `ended` is UTC seconds with
`<name>_source` (gps, system, system_unsynced; 'unknown' for records from before it) and
`<name>_mission`, the mission clock then. Records are listed in insertion order (rowid; tasks
in queue order), never by a time, and a sample's duration is its mission-clock time: a Pi's
clock that is set or jumps mid-mission reorders and stretches nothing.

Calls block for a few milliseconds (an fsync): from asyncio, run them in an executor.
"""

from __future__ import annotations

import json
import math
import sqlite3
import threading
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from typing import Any

from usvd import sqlitefile
from usvd.messages import INT64, CommandRejected
from usvd.storage import is_disk_full
from usvd.timebase import DEFAULT, Stamp

DB_NAME = "usvd.sqlite3"

_SCHEMA = """
CREATE TABLE IF NOT EXISTS tasks (
    task_id  TEXT PRIMARY KEY,
    lat      REAL NOT NULL,
    lon      REAL NOT NULL,
    depth_m  REAL,
    hold_s   REAL,
    pump_s   REAL,
    priority INTEGER NOT NULL DEFAULT 0,
    seq      INTEGER NOT NULL,
    front    INTEGER NOT NULL DEFAULT 0,
    status   TEXT NOT NULL CHECK (status IN ('queued','active','done','cancelled','failed')),
    created  REAL NOT NULL,
    updated  REAL NOT NULL,
    attempts INTEGER NOT NULL DEFAULT 0,
    note     TEXT NOT NULL DEFAULT ''
);
CREATE INDEX IF NOT EXISTS tasks_queue ON tasks (status, front DESC, priority DESC, seq);
CREATE TABLE IF NOT EXISTS samples (
    sample_id   TEXT PRIMARY KEY,
    task_id     TEXT NOT NULL REFERENCES tasks (task_id),
    lat         REAL NOT NULL,
    lon         REAL NOT NULL,
    x           REAL NOT NULL,
    y           REAL NOT NULL,
    cov         TEXT NOT NULL,
    depth_m     REAL,
    started     REAL NOT NULL,
    ended       REAL,
    status      TEXT NOT NULL CHECK (status IN ('pumping','ok','failed','interrupted')),
    pump_result TEXT NOT NULL DEFAULT ''
);
CREATE UNIQUE INDEX IF NOT EXISTS one_ok_sample_per_task ON samples (task_id)
    WHERE status = 'ok';
"""

# Changes to the schema above, in order; PRAGMA user_version counts those a file has had, so
# `open` brings a store written by an older usvd up to date (and a new one through all of them).
_MIGRATIONS = (
    # how the pump was confirmed on (usvd.pump); records from before it say 'unconfirmed'
    "ALTER TABLE samples ADD COLUMN confirmed_by TEXT NOT NULL DEFAULT 'unconfirmed'",
    # the visiting order (usvd.campaign.ordering); arrival order (seq) until one is computed
    "ALTER TABLE tasks ADD COLUMN ord INTEGER NOT NULL DEFAULT 0",
    "UPDATE tasks SET ord = seq",
    # the campaign a task came with ('' for a single `sample add`), and the campaigns loaded
    "ALTER TABLE tasks ADD COLUMN campaign TEXT NOT NULL DEFAULT ''",
    "CREATE TABLE campaigns (name TEXT PRIMARY KEY, cruise_speed_m_s REAL,"
    " return_home INTEGER NOT NULL, keep_order INTEGER NOT NULL, stations INTEGER NOT NULL,"
    " loaded REAL NOT NULL)",
    # the mission clock and the UTC's source beside each time (usvd.timebase); records from
    # before them have no mission time and a UTC from an unknown system clock
    *(
        f"ALTER TABLE {table} ADD COLUMN {col}_{kind}"
        + (" REAL" if kind == "mission" else " TEXT NOT NULL DEFAULT 'unknown'")
        for table, cols in (("tasks", ("created", "updated")), ("samples", ("started", "ended")))
        for col in cols
        for kind in ("mission", "source")
    ),
    # the sample-bottle rack (mission.bottles): one row per rack put on the boat; a sample
    # records the rack and the bottle it filled (NULL: no rack, or before racks were kept)
    "CREATE TABLE racks (rack INTEGER PRIMARY KEY, bottles INTEGER NOT NULL"
    " CHECK (bottles >= 0), installed REAL NOT NULL)",
    "ALTER TABLE samples ADD COLUMN rack INTEGER REFERENCES racks (rack)",
    "ALTER TABLE samples ADD COLUMN bottle INTEGER",
    # a fleet station's assignment epoch (usvd.fleet; NULL: not a fleet station)
    "ALTER TABLE tasks ADD COLUMN epoch INTEGER",
    # the water over the pump time (usvd.services.water): {quantity: {mean, min, max, n, unit}}
    "ALTER TABLE samples ADD COLUMN water TEXT NOT NULL DEFAULT '{}'",
    # where the water came from: the mean of the estimate over the pump time with its
    # covariance ('pump_mean'), or, for records from before it and unfinished ones, the
    # estimate when the pump started ('pump_start'); and the farthest the estimate strayed
    # from the station while pumping (NULL: not kept)
    "ALTER TABLE samples ADD COLUMN position_of TEXT NOT NULL DEFAULT 'pump_start'",
    "ALTER TABLE samples ADD COLUMN stray_m REAL",
)

# queue order: the active task, a task put back at the front, then by priority, then the
# visiting order (`set_order`), then arrival
_QUEUE_ORDER = "status='active' DESC, front DESC, priority DESC, ord, seq"
TASK_FIELDS = ("lat", "lon", "depth_m", "hold_s", "pump_s", "priority")
# a task with its campaign's cruise speed
_TASKS = (
    "SELECT tasks.*, campaigns.cruise_speed_m_s FROM tasks"
    " LEFT JOIN campaigns ON campaigns.name = tasks.campaign"
)


class TaskStatus(str, Enum):
    QUEUED = "queued"
    ACTIVE = "active"
    DONE = "done"
    CANCELLED = "cancelled"
    FAILED = "failed"


class PutResult(str, Enum):
    ADDED = "added"  # new task queued
    UPDATED = "updated"  # a queued task's fields changed (keeps its place)
    UNCHANGED = "unchanged"  # same fields again (a retransmitted put)
    REQUEUED = "requeued"  # a cancelled / failed task queued again at the back


class StoreError(CommandRejected):
    """A store request that cannot be done; the message says why (nothing changed). A
    CommandRejected, so a bus handler may let it through to the sender as the reason."""


class UnknownTask(StoreError):
    """No task with that id."""


class TaskConflict(StoreError):
    """The task's status does not allow the request (e.g. updating an active task)."""


@dataclass(frozen=True)
class SampleTask:
    """A sampling point to visit."""

    task_id: str
    lat: float
    lon: float
    depth_m: float | None
    hold_s: float | None
    pump_s: float | None
    priority: int
    seq: int
    status: TaskStatus
    created: float
    updated: float
    attempts: int
    note: str
    ord: int = 0  # place in the visiting order (within its priority)
    front: bool = False  # put back at the queue front (requeued, resumed after a restart)
    cruise_speed_m_s: float | None = None  # its campaign's (DO_CHANGE_SPEED), None: the default
    campaign: str = ""  # the campaign it came with, '' for a single point
    created_mission: float | None = None
    created_source: str = "unknown"
    updated_mission: float | None = None
    updated_source: str = "unknown"
    epoch: int | None = None  # a fleet station's assignment epoch (usvd.mission.lease)


@dataclass(frozen=True)
class CampaignRecord:
    """A campaign loaded as a whole (`put_tasks`): what its file said about all its stations."""

    name: str
    cruise_speed_m_s: float | None
    return_home: bool
    keep_order: bool
    stations: int
    loaded: float = 0.0


@dataclass(frozen=True)
class PumpedPosition:
    """Where a sample's water came from: the mean of the estimate over the pump time, the
    mean of its covariances (the estimate's error is slow, so the mean's is not smaller), and
    the farthest the boat was from the station while pumping, metres."""

    lat: float
    lon: float
    x: float
    y: float
    cov: list[list[float]]
    stray_m: float


@dataclass(frozen=True)
class SampleRecord:
    """A sample taken (or begun): where the water came from (`position_of`), and what
    happened."""

    sample_id: str
    task_id: str
    lat: float
    lon: float
    x: float
    y: float
    cov: list[list[float]]
    depth_m: float | None
    started: float
    ended: float | None
    status: str  # pumping | ok | failed | interrupted
    pump_result: str
    # how the pump was known to run: "ack" (COMMAND_ACK), "ack+relay_status" (and RELAY_STATUS
    # showed the relay on); "unconfirmed" for records made before usvd confirmed it
    confirmed_by: str = "unconfirmed"
    started_mission: float | None = None  # the mission clock (usvd.timebase)
    started_source: str = "unknown"  # where `started` (UTC) came from: gps, system, ...
    ended_mission: float | None = None
    ended_source: str = "unknown"

    rack: int | None = None  # the rack on the boat (None: no rack, `mission.bottles = 0`)
    bottle: int | None = None  # its bottle this sample filled, 1..bottles
    # per quantity over the pump time: {"temperature": {"mean", "min", "max", "n", "unit"}}
    water: dict[str, dict[str, Any]] = field(default_factory=dict)
    # lat/lon/x/y/cov: "pump_mean", the mean of the estimate over the pump time (cov: the mean
    # of its covariances), or "pump_start", the estimate when the pump started
    position_of: str = "pump_start"
    stray_m: float | None = None  # the farthest from the station while pumping (5 s means)

    @property
    def duration_s(self) -> float | None:
        """How long it pumped, on the mission clock (the UTC difference for old records)."""
        if self.ended is None:
            return None
        if self.started_mission is not None and self.ended_mission is not None:
            return self.ended_mission - self.started_mission
        return self.ended - self.started


@dataclass(frozen=True)
class Rack:
    """The sample-bottle rack on the boat: `bottles` in all (0: none), `used` so far."""

    rack: int
    bottles: int
    used: int
    installed: float

    @property
    def left(self) -> int:
        return max(0, self.bottles - self.used)

    @property
    def full(self) -> bool:
        return self.bottles > 0 and self.used >= self.bottles


def _finite(name: str, v: float | None, lo: float = -math.inf, hi: float = math.inf) -> None:
    if v is None:
        return
    if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
        raise StoreError(f"{name} must be a finite number, got {v!r}")
    if not lo <= v <= hi:
        raise StoreError(f"{name} {v} out of range [{lo}, {hi}]")


class MissionStore:
    """Tasks and samples in one SQLite file; safe across threads and processes."""

    def __init__(self, path: str | Path, clock: Callable[[], Stamp] = DEFAULT.now) -> None:
        self.path = Path(path)
        self._clock = clock
        self._lock = threading.Lock()
        self._db = sqlitefile.connect(self.path)
        self.recovery_pending = False  # crash recovery could not be written yet (a full disk)
        if self._read("PRAGMA user_version")[0][0] >= len(_MIGRATIONS):
            return  # up to date: nothing written (a store on a full disk still opens)
        with self._tx() as db:
            for stmt in filter(str.strip, _SCHEMA.split(";")):
                db.execute(stmt)
            version = db.execute("PRAGMA user_version").fetchone()[0]
            for stmt in _MIGRATIONS[version:]:
                db.execute(stmt)
            db.execute(f"PRAGMA user_version = {max(version, len(_MIGRATIONS))}")

    @classmethod
    def open(
        cls, state_dir: str | Path, recover: bool = True, clock: Callable[[], Stamp] = DEFAULT.now
    ) -> MissionStore:
        """Open (creating) `state_dir/usvd.sqlite3`; with `recover`, run crash recovery. On a
        full disk the recovery is left `recovery_pending` (the file as it was: nothing lost)
        for `recover()` to do once there is room, instead of failing the start."""
        state_dir = Path(state_dir)
        state_dir.mkdir(parents=True, exist_ok=True)
        store = cls(state_dir / DB_NAME, clock)
        if recover:
            try:
                store.recover()
            except sqlite3.OperationalError as exc:
                if not is_disk_full(exc):
                    raise
                store.recovery_pending = True
        return store

    def close(self) -> None:
        with self._lock:
            self._db.close()

    def __enter__(self) -> MissionStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _tx(self):
        """One write transaction (BEGIN IMMEDIATE: take the write lock before reading)."""
        return sqlitefile.write(self._lock, self._db)

    def _read(self, sql: str, args: tuple = ()) -> list[sqlite3.Row]:
        with self._lock:
            return self._db.execute(sql, args).fetchall()

    def _now(self) -> tuple[float, float | None, str]:
        """(UTC, mission clock, UTC's source): `<name>=?, <name>_mission=?, <name>_source=?`."""
        t = self._clock()
        return t.utc, t.mission_s, t.utc_source

    # --- tasks ---------------------------------------------------------------------------------
    def put_task(
        self,
        task_id: str,
        lat: float,
        lon: float,
        *,
        depth_m: float | None = None,
        hold_s: float | None = None,
        pump_s: float | None = None,
        priority: int = 0,
        campaign: str = "",
        epoch: int | None = None,
    ) -> PutResult:
        """Add a task, or update a queued one with the same id; committed when it returns.

        An active task cannot be changed (cancel it first); a done task cannot be re-put; a
        cancelled / failed one is queued again at the back. `epoch` (with its `campaign`): a
        fleet station at that assignment epoch; a queued or cancelled one takes the new epoch.
        """
        task = dict(depth_m=depth_m, hold_s=hold_s, pump_s=pump_s, priority=priority)
        with self._tx() as db:
            if epoch is None:
                return self._put(db, task_id, lat, lon, **task)
            row = db.execute("SELECT status, epoch FROM tasks WHERE task_id=?", (task_id,))
            before = row.fetchone()
            result = self._put(db, task_id, lat, lon, campaign=campaign, **task)
            moved = before is not None and before["epoch"] != epoch
            db.execute(
                "UPDATE tasks SET epoch=?, campaign=? WHERE task_id=? AND status='queued'",
                (epoch, campaign, task_id),
            )
            if moved and result == PutResult.UNCHANGED and before["status"] == "queued":
                return PutResult.UPDATED
            return result

    def fleet_queued(self) -> dict[str, int]:
        """The queued fleet stations: task id -> assignment epoch."""
        rows = self._read("SELECT task_id, epoch FROM tasks WHERE status='queued' AND epoch"
                          " IS NOT NULL")  # fmt: skip
        return {r[0]: int(r[1]) for r in rows}

    def fleet_tasks(self) -> list[SampleTask]:
        """Every fleet station this boat holds or held, in queue order."""
        return [t for t in self.tasks() if t.epoch is not None]

    def put_tasks(
        self, tasks: list[dict[str, Any]], campaign: CampaignRecord, order: list[str] | None = None
    ) -> list[PutResult]:
        """A campaign's tasks (dicts of `put_task`'s arguments), all in one transaction or none:
        a StoreError for one (its message names the task) leaves the store as it was. Putting
        the same tasks again changes nothing, whatever their status (done, cancelled and failed
        ones with the same fields stay as they are). `order`: the queued task ids in visiting
        order (`set_order`), committed with them."""
        with self._tx() as db:
            results = [self._put(db, campaign=campaign.name, again=True, **t) for t in tasks]
            db.execute(
                "INSERT OR REPLACE INTO campaigns (name, cruise_speed_m_s, return_home,"
                " keep_order, stations, loaded) VALUES (?,?,?,?,?,?)",
                (
                    campaign.name,
                    campaign.cruise_speed_m_s,
                    int(campaign.return_home),
                    int(campaign.keep_order),
                    campaign.stations,
                    self._clock().utc,
                ),
            )
            if order is not None:
                self._set_order(db, order)
            return results

    def _put(
        self,
        db: sqlite3.Connection,
        task_id: str,
        lat: float,
        lon: float,
        *,
        depth_m: float | None = None,
        hold_s: float | None = None,
        pump_s: float | None = None,
        priority: int = 0,
        campaign: str = "",
        again: bool = False,
    ) -> PutResult:
        """`put_task` inside a transaction; `again`: a finished task with the same fields is
        left as it is (a campaign loaded again) instead of requeued or refused."""
        if not isinstance(task_id, str) or not task_id:
            raise StoreError("task_id must be a non-empty string")
        _finite("lat", lat, -90, 90)
        _finite("lon", lon, -180, 180)
        _finite("depth_m", depth_m, 0)
        _finite("hold_s", hold_s, 0)
        _finite("pump_s", pump_s, 0)
        if not isinstance(priority, int) or isinstance(priority, bool):
            raise StoreError(f"priority must be an integer, got {priority!r}")
        if not INT64[0] <= priority <= INT64[1]:
            raise StoreError(f"priority {priority} out of the 64-bit integer range")
        fields = (lat, lon, depth_m, hold_s, pump_s, priority)
        now = self._now()
        row = db.execute("SELECT * FROM tasks WHERE task_id = ?", (task_id,)).fetchone()
        if row is None:
            db.execute(
                "INSERT INTO tasks (task_id, lat, lon, depth_m, hold_s, pump_s, priority,"
                " seq, ord, campaign, status, created, created_mission, created_source,"
                " updated, updated_mission, updated_source) VALUES (?,?,?,?,?,?,?,"
                " (SELECT COALESCE(MAX(seq), 0) + 1 FROM tasks),"
                " (SELECT COALESCE(MAX(ord), 0) + 1 FROM tasks), ?, 'queued', ?,?,?, ?,?,?)",
                (task_id, *fields, campaign, *now, *now),
            )
            return PutResult.ADDED
        status = TaskStatus(row["status"])
        same = tuple(row[k] for k in TASK_FIELDS) == fields
        if same and (again or status in (TaskStatus.ACTIVE, TaskStatus.QUEUED)):
            return PutResult.UNCHANGED
        if status == TaskStatus.ACTIVE:
            raise TaskConflict(f"task {task_id} is active: cancel it before changing it")
        if status == TaskStatus.DONE:
            raise TaskConflict(f"task {task_id} is already done: use a new task id")
        if status == TaskStatus.QUEUED:
            db.execute(
                "UPDATE tasks SET lat=?, lon=?, depth_m=?, hold_s=?, pump_s=?, priority=?,"
                " updated=?, updated_mission=?, updated_source=? WHERE task_id=?",
                (*fields, *now, task_id),
            )
            return PutResult.UPDATED
        db.execute(
            "UPDATE tasks SET lat=?, lon=?, depth_m=?, hold_s=?, pump_s=?, priority=?,"
            " updated=?, updated_mission=?, updated_source=?, status='queued', front=0, note='',"
            " seq=(SELECT MAX(seq) + 1 FROM tasks), ord=(SELECT MAX(ord) + 1 FROM tasks)"
            " WHERE task_id=?",
            (*fields, *now, task_id),
        )
        return PutResult.REQUEUED

    def set_order(self, task_ids: list[str]) -> None:
        """The visiting order: `task_ids` (queued ones; others are ignored) in this order, within
        their priority. Queued tasks not named keep their places after them."""
        with self._tx() as db:
            self._set_order(db, task_ids)

    def _set_order(self, db: sqlite3.Connection, task_ids: list[str]) -> None:
        named = set(task_ids)
        rest = [
            r[0]
            for r in db.execute(
                f"SELECT task_id FROM tasks WHERE status='queued' ORDER BY {_QUEUE_ORDER}"
            )
            if r[0] not in named
        ]
        db.executemany(
            "UPDATE tasks SET ord=? WHERE task_id=?",
            [(i, t) for i, t in enumerate([*task_ids, *rest], start=1)],
        )

    def campaigns(self) -> list[CampaignRecord]:
        """The campaigns loaded, oldest first."""
        rows = self._read("SELECT * FROM campaigns ORDER BY loaded, name")
        return [
            CampaignRecord(
                **{
                    **dict(r),
                    "return_home": bool(r["return_home"]),
                    "keep_order": bool(r["keep_order"]),
                }
            )
            for r in rows
        ]

    def cancel_task(self, task_id: str, reason: str = "cancelled") -> TaskStatus:
        """Cancel a queued or active task; returns the status it had (cancelling a cancelled
        task again is a no-op). Unknown ids raise UnknownTask; done / failed raise TaskConflict.
        """
        with self._tx() as db:
            status = _status(db, task_id)
            if status in (TaskStatus.DONE, TaskStatus.FAILED):
                raise TaskConflict(f"task {task_id} is {status.value}: nothing to cancel")
            if status != TaskStatus.CANCELLED:
                db.execute(
                    "UPDATE tasks SET status='cancelled', front=0, note=?,"
                    " updated=?, updated_mission=?, updated_source=? WHERE task_id=?",
                    (reason, *self._now(), task_id),
                )
                self._interrupt_pumping(db, task_id, f"task cancelled: {reason}")
            return status

    def next_task(self) -> SampleTask | None:
        """The active task if there is one, else the head of the queue (not marked)."""
        rows = self._read(
            f"{_TASKS} WHERE status IN ('active','queued') ORDER BY {_QUEUE_ORDER} LIMIT 1"
        )
        return _task(rows[0]) if rows else None

    def mark_active(self, task_id: str) -> SampleTask:
        """Make a queued task the active one (at most one task is active)."""
        with self._tx() as db:
            status = _status(db, task_id)
            if status == TaskStatus.ACTIVE:
                return self._get(db, task_id)
            if status != TaskStatus.QUEUED:
                raise TaskConflict(f"task {task_id} is {status.value}, not queued")
            other = db.execute("SELECT task_id FROM tasks WHERE status='active'").fetchone()
            if other is not None:
                raise TaskConflict(f"task {other['task_id']} is already active")
            db.execute(
                "UPDATE tasks SET status='active', front=0, attempts=attempts+1,"
                " updated=?, updated_mission=?, updated_source=? WHERE task_id=?",
                (*self._now(), task_id),
            )
            return self._get(db, task_id)

    def mark_failed(self, task_id: str, reason: str) -> None:
        """An active or queued task that cannot be done (e.g. unreachable)."""
        self._finish_task(task_id, TaskStatus.FAILED, reason)

    def requeue(self, task_id: str, reason: str) -> None:
        """Put the active task back at the queue front (e.g. abort of the current leg)."""
        with self._tx() as db:
            _require_active(db, task_id)
            db.execute(
                "UPDATE tasks SET status='queued', front=1, note=?, updated=?, updated_mission=?,"
                " updated_source=? WHERE task_id=?",
                (reason, *self._now(), task_id),
            )
            self._interrupt_pumping(db, task_id, f"requeued: {reason}")

    def _finish_task(self, task_id: str, status: TaskStatus, note: str) -> None:
        with self._tx() as db:
            current = _status(db, task_id)
            if current not in (TaskStatus.ACTIVE, TaskStatus.QUEUED):
                raise TaskConflict(f"task {task_id} is {current.value}")
            db.execute(
                "UPDATE tasks SET status=?, front=0, note=?, updated=?, updated_mission=?,"
                " updated_source=? WHERE task_id=?",
                (status.value, note, *self._now(), task_id),
            )
            self._interrupt_pumping(db, task_id, note)

    def get_task(self, task_id: str) -> SampleTask:
        with self._lock:
            return self._get(self._db, task_id)

    def _get(self, db: sqlite3.Connection, task_id: str) -> SampleTask:
        row = db.execute(f"{_TASKS} WHERE task_id=?", (task_id,)).fetchone()
        if row is None:
            raise UnknownTask(f"no task {task_id}")
        return _task(row)

    def tasks(self, *statuses: TaskStatus | str) -> list[SampleTask]:
        """Tasks (all, or those with the given statuses) in queue order."""
        sql = _TASKS
        args: tuple = ()
        if statuses:
            sql += f" WHERE status IN ({','.join('?' * len(statuses))})"
            args = tuple(TaskStatus(s).value for s in statuses)
        sql += f" ORDER BY {_QUEUE_ORDER}"
        return [_task(r) for r in self._read(sql, args)]

    def queue_length(self) -> int:
        """Tasks still to do (queued + active)."""
        rows = self._read("SELECT COUNT(*) FROM tasks WHERE status IN ('queued','active')")
        return int(rows[0][0])

    def recover(self) -> list[str]:
        """After a crash: active tasks go to the queue front, pumping samples become
        interrupted. Returns the ids of the tasks put back."""
        now = self._now()
        with self._tx() as db:
            ids = [r[0] for r in db.execute("SELECT task_id FROM tasks WHERE status='active'")]
            db.execute(
                "UPDATE tasks SET status='queued', front=1, note='resumed after restart',"
                " updated=?, updated_mission=?, updated_source=? WHERE status='active'",
                now,
            )
            # the mission clock may have restarted with the autopilot: no end time on it
            db.execute(
                "UPDATE samples SET status='interrupted', ended=?, ended_source=?,"
                " pump_result='interrupted by daemon restart' WHERE status='pumping'",
                (now[0], now[2]),
            )
        self.recovery_pending = False
        return ids

    # --- samples -------------------------------------------------------------------------------
    def begin_sample(
        self,
        task_id: str,
        *,
        lat: float,
        lon: float,
        x: float,
        y: float,
        cov: Any,
        depth_m: float | None = None,
        confirmed_by: str = "unconfirmed",
    ) -> str:
        """Record that pumping started for the active task, where the boat is (position and its
        covariance) and how the pump was confirmed on; with a rack, the sample takes its next
        bottle (a pump that started has wetted it, whatever happens next). Returns the new
        unique sample id. TaskConflict when the rack is full (nothing changed)."""
        for name, v in (("lat", lat), ("lon", lon), ("x", x), ("y", y), ("depth_m", depth_m)):
            _finite(name, v)
        if not isinstance(confirmed_by, str) or not confirmed_by:
            raise StoreError(f"confirmed_by must be a non-empty string, got {confirmed_by!r}")
        cov_list = _cov_list(cov)
        sample_id = str(uuid.uuid4())
        with self._tx() as db:
            _require_active(db, task_id)
            rack = _rack(db)
            if rack.full:
                raise TaskConflict(
                    f"the rack is full ({rack.used} of {rack.bottles} bottles): no bottle to fill"
                )
            bottle = rack.used + 1 if rack.bottles else None
            self._interrupt_pumping(db, task_id, "superseded by a new sample attempt")
            db.execute(
                "INSERT INTO samples (sample_id, task_id, lat, lon, x, y, cov, depth_m, started,"
                " started_mission, started_source, confirmed_by, rack, bottle, status)"
                " VALUES (?,?,?,?,?,?,?,?, ?,?,?, ?,?,?, 'pumping')",
                (
                    sample_id,
                    task_id,
                    lat,
                    lon,
                    x,
                    y,
                    json.dumps(cov_list),
                    depth_m,
                    *self._now(),
                    confirmed_by,
                    rack.rack if bottle else None,
                    bottle,
                ),
            )
        return sample_id

    def finish_sample(
        self,
        sample_id: str,
        ok: bool,
        pump_result: str,
        where: PumpedPosition | None = None,
    ) -> SampleRecord:
        """Close a pumping sample. ok=True also marks its task done (same transaction);
        ok=False leaves the task active for the daemon to retry or fail. `where`: the
        position over the pump time, which replaces the one at its start."""
        if where is not None:
            for name in ("lat", "lon", "x", "y", "stray_m"):
                _finite(name, getattr(where, name))
            _cov_list(where.cov)
        with self._tx() as db:
            row = db.execute(
                "SELECT task_id, status FROM samples WHERE sample_id=?", (sample_id,)
            ).fetchone()
            if row is None:
                raise StoreError(f"no sample {sample_id}")
            if row["status"] != "pumping":
                raise TaskConflict(f"sample {sample_id} is {row['status']}, not pumping")
            now = self._now()
            db.execute(
                "UPDATE samples SET status=?, ended=?, ended_mission=?, ended_source=?,"
                " pump_result=? WHERE sample_id=?",
                ("ok" if ok else "failed", *now, pump_result, sample_id),
            )
            if where is not None:
                db.execute(
                    "UPDATE samples SET lat=?, lon=?, x=?, y=?, cov=?, stray_m=?,"
                    " position_of='pump_mean' WHERE sample_id=?",
                    (where.lat, where.lon, where.x, where.y, json.dumps(_cov_list(where.cov)),
                     where.stray_m, sample_id),
                )  # fmt: skip
            if ok:
                db.execute(
                    "UPDATE tasks SET status='done', note=?, updated=?, updated_mission=?,"
                    " updated_source=? WHERE task_id=?",
                    (f"sample {sample_id}", *now, row["task_id"]),
                )
            return _sample(
                db.execute("SELECT * FROM samples WHERE sample_id=?", (sample_id,)).fetchone()
            )

    def samples(self, task_id: str | None = None) -> list[SampleRecord]:
        """Sample records (all, or one task's) in the order they were begun (insertion order:
        a clock set or jumping between two samples reorders nothing)."""
        if task_id is None:
            rows = self._read("SELECT * FROM samples ORDER BY rowid")
        else:
            rows = self._read("SELECT * FROM samples WHERE task_id=? ORDER BY rowid", (task_id,))
        return [_sample(r) for r in rows]

    def set_sample_water(self, sample_id: str, water: dict[str, dict[str, Any]]) -> None:
        """The water statistics of a sample's pump time (`WaterStore.stats`), kept with it."""
        for q, st in water.items():
            for k in ("mean", "min", "max"):
                _finite(f"water.{q}.{k}", st.get(k))
        with self._tx() as db:
            if (
                db.execute("SELECT 1 FROM samples WHERE sample_id=?", (sample_id,)).fetchone()
                is None
            ):
                raise StoreError(f"no sample {sample_id}")
            db.execute(
                "UPDATE samples SET water=? WHERE sample_id=?", (json.dumps(water), sample_id)
            )

    def confirm_sample(self, sample_id: str, confirmed_by: str) -> None:
        """The pump of a pumping sample is known to run now, confirmed by `confirmed_by`."""
        with self._tx() as db:
            db.execute(
                "UPDATE samples SET confirmed_by=? WHERE sample_id=? AND status='pumping'",
                (confirmed_by, sample_id),
            )

    def withdraw_sample(self, sample_id: str, why: str, pump_ran: bool) -> None:
        """A pumping sample whose pump start did not come to a sample: deleted when no pump
        ran (the autopilot refused the relay), else kept as 'failed' saying `why`."""
        with self._tx() as db:
            if not pump_ran:
                db.execute("DELETE FROM samples WHERE sample_id=? AND status='pumping'",
                           (sample_id,))  # fmt: skip
                return
            db.execute(
                "UPDATE samples SET status='failed', ended=?, ended_mission=?, ended_source=?,"
                " pump_result=? WHERE sample_id=? AND status='pumping'",
                (*self._now(), why, sample_id),
            )

    # --- the bottle rack -------------------------------------------------------------------------
    def fit_rack(self, bottles: int) -> Rack:
        """The rack on the boat holds `bottles` (`mission.bottles`; 0 = no rack): the first
        rack is put on, or the current one's size follows the configuration."""
        if not isinstance(bottles, int) or isinstance(bottles, bool) or bottles < 0:
            raise StoreError(f"bottles must be a whole number >= 0, got {bottles!r}")
        with self._tx() as db:
            current = db.execute("SELECT MAX(rack) FROM racks").fetchone()[0]
            if current is None:
                self._put_on_rack(db, bottles)
            else:  # only a change is written: a start on a full disk writes nothing here
                db.execute(
                    "UPDATE racks SET bottles=? WHERE rack=? AND bottles<>?",
                    (bottles, current, bottles),
                )
            return _rack(db)

    def rack(self) -> Rack:
        """The rack on the boat and how many of its bottles are used."""
        with self._lock:
            return _rack(self._db)

    def reset_rack(self) -> Rack:
        """A fresh rack of the same size was put on (`usvd shore bottles reset`): no bottle
        is used. The samples keep the rack and bottle they filled."""
        with self._tx() as db:
            self._put_on_rack(db, _rack(db).bottles)
            return _rack(db)

    def _put_on_rack(self, db: sqlite3.Connection, bottles: int) -> None:
        db.execute(
            "INSERT INTO racks (bottles, installed) VALUES (?, ?)", (bottles, self._now()[0])
        )

    def _interrupt_pumping(self, db: sqlite3.Connection, task_id: str, why: str) -> None:
        db.execute(
            "UPDATE samples SET status='interrupted', ended=?, ended_mission=?, ended_source=?,"
            " pump_result=? WHERE task_id=? AND status='pumping'",
            (*self._now(), why, task_id),
        )


def _status(db: sqlite3.Connection, task_id: str) -> TaskStatus:
    """A task's status (inside a transaction); UnknownTask when there is no such task."""
    row = db.execute("SELECT status FROM tasks WHERE task_id=?", (task_id,)).fetchone()
    if row is None:
        raise UnknownTask(f"no task {task_id}")
    return TaskStatus(row["status"])


def _rack(db: sqlite3.Connection) -> Rack:
    """The newest rack and its used bottles (a rack of 0 before any was fitted)."""
    row = db.execute("SELECT * FROM racks ORDER BY rack DESC LIMIT 1").fetchone()
    if row is None:
        return Rack(0, 0, 0, 0.0)
    used = db.execute(
        "SELECT COUNT(*) FROM samples WHERE rack=? AND bottle IS NOT NULL", (row["rack"],)
    ).fetchone()[0]
    return Rack(row["rack"], row["bottles"], int(used), row["installed"])


def _require_active(db: sqlite3.Connection, task_id: str) -> None:
    status = _status(db, task_id)
    if status != TaskStatus.ACTIVE:
        raise TaskConflict(f"task {task_id} is {status.value}, not active")


def _task(row: sqlite3.Row) -> SampleTask:
    d = dict(row)
    d["front"] = bool(d["front"])
    d["status"] = TaskStatus(d["status"])
    return SampleTask(**d)


def _cov_list(cov: Any) -> list[list[float]]:
    """A covariance as a list of lists of finite floats (StoreError if it is not one)."""
    try:
        cov_list = [[float(c) for c in row] for row in cov]
    except (TypeError, ValueError):
        raise StoreError(f"cov must be a matrix of numbers, got {cov!r}") from None
    if not all(math.isfinite(c) for row in cov_list for c in row):
        raise StoreError("cov must be finite (it is exported as JSON)")
    return cov_list


def _sample(row: sqlite3.Row) -> SampleRecord:
    d = dict(row)
    d["cov"] = json.loads(d["cov"])
    d["water"] = json.loads(d["water"])
    return SampleRecord(**d)
