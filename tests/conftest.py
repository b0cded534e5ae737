"""Fixtures more than one test module uses."""

import os
import threading

import pytest

from sim import browser
from sim.autopilot import SimAutopilot, SimConfig
from sim.world import get_world

HOME = (47.0, 8.0)


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """The end-to-end tests first, each file's tests in their order: on two workers (scripts/test,
    `--dist loadfile --no-loadscope-reorder`) the long files are handed out first and the short
    ones fill in after them, not a 150 s campaign begun last while the other worker idles."""
    items.sort(key=lambda item: not item.nodeid.startswith("tests/e2e/"))


@pytest.fixture
def sim():
    """Simulated Rover (relay 0 only, as Rover SITL) serving one TCP port, in a thread:
    (the simulator, its URL)."""
    s = SimAutopilot.from_world(
        get_world("paper30"), HOME, SimConfig(speedup=20.0, gps_fix_s=0.5, ekf_s=1.0)
    )
    link = s.add_link("tcp:127.0.0.1:0")
    thread = threading.Thread(target=s.run, daemon=True)
    thread.start()
    try:
        yield s, link.url
    finally:
        s.stop()
        thread.join(5)
        s.close()


@pytest.fixture(scope="session")
def chromium() -> None:
    """The page tests need Chromium and its driver: skipped without them, except in CI, where
    scripts/test installs them and these tests must not pass by being skipped."""
    why = browser.missing()
    if why:
        if os.environ.get("CI"):
            pytest.fail(why)
        pytest.skip(why)
