"""A fleet over mutual TLS: `usvd router`, three simulated boats whose daemons are its clients,
an operator's shore commanding each through it. One boat's link to the router is cut and
restored (a TCP relay in between): it keeps sampling on its own, comes back with every task,
and the other two never notice."""

from __future__ import annotations

import contextlib

import pytest

from sim.demo import Shore
from sim.world import from_art
from tests.bus_daemon import free_port
from tests.e2e.conftest import new_stack
from tests.e2e.tcp_proxy import TcpProxy
from tests.test_access import tls_keys, write_config
from tests.test_router import Router
from usvd.certs import init_ca, issue

pytestmark = pytest.mark.alone  # three boats behind a router

VESSELS = ("f1", "f2", "f3")
CUT = "f2"
# an open pond, 60 m across: this test is about the fleet's links, not about planning
POND = from_art("pond", "\n".join(
    ["#" * 30, *["#" + "." * 28 + "#"] * 12, "#" + "." * 13 + "S" + "." * 14 + "#",
     *["#" + "." * 28 + "#"] * 14, "#" + "." * 27 + "G" + "#", "#" * 30]
), resolution=2.0)  # fmt: skip
POINTS = ((14, 20), (8, 14))  # cells 13 m and 16 m from the start (16, 14)


def done(shore: Shore, ids: list[str]) -> bool:
    st = shore.latest_status() or {}
    if st.get("queue_length") != 0 or st.get("current_task") is not None:
        return False
    samples = shore.rpc("samples").get("samples") or []
    return sorted(s["task_id"] for s in samples if s["status"] == "ok") == ids


@pytest.mark.timeout(900)  # seven processes; on a loaded machine they start slowly
def test_three_boats_behind_a_tls_router_one_link_cut_and_restored(tmp_path):
    ca = tmp_path / "ca"
    init_ca(ca)
    for name, role in (("rt", "router"), ("alice", "operator"), *((v, "vessel") for v in VESSELS)):
        issue(ca, name, role)
    port = free_port()
    router_cfg = write_config(
        tmp_path / "router.toml",
        **{
            "zenoh.tls_root_ca_certificate": str(ca / "ca.crt"),
            "zenoh.tls_listen_certificate": str(ca / "rt.crt"),
            "zenoh.tls_listen_private_key": str(ca / "rt.key"),
            "zenoh.tls_enable_mtls": True,
            "zenoh.access.vessels": list(VESSELS),
            "zenoh.access.operators": ["alice"],
        },
    )
    router = Router("--listen", f"tls/127.0.0.1:{port}", "--config", str(router_cfg))
    proxy = TcpProxy(port)  # the cut boat's link to the router
    stacks, shores = {}, {}
    try:
        assert router.saw("listening on tls/"), router.lines
        for v in VESSELS:
            via = proxy.port if v == CUT else port
            extra = {f"zenoh.{k}": x for k, x in tls_keys(ca, v).items()}
            extra |= {
                "zenoh.mode": "client",
                "zenoh.connect": [f"tls/127.0.0.1:{via}"],
                "zenoh.listen": [],
                "zenoh.access.routers": ["rt"],
            }
            mission = {"hold_still_s": 20.0, "pump_s": 20.0}  # busy when its link is cut
            stacks[v] = new_stack(tmp_path / v, POND, vessel_id=v, extra=extra, mission=mission)
            stacks[v].start_sim()
        for v in VESSELS:
            stacks[v].start_daemon()
        ep = f"tls/127.0.0.1:{port}"
        for v in VESSELS:
            shores[v] = Shore(v, ep, mode="client", **tls_keys(ca, "alice"))
        for v in VESSELS:
            s = shores[v]
            # 180 s: six processes start at once, on a loaded machine slowly
            assert s.wait(lambda s=s: s.latest_status() is not None, 180), f"no status from {v}"
            assert router.saw(f"vessel {v} up")
        ids = {}
        for v in VESSELS:
            ids[v] = []
            for i, cell in enumerate(POINTS):
                lat, lon = stacks[v].cell_latlon(cell)
                point = {"task_id": f"{v}-{i}", "lat": lat, "lon": lon}
                reply = shores[v].rpc("sample_add", point, timeout_s=30)
                assert reply["ok"] and reply["task_id"] == f"{v}-{i}", reply
                ids[v].append(f"{v}-{i}")
        cut = shores[CUT]
        assert cut.wait(lambda: (cut.latest_status() or {}).get("current_task") is not None, 60)

        proxy.cut()
        assert router.saw(f"vessel {CUT} down", 30), router.lines
        heard = {v: len(shores[v].status) for v in VESSELS}
        # while it is away: the others go on being heard, the cut boat is not
        for v in VESSELS:
            if v != CUT:
                s = shores[v]
                assert s.wait(lambda s=s, v=v: len(s.status) >= heard[v] + 6, 20), v
        assert len(cut.status) == heard[CUT]
        replies = list(cut.session.get(cut.keys.status, timeout=2.0))
        assert not [r for r in replies if r.ok is not None]  # no answer through the router

        proxy.restore()
        assert cut.wait(lambda: len(cut.status) > heard[CUT], 30), "cut boat not back"
        assert router.saw(f"vessel {CUT} up", 5)
        assert sum(f"vessel {CUT} up" in x for x in router.lines) == 2  # before and after
        for v in VESSELS:
            s = shores[v]
            assert s.wait(lambda s=s, v=v: done(s, ids[v]), 240, step_s=1.0), (
                v,
                s.latest_status(),
            )
        for v in VESSELS:  # nobody restarted
            assert stacks[v].daemon.poll() is None and stacks[v].sim.poll() is None
            assert "collision" not in (stacks[v].workdir / "sim.log").read_text()
    finally:
        for s in shores.values():
            with contextlib.suppress(Exception):
                s.close()
        for stack in stacks.values():
            stack.close()
        proxy.close()
        router.stop()
