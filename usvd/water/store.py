"""The water readings on disk: `water.sqlite3` in the state directory (stdlib `sqlite3`, WAL).

Why SQLite and not Parquet: the task store and the learned map are SQLite already, so the
durability rules are the same (WAL, `synchronous=FULL` as issue 20 chose: a batch is on disk
when `append` returns), another process reads while the daemon writes (WAL readers never wait
on the writer), and a batch a second is one small transaction. Parquet is written in row groups
and footers: appending one second of readings at a time would either keep the data in memory
until a row group closes (a `kill -9` loses it) or make thousands of tiny files to compact, and
nothing reads a file that is still being written. The exports read the store and write
whatever format the user asks for.

Size (one day at 10 Hz from four quantities, 3.46 million readings, must fit in 200 MB; `usvd
bench water` measures it). Each reading is one row of integers, which SQLite stores in 0-6
bytes where a REAL always takes 8: the series (quantity, unit and instrument, named once in
`series`) as a small id, the position in mm east and north of the chart's datum, the latitude
and longitude in 1e-7 degrees (~1 cm), the covariance in mm^2; only the value is a REAL, kept
exactly. The row id is the time: `t_ms * SLOTS + slot` (the mission clock in ms; a slot for
each reading of the same millisecond), so the table itself is ordered by time and a time range
(a sample's pump time, a page) is a range of the key, with no index. Measured on 30 minutes of
readings (B/reading after VACUUM): a rowid table with an index on the time 62.2; the same with
REAL positions 90.3; WITHOUT ROWID keyed (t, series) 46.8; the time as the row id 47.6, chosen
(as small, and one integer is the key, the order and the paging cursor). A whole day: 49.9
B/reading, 172.5 MB (`usvd bench water`).

A reading read back has its time rounded to the millisecond and its position to the millimetre.
Pages are in time order: a reader paging while the daemon writes sees every reading whose time
is after its cursor, not one that arrives later with an earlier time. The mission clock is the
autopilot's boot time: readings of a run after the autopilot and the daemon both restarted lie
among the earlier run's times (a time range then spans both runs).
`append` blocks for an fsync: from asyncio, run it in an executor.
"""

from __future__ import annotations

import math
import sqlite3
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from usvd.water.placed import PlacedReading

WATER_DB_NAME = "water.sqlite3"
PAGE_MAX = 10_000
SLOTS = 64  # readings of one millisecond; a 65th is stored at the next millisecond

_SCHEMA = """
CREATE TABLE IF NOT EXISTS series (
    id         INTEGER PRIMARY KEY,
    quantity   TEXT NOT NULL,
    unit       TEXT NOT NULL,
    instrument TEXT NOT NULL,
    UNIQUE (quantity, unit, instrument)
);
CREATE TABLE IF NOT EXISTS readings (
    id     INTEGER PRIMARY KEY,  -- t_ms * SLOTS + slot: the time is the key (see above)
    series INTEGER NOT NULL REFERENCES series (id),
    value  REAL NOT NULL,
    x_mm   INTEGER,
    y_mm   INTEGER,
    lat_e7 INTEGER,
    lon_e7 INTEGER,
    cxx    INTEGER,
    cxy    INTEGER,
    cyy    INTEGER
);
"""

# scale of each stored integer column: stored = round(value * scale)
_SCALES = (1e3, 1e3, 1e7, 1e7, 1e6, 1e6, 1e6)  # x, y, lat, lon, cov_xx, cov_xy, cov_yy
_SHIFT = SLOTS.bit_length() - 1  # SLOTS is a power of two: t_ms = id >> _SHIFT

# each exported field as SQL over `readings r JOIN series s` (the export's columns, in order):
# SQLite formats the numbers (REAL as 15 significant digits) - a day's millions of readings
# are text at C speed, not a Python object each
_FIELDS_SQL = {
    "time_mission_s": f"(r.id >> {_SHIFT}) / 1000.0",
    "quantity": "s.quantity",
    "value": "r.value",
    "unit": "s.unit",
    "instrument": "s.instrument",
    "lat": "r.lat_e7 / 10000000.0",
    "lon": "r.lon_e7 / 10000000.0",
    "x": "r.x_mm / 1000.0",
    "y": "r.y_mm / 1000.0",
    "cov_xx": "r.cxx / 1000000.0",
    "cov_xy": "r.cxy / 1000000.0",
    "cov_yy": "r.cyy / 1000000.0",
}
_TEXT = ("quantity", "unit", "instrument")
FIELDS = tuple(_FIELDS_SQL)  # the exports' fields, in order


