"""The daemon's queue order (`usvd.services.ordering` in a real `Daemon`, no processes): the
store's queue follows the computed order, and revealed obstacles re-order it, rate-limited."""

from __future__ import annotations

import asyncio
import logging
import re

import numpy as np
from pytest import approx

from usvd.config import load_config
from usvd.daemon import Daemon
from usvd.grid import FREE, OBSTACLE
from usvd.mission import TaskStatus


def daemon(tmp_path) -> Daemon:
    cfg = load_config(
        None,
        {
            "state_dir": str(tmp_path / "state"),
            "chart.resolution_m": 2.0,  # open water, 400 m a side around the datum
            "campaign.reorder_interval_s": 30.0,
        },
    )
    d = Daemon(cfg)
    d.inputs.home = (0.0, 0.0)  # no autopilot: the queue starts at home
    return d


def reordered(caplog, reason):
    return [
        r
        for r in caplog.records
        if r.getMessage().startswith(f"queue_reordered: queue ordered ({reason})")
    ]


def test_revealed_obstacles_re_order_the_queue_at_most_every_interval(tmp_path, caplog):
    caplog.set_level(logging.INFO, logger="usvd")
    d = daemon(tmp_path)
    known = d.known
    # west first in arrival order; east is nearer, so east goes first
    d.store.put_task("west", *d.frame.to_geodetic(-30.0, 0.0))
    d.store.put_task("east", *d.frame.to_geodetic(20.0, 0.0))
    wall_r = np.arange(*sorted(known.cell_of(0.0, y)[0] for y in (-199.0, 180.0)))
    wall_c = np.full(wall_r.size, known.cell_of(10.0, 0.0)[1])

    async def go():
        d.order.request("restart")
        await d.order._job
        first = [t.task_id for t in d.store.tasks(TaskStatus.QUEUED)]
        known.mark(wall_r, wall_c, OBSTACLE)  # a wall between home and east, open at the north
        d.order.map_changed(100.0)
        await d.order._job
        second = [t.task_id for t in d.store.tasks(TaskStatus.QUEUED)]
        known.mark(wall_r, wall_c, FREE)  # it was a glitch: east is near again
        d.order.map_changed(110.0)  # too soon: no re-order yet
        third = [t.task_id for t in d.store.tasks(TaskStatus.QUEUED)]
        d.order.map_changed(131.0)
        await d.order._job
        return first, second, third, [t.task_id for t in d.store.tasks(TaskStatus.QUEUED)]

    try:
        first, second, third, fourth = asyncio.run(go())
    finally:
        d.order.close()
        d.store.close()
    assert first == ["east", "west"] and second == ["west", "east"]
    assert third == second and fourth == ["east", "west"]
    [changed, back] = [distances(r) for r in reordered(caplog, "map_changed")]
    assert changed[0] > 5 * 70 and changed[1] < changed[0]  # east first now costs the way round
    # on the open map again: west first would be 30 + 50 m, east first 20 + 50 m (distances
    # are the old order's and the new one's on the map as it is now)
    assert back == (approx(80.0, abs=1), approx(70.0, abs=1))
    assert d.order.plan.distance_m == approx(back[1], abs=1)


def distances(record) -> tuple[float, float]:
    """The old and new planned distances of a queue_reordered log line."""
    old, new = re.search(r"(\d+) m -> (\d+) m", record.getMessage()).groups()
    return float(old), float(new)
