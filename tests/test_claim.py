"""One vessel id, one daemon: the liveliness claim, down to `usvd run` refusing to start."""

from __future__ import annotations

import contextlib
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

from tests.bus_daemon import Boat, free_port
from tests.test_access import write_config
from usvd.claim import _order, describe


def test_claims_order_by_start_time_then_session():
    a, b = "usv/v/claim/1700000000000-aa", "usv/v/claim/1700000000000-bb"
    c = "usv/v/claim/1700000000001-00"
    assert sorted([c, b, a], key=_order) == [a, b, c]
    assert _order("usv/v/claim/garbage") > _order(c)  # a malformed claim never wins
    assert describe(a) == "Zenoh session aa, claimed at 2023-11-14T22:13:20+00:00"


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
