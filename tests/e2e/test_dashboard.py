"""The shore dashboard in a real browser: headless Chromium (selenium) on the page that
`usvd shore serve` serves, against the real simulator and daemon processes.

One stack, one bridge and one browser for the module (the tests run in order): the page shows
the boat and its mission state; a point clicked on the chart is queued and later shown sampled;
a point put by another shore client appears and is cancelled from the page; a refused action
shows the boat's reason; a second page shows the same; a restarted bridge is reconnected to.
The test of the sampled point leaves a small screenshot (`$USVD_DASHBOARD_PNG`, if set).
"""

from __future__ import annotations

import os
import re
import time

import pytest
from selenium.common.exceptions import NoSuchElementException, StaleElementReferenceException
from selenium.webdriver.common.by import By
from selenium.webdriver.support import expected_conditions as EC
from selenium.webdriver.support.ui import Select, WebDriverWait

from sim import browser
from sim.demo import free_port, pick_points
from tests.e2e.conftest import running_stack

WAIT_S = 90.0
SCREENSHOT = os.environ.get("USVD_DASHBOARD_PNG")


@pytest.fixture(scope="module")
def site(chromium, tmp_path_factory, small_lake):
    """(stack, shore, page, url): the stack with its dashboard, and a browser on the page."""
    workdir = tmp_path_factory.mktemp("dashboard")
    with running_stack(workdir, small_lake) as (stack, shore):
        http = f"127.0.0.1:{free_port()}"
        url = stack.start_dashboard(http)
        b = browser.Browser()
        try:
            b.driver.get(url)
            page = Page(b.driver, stack.vessel_id)
            yield stack, shore, page, url
        finally:
            b.quit()


class Page:
    """The dashboard page of one vessel, read the way a person would: from the DOM."""

    def __init__(self, driver, vessel_id: str) -> None:
        self.driver, self.vessel_id = driver, vessel_id

    def wait(self, predicate, timeout_s: float = WAIT_S, what: str = ""):
        def check(_):
            try:
                return predicate()
            except (NoSuchElementException, StaleElementReferenceException):
                return False

        return WebDriverWait(self.driver, timeout_s, 0.2).until(check, what)

    def choose(self, css: str, value: str) -> None:
        """Pick `value` in the section's <select> `css`, found afresh each try: the page may
        render it anew between finding and choosing (a stale element, seen under load)."""

        def pick() -> bool:
            Select(self.section().find_element(By.CSS_SELECTOR, css)).select_by_value(value)
            return True

        self.wait(pick, what=f"choose {value!r} in {css}")

    def section(self):
        return self.driver.find_element(By.ID, f"vessel-{self.vessel_id}")

    def text(self, css: str) -> str:
        return self.section().find_element(By.CSS_SELECTOR, css).text

    def row(self, table: str, task_id: str):
        return self.section().find_element(
            By.CSS_SELECTOR, f"table.{table} tr[data-task='{task_id}']"
        )

    def status_of(self, table: str, task_id: str) -> str:
        return self.row(table, task_id).find_elements(By.TAG_NAME, "td")[1].text

    def click_in_row(self, table: str, task_id: str, css: str) -> bool:
        self.row(table, task_id).find_element(By.CSS_SELECTOR, css).click()
        return True

    def reply(self) -> str:
        return self.text(".reply")

    def events(self) -> str:
        return self.text("ol.events")

    def click(self, css: str) -> None:
        self.section().find_element(By.CSS_SELECTOR, css).click()

    def body(self) -> str:
        """The page's text after its scripts ran (what a DOM dump shows)."""
        return self.driver.execute_script("return document.body.innerText")


