"""The learned map on disk: restored at start for the same chart only, written about once a
second off the loop, and what was committed survives kill -9."""

from __future__ import annotations

import asyncio
import logging
import os
import signal
import sqlite3
import subprocess
import sys
import textwrap

import numpy as np

from usvd.autopilot import RaySet
from usvd.config import ChartConfig
from usvd.grid import FREE, OBSTACLE, UNKNOWN, OccupancyGrid
from usvd.mapstore import FLUSH_S, MAP_DB_NAME, MapMemory, chart_identity, stored_chart_config
from usvd.obstacles import ScanMapper

DATUM = (47.0, 8.0)


def chart(n=30, unknown=True):
    cells = np.full((n, n), UNKNOWN if unknown else FREE, dtype=np.uint8)
    cells[0, :] = OBSTACLE  # a charted shore along the south edge
    return OccupancyGrid(cells, 1.0, (-15.0, -15.0))


def boat(state_dir, c, datum=DATUM, chart_file="lake.npy"):
    """What the daemon holds: the known map, its mapper, and their memory on disk."""
    known = c.copy()
    mapper = ScanMapper(c)
    memory = MapMemory.open(state_dir, known, mapper, chart_identity(c, datum), chart_file)
    return known, mapper, memory


def reef_ahead(known, mapper, scans=2):
    """Scans from the centre heading east that hit something 6.5 m ahead (cell (15, 22))."""
    rays = RaySet(0.0, np.zeros(1), np.array([6.5]), 0.2, 10.0)
    for _ in range(scans):
        mapper.apply(known, rays, 0.0, 0.0, 0.0)


def test_revealed_cells_their_evidence_and_the_version_come_back_after_a_restart(tmp_path):
    c = chart()
    known, mapper, memory = boat(tmp_path, c)
    assert not memory.restore().applied  # a new file
    reef_ahead(known, mapper)
    assert known.cells[15, 22] == OBSTACLE and (known.cells[15, 15:22] == FREE).all()
    memory.write(memory.changes())
    assert memory.changes() is None  # everything written
    memory._db.close()

    known2, mapper2, memory2 = boat(tmp_path, c)
    restored = memory2.restore()
    assert restored.applied and restored.cells == 8 and restored.version == known.version
    assert (known2.cells == known.cells).all()
    assert (mapper2.evidence == mapper.evidence).all()
    assert known2.version == known.version
    assert memory2.changes() is None  # nothing to write again


def test_a_map_learned_on_another_chart_is_not_applied_and_the_log_says_why(tmp_path, caplog):
    c = chart()
    known, mapper, memory = boat(tmp_path, c)
    memory.restore()
    reef_ahead(known, mapper)
    memory.write(memory.changes())
    memory._db.close()

    moved = chart()
    moved.cells[1, 1] = OBSTACLE  # one cell of the chart edited
    for other, datum, name, says in [
        (moved, DATUM, "lake.npy", "chart hash"),
        (chart(40), DATUM, "big.npy", "file lake.npy -> big.npy, shape 30x30 -> 40x40"),
        (c, (47.001, 8.0), "lake.npy", "chart hash"),  # the same cells placed elsewhere
    ]:
        known, mapper, memory = boat(tmp_path, c)  # the learned map is there again
        memory.restore()
        reef_ahead(known, mapper)
        memory.write(memory.changes())
        memory._db.close()
        known2, _, memory2 = boat(tmp_path, other, datum, name)
        with caplog.at_level(logging.WARNING, "usvd.mapstore"):
            restored = memory2.restore()
        assert not restored.applied and "NOT applied" in restored.message
        assert says in caplog.text
        assert (known2.cells == other.cells).all() and known2.version == 0
        memory2._db.close()
        # the file now belongs to the new chart: the old map is not applied to it later
        _, _, memory3 = boat(tmp_path, other, datum, name)
        assert memory3.restore().message == f"learned map restored from {memory3.path}: " \
            "0 cells, version 0"  # fmt: skip
        memory3._db.close()
        caplog.clear()


