"""`usvd bench tls`: what mutual TLS and access control cost on the shore's status round trip.

Three boats (simulator + daemon each, real processes) run side by side, each reached by its own
shore session over loopback:

- `tcp-open`: plain TCP, `zenoh.insecure = true` and nobody listed, so no access control;
- `tcp-acl`: plain TCP with the default loopback-only access control;
- `tls-acl`: mutual TLS (a fresh `usvd certs` CA), the shore's certificate listed as operator.

The shore queries `usv/<v>/status` (shore -> boat -> shore: the daemon's queryable answers on
its Zenoh thread) round-robin across the three, so machine load hits all of them alike, and
reports the round trip's p50 / p90 / p99 / max in milliseconds, plus an `rpc/samples` round
trip (through the daemon's asyncio loop and its store). Timings on a shared machine are noisy;
run it twice.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from sim.demo import Shore, Stack
from sim.world import random_lake
from usvd.certs import init_ca, issue

VARIANTS = ("tcp-open", "tcp-acl", "tls-acl")


def _stats(ms: list[float]) -> dict[str, float]:
    a = np.asarray(ms)
    return {
        "n": int(a.size),
        "p50": round(float(np.percentile(a, 50)), 3),
        "p90": round(float(np.percentile(a, 90)), 3),
        "p99": round(float(np.percentile(a, 99)), 3),
        "max": round(float(a.max()), 3),
    }


def _variant(name: str, stack: Stack, ca: Path) -> tuple[dict, dict]:
    """The daemon's extra config and the shore's [zenoh] keys for one variant."""
    if name == "tcp-open":
        return {"zenoh.insecure": True}, {}
    if name == "tcp-acl":
        return {}, {}
    tls = {"tls_root_ca_certificate": str(ca / "ca.crt"), "tls_enable_mtls": True}
    boat = {
        **{f"zenoh.{k}": v for k, v in tls.items()},
        "zenoh.tls_listen_certificate": str(ca / "bench-boat.crt"),
        "zenoh.tls_listen_private_key": str(ca / "bench-boat.key"),
        "zenoh.listen": [f"tls/127.0.0.1:{stack.zenoh_port}"],
        "zenoh.access.operators": ["bench-shore"],
    }
    shore = {
        **tls,
        "tls_connect_certificate": str(ca / "bench-shore.crt"),
        "tls_connect_private_key": str(ca / "bench-shore.key"),
    }
    return boat, shore


def _round_trip(shore: Shore) -> float | None:
    t0 = time.perf_counter()
    for reply in shore.session.get(shore.keys.status, timeout=5.0):
        if reply.ok is not None:
            return (time.perf_counter() - t0) * 1000
    return None


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="usvd bench tls", description=__doc__.splitlines()[0])
    parser.add_argument("--queries", type=int, default=500, help="status queries per variant")
    parser.add_argument("--rpcs", type=int, default=50, help="rpc/samples calls per variant")
    parser.add_argument("--json", metavar="FILE", help="also write the figures here")
    args = parser.parse_args(argv)

    world = random_lake(40, 2, resolution=2.0)
    stacks: dict[str, Stack] = {}
    shores: dict[str, Shore] = {}
    with tempfile.TemporaryDirectory(prefix="usvd-bench-tls-") as tmp:
        ca = Path(tmp) / "ca"
        init_ca(ca)
        issue(ca, "bench-boat", "vessel")
        issue(ca, "bench-shore", "operator")
        try:
            for name in VARIANTS:
                stack = Stack(Path(tmp) / name, world, vessel_id=name, sim_args=["--calm"])
                boat, shore_keys = _variant(name, stack, ca)
                stack.extra = boat
                stacks[name] = stack  # closed in `finally`, whatever happens next
                stack.start_sim()
                stack.start_daemon()
                proto = "tls" if name.startswith("tls") else "tcp"
                ep = f"{proto}/127.0.0.1:{stack.zenoh_port}"
                shores[name] = Shore(name, ep, **shore_keys)
            for name, shore in shores.items():
                if not shore.wait(lambda s=shore: s.latest_status() is not None, 120.0):
                    raise SystemExit(f"no status from the {name} daemon")
            for shore in shores.values():  # warm the links and the queryables
                for _ in range(20):
                    _round_trip(shore)
            status: dict[str, list[float]] = {n: [] for n in VARIANTS}
            lost = dict.fromkeys(VARIANTS, 0)
            for _ in range(args.queries):
                for name in VARIANTS:
                    ms = _round_trip(shores[name])
                    if ms is None:
                        lost[name] += 1
                    else:
                        status[name].append(ms)
            rpc: dict[str, list[float]] = {n: [] for n in VARIANTS}
            for _ in range(args.rpcs):
                for name in VARIANTS:
                    t0 = time.perf_counter()
                    if shores[name].rpc("samples").get("ok"):
                        rpc[name].append((time.perf_counter() - t0) * 1000)
        finally:
            for shore in shores.values():
                shore.close()
            for stack in stacks.values():
                stack.close()
    out = {
        "status_round_trip_ms": {n: {**_stats(status[n]), "lost": lost[n]} for n in VARIANTS},
        "rpc_samples_round_trip_ms": {n: _stats(rpc[n]) for n in VARIANTS},
    }
    s = out["status_round_trip_ms"]
    out["tls_cost_ms"] = {
        q: round(s["tls-acl"][q] - s["tcp-acl"][q], 3) for q in ("p50", "p90", "p99")
    }
    out["acl_cost_ms"] = {
        q: round(s["tcp-acl"][q] - s["tcp-open"][q], 3) for q in ("p50", "p90", "p99")
    }
    print(f"{'status round trip (ms)':<24}{'n':>6}{'p50':>9}{'p90':>9}{'p99':>9}{'max':>9}")
    for name in VARIANTS:
        r = s[name]
        print(f"{name:<24}{r['n']:>6}{r['p50']:>9.2f}{r['p90']:>9.2f}{r['p99']:>9.2f}"
              f"{r['max']:>9.2f}")  # fmt: skip
    print(f"{'rpc/samples (ms)':<24}")
    for name in VARIANTS:
        r = out["rpc_samples_round_trip_ms"][name]
        print(f"{name:<24}{r['n']:>6}{r['p50']:>9.2f}{r['p90']:>9.2f}{r['p99']:>9.2f}"
              f"{r['max']:>9.2f}")  # fmt: skip
    print("TLS cost (tls-acl - tcp-acl):", out["tls_cost_ms"])
    print("ACL cost (tcp-acl - tcp-open):", out["acl_cost_ms"])
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2) + "\n")
    return 0
