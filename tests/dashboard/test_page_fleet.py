"""The fleet's map in a real browser (headless Chromium): two synthetic boats on real Zenoh
sessions behind a router, `usvd fleet serve` and `usvd shore serve` as processes, a campaign put
to the fleet. The page draws every boat in its colour with its track, each boat's stations in
its colour numbered in its order, marks what is done, says the campaigns' progress and the
fleet's ETA, and lists a reassignment among the fleet's events when a boat is lost."""

from __future__ import annotations

import asyncio
import contextlib
import subprocess
import threading

import pytest
import zenoh
from selenium.webdriver.common.by import By

from sim import browser
from sim.browser import wait
from sim.demo import PYTHON, free_port, start_dashboard
from sim.fleet import SyntheticBoat
from sim.world import random_lake
from usvd.bus import rpc_call, wait_for, zenoh_config
from usvd.config import ZenohConfig

pytestmark = pytest.mark.timeout(300)
CHART = random_lake(60, 7, resolution=2.0).chart.cells
STATIONS = [(15.0 + 18.0 * i, 30.0 + 60.0 * (i % 2)) for i in range(6)]  # x, y: metres
FLEET_TOML = """
state_dir = "{state}"
[zenoh]
mode = "client"
connect = ["{ep}"]
multicast_scouting = false
[fleet]
renew_s = 0.3
lease_s = 1.5
lease_margin_s = 0.5
rpc_timeout_s = 1.0
allocate_time_s = 0.3
"""


@pytest.fixture(scope="module")
def page(chromium, tmp_path_factory):
    """(driver, boats, rpc): a page on a dashboard in front of a router with two boats and the
    fleet service; `rpc(verb, payload)` queries the fleet service."""
    tmp = tmp_path_factory.mktemp("fleet-page")
    ep = f"tcp/127.0.0.1:{free_port()}"
    router = zenoh.open(zenoh_config(ZenohConfig(mode="router", listen=[ep],
                                                 multicast_scouting=False)))  # fmt: skip
    loop = asyncio.new_event_loop()
    thread = threading.Thread(target=loop.run_forever, daemon=True)
    thread.start()

    def on_loop(coro):
        return asyncio.run_coroutine_threadsafe(coro, loop).result(60)

    wiring = {"connect": [ep], "listen": ["tcp/127.0.0.1:0"], "multicast_scouting": False}
    boats = {name: on_loop(SyntheticBoat(name, CHART, 2.0, wiring, phase=phase).start())
             for name, phase in (("b1", 0.0), ("b2", 3.0))}  # fmt: skip
    stop = asyncio.Event()
    running = [asyncio.run_coroutine_threadsafe(b.run(stop), loop) for b in boats.values()]
    (tmp / "fleet.toml").write_text(FLEET_TOML.format(state=tmp / "state", ep=ep))
    log = open(tmp / "processes.log", "wb")  # noqa: SIM115 - closed below
    service = subprocess.Popen([PYTHON, "-m", "usvd.cli", "fleet", "serve", "--config",
                                str(tmp / "fleet.toml")], stdout=log, stderr=log)  # fmt: skip
    serve, url = start_dashboard(ep, "127.0.0.1:0", log)

    def rpc(verb, payload=None):
        return rpc_call(router, "fleet", verb, payload, 30.0)

    b = browser.Browser()
    try:
        assert wait_for(lambda: all((rpc("status").get("boats") or {}).get(n, {}).get("position")
                                    for n in boats), 60, step_s=0.3)  # fmt: skip
        frame = boats["b1"].frame
        stations = [{"task_id": f"s{i}", **dict(zip(("lat", "lon"), frame.to_geodetic(x, y),
                                                    strict=True))}
                    for i, (x, y) in enumerate(STATIONS)]  # fmt: skip
        reply = rpc("load", {"name": "c1", "stations": stations})
        assert reply["ok"] and all(reply["routes"].values()), reply
        b.driver.get(url)
        yield b.driver, boats, rpc, on_loop
    finally:
        b.quit()
        for proc in (serve, service):
            proc.terminate()
            proc.wait(20)
        serve.stdout.close()
        log.close()
        loop.call_soon_threadsafe(stop.set)
        for r in running:
            r.result(30)
        for boat in boats.values():
            with contextlib.suppress(Exception):
                on_loop(boat.close())
        loop.call_soon_threadsafe(loop.stop)
        thread.join(10)
        router.close()


def drawn(driver) -> dict:
    return driver.execute_script("return window.usvdDashboard.fleetDrawn || null") or {}


def text(driver, css: str) -> str:
    return driver.find_element(By.ID, "fleet-view").find_element(By.CSS_SELECTOR, css).text


