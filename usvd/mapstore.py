"""The learned map on disk: what the boat's sensor revealed survives a restart.

The chart is what the boat starts with; its scans change cells and keep a per-cell evidence
count (`usvd.obstacles.ScanMapper`). `MapMemory` keeps both, and the map's version, in SQLite
(stdlib `sqlite3`, WAL) in the state directory (`map.sqlite3`, beside the task store: a file of
its own, so the map's writes never wait on the task queue's lock and the map can be thrown away
without touching a task).

- A learned map belongs to one chart: `chart_identity` hashes the chart's cells, shape,
  resolution, origin and datum. At start the stored map is applied only when it matches;
  otherwise it is not applied, the log says what changed (file, shape, hash), and the file
  starts over for the chart in use.
- The chart section of the config the daemon used (`chart_config`, its file made absolute) is
  kept beside the map, so an offline tool (`usvd data export`) places its output on the
  daemon's chart with only the state directory (`stored_chart_config`).
- Once a second (`flush`, from the event loop) the grid and the evidence are compared with what
  was last written (one numpy comparison of the whole grid, about a millisecond for 10^6
  cells) and the changed cells go to a writer thread as one transaction with the version,
  committed with `synchronous=FULL` (on disk when it returns). A `kill -9` or a power cut loses
  only what changed since the last commit: at most about a second. `close` writes the rest.
"""

from __future__ import annotations

import asyncio
import contextlib
import hashlib
import json
import logging
import sqlite3
import struct
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from usvd.grid import UNKNOWN, OccupancyGrid
from usvd.storage import is_disk_full

log = logging.getLogger(__name__)

MAP_DB_NAME = "map.sqlite3"
FLUSH_S = 1.0
SCHEMA = 1

_SCHEMA_SQL = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS cells (
    row      INTEGER NOT NULL,
    col      INTEGER NOT NULL,
    value    INTEGER NOT NULL,
    evidence INTEGER NOT NULL,
    PRIMARY KEY (row, col)
) WITHOUT ROWID;
"""


class HasEvidence(Protocol):
    evidence: np.ndarray  # int8, one count per cell (ScanMapper)


def chart_identity(chart: OccupancyGrid, datum: tuple[float, float]) -> str:
    """SHA-256 (hex) of what makes a learned map valid: the chart's cells and its placement."""
    h = hashlib.sha256()
    h.update(struct.pack("<ii5d", *chart.shape, chart.resolution, *chart.origin, *datum))
    h.update(np.ascontiguousarray(chart.cells, dtype=np.uint8).tobytes())
    return h.hexdigest()


@dataclass(frozen=True)
class Restored:
    """What `MapMemory.restore` did: how many cells it applied, and why if none."""

    applied: bool
    cells: int
    version: int
    message: str


@dataclass(frozen=True)
class _Batch:
    rows: np.ndarray
    cols: np.ndarray
    values: np.ndarray
    evidence: np.ndarray
    version: int