def _csv_sql() -> str:
    """One CSV line per reading (RFC 4180: names quoted, an empty field for NULL)."""
    parts = [
        f"""'"' || replace({sql}, '"', '""') || '"'""" if name in _TEXT else f"coalesce({sql}, '')"
        for name, sql in _FIELDS_SQL.items()
    ]
    return " || ',' || ".join(parts)


def _geojson_sql() -> str:
    """One GeoJSON Feature per placed reading, its fields as properties."""
    props = ", ".join(f"'{name}', {sql}" for name, sql in _FIELDS_SQL.items())
    return (
        "json_object('type', 'Feature', 'id', r.id, 'geometry', json_object('type', 'Point', "
        f"'coordinates', json_array({_FIELDS_SQL['lon']}, {_FIELDS_SQL['lat']})), "
        f"'properties', json_object({props}))"
    )


_FORMATS = {
    "csv": (_csv_sql(), ""),
    "geojson": (_geojson_sql(), " AND r.lat_e7 IS NOT NULL AND r.lon_e7 IS NOT NULL"),
}


class WaterStoreError(ValueError):
    """A reading or a query the store refuses (the message says why); nothing was written."""


@dataclass(frozen=True)
class StoredReading(PlacedReading):
    """A reading as read back: with its row id (time order; the paging cursor)."""

    id: int = 0

    def as_dict(self) -> dict:
        """The fields as a plain dict (an rpc/water row): `dataclasses.asdict` without its
        deep copy, 10,000 rows in a tenth of its time."""
        return dict(self.__dict__)


def _ms(t: float | None, name: str) -> int | None:
    if t is None:
        return None
    if not isinstance(t, (int, float)) or isinstance(t, bool) or not math.isfinite(t):
        raise WaterStoreError(f"{name} must be a finite number of seconds, got {t!r}")
    return round(t * 1e3)


def _scaled(v: float | None, scale: float) -> int | None:
    return None if v is None else round(v * scale)


def _unscaled(v: int | None, scale: float) -> float | None:
    return None if v is None else v / scale


def _check(r: PlacedReading) -> None:
    """Refuse what cannot be stored faithfully: a NaN/infinite number, an empty name."""
    if not isinstance(r, PlacedReading):
        raise WaterStoreError(f"not a PlacedReading: {r!r}")
    for name in ("quantity", "unit", "instrument"):
        if not isinstance(getattr(r, name), str) or (name != "unit" and not getattr(r, name)):
            raise WaterStoreError(f"reading {name} must be a non-empty string, got {r!r}")
    for name in ("time", "value", "x", "y", "lat", "lon", "cov_xx", "cov_xy", "cov_yy"):
        v = getattr(r, name)
        if name in ("time", "value") and v is None:
            raise WaterStoreError(f"reading {name} missing: {r!r}")
        if v is not None and (
            not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v)
        ):
            raise WaterStoreError(f"reading {name} must be finite, got {v!r} in {r!r}")