def test_the_page_shows_the_vessel_and_its_mission_state(site):
    stack, shore, page, _ = site
    page.wait(lambda: page.text(".badge.state"), what="no mission state on the page")
    states = {"idle", "planning", "transit", "station_keeping", "sampling", "paused"}
    page.wait(lambda: page.text(".badge.state") == shore.latest_status()["mission_state"])
    assert page.text(".badge.state") in states
    assert page.text(".vid") == stack.vessel_id
    page.wait(lambda: page.text(".badge.link") == "live", what="the boat never shown live")
    body = page.body()
    assert stack.vessel_id in body and page.text(".badge.state") in body
    page.wait(
        lambda: page.driver.execute_script(
            "return arguments[0] in window.usvdDashboard.chartDrawnMs", stack.vessel_id
        ),
        what="the boat's chart was never drawn",
    )


def test_a_point_clicked_on_the_chart_is_queued_and_later_shown_sampled(site, small_lake):
    stack, shore, page, _ = site
    [cell] = pick_points(small_lake, 1, clearance_m=small_lake.safety_m + 4.0, seed=5)
    x, y = small_lake.truth.cell_to_xy(*cell)
    browser.point_at(page.driver, stack.vessel_id, x, y, click=True)
    form = page.section().find_element(By.CSS_SELECTOR, "form.add")
    east = float(form.find_element(By.NAME, "x").get_attribute("value"))
    north = float(form.find_element(By.NAME, "y").get_attribute("value"))
    assert abs(east - x) < small_lake.resolution and abs(north - y) < small_lake.resolution
    for name, value in (("hold_s", "2"), ("pump_s", "2"), ("priority", "1")):
        field = form.find_element(By.NAME, name)
        field.clear()
        field.send_keys(value)
    form.find_element(By.CSS_SELECTOR, "button.add-point").click()
    page.wait(lambda: re.match(r"sample_add: (accepted|refused)", page.reply()), 30, "no reply")
    assert page.reply().startswith("sample_add: accepted"), page.reply()
    task_id = re.search(r"task_id (\w+)", page.reply()).group(1)
    # the boat has the point; the page shows it in the queue, then done, then its sample
    reply = shore.rpc("tasks")
    [task] = [t for t in reply["tasks"] if t["task_id"] == task_id]
    assert (task["hold_s"], task["pump_s"], task["priority"]) == (2.0, 2.0, 1)
    page.wait(lambda: page.row("queue", task_id), 30, "the point is not in the queue")
    assert task_id in page.body()
    page.wait(lambda: page.status_of("queue", task_id) == "done", 240, "never shown done")
    page.wait(lambda: page.status_of("samples", task_id) == "ok", 30, "no sample shown")
    if SCREENSHOT:
        shrink(page.driver.get_screenshot_as_png(), SCREENSHOT)


def shrink(png: bytes, path: str) -> None:
    """A small copy of a screenshot for the README (palette PNG, 900 px wide)."""
    import io

    from PIL import Image

    im = Image.open(io.BytesIO(png)).convert("RGB")
    im = im.resize((900, round(im.height * 900 / im.width)), Image.LANCZOS)
    im.quantize(64).save(path, optimize=True)


def test_a_point_from_another_shore_client_appears_and_is_cancelled_from_the_page(site, small_lake):
    stack, shore, page, _ = site
    [cell] = pick_points(small_lake, 1, clearance_m=small_lake.safety_m + 4.0, seed=9)
    lat, lon = stack.cell_latlon(cell)
    reply = shore.rpc("sample_add", {"task_id": "other-1", "lat": lat, "lon": lon, "hold_s": 30})
    assert reply["ok"], reply
    page.wait(lambda: page.row("queue", "other-1"), 30, "another client's point never shown")
    assert "other-1" in page.body()
    # the queue is redrawn whenever the boat's queue moves: find and click in one go
    page.wait(lambda: page.click_in_row("queue", "other-1", "button.cancel"), 30)
    page.wait(lambda: "sample_cancel: accepted" in page.reply(), 30)
    page.wait(lambda: page.status_of("queue", "other-1") == "cancelled", 30)


