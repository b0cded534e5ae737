"""A boat whose state directory fills (a real tmpfs of a few MB as the state directory): the
daemon says so (status, a `disk_full` event with the bytes free, the log), refuses new work
with that reason, finishes the stations it holds; killed with `kill -9` on a disk with no byte
left it starts again, waits for room to recover and then finishes the rest; nothing lost."""

from __future__ import annotations

import signal

import pytest

from sim.demo import pick_points
from tests.e2e.conftest import add_points
from tests.small_disk import fill, small_disk

KB = 1024
STORAGE = {"storage.min_free_bytes": 1024 * KB, "storage.reserve_bytes": 512 * KB}


def storage(shore) -> dict:
    return (shore.latest_status() or {}).get("storage") or {}


@pytest.mark.timeout(600)  # two daemon starts and three stations on a shared machine
def test_full_disk_refuses_new_work_finishes_what_it_holds_and_survives_kill_9(
    make_stack, small_lake
):
    stack = make_stack(small_lake, extra=STORAGE)
    with small_disk(stack.workdir / "state", "4m") as state:
        stack.start_sim()
        stack.start_daemon()
        shore = make_stack.shore(stack)
        assert shore.wait(lambda: storage(shore).get("low") is False, 120), shore.latest_status()
        assert (state / "reserve").stat().st_size == 512 * KB
        held = add_points(stack, shore, small_lake, 3, seed=11)

        filler = fill(state)  # logs, water data: the card is full
        assert shore.wait(lambda: storage(shore).get("low") is True, 15)
        full = shore.kinds("disk_full")
        assert len(full) == 1 and full[0]["severity"] == "error"
        assert full[0]["data"]["free_bytes"] == storage(shore)["free_bytes"] > 0  # the reserve
        assert str(full[0]["data"]["free_bytes"]) in full[0]["message"]
        lat, lon = stack.cell_latlon(pick_points(small_lake, 4, 8.0, seed=12)[-1])
        reply = shore.rpc("sample_add", {"task_id": "new1", "lat": lat, "lon": lon})
        assert reply["ok"] is False
        assert "full" in reply["error"] and "bytes free" in reply["error"], reply

        # the held stations go on; one sampled, then kill -9 with the disk at its last byte
        assert shore.wait(lambda: len(shore.kinds("sample_taken")) >= 1, 180)
        stack.daemon.send_signal(signal.SIGKILL)
        assert stack.daemon.wait(10) == -signal.SIGKILL
        fill(state, "filler2")
        n_status = len(shore.status)
        stack.start_daemon()
        assert shore.wait(lambda: len(shore.status) > n_status, 180), "restarted daemon not heard"
        assert shore.wait(lambda: storage(shore).get("low") is True, 15)
        # the restarted daemon says it again: in its log, and as an event (sent once the bus
        # is up; a shore whose subscription has not matched the new session yet misses it,
        # the status above is what it hears for sure)
        log = (stack.workdir / "daemon.log").read_text(errors="replace")
        said = [ln for ln in log.splitlines() if "disk_full: " in ln and "bytes free" in ln]
        assert len(said) == 2, said
        assert "0 bytes free" in said[1]

        for f in (filler, state / "filler2"):
            f.unlink()
        assert shore.wait(lambda: storage(shore).get("low") is False, 15)
        assert shore.kinds("disk_ok")
        assert shore.wait(lambda: shore.latest_status()["queue_length"] == 0, 240)
        samples = shore.rpc("samples")["samples"]
        ok = sorted(s["task_id"] for s in samples if s["status"] == "ok")
        assert ok == sorted(held)  # every held station sampled once, nothing lost
        assert not any(s["status"] == "pumping" for s in samples)
        assert shore.rpc("sample_add", {"task_id": "new1", "lat": lat, "lon": lon})["ok"]
        stack.close()  # the processes off the tmpfs before it is unmounted
