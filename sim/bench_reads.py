"""`usvd bench reads`: an operator's verbs while a viewer floods the boat with reads.

Runs the real processes (simulated autopilot and daemon on a 100 m lake) with one task under
way, then times the operator's pause / resume round trips (rpc, shore -> boat -> shore) first
without, then during a flood of `rpc/samples`, `rpc/tasks` and `map` queries from a viewer
process (no source id: one shared rate-limited bucket; `--inflight` unanswered at a time).
Timings on a shared, loaded machine are noisy: both phases suffer the same load.
Reported: verb latency p50 / p99 / max for each phase (target: max < 1 s under the flood), the
flood's queries sent / answered / refused per second, the events the flood caused (target 0)
and the boat's own count of refused reads (`links.shore_reads_refused`).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from sim.demo import Shore, Stack, pick_points
from sim.flood import FloodProcess, timed_verbs
from sim.world import random_lake


def _summary(timed: list[tuple[str, float, dict]]) -> dict:
    ms = np.array([dt * 1000 for _, dt, _ in timed])
    return {
        "verbs": len(ms),
        "refused": sum(1 for *_, r in timed if not r.get("ok")),
        "p50_ms": round(float(np.percentile(ms, 50)), 1),
        "p99_ms": round(float(np.percentile(ms, 99)), 1),
        "max_ms": round(float(ms.max()), 1),
    }


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="usvd bench reads", description=__doc__.splitlines()[0])
    parser.add_argument("--cycles", type=int, default=10, help="pause + resume pairs per phase")
    parser.add_argument("--inflight", type=int, default=64, help="flood queries unanswered")
    parser.add_argument("--json", metavar="FILE", help="also write the figures here")
    args = parser.parse_args(argv)
    world = random_lake(50, 4, resolution=2.0)
    [cell] = pick_points(world, 1, clearance_m=world.safety_m + 4.0, seed=11)
    with (
        tempfile.TemporaryDirectory(prefix="usvd-bench-") as tmp,
        Stack(Path(tmp), world, speedup=10.0, vessel_id="bench", sim_args=["--calm"]) as stack,
    ):
        stack.start_sim()
        stack.start_daemon()
        endpoint = f"tcp/127.0.0.1:{stack.zenoh_port}"
        operator = Shore(stack.vessel_id, endpoint)
        try:
            if not operator.wait(lambda: operator.latest_status() is not None, 120.0):
                raise SystemExit("no status from the daemon")
            lat, lon = stack.cell_latlon(cell)
            operator.rpc("sample_add", {"task_id": "b1", "lat": lat, "lon": lon, "hold_s": 3600})
            busy = ("planning", "transit", "station_keeping")
            if not operator.wait(lambda: operator.latest_status()["mission_state"] in busy, 60):
                raise SystemExit(f"the boat never set off: {operator.latest_status()}")
            verbs = ["pause", "resume"] * args.cycles
            quiet = timed_verbs(operator.session, stack.vessel_id, verbs, 0.3)
            events0 = len(operator.events)
            t0 = time.monotonic()
            flood = FloodProcess(endpoint, stack.vessel_id, args.inflight)  # another viewer
            time.sleep(3.0)  # its interpreter and session up, the flood on
            loaded = timed_verbs(operator.session, stack.vessel_id, verbs, 0.3)
            f = flood.stop()
            seconds = time.monotonic() - t0 - 3.0  # about: its start-up is not flood
            time.sleep(1.0)
            ours = {operator.keys.rpc(v) for v in ("pause", "resume")}
            caused = [e for e in operator.events[events0:]
                      if e.get("key") and e["key"] not in ours]  # fmt: skip
            figures = {
                "quiet": _summary(quiet),
                "flood": _summary(loaded),
                "flood_reads": {
                    "seconds": round(seconds, 1),
                    "sent_per_s": round(f.sent / seconds),
                    "answered_per_s": round(f.ok / seconds, 1),
                    "refused_per_s": round(f.refused / seconds),
                    "errors": f.errors,
                },
                "events_from_flood": len(caused),
                "status_reads_refused": operator.latest_status()["links"]["shore_reads_refused"],
            }
        finally:
            operator.close()
    print(f"{'phase':<8} {'verbs':>5} {'refused':>7} {'p50 ms':>8} {'p99 ms':>8} {'max ms':>8}")
    for phase in ("quiet", "flood"):
        s = figures[phase]
        print(f"{phase:<8} {s['verbs']:>5} {s['refused']:>7} {s['p50_ms']:>8} {s['p99_ms']:>8} "
              f"{s['max_ms']:>8}")  # fmt: skip
    r = figures["flood_reads"]
    print(f"flood: {r['seconds']} s, {r['sent_per_s']} reads/s sent, {r['answered_per_s']}/s "
          f"answered, {r['refused_per_s']}/s refused {r['errors']}")  # fmt: skip
    print(f"events caused by the flood: {figures['events_from_flood']}; status "
          f"links.shore_reads_refused = {figures['status_reads_refused']}")  # fmt: skip
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2))
    return 0 if figures["flood"]["max_ms"] < 1000 and not figures["flood"]["refused"] else 1
