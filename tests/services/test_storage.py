"""The storage watch in a real `Daemon` whose state directory is a real small tmpfs: filled,
it says so once (event with the bytes free), refuses new points and campaigns with that
reason and writes nothing; with room again, it says so and takes them."""

from __future__ import annotations

import asyncio

import pytest

from tests.small_disk import fill, small_disk
from usvd.config import load_config
from usvd.daemon import Daemon
from usvd.messages import CampaignCommand, CommandRejected, SampleCommand

KB = 1024


async def settle(d: Daemon, t: float) -> float:
    """Two of the watch's checks (one measures in a worker thread, the next applies it)."""
    loop = asyncio.get_running_loop()
    for _ in range(2):
        t += 2.0
        d.storage.check(loop, t)
        await asyncio.sleep(0.3)
    return t


def test_a_full_state_directory_refuses_new_work_with_the_bytes_free(tmp_path):
    with small_disk(tmp_path / "state", "4m") as state:
        cfg = load_config(None, {
            "state_dir": str(state), "chart.datum_lat": 47.0, "chart.datum_lon": 8.0,
            "storage.min_free_bytes": 1024 * KB, "storage.reserve_bytes": 512 * KB,
        })  # fmt: skip
        d = Daemon(cfg)
        events: list[tuple[str, str, dict]] = []
        d.storage.event = lambda kind, msg, **data: events.append((kind, msg, data))
        point = SampleCommand(task_id="p1", lat=47.0001, lon=8.0001)
        campaign = CampaignCommand(name="c", stations=[{"task_id": "s1", "lat": 47.0, "lon": 8.0}])

        async def scenario() -> None:
            t = await settle(d, 0.0)
            assert not d.storage.status().low and events == []
            filler = fill(state)
            t = await settle(d, t)
            status = d.storage.status()
            assert status.low and status.free_bytes == 512 * KB  # the reserve, given back
            [(kind, msg, data)] = events
            assert kind == "disk_full" and data["free_bytes"] == status.free_bytes
            assert f"{status.free_bytes} bytes free" in msg
            for verb, cmd in ((d.shore.sample_put, point), (d.shore.campaign_load, campaign)):
                with pytest.raises(CommandRejected) as e:
                    await verb(cmd)
                assert "is full" in e.value.reason and "bytes free" in e.value.reason
            assert d.store.tasks() == []  # nothing written
            t = await settle(d, t)
            assert len(events) == 1  # said once
            filler.unlink()
            await settle(d, t)
            assert [k for k, _, _ in events] == ["disk_full", "disk_ok"]
            assert (await d.shore.sample_put(point))["result"] == "added"

        try:
            asyncio.run(scenario())
        finally:
            d.store.close()
