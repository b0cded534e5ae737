"""The fleet service's durable state: campaigns, stations, assignments with their epoch, and
what the boats were granted (SQLite, WAL, synchronous=FULL: every change is on disk before the
boat hears of it, so a `kill -9` of the service loses nothing it told anyone).

A station's life: `unassigned` -> `assigned` (to one boat, at an epoch: a number the store
hands out once, ever, so an old assignment is never mistaken for a new one) -> `done` or
`failed` (the boat's outcome), or `cancelled`. `granted`: the boat may take it next (its lease
says so, `usvd.mission.lease`); `started`: the boat said it took it. A station granted or
started stays with its boat until the boat tells its outcome or that it did not start it, or
until the boat is lost for `fleet.in_doubt_after_s`: then it is `failed` and `in_doubt` (the
outcome is unknown; it is not reassigned, so it cannot be sampled twice). The boat's word
still wins when it comes back (`done` recorded); an operator may release it for reassignment.
"""

from __future__ import annotations

import json
import sqlite3
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from usvd import sqlitefile

SCHEMA = """
CREATE TABLE IF NOT EXISTS campaigns (
    name     TEXT PRIMARY KEY,
    file     TEXT NOT NULL DEFAULT '',
    status   TEXT NOT NULL CHECK (status IN ('active','done','cancelled')),
    loaded   REAL NOT NULL,
    spec     TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS stations (
    campaign   TEXT NOT NULL REFERENCES campaigns (name),
    station_id TEXT NOT NULL,
    seq        INTEGER NOT NULL,
    lat        REAL NOT NULL,
    lon        REAL NOT NULL,
    hold_s     REAL,
    pump_s     REAL,
    depth_m    REAL,
    status     TEXT NOT NULL
        CHECK (status IN ('unassigned','assigned','done','failed','cancelled')),
    boat       TEXT,
    epoch      INTEGER,
    rank       INTEGER NOT NULL DEFAULT 0,
    granted    INTEGER NOT NULL DEFAULT 0,
    started    INTEGER NOT NULL DEFAULT 0,
    note       TEXT NOT NULL DEFAULT '',
    in_doubt   INTEGER NOT NULL DEFAULT 0,
    PRIMARY KEY (campaign, station_id)
);
CREATE UNIQUE INDEX IF NOT EXISTS one_station_id ON stations (station_id);
CREATE TABLE IF NOT EXISTS events (
    seq      INTEGER PRIMARY KEY AUTOINCREMENT,
    utc      REAL NOT NULL,
    kind     TEXT NOT NULL,
    campaign TEXT,
    station  TEXT,
    boat     TEXT,
    message  TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value INTEGER NOT NULL);
"""

OPEN = ("unassigned", "assigned")


class FleetStoreError(ValueError):
    """A request the store refuses (duplicate campaign, unknown campaign); changes nothing."""


@dataclass(frozen=True)
class FleetStation:
    campaign: str
    station_id: str
    seq: int
    lat: float
    lon: float
    hold_s: float | None
    pump_s: float | None
    depth_m: float | None
    status: str
    boat: str | None
    epoch: int | None
    rank: int
    granted: bool
    started: bool
    note: str
    in_doubt: bool = False