def test_flush_writes_in_a_worker_thread_at_most_once_a_second(tmp_path):
    async def scenario():
        c = chart()
        known, mapper, memory = boat(tmp_path, c)
        memory.restore()
        loop = asyncio.get_running_loop()
        reef_ahead(known, mapper, scans=1)
        memory.flush(loop, 100.0)
        await asyncio.sleep(0.2)
        memory.flush(loop, 100.2)  # collects the finished write
        assert memory.writes == 1
        reef_ahead(known, mapper, scans=1)  # the second hit: the reef cell is an obstacle
        memory.flush(loop, 100.0 + FLUSH_S / 2)
        await asyncio.sleep(0.2)
        assert memory.writes == 1 and memory.changes() is not None  # not yet due
        memory.flush(loop, 100.0 + FLUSH_S)
        await asyncio.sleep(0.2)
        assert memory.writes == 2 and memory.changes() is None
        reef_ahead(known, mapper, scans=1)
        await memory.close()  # writes what is left
        assert memory.writes == 3
        return known

    known = asyncio.run(scenario())
    known2, _, memory2 = boat(tmp_path, chart())
    assert memory2.restore().version == known.version
    assert (known2.cells == known.cells).all()


def test_a_committed_write_survives_kill_9(tmp_path):
    script = textwrap.dedent(
        f"""
        import sys, time
        sys.path.insert(0, {os.getcwd()!r})
        from tests.test_mapstore import boat, chart, reef_ahead
        known, mapper, memory = boat({str(tmp_path)!r}, chart())
        memory.restore()
        reef_ahead(known, mapper)
        memory.write(memory.changes())
        print(known.version, flush=True)
        time.sleep(60)
        """
    )
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    try:
        version = int(proc.stdout.readline())
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    assert proc.returncode == -signal.SIGKILL
    known, _, memory = boat(tmp_path, chart())
    restored = memory.restore()
    assert restored.applied and restored.version == version
    assert known.cells[15, 22] == OBSTACLE


def test_an_unreadable_map_file_is_moved_aside_and_a_new_one_started(tmp_path, caplog):
    (tmp_path / MAP_DB_NAME).write_bytes(b"this is not a database" * 100)
    with caplog.at_level(logging.ERROR, "usvd.mapstore"):
        known, mapper, memory = boat(tmp_path, chart())
    assert "unreadable" in caplog.text
    assert not memory.restore().applied
    assert list(tmp_path.glob(f"{MAP_DB_NAME}.unreadable-*"))
    reef_ahead(known, mapper)
    memory.write(memory.changes())
    assert sqlite3.connect(tmp_path / MAP_DB_NAME).execute("SELECT COUNT(*) FROM cells").fetchone()[
        0
    ] == 8  # fmt: skip


def test_stored_cells_off_the_grid_or_with_bad_values_are_ignored(tmp_path):
    known, mapper, memory = boat(tmp_path, chart())
    memory.restore()
    with memory._db:
        memory._db.executemany(
            "INSERT INTO cells VALUES (?, ?, ?, ?)",
            [(3, 4, OBSTACLE, 5), (30, 0, OBSTACLE, 5), (-1, 2, FREE, -3), (5, 5, 7, 0)],
        )
    memory._db.close()
    known, mapper, memory = boat(tmp_path, chart())
    assert memory.restore().cells == 1
    assert known.cells[3, 4] == OBSTACLE and mapper.evidence[3, 4] == 5
    assert (known.cells[5] == UNKNOWN).all()


def test_the_chart_section_is_kept_for_offline_tools_with_its_file_absolute(tmp_path, monkeypatch):
    assert stored_chart_config(tmp_path) is None
    (tmp_path / "lake.npy").write_bytes(b"")
    monkeypatch.chdir(tmp_path)  # the daemon's config names the file relative to its cwd
    section = ChartConfig(file="lake.npy", resolution_m=2.0, datum_lat=47.0, datum_lon=8.0)
    c = chart()
    memory = MapMemory.open(
        tmp_path, c.copy(), ScanMapper(c), chart_identity(c, DATUM), "lake.npy",
        chart_config=section.portable(),
    )  # fmt: skip
    memory.restore()
    got = stored_chart_config(tmp_path)
    assert got["file"] == str(tmp_path / "lake.npy") and got["resolution_m"] == 2.0
    assert ChartConfig(**got).datum == (47.0, 8.0)