def ring(driver, x: float, y: float) -> list[int]:
    """The fleet map's colour on a station's ring (8 px east of its centre)."""
    return driver.execute_script(
        """const c = window.usvdDashboard.fleet.chart, dpr = window.devicePixelRatio || 1;
        const [px, py] = c.toScreen(arguments[0], arguments[1]);
        const d = c.ctx.getImageData(Math.round((px + 8) * dpr), Math.round(py * dpr), 1, 1).data;
        return [d[0], d[1], d[2]];""",
        x,
        y,
    )


def rgb(hex_colour: str) -> list[int]:
    return [int(hex_colour[i : i + 2], 16) for i in (1, 3, 5)]


def test_every_boat_and_its_stations_are_drawn_in_its_colour_and_order(page):
    driver, boats, rpc, _ = page
    got = wait(driver, lambda: (d := drawn(driver)) and len(d["stations"]) == 6
               and set(d["boats"]) == {"b1", "b2"} and d, "both boats, six stations")  # fmt: skip
    assert all(b["track"] > 0 for b in got["boats"].values())
    assert got["boats"]["b1"]["colour"] != got["boats"]["b2"]["colour"]
    fleet = {s["station_id"]: s for s in rpc("status")["stations"]}
    for sid, s in got["stations"].items():
        assert s["boat"] == fleet[sid]["boat"] and s["colour"] == got["boats"][s["boat"]]["colour"]
        x, y = STATIONS[int(sid[1:])]
        assert (s["x"], s["y"]) == pytest.approx((x, y), abs=0.5)  # lat/lon back on the map
    for name in boats:  # each boat's stations numbered 1..k
        mine = sorted(s["order"] for s in got["stations"].values() if s["boat"] == name)
        assert mine == list(range(1, len(mine) + 1))
    todo = [s for s in got["stations"].values() if s["order"]]
    pixel = ring(driver, todo[0]["x"], todo[0]["y"])
    assert max(abs(a - b) for a, b in zip(pixel, rgb(todo[0]["colour"]), strict=True)) < 60, pixel
    # the panel is built again with each status: read it in one go
    panel = wait(driver, lambda: driver.execute_script(
        """const f = document.getElementById("fleet-view");
        return {progress: f.querySelector("ul.progress").innerText,
                eta: f.querySelector(".eta").innerText,
                boats: [...f.querySelectorAll("table.fleet-boats tbody tr")].map((r) =>
                  [r.dataset.boat, r.cells[1].innerText, r.cells[3].innerText])};"""), "the panel")
    assert panel["progress"] == "c1: 0 of 6 done, 0 failed"
    assert panel["eta"].startswith("fleet ETA ")
    to_do = {n: str(sum(s["boat"] == n for s in todo)) for n in boats}
    assert panel["boats"] == [["b1", "live", to_do["b1"]], ["b2", "live", to_do["b2"]]]


def test_a_station_done_is_marked_and_counted(page):
    driver, boats, _, on_loop = page
    b1 = boats["b1"]
    wait(driver, lambda: b1.taken is not None, "b1 on a station")
    done = b1.finish()
    wait(driver, lambda: text(driver, "ul.progress") == "c1: 1 of 6 done, 0 failed", "1 done")
    s = wait(driver, lambda: drawn(driver)["stations"][done]["status"] == "done"
             and drawn(driver)["stations"][done], "drawn done")  # fmt: skip
    assert s["order"] is None


def test_a_lost_boats_stations_are_reassigned_and_the_page_lists_it(page):
    driver, boats, rpc, on_loop = page
    b2 = boats["b2"]
    mine = {s["station_id"] for s in rpc("status")["stations"]
            if s["boat"] == "b2" and s["status"] == "assigned" and not s["started"]}  # fmt: skip
    on_loop(b2.close())  # its token and its answers gone: lost
    events = wait(driver, lambda: "reassigned" in text(driver, "ol.fleet-events")
                  and text(driver, "ol.fleet-events"), "a reassignment listed", 60)  # fmt: skip
    line = next(t for t in events.splitlines() if "reassigned" in t)
    assert "-> b1" in line and "was b2" in line
    moved = wait(driver, lambda: [sid for sid in mine
                                  if drawn(driver)["stations"][sid]["boat"] == "b1"],
                 "b2's stations drawn as b1's")  # fmt: skip
    colour = drawn(driver)["boats"]["b1"]["colour"]
    assert all(drawn(driver)["stations"][sid]["colour"] == colour for sid in moved)
    li = driver.find_element(By.CSS_SELECTOR, "#fleet-view ol.fleet-events li.reassigned")
    assert "warning" in li.get_attribute("class")
