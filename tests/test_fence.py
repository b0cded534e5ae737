"""The geofence as ArduPilot stores it: mission items -> zones -> no-go cells and point checks."""

import json

import numpy as np
import pytest

from usvd.fence import (
    CIRCLE_EXCLUSION,
    CIRCLE_INCLUSION,
    POLYGON_EXCLUSION,
    POLYGON_INCLUSION,
    RETURN_POINT,
    Fence,
    FenceError,
    FenceItem,
)
from usvd.geo import LocalFrame
from usvd.grid import FREE, OccupancyGrid

FRAME = LocalFrame(47.0, 8.0)


def items(command, points, param1=None):
    return [FenceItem(command, *FRAME.to_geodetic(x, y), param1 or len(points)) for x, y in points]


SQUARE = [(0.0, 0.0), (40.0, 0.0), (40.0, 40.0), (0.0, 40.0)]
HOLE = [(10.0, 10.0), (20.0, 10.0), (20.0, 20.0), (10.0, 20.0)]


def grid(n=50):
    """1 m cells, cell (0, 0) centred 5 m south-west of the datum."""
    return OccupancyGrid(np.full((n, n), FREE, dtype=np.uint8), 1.0, (-5.0, -5.0))


def test_items_as_ardupilot_sends_them_become_zones_and_back():
    fence_items = (
        [FenceItem(RETURN_POINT, *FRAME.to_geodetic(5, 5))]
        + items(POLYGON_INCLUSION, SQUARE)
        + items(POLYGON_EXCLUSION, HOLE)
        + [FenceItem(CIRCLE_EXCLUSION, *FRAME.to_geodetic(30, 30), 3.0)]
    )
    fence = Fence.from_items(fence_items)
    kinds = [(z.inclusion, len(z.vertices), z.radius_m) for z in fence.zones]
    assert kinds == [(True, 4, 0.0), (False, 4, 0.0), (False, 0, 3.0)]
    assert Fence.from_items(fence.items()) == fence  # the return point is no zone
    assert Fence.from_json(json.loads(json.dumps(fence.to_json()))) == fence


@pytest.mark.parametrize(
    "bad, says",
    [
        (items(POLYGON_INCLUSION, SQUARE[:3], param1=4), "polygon of 4 vertices, 3 found"),
        (items(POLYGON_INCLUSION, SQUARE[:2]), "polygon of 2 vertices"),
        (items(POLYGON_INCLUSION, SQUARE[:2]) + items(POLYGON_EXCLUSION, SQUARE[2:], 4), "found"),
        ([FenceItem(CIRCLE_INCLUSION, 47.0, 8.0, 0.0)], "circle radius"),
        ([FenceItem(CIRCLE_INCLUSION, float("nan"), 8.0, 5.0)], "not on Earth"),
        ([FenceItem(16, 47.0, 8.0, 0.0)], "not a fence item"),
    ],
)
def test_a_broken_fence_is_refused_naming_the_item(bad, says):
    with pytest.raises(FenceError, match=says):
        Fence.from_items(bad)


def test_outside_the_inclusion_and_inside_the_exclusion_is_no_go():
    fence = Fence.from_items(items(POLYGON_INCLUSION, SQUARE) + items(POLYGON_EXCLUSION, HOLE))
    g = grid()
    no_go = fence.no_go(FRAME, g)

    def at(x, y):
        r, c = g.cell_of(x, y)
        return bool(no_go[r, c])

    assert at(-3, 20) and at(44, 20) and at(20, 43)  # outside the square
    assert at(15, 15) and at(10, 15)  # inside the hole, and its edge
    assert not at(5, 5) and not at(30, 30) and not at(25, 15)
    assert at(0, 20) and at(40, 20)  # a cell the edge touches is no-go
    assert fence.contains(FRAME, *FRAME.to_geodetic(5, 5))
    assert not fence.contains(FRAME, *FRAME.to_geodetic(15, 15))
    assert not fence.contains(FRAME, *FRAME.to_geodetic(45, 5))
    assert not Fence().no_go(FRAME, g).any() and Fence().contains(FRAME, 47.0, 8.0)


def test_a_circle_inclusion_fence():
    fence = Fence.from_items([FenceItem(CIRCLE_INCLUSION, *FRAME.to_geodetic(20, 20), 10.0)])
    g = grid()
    no_go = fence.no_go(FRAME, g)
    free = np.argwhere(~no_go)
    xy = np.array([g.cell_to_xy(r, c) for r, c in free])
    assert np.hypot(xy[:, 0] - 20, xy[:, 1] - 20).max() <= 10.0  # every free cell inside
    assert no_go.sum() < g.cells.size - 250  # and most of the circle is free (pi 10^2 = 314)


def test_qgroundcontrol_plan_files(tmp_path):
    fence = Fence.from_items(items(POLYGON_INCLUSION, SQUARE))
    plan = tmp_path / "a.plan"
    plan.write_text(json.dumps({"fileType": "Plan", "geoFence": fence.to_json()}))
    assert Fence.from_plan(plan) == fence
    for text, says in (("{", "a.plan"), ("[]", "not a JSON object"),
                       ('{"geoFence": {"polygons": [{"polygon": 5}]}}', "geoFence")):  # fmt: skip
        plan.write_text(text)
        with pytest.raises(FenceError, match=says):
            Fence.from_plan(plan)