def test_a_refused_action_shows_the_boats_reason(site):
    stack, shore, page, _ = site
    page.wait(lambda: shore.latest_status()["mission_state"] == "idle", 60, "boat never idle")
    page.click(".verbs button[data-verb='resume']")
    page.wait(lambda: "resume: refused: nothing to resume in idle" in page.reply(), 30)
    page.wait(lambda: "nothing to resume in idle" in page.events(), 30, "no rejection event")
    rejected = [e for e in page.events().splitlines() if "command_rejected" in e]
    assert any(f"usv/{stack.vessel_id}/rpc/resume: nothing to resume" in e for e in rejected)
    before = len(shore.events)
    page.click(".verbs button[data-verb='rtl']")  # rtl asks first; saying no sends nothing
    WebDriverWait(page.driver, 10).until(EC.alert_is_present()).dismiss()
    page.wait(lambda: "rtl: refused: not sent" in page.reply(), 10)
    time.sleep(1.0)
    assert not [e for e in shore.events[before:] if "rtl" in (e.get("key") or "")]


def test_a_second_page_shows_the_same_state(site):
    stack, shore, page, url = site
    driver = page.driver
    first = driver.current_window_handle
    rows = lambda: [  # noqa: E731
        tr.text for tr in page.section().find_elements(By.CSS_SELECTOR, "table.queue tbody tr")
    ]
    mine = rows()
    driver.switch_to.new_window("tab")
    try:
        driver.get(url)
        page.wait(lambda: rows() == mine and mine, 30, "the second page differs")
        assert page.text(".badge.state") == shore.latest_status()["mission_state"]
    finally:
        driver.close()
        driver.switch_to.window(first)


def test_the_page_reconnects_to_a_restarted_bridge(site):
    stack, shore, page, url = site
    stack.stop(stack.dashboard)
    feed = lambda: page.driver.find_element(By.ID, "feed").text  # noqa: E731
    page.wait(lambda: "disconnected" in feed(), 30, "the page did not notice")
    port = url.rstrip("/").rsplit(":", 1)[1]
    assert stack.start_dashboard(f"127.0.0.1:{port}") == url
    page.wait(lambda: feed() == "bridge connected", 30, "the page did not reconnect")
    page.wait(lambda: page.row("queue", "other-1") and page.text(".badge.link") == "live", 30)


def test_events_fold_repeats_and_filter_and_the_cursor_shows_latitude_longitude(site):
    stack, shore, page, _ = site
    vid = stack.vessel_id
    # the page knows the boat (after the bridge restart above it hears it again)
    has = "return window.usvdDashboard.vessels.has(arguments[0])"
    page.wait(lambda: page.driver.execute_script(has, vid), what="the boat on the page")
    page.driver.execute_script(
        """const v = window.usvdDashboard.vessels.get(arguments[0]);
        for (let i = 0; i < 118; i++) v.event({time: Date.now() / 1000, seq: 10000 + i,
          kind: "obstacle_found", severity: "info", message: `${i % 7 + 1} obstacle cells`});
        v.event({time: Date.now() / 1000, seq: 20000, kind: "failsafe", severity: "error",
          message: "no shore contact for 60 s"});""",
        vid,
    )
    # the boat's own obstacle_found events (the last of them may join the fold, and new
    # ones come on top) make it 118 or more, in one row
    def folded() -> int:
        counts = re.findall(r"obstacle_found x(\d+)", page.events())
        return max(map(int, counts), default=0)

    page.wait(lambda: folded() >= 118, 10, "repeats not folded")
    assert "failsafe no shore contact" in page.events()  # not pushed out by the repeats
    page.choose("select.ev-kind", "failsafe")
    page.wait(lambda: page.events().splitlines()[0].endswith("no shore contact for 60 s"), 10)
    assert "obstacle_found" not in page.events()
    page.choose("select.ev-kind", "")
    page.choose("select.ev-sev", "warning")
    page.wait(lambda: "obstacle_found" not in page.events(), 10, "severity filter")
    assert "no shore contact" in page.events()
    page.choose("select.ev-sev", "")
    # the cursor: latitude / longitude of the point under it (the boat's own datum)
    x, y = 20.0, 30.0
    browser.point_at(page.driver, vid, x, y)
    text = page.text(".cursor")
    m = re.match(r"([\d.]+)° ([NS]) ([\d.]+)° ([EW]) \(east ([-\d.]+) m, north ([-\d.]+) m\)", text)
    assert m, text
    lat = float(m[1]) * (1 if m[2] == "N" else -1)
    lon = float(m[3]) * (1 if m[4] == "E" else -1)
    ex, ny = float(m[5]), float(m[6])
    want = stack.frame.to_geodetic(ex, ny)
    assert abs(lat - want[0]) < 2e-6 and abs(lon - want[1]) < 2e-6, (text, want)
    assert abs(ex - x) < 1.5 and abs(ny - y) < 1.5