class MapMemory:
    """One chart's learned cells in `state_dir/map.sqlite3` (see the module docstring).

    `grid` is the daemon's known map and `mapper` holds its evidence; both are read (and, by
    `restore`, written) in place.
    """

    def __init__(
        self,
        path: str | Path,
        grid: OccupancyGrid,
        mapper: HasEvidence,
        chart_id: str,
        chart_file: str = "",
        chart_config: dict | None = None,
    ) -> None:
        self.path = Path(path)
        self.grid, self.mapper = grid, mapper
        self.chart_id, self.chart_file = chart_id, chart_file
        self.chart_config = chart_config
        self._db = _connect(self.path)
        self._saved_cells = grid.cells.copy()
        self._saved_evidence = mapper.evidence.copy()
        self._write: asyncio.Future | None = None
        self._next_flush = 0.0
        self.writes = 0
        self.failed = 0
        self._start_pending = False  # the file is to be started over for this chart first

    @classmethod
    def open(
        cls,
        state_dir: str | Path,
        grid: OccupancyGrid,
        mapper: HasEvidence,
        chart_id: str,
        chart_file: str = "",
        chart_config: dict | None = None,
    ) -> MapMemory:
        """Open (creating) the state directory's map file; an unreadable one is moved aside.
        `chart_config`: the config's chart section, kept for offline tools."""
        state_dir = Path(state_dir)
        state_dir.mkdir(parents=True, exist_ok=True)
        path = state_dir / MAP_DB_NAME
        try:
            return cls(path, grid, mapper, chart_id, chart_file, chart_config)
        except sqlite3.DatabaseError as exc:
            if is_disk_full(exc):  # no room is not an unreadable file: keep it
                raise
            aside = path.with_name(f"{path.name}.unreadable-{int(time.time())}")
            log.error("learned map %s unreadable (%s): moved to %s, started anew", path, exc, aside)
            for suffix in ("", "-wal", "-shm"):
                with contextlib.suppress(FileNotFoundError):
                    Path(f"{path}{suffix}").rename(f"{aside}{suffix}")
            return cls(path, grid, mapper, chart_id, chart_file, chart_config)

    # --- start --------------------------------------------------------------------------------
    def restore(self) -> Restored:
        """Apply the stored cells, evidence and version to the grid if they are this chart's;
        else start the file over for this chart. Logs what it did either way."""
        meta = dict(self._db.execute("SELECT key, value FROM meta").fetchall())
        h, w = self.grid.shape
        stored = meta.get("chart_id")
        if stored is None:
            self._start_over()
            return Restored(False, 0, 0, "no learned map yet")
        count = self._db.execute("SELECT COUNT(*) FROM cells").fetchone()[0]
        if stored != self.chart_id or int(meta.get("schema", 0)) != SCHEMA:
            msg = (
                f"learned map in {self.path} ({count} cells, version {meta.get('version')}) "
                f"NOT applied: it was learned on another chart ({_differences(meta, self)}); "
                "starting a new learned map for this chart"
            )
            log.warning(msg)
            self._start_over()
            return Restored(False, 0, 0, msg)
        rows = np.array(self._db.execute("SELECT row, col, value, evidence FROM cells").fetchall())
        version = int(meta.get("version", 0))
        if len(rows):
            r, c, v, e = (rows[:, i] for i in range(4))
            ok = (r >= 0) & (r < h) & (c >= 0) & (c < w) & (v >= 0) & (v <= UNKNOWN)
            ok &= (e >= -128) & (e <= 127)
            r, c, v, e = r[ok], c[ok], v[ok], e[ok]
            self.grid.cells[r, c] = v.astype(np.uint8)
            self.mapper.evidence[r, c] = e.astype(np.int8)
            self._saved_cells[r, c] = v
            self._saved_evidence[r, c] = e
            count = int(ok.sum())
        self.grid.continue_version(version)
        self._keep_chart_config()
        msg = f"learned map restored from {self.path}: {count} cells, version {version}"
        log.info(msg)
        return Restored(True, count, version, msg)

    def _start_over(self) -> None:
        """The file emptied for this chart; on a full disk, left as it was until the first
        write (which starts it over first), so the daemon still starts."""
        try:
            self._write_start()
        except sqlite3.OperationalError as exc:
            if not is_disk_full(exc):
                raise
            log.error("learned map %s not started over (%s): at the first save", self.path, exc)
            self._start_pending = True

    def _write_start(self) -> None:
        with self._db:
            self._db.execute("DELETE FROM cells")
            self._db.execute("DELETE FROM meta")
            self._db.executemany(
                "INSERT INTO meta (key, value) VALUES (?, ?)",
                [
                    ("schema", str(SCHEMA)),
                    ("chart_id", self.chart_id),
                    ("chart_file", self.chart_file),
                    ("shape", "x".join(map(str, self.grid.shape))),
                    ("version", str(self.grid.version)),
                ],
            )
        self._keep_chart_config()

    def _keep_chart_config(self) -> None:
        if self.chart_config is None:
            return
        with self._db:
            self._db.execute(
                "INSERT OR REPLACE INTO meta (key, value) VALUES ('chart_config', ?)",
                (json.dumps(self.chart_config),),
            )

    # --- while running ------------------------------------------------------------------------
    def changes(self) -> _Batch | None:
        """The cells whose value or evidence differ from what was last written (on the loop)."""
        ev = self.mapper.evidence
        r, c = np.nonzero((self.grid.cells != self._saved_cells) | (ev != self._saved_evidence))
        if not len(r):
            return None
        return _Batch(r, c, self.grid.cells[r, c].copy(), ev[r, c].copy(), self.grid.version)

    def write(self, batch: _Batch) -> None:
        """Commit one batch (in a worker thread; one at a time), then count it as written."""
        if self._start_pending:
            self._write_start()
            self._start_pending = False
        with self._db:
            self._db.executemany(
                "INSERT OR REPLACE INTO cells (row, col, value, evidence) VALUES (?, ?, ?, ?)",
                zip(
                    batch.rows.tolist(),
                    batch.cols.tolist(),
                    batch.values.tolist(),
                    batch.evidence.tolist(),
                    strict=True,
                ),
            )
            self._db.execute(
                "UPDATE meta SET value = ? WHERE key = 'version'", (str(batch.version),)
            )
        self._saved_cells[batch.rows, batch.cols] = batch.values
        self._saved_evidence[batch.rows, batch.cols] = batch.evidence
        self.writes += 1

    def flush(self, loop: asyncio.AbstractEventLoop, now: float) -> None:
        """Every FLUSH_S seconds of `now` (any monotonic clock), hand the changes to a worker
        thread; never more than one write at a time. Call from the loop."""
        fut = self._write
        if fut is not None:
            if not fut.done():
                return
            self._write = None
            exc = fut.exception()
            if exc is not None:
                self.failed += 1
                log.error("learned map not saved (%s): retrying in %.0f s", exc, FLUSH_S)
        if now < self._next_flush:
            return
        self._next_flush = now + FLUSH_S
        batch = self.changes()
        if batch is not None:
            self._write = loop.run_in_executor(None, self.write, batch)

    async def close(self) -> None:
        """Wait for a write under way, write what is left, close the file."""
        if self._write is not None:
            with contextlib.suppress(Exception):
                await self._write
            self._write = None
        batch = self.changes()
        if batch is not None:
            try:
                await asyncio.get_running_loop().run_in_executor(None, self.write, batch)
            except sqlite3.Error as exc:
                log.error("learned map: last changes not saved (%s)", exc)
        self._db.close()


