"""The dashboard's water layers with real Zenoh sessions and a real water store behind a
synthetic boat: the readings of a quantity packed for the page (and only the new ones on the
next ask), the interpolated surface over the boat's map, the latest values and instruments."""

from __future__ import annotations

import asyncio
import base64
import contextlib
import json

import numpy as np
import pytest

from sim.fleet import SyntheticBoat, survey
from tests.bus_daemon import free_port
from tests.dashboard.test_bridge import CHART, dashboard, eventually, feed_until, run
from usvd.dashboard.state import Fleet
from usvd.dashboard.water import QuantityHistory
from usvd.water.placed import PlacedReading
from usvd.water.store import WaterStore

pytestmark = pytest.mark.timeout(180)


def floats(b64: str) -> np.ndarray:
    return np.frombuffer(base64.b64decode(b64), "<f4")


@contextlib.asynccontextmanager
async def surveyed(tmp_path, n: int = 3000, publish: bool = False):
    """A boat with `n` stored readings (and one unplaced), a dashboard with its map; yields
    (boat, store, http)."""
    store = WaterStore.open(tmp_path)
    survey(store, CHART, 2.0, n)
    store.append([PlacedReading(1e5, "temperature", 9.0, "degC", "sonde", *[None] * 7)])
    port = free_port()
    zenoh = {"listen": [f"tcp/127.0.0.1:{port}"], "multicast_scouting": False}
    b = await SyntheticBoat("b1", CHART, 2.0, zenoh, water=store).start()
    stop = asyncio.Event()
    pub = asyncio.create_task(b.run(stop)) if publish else None
    try:
        async with dashboard(port) as http:
            await eventually(http, lambda vs: "b1" in vs and vs["b1"]["chart"])
            yield b, store, http
    finally:
        stop.set()
        if pub is not None:
            await pub
        await b.close()
        store.close()


def placed(store: WaterStore) -> np.ndarray:
    rows, cursor, out = None, None, []
    while True:
        rows, cursor = store.readings(quantity="temperature", limit=10_000, after=cursor)
        out += [(r.x, r.y, r.value, r.time) for r in rows if r.x is not None]
        if cursor is None:
            return np.array(out)


def test_a_layer_gets_every_placed_reading_then_only_the_new_ones(tmp_path):
    async def main():
        async with surveyed(tmp_path, n=25_000) as (b, store, http):
            async with http.get("/api/vessels/b1/water", params={"quantity": "temperature"}) as r:
                assert r.status == 200, await r.text()
                first = await r.json()
            want = placed(store)
            assert first["total"] == len(want) > 20_000 and first["start"] == 0
            assert first["unplaced"] == 1 and first["unit"] == "degC"
            got = np.column_stack([floats(first[c]) for c in ("x", "y", "value", "time")])
            assert got == pytest.approx(want.astype(np.float32), rel=1e-6)
            assert (first["min"], first["max"]) == pytest.approx(
                (want[:, 2].min(), want[:, 2].max())
            )
            store.append(
                [
                    PlacedReading(
                        2e5 + i,
                        "temperature",
                        20.0 + i,
                        "degC",
                        "sonde",
                        10.0,
                        12.0,
                        47.0,
                        8.0,
                        0.1,
                        0.0,
                        0.1,
                    )
                    for i in range(3)
                ]
            )
            params = {"quantity": "temperature", "from": str(first["total"])}
            async with http.get("/api/vessels/b1/water", params=params) as r:
                more = await r.json()
            assert (more["start"], more["total"]) == (first["total"], first["total"] + 3)
            assert floats(more["value"]).tolist() == [20.0, 21.0, 22.0]

    run(main())


def test_the_surface_lies_on_the_boats_water_and_spans_the_readings(tmp_path):
    async def main():
        async with surveyed(tmp_path, n=20_000) as (b, store, http):
            params = {"quantity": "temperature"}
            async with http.get("/api/vessels/b1/water/surface", params=params) as r:
                assert r.status == 200, await r.text()
                s = await r.json()
            grid = floats(s["values"]).reshape(s["rows"], s["cols"])
            res = s["resolution_m"]
            ys = s["north"] - (np.arange(s["rows"]) + 0.5) * res
            xs = s["west"] + (np.arange(s["cols"]) + 0.5) * res
            r = np.clip(np.rint(ys / 2.0).astype(int), 0, CHART.shape[0] - 1)
            c = np.clip(np.rint(xs / 2.0).astype(int), 0, CHART.shape[1] - 1)
            land = CHART[np.ix_(r, c)] == 1
            assert land.any() and np.isnan(grid[land]).all()
            v = placed(store)[:, 2]
            known = grid[np.isfinite(grid)]
            assert known.size > 0.5 * (~land).sum()
            assert v.min() - 1e-3 <= known.min() and known.max() <= v.max() + 1e-3
            assert (s["min"], s["unit"]) == (pytest.approx(float(known.min())), "degC")

    run(main())


