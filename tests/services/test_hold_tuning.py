"""While the boat holds a station, Rover's WP_RADIUS and LOIT_RADIUS are narrowed by PARAM_SET
and given back after, also by the next run when a daemon died holding one.

Against the simulated Rover in this process (real MAVLink over loopback TCP, its PARAM_*
protocol and parameter ranges).
"""

from __future__ import annotations

import asyncio
import json

import pytest

from usvd.autopilot import AutopilotLink
from usvd.services.hold_tuning import HoldTuning


def run(url: str, scenario):
    async def main():
        link = AutopilotLink(url, rates={})
        await link.start()
        try:
            await link.wait_connected(10)
            return await scenario(link)
        finally:
            await link.close()

    return asyncio.run(main())


async def until(tuning: HoldTuning, holding: bool, done, ticks: int = 100) -> None:
    """`want(holding)` every 50 ms tick until `done()`."""
    for _ in range(ticks):
        tuning.want(holding)
        if done():
            return
        await asyncio.sleep(0.05)
    raise AssertionError("never done")


def test_the_radii_are_narrowed_while_holding_and_given_back_after(sim, tmp_path):
    s, url = sim
    s.params["WP_RADIUS"], s.params["LOIT_RADIUS"] = 1.5, 3.0  # the owner's own
    saved = tmp_path / "hold_radii.json"
    events = []

    async def scenario(link):
        t = HoldTuning(link, 0.2, saved, lambda kind, msg, **k: events.append((kind, msg)))
        await until(t, True, lambda: t.applied)
        assert s.params["WP_RADIUS"] == pytest.approx(0.2)
        assert s.params["LOIT_RADIUS"] == pytest.approx(0.2)
        assert json.loads(saved.read_text()) == {"WP_RADIUS": 1.5, "LOIT_RADIUS": 3.0}
        t.want(True)  # held on: nothing sent again
        await until(t, False, lambda: t.saved is None)
        assert (s.params["WP_RADIUS"], s.params["LOIT_RADIUS"]) == (1.5, 3.0)
        assert not saved.exists() and not t.applied

    run(url, scenario)
    assert [k for k, _ in events] == ["hold_radii", "hold_radii"]
    assert "the autopilot's own radii back: WP_RADIUS 1.5 m, LOIT_RADIUS 3 m" in events[1][1]


def test_a_run_that_died_holding_is_undone_by_the_next_one(sim, tmp_path):
    s, url = sim
    s.params["WP_RADIUS"] = s.params["LOIT_RADIUS"] = 0.2  # left narrowed by a dead daemon
    saved = tmp_path / "hold_radii.json"
    saved.write_text(json.dumps({"WP_RADIUS": 2.0, "LOIT_RADIUS": 2.0}))

    async def scenario(link):
        t = HoldTuning(link, 0.2, saved)
        await until(t, False, lambda: t.saved is None)

    run(url, scenario)
    assert (s.params["WP_RADIUS"], s.params["LOIT_RADIUS"]) == (2.0, 2.0)
    assert not saved.exists()


def test_a_radius_the_autopilot_refuses_is_said_with_its_reason_and_never_counts_as_set(sim):
    s, url = sim
    events = []

    async def scenario(link):
        # LOIT_RADIUS may be 0..20 m: 25 is refused (WP_RADIUS takes it)
        t = HoldTuning(link, 25.0, None, lambda kind, msg, **k: events.append((kind, msg)))
        for _ in range(40):
            t.want(True)
            await asyncio.sleep(0.05)
        assert not t.applied
        return t

    t = run(url, scenario)
    assert s.params["LOIT_RADIUS"] == 2.0
    assert events and events[0][0] == "command_refused"
    assert "PARAM_SET LOIT_RADIUS=25: it stays 2" in events[0][1]
    assert t.saved == {"WP_RADIUS": 2.0, "LOIT_RADIUS": 2.0}  # to give back WP_RADIUS's 2 m
