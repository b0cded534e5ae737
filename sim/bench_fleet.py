"""`usvd bench fleet`: the fleet's allocation against one boat and against the solver's best.

Three boats at three seeded places of a random lake (lake:SIZE, islands and reefs), 30 seeded
stations on its charted water; each boat's distances over water as its own planner gives them
(`usvd.campaign.queue.distance_matrix`, what `rpc/distances` answers), the cruise speed and the
hold and pump times of the default `[mission]`. Printed: the makespan (the fleet's finish, from
each boat where it is) of the allocation with `fleet.allocate_time_s`, of the same solver given
`--best-s` seconds, and of one boat doing every station (the same solver, that boat alone);
the ratios, and the solve times. With `--battery-mah C` (one capacity for every boat, or one per
boat) the fleet and best runs again with each boat's battery full at C mAh as the boat would
tell it (`usvd.mission.battery.budget`: the default reserve and priors, not learned yet; home
where it starts): their makespans, the stations the batteries leave out, and each boat's need.
Then the dashboard's fleet map for the allocation (`usvd.fleet.progress`): its status message's
size and build time, and its ETA (straight from each boat to its first station, then the boats'
metres over water) against the makespan.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np
from scipy import ndimage

from sim.world import random_lake
from usvd.campaign.queue import distance_matrix
from usvd.config import FleetConfig, MissionConfig
from usvd.fleet.allocate import Allocation, Boat, Station, allocate
from usvd.fleet.progress import Legs, fleet_status
from usvd.fleet.store import FleetStation
from usvd.geo import LocalFrame
from usvd.grid import FREE, OBSTACLE
from usvd.mission.battery import BatteryLevel, ConsumptionEstimator, budget

FRAME = LocalFrame(47.0, 8.0)  # the lake's datum, for the fleet map's lat/lon


def case(size: int, boats: int, n: int, seed: int) -> tuple[list[Station], list[Boat], list]:
    """The stations, the boats, and where they are (local metres: the boats', then the
    stations')."""
    lake = random_lake(size, seed)
    grid, m = lake.chart, MissionConfig()
    blocked = grid.inflated(lake.safety_m).cells == OBSTACLE
    labels, _ = ndimage.label(~blocked)
    free = np.argwhere((labels == labels[lake.start]) & (grid.cells == FREE) & ~blocked)
    rng = np.random.default_rng(seed)
    pick = free[rng.choice(len(free), n + boats, replace=False)]
    pts = [grid.cell_to_xy(*c) for c in pick[boats:]]
    stations = [Station(f"s{i}", m.hold_still_s + m.pump_s) for i in range(n)]
    out = []
    for v, cell in enumerate(pick[:boats]):
        matrix, refused = distance_matrix(grid, lake.safety_m, grid.cell_to_xy(*cell), pts)
        assert not refused, refused
        out.append(Boat(f"boat{v + 1}", matrix, m.cruise_speed_m_s))
    return stations, out, [grid.cell_to_xy(*c) for c in pick[:boats]] + pts


def fleet_map(stations: list[Station], boats: list[Boat], xy: list, alloc: Allocation) -> dict:
    """The fleet map's status for `alloc`, as the fleet service publishes it: bytes, build
    time, ETA."""
    ll = [tuple(float(v) for v in FRAME.to_geodetic(x, y)) for x, y in xy]
    at = {s.id: ll[len(boats) + i] for i, s in enumerate(stations)}
    service = {s.id: s.service_s for s in stations}
    rows = [FleetStation("bench", sid, i, *at[sid], None, None, None, "assigned", b, i, rank,
                         False, False, "")
            for b, route in alloc.routes.items() for rank, sid in enumerate(route)
            for i in [int(sid[1:])]]  # fmt: skip
    ids = {s.id: i + 1 for i, s in enumerate(stations)}
    legs = {b.name: Legs(ids, b.matrix) for b in boats}
    views = {b.name: {"alive": True, "unfit": None, "state": "idle", "position": list(ll[v])}
             for v, b in enumerate(boats)}  # fmt: skip
    campaign = [{"name": "bench", "status": "active"}]
    t = time.perf_counter()
    msg = fleet_status("fleet", campaign, rows, views, legs, boats[0].speed_m_s,
                       lambda s: service[s.station_id], [])  # fmt: skip
    payload = msg.to_json()
    return {"build_ms": (time.perf_counter() - t) * 1000, "bytes": len(payload),
            "eta_s": msg.eta_s, "makespan_s": alloc.makespan_s}  # fmt: skip


def with_batteries(boats: list[Boat], capacities: list[float]) -> list[Boat]:
    """The boats with full batteries of these capacities, as each would tell the fleet, and
    home where it starts (its distances are symmetric: home_m is its matrix's first column)."""
    m = MissionConfig()
    use = ConsumptionEstimator(m.battery_prior_mah_per_m, m.battery_prior_mah_per_s).estimate()
    return [
        dataclasses.replace(b, energy=budget(BatteryLevel(consumed_mah=0.0, capacity_mah=c), use,
                                             m.battery_reserve_pct),
                            home_m=b.matrix[:, 0].copy())
        for b, c in zip(boats, capacities, strict=True)
    ]  # fmt: skip


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="usvd bench fleet", description=__doc__.splitlines()[0])
    p.add_argument("--size", type=int, default=200, help="lake size, cells a side")
    p.add_argument("--boats", type=int, default=3)
    p.add_argument("--stations", type=int, default=30)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--best-s", type=float, default=30.0, help="the solver's long run, seconds")
    p.add_argument("--battery-mah", type=float, nargs="+", metavar="C",
                   help="also with full batteries of C mAh (one for all boats, or one per boat)")
    p.add_argument("--json", type=Path, help="write the figures here")
    a = p.parse_args(argv)
    if a.battery_mah and len(a.battery_mah) not in (1, a.boats):
        p.error(f"--battery-mah: one capacity, or {a.boats} (one per boat)")
    limit = FleetConfig().allocate_time_s
    t = time.perf_counter()
    stations, boats, xy = case(a.size, a.boats, a.stations, a.seed)
    matrices_s = time.perf_counter() - t
    tries = [("fleet", boats, limit), ("best", boats, a.best_s), ("one boat", boats[:1], limit)]
    if a.battery_mah:
        held = with_batteries(boats, a.battery_mah * (a.boats // len(a.battery_mah)))
        tries += [("fleet+batt", held, limit), ("best+batt", held, a.best_s)]
    runs, allocs = {}, {}
    for what, fleet, secs in tries:
        t = time.perf_counter()
        alloc = allocs[what] = allocate(stations, fleet, secs)
        runs[what] = {"makespan_s": alloc.makespan_s, "solve_s": time.perf_counter() - t,
                      "limit_s": secs, "per_boat": {b: len(r) for b, r in alloc.routes.items()},
                      "finish_s": alloc.finish_s, "refused": len(alloc.refused),
                      "unallocated": len(alloc.unallocated),
                      "need_mah": alloc.need_mah}  # fmt: skip
    f, best, one = runs["fleet"], runs["best"], runs["one boat"]
    print(f"lake:{a.size}:{a.seed}, {a.boats} boats, {a.stations} stations "
          f"(distance matrices {matrices_s:.1f} s)")  # fmt: skip
    if a.battery_mah:
        print("batteries (usable mAh above the reserve): " + ", ".join(
            f"{b.name} {b.energy.usable_mah:.0f}" for b in held))  # fmt: skip
    print(f"{'allocation':<12} {'limit s':>8} {'makespan s':>11} {'stations per boat':>18}"
          f" {'left out':>9} {'need mAh per boat':>22}")  # fmt: skip
    for what, r in runs.items():
        per = "/".join(str(k) for k in r["per_boat"].values())
        need = "/".join(f"{v:.0f}" for v in r["need_mah"].values()) if "batt" in what else "-"
        print(f"{what:<12} {r['limit_s']:>8.1f} {r['makespan_s']:>11.0f} {per:>18}"
              f" {r['unallocated']:>9} {need:>22}")  # fmt: skip
    print(f"fleet / best {f['makespan_s'] / best['makespan_s']:.3f}   "
          f"fleet / one boat {f['makespan_s'] / one['makespan_s']:.3f}")  # fmt: skip
    if a.battery_mah:
        fb, bb = runs["fleet+batt"], runs["best+batt"]
        print(f"with batteries: fleet / best {fb['makespan_s'] / bb['makespan_s']:.3f}   "
              f"fleet / fleet without {fb['makespan_s'] / f['makespan_s']:.3f}   (stations left"
              f" out {fb['unallocated']} and {bb['unallocated']}: fewer first, then the"
              " makespan)")  # fmt: skip
    shown = fleet_map(stations, boats, xy, allocs["fleet"])
    print(f"fleet map: status of {a.stations} stations {shown['bytes'] / 1000:.1f} kB, built in "
          f"{shown['build_ms']:.1f} ms; ETA {shown['eta_s']:.0f} s vs makespan "
          f"{shown['makespan_s']:.0f} s")  # fmt: skip
    if a.json:
        a.json.write_text(json.dumps({"args": vars(a) | {"json": str(a.json)}, **runs,
                                      "fleet_map": shown}, indent=2))  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
