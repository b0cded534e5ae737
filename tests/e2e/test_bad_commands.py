"""Every bad shore command gets a `command_rejected` event naming the key and why, and changes
nothing; the same through `rpc/` gets the reason as its error reply."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from tests.e2e.conftest import running_stack
from usvd.grid import FREE, OBSTACLE, UNKNOWN


@pytest.fixture(scope="module")
def running(small_lake, tmp_path_factory):
    with running_stack(tmp_path_factory.mktemp("bad"), small_lake) as (stack, shore):
        yield stack, shore


def land_cell(world):
    return tuple(int(v) for v in np.argwhere(world.chart.cells == OBSTACLE)[0])


def enclosed_water(world):
    """A charted water cell not connected by water to the start, if the lake has one."""
    labels, _ = ndimage.label(np.isin(world.chart.cells, (FREE, UNKNOWN)))
    cells = np.argwhere((labels != labels[world.start]) & (labels > 0))
    return tuple(int(v) for v in cells[0]) if len(cells) else None


def rejection(shore, key, before):
    ok = shore.wait(lambda: len(shore.kinds("command_rejected")) > before, 10)
    assert ok, f"no rejection event for {key}"
    ev = shore.kinds("command_rejected")[before]
    assert ev["key"] == key and ev["severity"] == "warning"
    return ev["reason"]


def nothing_changed(shore):
    reply = shore.rpc("samples")
    assert reply["ok"] and reply["samples"] == [], reply
    st = shore.latest_status()
    assert st["queue_length"] == 0 and st["current_task"] is None


BAD_PUTS = [
    ("not-json", b"{lat: 1", "not JSON"),
    ("not-utf8", b"\xff\xfe\x00", "not UTF-8"),
    ("nan", b'{"lat": NaN, "lon": 149.1}', "not valid JSON"),
    ("array", b"[1, 2]", "JSON object"),
    ("missing", b'{"lat": -35.36}', "lon"),
    ("string-number", b'{"lat": "-35.36", "lon": 149.16}', "lat"),
    ("unknown-field", b'{"lat": -35.36, "lon": 149.16, "depth": 1}', "unknown field"),
    ("out-of-range", b'{"lat": 95.0, "lon": 149.16}', "lat"),
]


@pytest.mark.parametrize("task, payload, why", BAD_PUTS, ids=[b[0] for b in BAD_PUTS])
def test_malformed_sample_puts_are_rejected_and_change_nothing(running, task, payload, why):
    stack, shore = running
    key = shore.keys.sample(task)
    before = len(shore.kinds("command_rejected"))
    shore.put(key, payload)
    assert why in rejection(shore, key, before)
    nothing_changed(shore)


def test_points_off_the_chart_on_land_or_unreachable_are_rejected(running, small_lake):
    stack, shore = running
    cases = [("off-chart", stack.frame.to_geodetic(-500.0, -500.0), "off the chart")]
    cases.append(("on-land", stack.cell_latlon(land_cell(small_lake)), "on land"))
    pocket = enclosed_water(small_lake)
    if pocket is not None:
        cases.append(("pocket", stack.cell_latlon(pocket), "cannot be reached"))
    for task, (lat, lon), why in cases:
        key = shore.keys.sample(task)
        before = len(shore.kinds("command_rejected"))
        shore.put(key, f'{{"lat": {lat}, "lon": {lon}}}')
        assert why in rejection(shore, key, before), task
        before = len(shore.kinds("command_rejected"))
        reply = shore.rpc("sample_add", {"task_id": task, "lat": lat, "lon": lon})
        assert not reply["ok"] and why in reply["error"]
        assert why in rejection(shore, shore.keys.rpc("sample_add"), before)
    nothing_changed(shore)


def test_unknown_tasks_and_verbs_are_rejected(running):
    stack, shore = running
    before = len(shore.kinds("command_rejected"))
    shore.delete(shore.keys.sample("nosuch"))
    assert "no task nosuch" in rejection(shore, shore.keys.sample("nosuch"), before)
    before = len(shore.kinds("command_rejected"))
    reply = shore.rpc("sample_cancel", {"task_id": "nosuch"})
    assert not reply["ok"] and "no task nosuch" in reply["error"]
    assert "no task nosuch" in rejection(shore, shore.keys.rpc("sample_cancel"), before)
    before = len(shore.kinds("command_rejected"))
    shore.put(shore.keys.cmd("fly"), b"{}")
    assert "unknown command" in rejection(shore, shore.keys.cmd("fly"), before)
    before = len(shore.kinds("command_rejected"))
    shore.put(shore.keys.cmd("resume"), b"{}")  # nothing paused
    assert "nothing to resume" in rejection(shore, shore.keys.cmd("resume"), before)
    before = len(shore.kinds("command_rejected"))
    assert not shore.rpc("bogus")["ok"]
    assert "unknown rpc" in rejection(shore, shore.keys.rpc("bogus"), before)
    nothing_changed(shore)
    assert shore.latest_status()["mission_state"] == "idle"


def test_a_good_command_after_the_bad_ones_is_accepted(running, small_lake):
    stack, shore = running
    from sim.demo import pick_points

    lat, lon = stack.cell_latlon(pick_points(small_lake, 1, clearance_m=7.0)[0])
    reply = shore.rpc("sample_add", {"task_id": "good", "lat": lat, "lon": lon})
    assert reply["ok"] and reply["result"] == "added"
    assert shore.wait(lambda: shore.latest_status()["current_task"] == "good", 30)
    # cancelling it stops the boat going there and leaves nothing queued
    assert shore.rpc("sample_cancel", {"task_id": "good"})["ok"]
    assert shore.wait(
        lambda: (
            shore.latest_status()["queue_length"] == 0
            and shore.latest_status()["current_task"] is None
        ),
        10,
    )