class FleetStore:
    """One SQLite file; every method is one transaction (safe from any thread)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._lock = threading.Lock()
        self._db = sqlitefile.connect(self.path)
        with self._tx() as db:
            for stmt in filter(str.strip, SCHEMA.split(";")):
                db.execute(stmt)
            columns = {r[1] for r in db.execute("PRAGMA table_info(stations)")}
            if "in_doubt" not in columns:  # a store written before stations could be in doubt
                db.execute("ALTER TABLE stations ADD COLUMN in_doubt INTEGER NOT NULL DEFAULT 0")

    def close(self) -> None:
        with self._lock:
            self._db.close()

    def _tx(self):
        return sqlitefile.write(self._lock, self._db)

    def _read(self, sql: str, args: tuple = ()) -> list[sqlite3.Row]:
        with self._lock:
            return self._db.execute(sql, args).fetchall()

    # --- campaigns ---------------------------------------------------------------------------
    def add_campaign(self, name: str, file: str, spec: dict, stations: list[dict]) -> None:
        """A campaign and its stations, unassigned, all or nothing: a name loaded before, or a
        station id another campaign has, is refused (FleetStoreError naming it)."""
        with self._tx() as db:
            if db.execute("SELECT 1 FROM campaigns WHERE name=?", (name,)).fetchone():
                raise FleetStoreError(f"campaign {name!r} is already loaded on the fleet")
            ids = [st["task_id"] for st in stations]
            marks = ",".join("?" * len(ids))
            taken = db.execute(
                f"SELECT station_id, campaign FROM stations WHERE station_id IN ({marks})", ids
            ).fetchall()
            if taken:
                names = ", ".join(f"{r[0]} (campaign {r[1]})" for r in taken[:10])
                raise FleetStoreError(f"station ids already on the fleet: {names}")
            db.execute(
                "INSERT INTO campaigns (name, file, status, loaded, spec) VALUES (?,?,?,?,?)",
                (name, file, "active", time.time(), json.dumps(spec)),
            )
            db.executemany(
                "INSERT INTO stations (campaign, station_id, seq, lat, lon, hold_s, pump_s,"
                " depth_m, status) VALUES (?,?,?,?,?,?,?,?,'unassigned')",
                [
                    (name, st["task_id"], i, st["lat"], st["lon"], st.get("hold_s"),
                     st.get("pump_s"), st.get("depth_m"))
                    for i, st in enumerate(stations)
                ],
            )  # fmt: skip
            self._event(db, "campaign_loaded", f"{len(stations)} stations", campaign=name)

    def campaigns(self) -> list[dict]:
        return [dict(r) for r in self._read("SELECT name, file, status, loaded FROM campaigns"
                                            " ORDER BY loaded")]  # fmt: skip

    def cancel_campaign(self, name: str) -> list[FleetStation]:
        """Cancel a campaign: its open stations cancelled; returns those a boat held."""
        with self._tx() as db:
            if not db.execute("SELECT 1 FROM campaigns WHERE name=?", (name,)).fetchone():
                raise FleetStoreError(f"no campaign {name!r} on the fleet")
            held = [_station(r) for r in db.execute(
                "SELECT * FROM stations WHERE campaign=? AND status='assigned'", (name,)
            )]  # fmt: skip
            db.execute("UPDATE stations SET status='cancelled', granted=0 WHERE campaign=? AND"
                       " status IN ('unassigned','assigned')", (name,))  # fmt: skip
            db.execute("UPDATE campaigns SET status='cancelled' WHERE name=?", (name,))
            self._event(db, "campaign_cancelled", f"{len(held)} held by boats", campaign=name)
            return held

    # --- stations ----------------------------------------------------------------------------
    def stations(self, *statuses: str, campaign: str | None = None) -> list[FleetStation]:
        sql, args = "SELECT * FROM stations", []
        where = []
        if statuses:
            where.append(f"status IN ({','.join('?' * len(statuses))})")
            args += list(statuses)
        if campaign is not None:
            where.append("campaign=?")
            args.append(campaign)
        if where:
            sql += " WHERE " + " AND ".join(where)
        return [_station(r) for r in self._read(sql + " ORDER BY boat, rank, seq", tuple(args))]

    def assign(self, routes: dict[str, list[str]]) -> dict[str, int]:
        """Each boat's stations in visiting order (its `rank`); a station that changes boat, or
        had none, gets a new epoch. Returns station -> epoch of every station named."""
        out: dict[str, int] = {}
        with self._tx() as db:
            epoch = self._meta(db, "epoch")
            for boat, ids in routes.items():
                for rank, sid in enumerate(ids):
                    row = db.execute("SELECT * FROM stations WHERE station_id=?", (sid,)).fetchone()
                    if row is None or row["status"] not in OPEN:
                        continue
                    if row["boat"] == boat and row["status"] == "assigned":
                        db.execute("UPDATE stations SET rank=? WHERE station_id=?", (rank, sid))
                        out[sid] = row["epoch"]
                        continue
                    epoch += 1
                    db.execute(
                        "UPDATE stations SET status='assigned', boat=?, epoch=?, rank=?,"
                        " granted=0, started=0 WHERE station_id=?",
                        (boat, epoch, rank, sid),
                    )
                    was = row["boat"]
                    kind = "assigned" if was is None else "reassigned"
                    text = f"{sid} -> {boat} (epoch {epoch})" + (f", was {was}" if was else "")
                    self._event(db, kind, text, campaign=row["campaign"], station=sid, boat=boat)
                    out[sid] = epoch
            db.execute("INSERT OR REPLACE INTO meta (key, value) VALUES ('epoch', ?)", (epoch,))
        return out

    def release(self, station_ids: list[str], why: str) -> None:
        """Stations back to unassigned (their boat lost them: `why`), for the next allocation.
        Their old epoch is dead: the boat that had it drops it when it hears from us again."""
        with self._tx() as db:
            for sid in station_ids:
                row = db.execute("SELECT * FROM stations WHERE station_id=? AND"
                                 " status='assigned'", (sid,)).fetchone()  # fmt: skip
                if row is None:
                    continue
                db.execute("UPDATE stations SET status='unassigned', granted=0, started=0,"
                           " note=? WHERE station_id=?", (why, sid))  # fmt: skip
                self._event(db, "released", f"{sid} taken from {row['boat']}: {why}",
                            campaign=row["campaign"], station=sid, boat=row["boat"])  # fmt: skip

    def unallocated(self, reasons: dict[str, str]) -> list[str]:
        """Stations an allocation left out (station -> why: no battery or bottle for them):
        unassigned with the reason as their note, an `unallocated` event when the reason is
        new. One assigned to a boat that has not been granted it is taken back (its epoch is
        dead, as for `release`); one granted or started stays with its boat. Returns the
        stations whose reason is new."""
        said: list[str] = []
        with self._tx() as db:
            for sid, why in reasons.items():
                row = db.execute("SELECT * FROM stations WHERE station_id=?", (sid,)).fetchone()
                if row is None or row["status"] not in OPEN or row["granted"] or row["started"]:
                    continue
                if row["status"] == "unassigned" and row["note"] == why:
                    continue
                db.execute("UPDATE stations SET status='unassigned', note=? WHERE station_id=?",
                           (why, sid))  # fmt: skip
                was = f" (taken from {row['boat']})" if row["status"] == "assigned" else ""
                self._event(db, "unallocated", f"{sid}: {why}{was}", campaign=row["campaign"],
                            station=sid, boat=row["boat"] if was else None)  # fmt: skip
                said.append(sid)
        return said

    def grant(self, boat: str, station_ids: list[str]) -> None:
        """Mark stations granted to `boat` (before the lease that grants them is sent)."""
        with self._tx() as db:
            db.executemany("UPDATE stations SET granted=1 WHERE station_id=? AND boat=? AND"
                           " status='assigned'", [(s, boat) for s in station_ids])  # fmt: skip

    def report(self, boat: str, tasks: list[dict], taken: str | None, granted: list[str]) -> None:
        """A boat's answer to its lease: each of its fleet stations' status at its epoch, and
        the station it took. Stations granted in that lease and not taken are no longer so."""
        with self._tx() as db:
            mine = {r["station_id"]: r for r in db.execute(
                "SELECT * FROM stations WHERE boat=? AND status='assigned'", (boat,))}  # fmt: skip
            self._settle_doubt(db, boat, tasks)
            for t in tasks:
                row = mine.get(t.get("task_id"))
                if row is None or row["epoch"] != t.get("epoch"):
                    continue
                sid, status = row["station_id"], t.get("status")
                if status in ("done", "failed"):
                    db.execute("UPDATE stations SET status=?, granted=0, note=? WHERE"
                               " station_id=?", (status, t.get("note") or "", sid))  # fmt: skip
                    self._event(db, status, f"{sid} {status} by {boat}", campaign=row["campaign"],
                                station=sid, boat=boat)  # fmt: skip
                elif status == "active":
                    db.execute("UPDATE stations SET started=1 WHERE station_id=?", (sid,))
                elif status == "cancelled":
                    db.execute("UPDATE stations SET status='unassigned', granted=0, started=0,"
                               " note=? WHERE station_id=?",
                               (f"cancelled on {boat}: {t.get('note') or ''}", sid))  # fmt: skip
                    self._event(db, "released", f"{sid} cancelled on {boat}",
                                campaign=row["campaign"], station=sid, boat=boat)  # fmt: skip
            if taken in mine:
                db.execute("UPDATE stations SET started=1 WHERE station_id=?", (taken,))
            loose = [s for s in granted if s != taken]
            db.executemany("UPDATE stations SET granted=0 WHERE station_id=? AND boat=? AND"
                           " started=0", [(s, boat) for s in loose])  # fmt: skip
            self._finish_campaigns(db)

    def _settle_doubt(self, db: sqlite3.Connection, boat: str, tasks: list[dict]) -> None:
        """Stations in doubt that `boat` now reports done or failed at their epoch: its word
        wins (the truth: it did sample it, or it did not), with an event."""
        doubt = {r["station_id"]: r for r in db.execute(
            "SELECT * FROM stations WHERE boat=? AND in_doubt=1", (boat,))}  # fmt: skip
        for t in tasks:
            row, status = doubt.get(t.get("task_id")), t.get("status")
            if row is None or row["epoch"] != t.get("epoch") or status not in ("done", "failed"):
                continue
            sid = row["station_id"]
            db.execute("UPDATE stations SET status=?, in_doubt=0, note=? WHERE station_id=?",
                       (status, t.get("note") or "", sid))  # fmt: skip
            self._event(db, "in_doubt_settled", f"{sid} {status} by {boat}, back after it was"
                        " given up: its report recorded", campaign=row["campaign"], station=sid,
                        boat=boat)  # fmt: skip

    def _finish_campaigns(self, db: sqlite3.Connection) -> None:
        """Active campaigns with no open station left marked done."""
        for c in db.execute("SELECT name FROM campaigns WHERE status='active'").fetchall():
            left = db.execute("SELECT COUNT(*) FROM stations WHERE campaign=? AND status IN"
                              " ('unassigned','assigned')", (c[0],)).fetchone()[0]  # fmt: skip
            if left == 0:
                db.execute("UPDATE campaigns SET status='done' WHERE name=?", (c[0],))
                self._event(db, "campaign_done", "every station done or failed",
                            campaign=c[0])  # fmt: skip

    def give_up(self, station_id: str, why: str) -> bool:
        """A station its lost boat held (granted or started) failed, in doubt (`why`): not
        reassigned, so it cannot be sampled twice; its campaign may finish. False when it was
        no longer assigned."""
        with self._tx() as db:
            row = db.execute("SELECT * FROM stations WHERE station_id=? AND status='assigned'",
                             (station_id,)).fetchone()  # fmt: skip
            if row is None:
                return False
            db.execute("UPDATE stations SET status='failed', granted=0, in_doubt=1, note=? WHERE"
                       " station_id=?", (why, station_id))  # fmt: skip
            self._event(db, "in_doubt", f"{station_id} failed: {why}", campaign=row["campaign"],
                        station=station_id, boat=row["boat"])  # fmt: skip
            self._finish_campaigns(db)
            return True

    def release_in_doubt(self, campaign: str, station_id: str) -> FleetStation:
        """An operator's word that the boat holding a station in doubt is really gone: the
        station back to unassigned, its campaign active again (FleetStoreError if it is not in
        doubt). Its old epoch is dead, as for `release`."""
        with self._tx() as db:
            row = db.execute("SELECT * FROM stations WHERE campaign=? AND station_id=?",
                             (campaign, station_id)).fetchone()  # fmt: skip
            if row is None:
                raise FleetStoreError(f"no station {station_id!r} in campaign {campaign!r}")
            if not row["in_doubt"]:
                raise FleetStoreError(
                    f"station {station_id} is not in doubt (it is"
                    f" {row['status']}): only one given up can be released"
                )
            why = f"released by an operator: {row['boat']} is taken to be lost"
            db.execute("UPDATE stations SET status='unassigned', granted=0, started=0,"
                       " in_doubt=0, note=? WHERE station_id=?", (why, station_id))  # fmt: skip
            db.execute("UPDATE campaigns SET status='active' WHERE name=? AND status='done'",
                       (campaign,))  # fmt: skip
            self._event(db, "released", f"{station_id} in doubt on {row['boat']} {why}",
                        campaign=campaign, station=station_id, boat=row["boat"])  # fmt: skip
            return _station(db.execute("SELECT * FROM stations WHERE station_id=?",
                                       (station_id,)).fetchone())  # fmt: skip

    # --- events ------------------------------------------------------------------------------
    def event(self, kind: str, message: str, **where: str | None) -> None:
        with self._tx() as db:
            self._event(db, kind, message, **where)

    def events(self, after: int = 0) -> list[dict]:
        return [dict(r) for r in self._read("SELECT * FROM events WHERE seq > ? ORDER BY seq",
                                            (after,))]  # fmt: skip

    def recent_events(self, n: int) -> list[dict]:
        """The last `n` events, oldest first."""
        return [dict(r) for r in self._read("SELECT * FROM (SELECT * FROM events ORDER BY seq"
                                            " DESC LIMIT ?) ORDER BY seq", (n,))]  # fmt: skip

    def _event(self, db, kind, message, campaign=None, station=None, boat=None) -> None:
        db.execute("INSERT INTO events (utc, kind, campaign, station, boat, message) VALUES"
                   " (?,?,?,?,?,?)",
                   (time.time(), kind, campaign, station, boat, message))  # fmt: skip

    def _meta(self, db: sqlite3.Connection, key: str) -> int:
        row = db.execute("SELECT value FROM meta WHERE key=?", (key,)).fetchone()
        return int(row[0]) if row else 0


def _station(row: sqlite3.Row) -> FleetStation:
    d = dict(row)
    for k in ("granted", "started", "in_doubt"):
        d[k] = bool(d[k])
    return FleetStation(**d)
