"""The dashboard's fleet state from the boats' own messages: plain data, no sessions."""

from __future__ import annotations

import json

import numpy as np
import pytest

from usvd.dashboard.state import GONE, LIVE, STALE, TRACK_STEP_M, Fleet
from usvd.geo import LocalFrame
from usvd.messages import (
    EventMsg,
    FleetEvent,
    FleetStationState,
    FleetStatusMsg,
    MapDelta,
    MapSnapshot,
    PathMsg,
    PoseMsg,
    StatusMsg,
)

V = "b1"
DATUM = (47.0, 8.0)


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def pose(x: float, y: float, vessel_id: str = V) -> bytes:
    lat, lon = LocalFrame(*DATUM).to_geodetic(x, y)
    return PoseMsg(
        vessel_id=vessel_id, time=1.0, lat=lat, lon=lon, x=x, y=y, heading_deg=90, speed_m_s=1
    ).to_json()


def snapshot(cells: np.ndarray, version: int = 4, revealed=None) -> MapSnapshot:
    return MapSnapshot.from_cells(
        cells, revealed=revealed, vessel_id=V, version=version, resolution_m=2.0,
        origin_x_m=0.0, origin_y_m=0.0, datum_lat=DATUM[0], datum_lon=DATUM[1],
    )  # fmt: skip


@pytest.fixture
def fleet():
    return Fleet(stale_after_s=3.0, clock=Clock())


def test_status_path_and_events_reach_every_browser_as_they_came(fleet):
    st = StatusMsg(vessel_id=V, mission_state="transit", queue_length=2).to_json()
    out = fleet.apply("status", V, st)
    assert [m["type"] for m in out] == ["presence", "status"]
    assert out[0]["link"] == LIVE and out[1]["data"] == json.loads(st)
    path = PathMsg(
        vessel_id=V, reason="task_start", planner="hybrid", planner_reason="initial",
        planning_ms=3.0, length_m=10.0, waypoints=[],
    ).to_json()  # fmt: skip
    assert fleet.apply("path", V, path)[0]["data"]["planner_reason"] == "initial"
    ev = EventMsg(vessel_id=V, seq=1, kind="failsafe", severity="warning", message="gps").to_json()
    assert fleet.apply("events", V, ev)[0] == {"type": "event", "vessel": V, "data": json.loads(ev)}
    snap = fleet.snapshot()["vessels"][0]
    assert snap["status"]["mission_state"] == "transit" and snap["events"][0]["kind"] == "failsafe"
    assert snap["path"]["planner"] == "hybrid" and snap["link"] == LIVE


def test_the_track_grows_by_steps_not_by_every_pose(fleet):
    for x in np.arange(0.0, 5.0, 0.1):
        fleet.apply("pose", V, pose(float(x), 0.0))
    track = fleet.snapshot()["vessels"][0]["track"]
    assert track[0] == [0.0, 0.0] and len(track) == pytest.approx(5.0 / TRACK_STEP_M, abs=1)
    assert all(np.diff(np.array(track)[:, 0]) >= TRACK_STEP_M - 1e-9)
    assert fleet.vessels[V].pose["x"] == pytest.approx(4.9)


@pytest.mark.parametrize(
    "kind,payload,reason",
    [
        ("status", b"{not json", "payload is not JSON"),
        ("status", b'{"schema": 1, "vessel_id": "b1", "mission_state": NaN}', "NaN is not valid"),
        ("pose", b'{"schema": 1, "vessel_id": "b1", "x": 1}', "lat: Field required"),
        ("status", StatusMsg(vessel_id="other", mission_state="idle").to_json(), "'other' on"),
        ("events", b'{"schema": 1, "vessel_id": "b1", "kind": "x", "extra": 1}', "unknown field"),
    ],
)
def test_a_bad_message_changes_nothing_and_is_counted_with_its_reason(fleet, kind, payload, reason):
    fleet.apply("status", V, StatusMsg(vessel_id=V, mission_state="idle").to_json())
    before = fleet.snapshot()
    [out] = fleet.apply(kind, V, payload)
    assert out["type"] == "bad" and reason in out["reason"], out
    after = fleet.snapshot()
    assert after["vessels"][0].pop("bad") == {kind: {"count": 1, "last": out["reason"]}}
    before["vessels"][0].pop("bad")
    assert after == before


