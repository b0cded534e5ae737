"""One SQLite file as the daemon's and the fleet service's stores keep theirs: WAL, every
commit fsynced (`synchronous=FULL`), foreign keys on, rows by name; write transactions that
take the write lock first (BEGIN IMMEDIATE), one thread at a time."""

from __future__ import annotations

import sqlite3
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


def connect(path: str | Path) -> sqlite3.Connection:
    """The file opened for use from any thread (callers hold their lock around each use)."""
    db = sqlite3.connect(path, timeout=10.0, isolation_level=None, check_same_thread=False)
    db.row_factory = sqlite3.Row
    db.execute("PRAGMA journal_mode=WAL")
    db.execute("PRAGMA synchronous=FULL")
    db.execute("PRAGMA foreign_keys=ON")
    return db


@contextmanager
def write(lock: threading.Lock, db: sqlite3.Connection) -> Iterator[sqlite3.Connection]:
    """One write transaction under `lock`: committed at the end, rolled back on any error."""
    with lock:
        db.execute("BEGIN IMMEDIATE")
        try:
            yield db
            db.execute("COMMIT")
        except BaseException:
            # a COMMIT that failed (a full disk) may have rolled back already
            if db.in_transaction:
                db.execute("ROLLBACK")
            raise