def stored_chart_config(state_dir: str | Path) -> dict | None:
    """The chart section the daemon last ran with in `state_dir`, or None (no map file, or
    one from before it was kept)."""
    path = Path(state_dir) / MAP_DB_NAME
    if not path.is_file():
        return None
    db = sqlite3.connect(path, timeout=10.0)
    try:
        row = db.execute("SELECT value FROM meta WHERE key = 'chart_config'").fetchone()
    except sqlite3.DatabaseError:
        return None
    finally:
        db.close()
    return None if row is None else json.loads(row[0])


def _connect(path: Path) -> sqlite3.Connection:
    db = sqlite3.connect(path, timeout=10.0, check_same_thread=False)
    db.execute("PRAGMA journal_mode=WAL")
    # FULL: each commit is on disk when it returns (a WAL fsync), so a power cut - not only a
    # kill -9 - loses at most the last second's changes (NORMAL kept them in the OS's cache
    # until a checkpoint). The writes run in a worker thread once a second.
    db.execute("PRAGMA synchronous=FULL")
    db.executescript(_SCHEMA_SQL)
    return db


def _differences(meta: dict[str, str], memory: MapMemory) -> str:
    """What differs between the stored map's chart and this one, for the log."""
    parts = []
    before, now = meta.get("chart_file") or "(none)", memory.chart_file or "(none)"
    if before != now:
        parts.append(f"file {before} -> {now}")
    shape = "x".join(map(str, memory.grid.shape))
    if meta.get("shape") != shape:
        parts.append(f"shape {meta.get('shape')} -> {shape}")
    if int(meta.get("schema", 0)) != SCHEMA:
        parts.append(f"schema {meta.get('schema')} -> {SCHEMA}")
    parts.append(f"chart hash {meta.get('chart_id', '')[:12]} -> {memory.chart_id[:12]}")
    return ", ".join(parts)