def test_a_silent_boat_turns_stale_then_gone_and_comes_back_live(fleet):
    clock = fleet.clock
    fleet.set_alive(V, True)
    fleet.apply("pose", V, pose(1.0, 1.0))
    assert fleet.vessels[V].link == LIVE and fleet.tick() == []
    clock.t += 3.5
    [m] = fleet.tick()
    assert (m["type"], m["link"], m["age_s"]) == ("presence", STALE, 3.5)
    assert fleet.tick() == []  # told once
    assert fleet.set_alive(V, False)[0]["link"] == GONE
    assert fleet.snapshot()["vessels"][0]["link"] == GONE
    fleet.vessels[V].wants.clear()
    out = fleet.set_alive(V, True)  # restarted: everything is fetched again
    assert out[0]["link"] == LIVE and fleet.vessels[V].wants == {"map", "tasks", "samples"}


def test_map_then_deltas_revealed_and_a_gap_asks_for_the_map_again(fleet):
    fleet.apply("status", V, StatusMsg(vessel_id=V, mission_state="idle").to_json())  # live
    cells = np.full((10, 12), 2, dtype=np.uint8)
    out = fleet.set_chart(V, snapshot(cells, version=4))
    assert out == [{"type": "chart", "vessel": V, "chart": fleet.vessels[V].chart.header()}]
    assert "map" not in fleet.vessels[V].wants
    d = MapDelta(vessel_id=V, base_version=4, version=5, rows=[1, 2], cols=[3, 4], values=[0, 1])
    [m] = fleet.apply("map/delta", V, d.to_json())
    assert m["type"] == "chart_delta" and m["version"] == 5
    chart = fleet.vessels[V].chart
    assert chart.cells[1, 3] == 0 and chart.cells[2, 4] == 1 and chart.revealed.sum() == 2
    assert fleet.apply("map/delta", V, d.to_json()) == []  # already in: nothing new
    gap = MapDelta(vessel_id=V, base_version=7, version=8, rows=[0], cols=[0], values=[0])
    assert [m["type"] for m in fleet.apply("map/delta", V, gap.to_json())] == []
    assert "map" in fleet.vessels[V].wants and chart.version == 5 and chart.cells[0, 0] == 2
    off = MapDelta(vessel_id=V, base_version=5, version=6, rows=[10], cols=[0], values=[0])
    [bad] = fleet.apply("map/delta", V, off.to_json())
    assert bad["type"] == "bad" and "off the 10x12 map" in bad["reason"] and chart.version == 5


def test_the_boats_revealed_mask_is_kept(fleet):
    cells = np.zeros((10, 12), dtype=np.uint8)
    revealed = np.zeros_like(cells, dtype=bool)
    revealed[2, 3] = True
    fleet.set_chart(V, snapshot(cells, revealed=revealed))
    assert fleet.vessels[V].chart.revealed[2, 3] and fleet.vessels[V].chart.revealed.sum() == 1


def test_tasks_are_placed_on_the_chart_once_it_is_known(fleet):
    lat, lon = LocalFrame(*DATUM).to_geodetic(6.0, 8.0)
    task = {"task_id": "p1", "lat": lat, "lon": lon, "status": "queued"}
    [m] = fleet.set_tasks(V, [task])
    assert m["data"] == [task]  # no chart yet: no x, y
    out = fleet.set_chart(V, snapshot(np.zeros((10, 12), dtype=np.uint8)))
    [placed] = out[-1]["data"]
    assert out[-1]["type"] == "tasks" and (placed["x"], placed["y"]) == (6.0, 8.0)
    [bad] = fleet.set_tasks(V, [{"task_id": "p2", "lat": None, "lon": 1.0}])
    assert bad["type"] == "bad" and fleet.vessels[V].tasks == [placed]


def test_the_boat_says_when_its_queue_or_samples_moved(fleet):
    v = fleet.vessel(V)
    fleet.apply("status", V, StatusMsg(vessel_id=V, mission_state="idle").to_json())
    v.wants.clear()
    fleet.apply("status", V, StatusMsg(vessel_id=V, mission_state="idle").to_json())
    assert v.wants == set()
    fleet.apply("status", V, StatusMsg(vessel_id=V, mission_state="idle", queue_length=1).to_json())
    assert v.wants == {"tasks"}
    v.wants.clear()
    ev = EventMsg(vessel_id=V, kind="sample_taken", task_id="p1").to_json()
    fleet.apply("events", V, ev)
    assert v.wants == {"tasks", "samples"}