def test_latest_values_and_instruments_reach_the_page(tmp_path):
    async def main():
        async with surveyed(tmp_path, n=100, publish=True) as (b, _, http):
            value = {"instrument": "sonde", "quantity": "temperature", "value": 14.5,
                     "unit": "degC", "time": 12.0}  # fmt: skip
            b.water_values = [value]
            b.instruments = [{"name": "sonde", "readings": 100, "latest": [value],
                              "stale": False, "unhealthy": True, "age_s": 0.4}]  # fmt: skip
            ws = await http.ws_connect("/ws")
            seen = await feed_until(ws, lambda m: m["type"] == "water", 15)
            assert seen[-1]["data"] == [value]
            vs = await eventually(http, lambda vs: vs["b1"]["water"] and
                                  vs["b1"]["status"]["instruments"])  # fmt: skip
            assert vs["b1"]["water"] == [value]
            assert vs["b1"]["status"]["instruments"][0]["unhealthy"] is True
            await ws.close()

    run(main())


def test_bad_asks_are_refused_with_the_reason(tmp_path):
    async def main():
        async with surveyed(tmp_path, n=100) as (b, _, http):
            for url, params, status, why in (
                ("/api/vessels/b1/water", {}, 400, "quantity"),
                ("/api/vessels/b1/water", {"quantity": "x", "from": "one"}, 400, "from"),
                ("/api/vessels/nobody/water", {"quantity": "ph"}, 404, "nobody"),
                ("/api/vessels/b1/water/surface", {"quantity": "ph"}, 404, "no placed reading"),
            ):
                async with http.get(url, params=params) as r:
                    assert r.status == status and why in await r.text(), (url, params)
            b.water.close()  # the boat's store fails: its refusal comes back, the bridge lives
            async with http.get("/api/vessels/b1/water", params={"quantity": "ph"}) as r:
                assert r.status == 502 and "rpc/water" in await r.text()

    run(main())


def test_a_history_keeps_placed_readings_of_its_quantity_and_counts_the_rest():
    h = QuantityHistory("ph")
    ok = {"id": 7, "quantity": "ph", "value": 7.5, "unit": "pH", "time": 1.0, "x": 1.0, "y": 2.0}
    rows = [ok, {**ok, "id": 9, "x": None}, {**ok, "id": 8, "quantity": "depth"},
            {"value": "7"}, "garbage", {**ok, "id": 10, "value": None}]  # fmt: skip
    assert h.add_page(rows) == 1
    assert (len(h), h.unplaced, h.bad, h.cursor, h.unit) == (1, 1, 4, 10, "pH")
    p = h.packed(5)
    assert (p["start"], p["total"], floats(p["value"]).size) == (1, 1, 0)


def test_water_messages_keep_the_latest_value_per_instrument_and_quantity():
    fleet = Fleet()
    value = {"instrument": "sonde", "quantity": "ph", "value": 7.5, "unit": "pH", "time": 3.0}
    msg = {"schema": 1, "vessel_id": "b1", "time": 1.0, "values": [value]}
    [_, out] = fleet.apply("water", "b1", json.dumps(msg).encode())
    assert out == {"type": "water", "vessel": "b1", "data": [value]}
    newer = {**value, "value": 7.6, "time": 4.0}
    fleet.apply("water", "b1", json.dumps({**msg, "values": [newer]}).encode())
    assert fleet.snapshot()["vessels"][0]["water"] == [newer]
    for bad in (b'{"schema": 1, "vessel_id": "b1", "time": 1, "values": [{"value": 1}]}',
                b'{"schema": 1, "vessel_id": "b1", "time": 1, "values": [{"value": NaN}]}',
                b"garbage"):  # fmt: skip
        [m] = fleet.apply("water", "b1", bad)
        assert m["type"] == "bad" and m["kind"] == "water"
    assert fleet.snapshot()["vessels"][0]["water"] == [newer]