ATTACK = """
const [url, done] = [arguments[0], arguments[arguments.length - 1]];
const out = {};
try {
  const r = await fetch(url + "api/vessels/" + arguments[1] + "/rpc/hold", {
    method: "POST", mode: arguments[2], headers: {"Content-Type": "text/plain"}, body: "{}"});
  out.post = r.type === "opaque" ? "opaque" : r.status;
} catch (e) { out.post = "failed: " + e; }
const ws = new WebSocket(url.replace("http", "ws") + "ws");
out.ws = await new Promise((resolve) => {
  ws.onopen = () => resolve("open");
  ws.onmessage = (m) => resolve("message");
  ws.onerror = () => resolve("refused");
  setTimeout(() => resolve("timeout"), 5000);
});
done(out);
"""


def test_a_rebinding_name_or_another_port_can_neither_act_nor_open_the_feed(site):
    """evil.test resolves to 127.0.0.1 (as a rebinding attacker's name would once its page has
    loaded): a script in that origin, and one in a page on another port, get nothing."""
    import http.server
    import threading

    stack, shore, page, url = site
    port = int(url.rstrip("/").rsplit(":", 1)[1])
    since = len(shore.events)
    state = shore.latest_status()["mission_state"]
    other = http.server.ThreadingHTTPServer(("127.0.0.1", 0), http.server.SimpleHTTPRequestHandler)
    threading.Thread(target=other.serve_forever, daemon=True).start()
    b = browser.Browser(flags=("--host-resolver-rules=MAP evil.test 127.0.0.1",))
    try:
        d = b.driver
        d.set_script_timeout(20)
        evil = f"http://evil.test:{port}/"
        d.get(evil)  # the server refuses the page itself; the attacker's script runs here
        assert "evil.test" in d.find_element(By.TAG_NAME, "body").text  # our 421 refusal
        out = d.execute_async_script(ATTACK, evil, stack.vessel_id, "same-origin")
        assert out == {"post": 421, "ws": "refused"}, out
        d.get(f"http://127.0.0.1:{other.server_address[1]}/")
        out = d.execute_async_script(ATTACK, url, stack.vessel_id, "no-cors")
        assert out["ws"] == "refused", out  # the POST is opaque to the page; the boat:
    finally:
        b.quit()
        other.shutdown()
    time.sleep(1.0)
    assert not [e for e in shore.events[since:] if "hold" in (e.get("key") or "")]
    assert shore.latest_status()["mission_state"] == state
    # the real page still acts (with the token it asked again of the restarted server)
    since = len(shore.events)
    page.click(".verbs button[data-verb='resume']")
    resume = shore.keys.rpc("resume")
    page.wait(lambda: [e for e in shore.events[since:] if e.get("key") == resume], 30)
    page.wait(lambda: "resume: refused: nothing to resume" in page.reply(), 30)