def test_the_autopilots_fence_is_drawn_in_chart_metres_and_a_new_one_fetches_the_map(fleet):
    frame = LocalFrame(*DATUM)
    ring = [(2.0, 2.0), (20.0, 2.0), (20.0, 16.0), (2.0, 16.0)]
    fence = {
        "polygons": [{"inclusion": True, "polygon": [list(frame.to_geodetic(*p)) for p in ring]}],
        "circles": [{"inclusion": False, "circle": {"center": list(frame.to_geodetic(8, 8)),
                                                    "radius": 3.0}}],
    }  # fmt: skip
    snap = snapshot(np.zeros((10, 12), dtype=np.uint8)).model_copy(update={"fence": fence})
    [m] = fleet.set_chart(V, snap)
    poly, circle = m["chart"]["fence"]
    assert poly["inclusion"] and np.allclose(poly["ring"], ring, atol=1e-6)
    assert not circle["inclusion"] and np.allclose(circle["center"], (8, 8), atol=1e-6)
    assert circle["radius"] == 3.0
    v = fleet.vessels[V]
    v.wants.clear()
    fleet.apply("events", V, EventMsg(vessel_id=V, kind="fence", message="new fence").to_json())
    assert v.wants == {"map"}
    bad = snapshot(np.zeros((10, 12), dtype=np.uint8)).model_copy(
        update={"fence": {"polygons": [{"inclusion": True, "polygon": [[0, 0], [1, 1]]}]}}
    )
    [out] = fleet.set_chart(V, bad)
    assert out["type"] == "bad" and "fence" in out["reason"]


def fleet_status(events: list[dict], fleet_name: str = "fleet", **kw) -> bytes:
    station = FleetStationState(station_id="s1", campaign="c1", lat=47.0, lon=8.0,
                                status="assigned", boat="b1", order=1, epoch=2)  # fmt: skip
    return FleetStatusMsg(fleet=fleet_name, stations=[station], eta_s=120.0,
                          events=[FleetEvent(**e) for e in events], **kw).to_json()  # fmt: skip


def ev(seq: int, kind: str = "assigned") -> dict:
    return {"seq": seq, "utc": 1.0, "kind": kind, "message": f"s1 -> b1 (epoch {seq})",
            "station": "s1", "boat": "b1"}  # fmt: skip


def test_the_fleet_services_status_is_kept_and_each_of_its_events_listed_once(fleet):
    out = fleet.apply_fleet(fleet_status([ev(1), ev(2)]))
    assert [m["type"] for m in out] == ["fleet_events", "fleet"]
    assert out[1]["data"]["eta_s"] == 120.0 and "events" not in out[1]["data"]
    assert [e["seq"] for e in out[0]["data"]] == [1, 2]
    # the next status repeats the last events: only the new one is listed
    out = fleet.apply_fleet(fleet_status([ev(2), ev(3, "reassigned")]))
    assert [e["kind"] for e in out[0]["data"]] == ["reassigned"]
    assert [m["type"] for m in fleet.apply_fleet(fleet_status([ev(2), ev(3)]))] == ["fleet"]
    snap = fleet.snapshot()["fleet"]
    assert [e["seq"] for e in snap["events"]] == [1, 2, 3]
    assert snap["status"]["stations"][0]["order"] == 1 and snap["age_s"] == 0.0
    assert fleet.vessels == {}  # the fleet service is no boat
    # a new store numbers from 1 again: its events start the list anew
    fleet.apply_fleet(fleet_status([ev(1, "campaign_loaded")]))
    assert [e["kind"] for e in fleet.snapshot()["fleet"]["events"]] == ["campaign_loaded"]


@pytest.mark.parametrize(
    "payload, why",
    [
        (b"{not json", "payload is not JSON"),
        (b'{"schema": 1, "fleet": "fleet", "eta_s": NaN}', "NaN"),
        (b'{"schema": 1, "fleet": "fleet", "stations": [{"station_id": "s"}]}', "campaign"),
        (None, "fleet 'other' on usv/fleet/status"),
    ],
)
def test_a_bad_fleet_status_changes_nothing_and_is_counted(fleet, payload, why):
    fleet.apply_fleet(fleet_status([ev(1)]))
    before = fleet.snapshot()["fleet"]
    out = fleet.apply_fleet(payload if payload is not None else fleet_status([], "other"))
    assert out[0]["type"] == "fleet_bad" and why in out[0]["reason"], out
    after = fleet.snapshot()["fleet"]
    assert after["status"] == before["status"] and after["events"] == before["events"]
    assert after["bad"]["count"] == 1
