"""The water layers in a real browser (headless Chromium): a synthetic boat with a real water
store on a real Zenoh session, `usvd shore serve` as a process, the page read from its DOM and
canvas. The layer switch colours the track by a quantity (a colour bar with the unit, the value
under the cursor) or lays its surface; the status panel lists the latest readings and marks an
unhealthy or stale instrument."""

from __future__ import annotations

import asyncio
import re
import threading
import time

import numpy as np
import pytest
from selenium.webdriver.common.by import By
from selenium.webdriver.support.ui import Select

from sim import browser
from sim.browser import wait
from sim.demo import free_port, start_dashboard
from sim.fleet import SyntheticBoat, survey
from sim.world import random_lake
from usvd.water.store import WaterStore

pytestmark = pytest.mark.timeout(300)
CHART = random_lake(60, 7, resolution=2.0).chart.cells
SONDE = {
    "instrument": "sonde",
    "quantity": "temperature",
    "value": 14.25,
    "unit": "degC",
    "time": 500.0,
}


@pytest.fixture(scope="module")
def page(chromium, tmp_path_factory):
    """(driver, boat, store): a page on a dashboard in front of a surveyed boat."""
    tmp = tmp_path_factory.mktemp("water-page")
    store = WaterStore.open(tmp)
    survey(store, CHART, 2.0, 6000)
    loop = asyncio.new_event_loop()
    thread = threading.Thread(target=loop.run_forever, daemon=True)
    thread.start()

    def on_loop(coro):
        return asyncio.run_coroutine_threadsafe(coro, loop).result(60)

    port = free_port()
    zenoh = {"listen": [f"tcp/127.0.0.1:{port}"], "multicast_scouting": False}
    boat = on_loop(SyntheticBoat("w1", CHART, 2.0, zenoh, water=store).start())
    boat.water_values = [SONDE]
    boat.instruments = [
        {
            "name": "sonde",
            "readings": 6000,
            "latest": [SONDE],
            "stale": False,
            "unhealthy": False,
            "age_s": 0.3,
        }
    ]
    stop = asyncio.Event()
    running = asyncio.run_coroutine_threadsafe(boat.run(stop), loop)
    log = open(tmp / "dashboard.log", "wb")  # noqa: SIM115 - closed below
    serve, url = start_dashboard(f"tcp/127.0.0.1:{port}", "127.0.0.1:0", log)
    b = browser.Browser()
    try:
        b.driver.get(url)
        yield b.driver, boat, store
    finally:
        b.quit()
        serve.terminate()
        serve.wait(20)
        serve.stdout.close()
        log.close()
        loop.call_soon_threadsafe(stop.set)
        running.result(30)
        on_loop(boat.close())
        loop.call_soon_threadsafe(loop.stop)
        thread.join(10)
        store.close()


def section(driver):
    return driver.find_element(By.ID, "vessel-w1")


def text(driver, css: str) -> str:
    return section(driver).find_element(By.CSS_SELECTOR, css).text


def choose(driver, value: str) -> None:
    sel = wait(
        driver,
        lambda: section(driver).find_element(By.CSS_SELECTOR, "select.layer"),
        "the layer switch",
    )
    wait(
        driver,
        lambda: value in [o.get_attribute("value") for o in Select(sel).options],
        f"a {value} option",
    )
    Select(sel).select_by_value(value)


def test_the_status_panel_lists_the_latest_reading_of_each_instrument(page):
    driver, _, _ = page
    line = wait(
        driver,
        lambda: (
            "temperature" in text(driver, "ul.water-latest") and text(driver, "ul.water-latest")
        ),
        "the sonde's line",
    )
    assert line.startswith("sonde: temperature 14.25 degC")
    assert "UNHEALTHY" not in line and "STALE" not in line


def test_an_unhealthy_then_stale_instrument_is_marked(page):
    driver, boat, _ = page
    boat.instruments = [{**boat.instruments[0], "unhealthy": True, "port": {"connected": False}}]
    wait(driver, lambda: "UNHEALTHY" in text(driver, "ul.water-latest"), "marked unhealthy")
    li = section(driver).find_element(By.CSS_SELECTOR, "ul.water-latest li[data-instrument=sonde]")
    assert "unhealthy" in li.get_attribute("class")
    boat.instruments = [{**boat.instruments[0], "unhealthy": False, "stale": True, "age_s": 42.0}]
    wait(driver, lambda: "STALE" in text(driver, "ul.water-latest"), "marked stale")
    assert "UNHEALTHY" not in text(driver, "ul.water-latest")
    assert "42.0 s ago" in text(driver, "ul.water-latest")


def test_the_track_is_coloured_by_temperature_with_its_colour_bar_and_cursor(page):
    driver, _, store = page
    choose(driver, "track:temperature")
    drawn = wait(
        driver,
        lambda: driver.execute_script("return window.usvdDashboard.waterDraws.w1 || null"),
        "the track drawn",
    )
    placed = [r for r in store.readings(quantity="temperature", limit=10_000)[0] if r.x is not None]
    assert drawn["readings"] == len(placed) and drawn["segments"] > 0
    bar = section(driver).find_element(By.CSS_SELECTOR, ".colourbar")
    assert bar.is_displayed()
    values = [r.value for r in placed]
    assert text(driver, ".cb-unit") == "temperature (degC)"
    assert float(text(driver, ".cb-min")) == pytest.approx(min(values), abs=0.01)
    assert float(text(driver, ".cb-max")) == pytest.approx(max(values), abs=0.1)
    # the cursor over a reading: its value, with the unit
    r = placed[len(placed) // 2]
    browser.point_at(driver, "w1", r.x, r.y)
    value = re.compile(r"temperature (-?[\d.]+) degC")
    cursor = wait(driver, lambda: value.search(text(driver, ".cursor")), "a value under the cursor")
    near = [p.value for p in placed if np.hypot(p.x - r.x, p.y - r.y) < 5.0]
    assert min(near) - 0.01 <= float(cursor.group(1)) <= max(near) + 0.01


def pixel(driver, x: float, y: float) -> list[int]:
    """The chart canvas's colour at chart metres (x, y)."""
    return driver.execute_script(
        """const v = window.usvdDashboard.vessels.get('w1'), c = v.chart;
        const [px, py] = c.toScreen(arguments[0], arguments[1]), dpr = window.devicePixelRatio || 1;
        const d = c.ctx.getImageData(Math.round(px * dpr), Math.round(py * dpr), 1, 1).data;
        return [d[0], d[1], d[2]];""",
        x,
        y,
    )


def test_the_surface_of_temperature_is_laid_over_the_water_between_the_lanes(page):
    driver, _, store = page
    choose(driver, "")
    rows, _ = store.readings(quantity="temperature", limit=3000)
    r = rows[2000]
    x, y = r.x, r.y + 5.0  # halfway to the next lane: no reading there
    time.sleep(0.5)
    water = pixel(driver, x, y)
    choose(driver, "surface:temperature")
    wait(driver, lambda: "readings" in text(driver, ".cb-note"), "the surface loaded")
    wait(driver, lambda: pixel(driver, x, y) != water, "the surface drawn there")
    assert text(driver, ".cb-unit") == "temperature (degC)"
    choose(driver, "")
    wait(
        driver,
        lambda: not section(driver).find_element(By.CSS_SELECTOR, ".colourbar").is_displayed(),
        "the colour bar hidden",
    )
