"""The state directory's free space, on a real small file system (a tmpfs): low below the
threshold, the reserve given back when low and kept while there is room, and the task store
opening, recovering later and refusing nothing it holds on a disk with no byte left."""

from __future__ import annotations

import shutil
import sqlite3
import subprocess
import sys

import pytest

from tests.small_disk import fill, small_disk
from usvd.mission.store import MissionStore, TaskStatus
from usvd.storage import DiskSpace, is_disk_full

MB = 1024 * 1024


@pytest.fixture
def disk(tmp_path):
    with small_disk(tmp_path / "state", "4m") as where:
        yield where


def test_reserve_kept_while_there_is_room_and_given_back_when_low(disk):
    space = DiskSpace(disk, min_free_bytes=1 * MB, reserve_bytes=1 * MB)
    first = space.check()
    assert not first.low and space.reserve.stat().st_size == 1 * MB
    assert shutil.disk_usage(disk).free <= 3 * MB  # its blocks are written, not sparse
    filler = fill(disk)
    assert shutil.disk_usage(disk).free == 0
    low = space.check()
    assert low.low and not space.reserve.exists()
    assert low.free_bytes >= 1 * MB - 64 * 1024  # the reserve's bytes are free again
    assert "full" in low.reason() and str(low.free_bytes) in low.reason()
    assert space.check().low  # the freed reserve does not make it look roomy
    filler.unlink()
    again = space.check()
    assert not again.low and space.reserve.stat().st_size == 1 * MB


KILLED = """
import os, sys
from usvd.mission.store import MissionStore
store = MissionStore.open(sys.argv[1])
store.fit_rack(4)
for i in range(5):
    store.put_task(f"t{i}", 47.0, 8.0 + i * 1e-4)
store.mark_active("t2")
os._exit(0)  # as kill -9: t2 left active, the WAL left as it is
"""


def killed_with_an_active_task(state_dir) -> None:
    subprocess.run([sys.executable, "-c", KILLED, str(state_dir)], check=True)


def test_store_opens_on_a_full_disk_and_recovers_once_there_is_room(disk):
    killed_with_an_active_task(disk)
    filler = fill(disk)
    with pytest.raises(sqlite3.OperationalError) as exc:  # what the daemon met before
        MissionStore(disk / "usvd.sqlite3").put_task("x", 47.0, 8.0)
    assert is_disk_full(exc.value)

    store = MissionStore.open(disk)  # no exception: the start goes on
    assert store.recovery_pending
    assert [t.task_id for t in store.tasks()] == ["t2", "t0", "t1", "t3", "t4"]  # nothing lost
    assert store.rack().bottles == 4
    store.fit_rack(4)  # the same rack: nothing to write, no error
    filler.unlink()
    assert store.recover() == ["t2"] and not store.recovery_pending
    t2 = store.get_task("t2")
    assert t2.status == TaskStatus.QUEUED and t2.front
    store.close()


def test_the_reserve_gives_a_cleanly_closed_store_room_to_open_and_recover(disk):
    space = DiskSpace(disk, min_free_bytes=1 * MB, reserve_bytes=1 * MB)
    assert not space.check().low
    killed_with_an_active_task(disk)
    MissionStore.open(disk, recover=False).close()  # a clean close: no WAL file left
    fill(disk)
    with pytest.raises(sqlite3.OperationalError):  # no byte for its WAL: it cannot even open
        MissionStore.open(disk)
    assert space.check().low  # what the daemon does first: the reserve given back
    store = MissionStore.open(disk)
    assert not store.recovery_pending and store.get_task("t2").front
    assert store.mark_active("t2").status == TaskStatus.ACTIVE  # the work held is written
    store.close()
