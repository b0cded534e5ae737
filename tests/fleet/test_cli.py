"""`usvd fleet serve` as systemd runs it: started before its router, it waits for it (each
attempt logged, with back-off) and then serves; SIGTERM stops it with status 0."""

from __future__ import annotations

import signal
import subprocess
import sys
import threading

import zenoh

from tests.bus_daemon import free_port
from usvd.bus import rpc_call, wait_for, zenoh_config
from usvd.config import ZenohConfig


def test_fleet_serve_started_before_its_router_waits_for_it_then_serves(tmp_path):
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    cmd = [sys.executable, "-m", "usvd.cli", "fleet", "serve", "--zenoh-mode", "client",
           "--zenoh-connect", ep, "--state-dir", str(tmp_path)]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    out: list[str] = []
    err: list[str] = []
    readers = [threading.Thread(target=lambda s=s, to=to: to.extend(iter(s.readline, "")),
                                daemon=True)
               for s, to in ((proc.stdout, out), (proc.stderr, err))]  # fmt: skip
    for r in readers:
        r.start()
    router = None

    def attempts() -> int:
        return sum("usvd fleet: Unable to connect" in line for line in err)

    try:
        assert wait_for(lambda: attempts() >= 2, 60, step_s=0.2), (err, proc.poll())
        assert proc.poll() is None  # still waiting, not exited 1
        assert "retrying in 1 s" in "".join(err)
        assert "retrying in 2 s" in "".join(err)  # back-off: the wait doubles
        router = zenoh.open(zenoh_config(ZenohConfig(mode="router", listen=[ep])))
        assert wait_for(lambda: any("serving usv/fleet/rpc/*" in line for line in out), 60,
                        step_s=0.2), (out, err[-3:])  # fmt: skip
        shore = zenoh.open(zenoh_config(ZenohConfig(mode="client", connect=[ep])))
        try:
            reply = rpc_call(shore, "fleet", "status", None, 20.0)
        finally:
            shore.close()
        assert reply["ok"] and reply["fleet"] == "fleet", reply
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(30) == 0, err[-5:]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
        if router is not None:
            router.close()
