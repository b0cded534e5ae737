"""One vessel id, one daemon: the liveliness claim, down to `usvd run` refusing to start."""

from __future__ import annotations

import subprocess
import sys
import time

from tests.bus_daemon import Boat, free_port
from tests.test_access import write_config
from usvd.claim import _order, describe


def test_claims_order_by_start_time_then_session():
    a, b = "usv/v/claim/1700000000000-aa", "usv/v/claim/1700000000000-bb"
    c = "usv/v/claim/1700000000001-00"
    assert sorted([c, b, a], key=_order) == [a, b, c]
    assert _order("usv/v/claim/garbage") > _order(c)  # a malformed claim never wins
    assert describe(a) == "Zenoh session aa, claimed at 2023-11-14T22:13:20+00:00"


def test_usvd_run_refuses_a_vessel_id_another_daemon_holds(tmp_path):
    port = free_port()
    holder = Boat(tmp_path / "holder", port, "dup")
    try:
        assert holder.wait_line(lambda x: x == "READY"), holder.lines
        cfg = write_config(
            tmp_path / "usvd.toml",
            vessel_id="dup",
            state_dir=str(tmp_path / "second"),
            **{
                "mavlink.url": f"tcp:127.0.0.1:{free_port()}",  # no autopilot: not needed
                "zenoh.mode": "client",
                "zenoh.connect": [f"tcp/127.0.0.1:{port}"],
                "zenoh.lease_s": 1.0,
            },
        )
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
    finally:
        holder.stop()
