"""The helm's store calls: a write the disk had no room for gets the reserve's bytes, once."""

import asyncio
import sqlite3
from types import SimpleNamespace

import pytest

from usvd.mission.helm import Helm


def full(calls: list, times: int):
    """A store write that finds the disk full `times` times, then succeeds."""

    def write(task_id):
        calls.append(task_id)
        if len(calls) <= times:
            raise sqlite3.OperationalError("database or disk is full")
        return f"{task_id} active"

    return write


def helm(reserve: bool) -> SimpleNamespace:
    released = []

    def free_reserve() -> bool:
        released.append(True)
        return reserve and len(released) == 1

    return SimpleNamespace(free_reserve=free_reserve, released=released)


def test_a_write_the_disk_had_no_room_for_is_tried_again_once_the_reserve_is_released():
    calls, h = [], helm(reserve=True)
    assert asyncio.run(Helm.stored(h, full(calls, 1), "k0")) == "k0 active"
    assert calls == ["k0", "k0"] and h.released == [True]


def test_without_a_reserve_to_release_or_full_again_the_error_is_the_callers():
    calls, h = [], helm(reserve=False)
    with pytest.raises(sqlite3.OperationalError, match="disk is full"):
        asyncio.run(Helm.stored(h, full(calls, 1), "k0"))
    assert calls == ["k0"]
    calls, h = [], helm(reserve=True)
    with pytest.raises(sqlite3.OperationalError, match="disk is full"):
        asyncio.run(Helm.stored(h, full(calls, 2), "k0"))
    assert calls == ["k0", "k0"]  # once more only


def test_other_store_errors_are_not_retried():
    calls, h = [], helm(reserve=True)

    def locked(task_id):
        calls.append(task_id)
        raise sqlite3.OperationalError("database is locked")

    with pytest.raises(sqlite3.OperationalError, match="locked"):
        asyncio.run(Helm.stored(h, locked, "k0"))
    assert calls == ["k0"] and h.released == []
