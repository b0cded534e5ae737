"""Debian's Chromium, headless, driven by selenium through Debian's chromedriver.

For the dashboard's browser tests and `usvd bench dashboard`. Nothing is downloaded: the
driver path is given, so Selenium Manager is not asked, and the flags keep Chromium from
reaching out (no background networking, component updates, sync or QUIC). Each browser gets
a fresh profile directory, removed when it quits.
"""

from __future__ import annotations

import contextlib
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

CHROMIUM = Path("/usr/bin/chromium")
CHROMEDRIVER = Path("/usr/bin/chromedriver")
FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-dev-shm-usage",
)


def missing() -> str | None:
    """Why no browser can start here (None when Chromium and its driver are installed)."""
    for p in (CHROMIUM, CHROMEDRIVER):
        if not p.exists():
            return f"{p} not installed (apt-get install chromium chromium-driver)"
    return None


class Browser:
    """One headless Chromium window (`driver` is the selenium WebDriver); `quit()` at the end."""

    def __init__(self, width: int = 1280, height: int = 900, flags: tuple[str, ...] = ()) -> None:
        """`flags`: more Chromium flags (e.g. `--host-resolver-rules=...`)."""
        from selenium import webdriver
        from selenium.webdriver.chrome.service import Service

        self.profile = tempfile.mkdtemp(prefix="usvd-chromium-")
        options = webdriver.ChromeOptions()
        options.binary_location = str(CHROMIUM)
        for flag in (*FLAGS, *flags):
            options.add_argument(flag)
        options.add_argument(f"--user-data-dir={self.profile}")
        options.add_argument(f"--window-size={width},{height}")
        try:
            self.driver = webdriver.Chrome(options=options, service=Service(str(CHROMEDRIVER)))
        except Exception:
            shutil.rmtree(self.profile, ignore_errors=True)
            raise

    def quit(self) -> None:
        try:
            self.driver.quit()
        finally:
            shutil.rmtree(self.profile, ignore_errors=True)

    def __enter__(self) -> Browser:
        return self

    def __exit__(self, *exc: object) -> None:
        self.quit()


def wait(driver: Any, predicate: Callable[[], Any], what: str, timeout_s: float = 60.0) -> Any:
    """`predicate()`'s first truthy value, polled every 0.2 s (an exception counts as not yet:
    the page is still being built); selenium's TimeoutException naming `what` after
    `timeout_s`."""
    from selenium.webdriver.support.ui import WebDriverWait

    def check(_):
        with contextlib.suppress(Exception):
            return predicate()
        return False

    return WebDriverWait(driver, timeout_s, 0.2).until(check, what)


def point_at(driver: Any, vessel_id: str, x: float, y: float, click: bool = False) -> None:
    """Move the pointer over chart metres (x, y) of `vessel_id`'s chart (and click there).

    The page is scrolled to its top first: a page scrolled down moves its chart whenever the
    event list below it grows or shrinks (the window's scroll is clamped to the page), and a
    move that began before such a shift ends a line off the point. The move is done again if
    the canvas moved during it.
    """
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By

    canvas = driver.find_element(By.CSS_SELECTOR, f"#vessel-{vessel_id} canvas.chart")
    where = "const r = arguments[0].getBoundingClientRect(); return [r.left, r.top];"
    for _ in range(5):
        driver.execute_script("window.scrollTo(0, 0)")
        before = driver.execute_script(where, canvas)
        off = driver.execute_script(
            "return window.usvdDashboard.toCanvasOffset(arguments[0], arguments[1], arguments[2])",
            vessel_id, x, y,
        )  # fmt: skip
        ActionChains(driver).move_to_element_with_offset(canvas, off["dx"], off["dy"]).perform()
        if driver.execute_script(where, canvas) == before:
            break
    if click:
        ActionChains(driver).click().perform()
