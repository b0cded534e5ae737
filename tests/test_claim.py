"""One vessel id, one daemon: the liveliness claim, down to `usvd run` refusing to start."""

from __future__ import annotations

import contextlib
import logging
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh

from tests.bus_daemon import Boat, free_port
from tests.test_access import write_config
from usvd import messages
from usvd.claim import VesselClaim, VesselIdClash, describe


def test_a_claim_names_its_session_and_whether_it_holds_or_waits():
    assert describe("usv/v/claim/aa") == "Zenoh session aa"
    assert describe("usv/v/claim/wait-bb") == "Zenoh session bb, waiting for the id"


def session(port: int, listen: bool) -> zenoh.Session:
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    endpoint = f'["tcp/127.0.0.1:{port}"]'
    conf.insert_json5("listen/endpoints" if listen else "connect/endpoints", endpoint)
    if not listen:
        conf.insert_json5("listen/endpoints", "[]")
    return zenoh.open(conf)


def test_the_holder_wins_and_both_log_the_clash(caplog):
    """Two real Zenoh sessions: the holder keeps the id, the newcomer waits and refuses; the
    holder's log says a newcomer came, the newcomer's that the id is held."""
    port = free_port()
    keys = messages.keys("clash")
    with session(port, True) as a, session(port, False) as b:
        holder = VesselClaim(a, keys, wait_s=1.0)
        holder.acquire()
        newcomer = VesselClaim(b, keys, wait_s=1.0, connects=True)
        with caplog.at_level(logging.INFO, "usvd.claim"), pytest.raises(VesselIdClash) as clash:
            newcomer.acquire()
        assert f"already claimed by another daemon (Zenoh session {holder.zid})" in str(clash.value)
        said = [r.getMessage() for r in caplog.records]
        assert f"vessel id clash: Zenoh session {newcomer.zid}, waiting for the id claims our" \
            " vessel id; it must not start (we hold it)" in said  # fmt: skip
        assert str(clash.value) in said
        holder.release()
        VesselClaim(b, keys, wait_s=1.0).acquire()  # the id is free again: taken at once


@contextlib.contextmanager
def holder_of(tmp_path, vessel_id: str = "dup") -> Iterator[tuple[Boat, int]]:
    """A boat holding `vessel_id` (its Zenoh port too), stopped at exit."""
    port = free_port()
    holder = Boat(tmp_path / "holder", port, vessel_id)
    try:
        assert holder.wait_line(lambda x: x == "READY"), holder.lines
        yield holder, port
    finally:
        holder.stop()


def second_daemon(tmp_path, port: int, vessel_id: str = "dup", **extra) -> Path:
    """The config of a `usvd run` with the holder's vessel id, a client of its Zenoh port."""
    return write_config(
        tmp_path / "usvd.toml",
        vessel_id=vessel_id,
        state_dir=str(tmp_path / "second"),
        **{
            "mavlink.url": f"tcp:127.0.0.1:{free_port()}",  # no autopilot: not needed
            "zenoh.mode": "client",
            "zenoh.connect": [f"tcp/127.0.0.1:{port}"],
            **extra,
        },
    )


def test_usvd_run_refuses_a_vessel_id_another_daemon_holds(tmp_path):
    with holder_of(tmp_path) as (holder, port):
        cfg = second_daemon(tmp_path, port, **{"zenoh.lease_s": 1.0})
        t0 = time.monotonic()
        r = subprocess.run(
            [sys.executable, "-m", "usvd.cli", "run", "--config", str(cfg)],
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert r.returncode == 3, r.stderr[-2000:]
        assert "usvd run: vessel id 'dup' is already claimed by another daemon" in r.stderr
        assert "refusing to start the mission" in r.stderr
        assert time.monotonic() - t0 < 100
        assert holder.proc.poll() is None  # the holder carries on


def faketime_env(offset: str) -> dict[str, str]:
    """The environment that runs a process with its wall clock shifted by `offset` (libfaketime,
    Debian's `faketime`, installed here when missing and apt is at hand); its monotonic clock
    left true, as a Pi's is."""
    if shutil.which("faketime") is None and os.geteuid() == 0 and shutil.which("apt-get"):
        subprocess.run(["apt-get", "install", "-y", "-q", "faketime"], capture_output=True)
    lib = next(Path("/usr/lib").glob("*/faketime/libfaketime.so.1"), None)
    if lib is None:
        pytest.skip("libfaketime is not installed and cannot be (apt-get install faketime)")
    return {
        **os.environ,
        "LD_PRELOAD": str(lib),
        "FAKETIME": offset,
        "FAKETIME_DONT_FAKE_MONOTONIC": "1",
        "FAKETIME_DONT_RESET": "1",
    }


def test_a_daemon_started_two_years_behind_does_not_take_a_live_vessel_id(tmp_path):
    """The Pi booted with its clock two years behind: under the old ordering by wall-clock
    milliseconds its claim looked older and it ran beside the holder. The holder wins."""
    env = faketime_env("-730d")
    behind = subprocess.run(
        [sys.executable, "-c", "import time; print(time.time())"], env=env,
        capture_output=True, text=True, check=True,
    )  # fmt: skip
    assert time.time() - float(behind.stdout) > 700 * 86400  # the clock really is behind
    with holder_of(tmp_path) as (holder, port):
        cfg = second_daemon(tmp_path, port, **{"zenoh.lease_s": 1.0})
        r = subprocess.run(
            [sys.executable, "-m", "usvd.cli", "run", "--config", str(cfg)],
            capture_output=True, text=True, timeout=120, env=env,
        )  # fmt: skip
        assert r.returncode == 3, r.stderr[-2000:]
        assert "usvd run: vessel id 'dup' is already claimed by another daemon" in r.stderr
        assert holder.proc.poll() is None  # the holder carries on