class WaterStore:
    """The readings in one SQLite file; one writer (the daemon), any number of readers."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._lock = threading.Lock()
        self._db = sqlite3.connect(
            self.path, timeout=10.0, isolation_level=None, check_same_thread=False
        )
        self._db.execute("PRAGMA journal_mode=WAL")
        # FULL (issue 20): a batch is on disk when append returns; kill -9 or a power cut loses
        # only the batch being gathered (the caller's last second)
        self._db.execute("PRAGMA synchronous=FULL")
        with self._lock:
            self._db.executescript(_SCHEMA)
        self._series: dict[tuple[str, str, str], int] = {}
        self._names: dict[int, tuple[str, str, str]] = {}
        self._load_series()

    @classmethod
    def open(cls, state_dir: str | Path) -> WaterStore:
        """Open (creating) `state_dir/water.sqlite3`."""
        state_dir = Path(state_dir)
        state_dir.mkdir(parents=True, exist_ok=True)
        return cls(state_dir / WATER_DB_NAME)

    def close(self) -> None:
        with self._lock:
            self._db.close()

    def __enter__(self) -> WaterStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _load_series(self) -> None:
        for sid, q, u, i in self._db.execute("SELECT id, quantity, unit, instrument FROM series"):
            self._series[(q, u, i)] = sid
            self._names[sid] = (q, u, i)

    # --- writing ------------------------------------------------------------------------------
    def append(self, readings: list[PlacedReading]) -> None:
        """Store a batch in one transaction (all or nothing): on disk when this returns.

        A reading with a NaN, an infinity or an empty name refuses the whole batch with
        `WaterStoreError` before anything is written (the inputs drop such readings first)."""
        for r in readings:
            _check(r)
        if not readings:
            return
        with self._lock:
            self._db.execute("BEGIN IMMEDIATE")
            try:
                new = {}
                rows = []
                for r in sorted(readings, key=lambda r: r.time):
                    key = (r.quantity, r.unit, r.instrument)
                    sid = self._series.get(key) or new.get(key)
                    if sid is None:
                        sid = self._db.execute(
                            "INSERT INTO series (quantity, unit, instrument) VALUES (?, ?, ?) "
                            "ON CONFLICT DO UPDATE SET unit = unit RETURNING id",
                            key,
                        ).fetchone()[0]
                        new[key] = sid
                    pos = (r.x, r.y, r.lat, r.lon, r.cov_xx, r.cov_xy, r.cov_yy)
                    rows.append(
                        [
                            _ms(r.time, "time") * SLOTS,
                            sid,
                            float(r.value),
                            *(_scaled(v, s) for v, s in zip(pos, _SCALES, strict=True)),
                        ]
                    )
                self._assign_slots(rows)
                self._db.executemany(
                    "INSERT INTO readings (id, series, value, x_mm, y_mm, lat_e7, lon_e7, "
                    "cxx, cxy, cyy) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                    rows,
                )
                self._db.execute("COMMIT")
            except BaseException:
                if self._db.in_transaction:  # a failed COMMIT may have rolled back already
                    self._db.execute("ROLLBACK")
                raise
            for key, sid in new.items():
                self._series[key] = sid
                self._names[sid] = key

    def _assign_slots(self, rows: list[list]) -> None:
        """Give each row (time-sorted, id = t_ms * SLOTS) the first free slot of its ms, or
        of the next ms when its ms is full."""
        used: set[int] = set()
        for row in rows:
            want = row[0]
            while True:
                base = want - want % SLOTS
                last = self._db.execute(
                    "SELECT MAX(id) FROM readings WHERE id BETWEEN ? AND ?",
                    (base, base + SLOTS - 1),
                ).fetchone()[0]
                cand = want if last is None else max(want, last + 1)
                while cand in used:
                    cand += 1
                if cand < base + SLOTS:
                    break
                want = base + SLOTS
            row[0] = cand
            used.add(cand)

    # --- reading ------------------------------------------------------------------------------
    def _series_of(self, quantity: str | None) -> list[int] | None:
        """The series ids of `quantity` (None: every series); re-reads series another process
        (the daemon) added since this store was opened."""
        with self._lock:
            self._load_series()
        if quantity is None:
            return None
        return [sid for sid, (q, _, _) in self._names.items() if q == quantity]

    def _where(
        self, since: float | None, until: float | None, quantity: str | None, table: str = ""
    ) -> tuple[str, list]:
        """The SQL condition (on the readings table, named `table` if not "") and its args."""
        t = f"{table}." if table else ""
        clauses, args = [], []
        if since is not None:
            clauses.append(f"{t}id >= ?")
            args.append(_ms(since, "since") * SLOTS)
        if until is not None:
            clauses.append(f"{t}id < ?")
            args.append((_ms(until, "until") + 1) * SLOTS)
        sids = self._series_of(quantity)
        if sids is not None:
            clauses.append(f"{t}series IN ({','.join('?' * len(sids))})" if sids else "0")
            args += sids
        return " AND ".join(clauses) or "1", args

    def readings(
        self,
        since: float | None = None,
        until: float | None = None,
        quantity: str | None = None,
        limit: int = 1000,
        after: int | None = None,
    ) -> tuple[list[StoredReading], int | None]:
        """One page of the readings with `since <= time <= until` (mission clock, s; None: no
        bound) of `quantity` (None: all), in time order, after the row id `after` (the
        cursor a previous page returned). Returns the page and the next cursor (None at the
        end). `limit` is 1..PAGE_MAX."""
        if not isinstance(limit, int) or isinstance(limit, bool) or not 1 <= limit <= PAGE_MAX:
            raise WaterStoreError(f"limit must be an integer 1..{PAGE_MAX}, got {limit!r}")
        if after is not None and (not isinstance(after, int) or isinstance(after, bool)):
            raise WaterStoreError(f"after must be a cursor (an integer), got {after!r}")
        where, args = self._where(since, until, quantity)
        if after is not None:
            where += " AND id > ?"
            args.append(after)
        with self._lock:
            rows = self._db.execute(
                "SELECT id, series, value, x_mm, y_mm, lat_e7, lon_e7, cxx, cxy, cyy "
                f"FROM readings WHERE {where} ORDER BY id LIMIT ?",
                [*args, limit + 1],
            ).fetchall()
        more = len(rows) > limit
        rows = rows[:limit]
        page = [self._reading(row) for row in rows]
        return page, (rows[-1][0] if more else None)

    def _reading(self, row: tuple) -> StoredReading:
        rid, sid, value, *pos = row
        q, unit, instrument = self._names[sid]
        x, y, lat, lon, cxx, cxy, cyy = (_unscaled(v, s) for v, s in zip(pos, _SCALES, strict=True))
        return StoredReading(
            (rid // SLOTS) / 1e3, q, value, unit, instrument, x, y, lat, lon, cxx, cxy, cyy, id=rid
        )

    def text_pages(
        self,
        fmt: str,
        since: float | None = None,
        until: float | None = None,
        quantity: str | None = None,
        page: int = 50_000,
    ) -> Iterator[list[str]]:
        """The readings in the range as text, a page of lines at a time, in time order: `csv`
        (the fields of `FIELDS`, one line each) or `geojson` (one Feature each, placed readings
        only). The lock is held for a page, not for the whole export."""
        sql, extra = _FORMATS[fmt]
        where, args = self._where(since, until, quantity, table="r")
        where += extra
        after = None
        while True:
            cond = where if after is None else f"{where} AND r.id > {int(after)}"
            with self._lock:
                rows = self._db.execute(
                    f"SELECT r.id, {sql} FROM readings r JOIN series s ON s.id = r.series "
                    f"WHERE {cond} ORDER BY r.id LIMIT ?",
                    [*args, page],
                ).fetchall()
            if not rows:
                return
            after = rows[-1][0]
            yield [row[1] for row in rows]

    def unplaced(
        self, since: float | None = None, until: float | None = None, quantity: str | None = None
    ) -> int:
        """How many readings in the range have no position."""
        where, args = self._where(since, until, quantity)
        with self._lock:
            return self._db.execute(
                f"SELECT COUNT(*) FROM readings WHERE {where} "
                "AND (lat_e7 IS NULL OR lon_e7 IS NULL)",
                args,
            ).fetchone()[0]

    def placed(
        self, since: float | None = None, until: float | None = None, quantity: str | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """x, y (m) and value of every placed reading in the range, as arrays (for a surface:
        millions of readings without a Python object each)."""
        where, args = self._where(since, until, quantity)
        with self._lock:
            rows = self._db.execute(
                f"SELECT x_mm, y_mm, value FROM readings WHERE {where} AND x_mm IS NOT NULL "
                "AND y_mm IS NOT NULL",
                args,
            ).fetchall()
        a = np.array(rows, dtype=float).reshape(-1, 3)
        return a[:, 0] / 1e3, a[:, 1] / 1e3, a[:, 2]

    def stats(self, since: float | None, until: float | None) -> dict[str, dict]:
        """Per quantity over `since <= time <= until`: {quantity: {mean, min, max, n, unit}}
        (a sample's statistics over its pump time). A quantity measured in two units (two
        instruments that disagree on it) is keyed `quantity [unit]` for the second unit, so
        no mean ever mixes units."""
        where, args = self._where(since, until, None)
        with self._lock:
            rows = self._db.execute(
                f"SELECT series, SUM(value), MIN(value), MAX(value), COUNT(*) FROM readings "
                f"WHERE {where} GROUP BY series",
                args,
            ).fetchall()
        merged: dict[tuple[str, str], list[float]] = {}
        for sid, total, lo, hi, n in rows:
            q, unit, _ = self._names[sid]
            m = merged.setdefault((q, unit), [0.0, math.inf, -math.inf, 0])
            m[0] += total
            m[1], m[2], m[3] = min(m[1], lo), max(m[2], hi), m[3] + n
        out: dict[str, dict] = {}
        for (q, unit), (total, lo, hi, n) in sorted(merged.items(), key=lambda kv: -kv[1][3]):
            key = q if q not in out else f"{q} [{unit}]"
            out[key] = {"mean": total / n, "min": lo, "max": hi, "n": n, "unit": unit}
        return out

    def quantities(self) -> dict[str, str]:
        """Every quantity stored, with its unit (the first unit stored for it)."""
        self._series_of(None)
        out: dict[str, str] = {}
        for sid in sorted(self._names):
            q, unit, _ = self._names[sid]
            out.setdefault(q, unit)
        return out

    def count(self) -> int:
        """How many readings are stored."""
        with self._lock:
            return self._db.execute("SELECT COUNT(*) FROM readings").fetchone()[0]
