"""Bus payloads: strict command validation, schema version, NaN never on the wire, map codecs."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from usvd.grid import OccupancyGrid
from usvd.messages import (
    CampaignCommand,
    CommandRejected,
    EventMsg,
    MapDelta,
    MapSnapshot,
    PoseMsg,
    RpcReply,
    SampleCommand,
    StatusMsg,
    VerbCommand,
    keys,
    parse_command,
)


def test_keys():
    k = keys("boat7")
    assert k.sample("t1") == "usv/boat7/cmd/sample/t1"
    assert (k.status, k.map_delta, k.rpc("pause"), k.alive) == (
        "usv/boat7/status",
        "usv/boat7/map/delta",
        "usv/boat7/rpc/pause",
        "usv/boat7/alive",
    )


def test_good_sample_command():
    c = parse_command(SampleCommand, b'{"schema": 1, "lat": -35.5, "lon": 149, "hold_s": 20}')
    assert (c.lat, c.lon, c.hold_s, c.priority, c.task_id) == (-35.5, 149.0, 20.0, 0, None)


@pytest.mark.parametrize(
    "payload,reason",
    [
        (b"", "empty payload"),
        (b'{"lat": Infinity, "lon": 1}', "Infinity is not valid JSON"),
        (b'{"lat": -Infinity, "lon": 1}', "-Infinity is not valid JSON"),
        (b'{"lat": 1, "lon": 1, "priority": 1.5}', "priority: Input should be a valid integer"),
        (b'{"lat": 1, "lon": 1, "priority": true}', "priority: Input should be a valid integer"),
        (b'{"lat": 1, "lon": 1, "priority": 1e400}', "priority: Input should be a valid integer"),
        (
            b'{"lat": 1, "lon": 1, "priority": 9223372036854775808}',
            "priority: Input should be less",
        ),
        (b'{"lat": 1, "lon": 1, "pump_s": 0}', "pump_s: Input should be greater than 0"),
        (b'{"lat": 1, "lon": 1, "task_id": ""}', "task_id: String should match"),
        (b'{"lat": null, "lon": 1}', "lat: Input should be a valid number"),
        (b'"just a string"', "must be a JSON object, got str"),
    ],
)
def test_bad_sample_commands(payload, reason):
    with pytest.raises(CommandRejected) as e:
        parse_command(SampleCommand, payload)
    assert reason in e.value.reason


def test_verb_payload_may_be_empty():
    assert parse_command(VerbCommand, b"", allow_empty=True).reason is None
    assert parse_command(VerbCommand, b"  ", allow_empty=True).reason is None
    with pytest.raises(CommandRejected, match="unknown field"):
        parse_command(VerbCommand, b'{"speed": 3}', allow_empty=True)


def test_outgoing_nan_is_null_and_schema_is_written():
    p = PoseMsg(
        vessel_id="v",
        time=1.0,
        lat=1.0,
        lon=2.0,
        x=math.nan,
        y=math.inf,
        heading_deg=0.0,
        speed_m_s=0.0,
    )
    d = json.loads(p.to_json())  # strict JSON: would fail on NaN
    assert d["schema"] == 1 and d["x"] is None and d["y"] is None


def test_event_data_with_numpy_values_serialises():
    ev = EventMsg(
        vessel_id="v",
        kind="obstacle_found",
        data={"cells": np.int64(7), "at": np.array([1.5, 2.0])},
    )
    assert json.loads(ev.to_json())["data"] == {"cells": 7, "at": [1.5, 2.0]}


def test_status_round_trip():
    st = StatusMsg(vessel_id="v", mission_state="transit", queue_length=3)
    again = StatusMsg.model_validate_json(st.to_json())
    assert again == st


def test_rpc_reply_carries_extra_fields_and_omits_none():
    assert json.loads(RpcReply(ok=True, task_id="a").to_json()) == {
        "schema": 1,
        "ok": True,
        "task_id": "a",
    }
    assert json.loads(RpcReply(ok=False, error="no").to_json()) == {
        "schema": 1,
        "ok": False,
        "error": "no",
    }


def test_map_snapshot_and_delta_round_trip():
    rng = np.random.default_rng(1)
    cells = rng.integers(0, 3, size=(300, 200), dtype=np.uint8)
    grid = OccupancyGrid(cells.copy(), resolution=0.5, origin=(-10.0, 5.0))
    snap = MapSnapshot.from_grid(grid, vessel_id="v", datum_lat=1.0, datum_lon=2.0)
    back = MapSnapshot.model_validate_json(snap.to_json())
    assert np.array_equal(back.to_cells(), cells)
    assert (back.resolution_m, back.origin_x_m, back.origin_y_m) == (0.5, -10.0, 5.0)
    after = cells.copy()
    after[10:12, 20:25] = 1
    after[0, 0] = 2 if after[0, 0] != 2 else 0
    delta = MapDelta.from_changes(cells, after, vessel_id="v", base_version=0, version=1)
    assert len(delta.rows) == int((cells != after).sum())
    mirror = back.to_cells()
    MapDelta.model_validate_json(delta.to_json()).apply(mirror)
    assert np.array_equal(mirror, after)


def test_map_snapshot_carries_the_revealed_mask_when_given():
    cells = np.zeros((40, 30), dtype=np.uint8)
    revealed = np.zeros_like(cells, dtype=bool)
    revealed[3, 4] = revealed[39, 29] = True
    snap = MapSnapshot.from_cells(
        cells, revealed=revealed, vessel_id="v", version=1, resolution_m=1.0,
        origin_x_m=0.0, origin_y_m=0.0, datum_lat=0.0, datum_lon=0.0,
    )  # fmt: skip
    back = MapSnapshot.model_validate_json(snap.to_json())
    assert np.array_equal(back.to_revealed(), revealed)
    bare = MapSnapshot.from_cells(
        cells, vessel_id="v", version=1, resolution_m=1.0,
        origin_x_m=0.0, origin_y_m=0.0, datum_lat=0.0, datum_lon=0.0,
    )  # fmt: skip
    assert bare.revealed is None and not bare.to_revealed().any()


def test_a_campaign_payload_is_checked_station_by_station():
    good = {
        "name": "lake",
        "stations": [{"task_id": "a", "lat": 47.0, "lon": 8.0, "where": "line 2"}],
    }
    cmd = parse_command(CampaignCommand, json.dumps(good).encode())
    assert cmd.stations[0].where == "line 2" and not cmd.keep_order
    for bad, reason in [
        ({**good, "stations": []}, "stations: List should have at least 1 item"),
        ({**good, "stations": [{"lat": 47.0, "lon": 8.0}]}, "stations.0.task_id: Field required"),
        ({**good, "name": "a/b"}, "name: String should match pattern"),
        ({**good, "cruise_speed_m_s": 0}, "cruise_speed_m_s: Input should be greater than 0"),
    ]:
        with pytest.raises(CommandRejected, match=reason):
            parse_command(CampaignCommand, json.dumps(bad).encode())
