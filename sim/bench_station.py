"""`usvd bench station`: how close to its station each sample's water really came from.

Runs the real processes (simulated autopilot, daemon, a shore client in this process) on the
demo's lake (`examples/lake.geojson`) in the demo's seeded breeze and current, and again in calm
water (`usvd sim --calm`), giving the boat `--stations` stations over open water each time, once
per receiver: the simulator's default standalone receiver and an RTK one. The simulator's truth
(SIMSTATE on a spare port, `sim.clearance.TruthTrack`) and the autopilot's own position
(GLOBAL_POSITION_INT) are kept for every run of the pump. For each sample it prints:

- `true_m`: the distance from the station of where the boat really was while pumping (the mean
  of the truth over the pump's run): where the water came from;
- `drift_m`: the farthest the boat really was from the station while pumping;
- `hold_m`: the distance from the station of the autopilot's mean position over the run: the
  holding itself, as well as anything on board can judge it;
- `receiver_m`: how far the autopilot's mean position was from the truth's: the receiver's
  error, which neither the autopilot nor the daemon can see;
- `record_err_m`: the distance of the sample record's position from the truth mean (what the
  record says against what happened);
- `stray_m`: how far the record says the boat strayed (by the estimate), and whether the
  sample was marked strayed (`strayed` in the summary: how many were);

and p50 / p95 of each. Targets: p95 of `true_m` and `drift_m` <= 0.5 m calm, <= 1.0 m in the
breeze. `true_m` is the holding and the receiver's error together, so the receiver is named with
each figure:

- `standalone`: the simulator's default (`usvd sim --gps 1.0:0.5`): 1.0 m white noise and a slow
  (Gauss-Markov, 300 s) error of 0.5 m per axis, a single-frequency receiver with SBAS;
- `rtk`: `--gps 0.02:0.02`, an RTK fix, the kind of receiver boats that hold within decimetres
  carry.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from sim.clearance import TruthTrack, off_station, split_off_station
from sim.demo import (
    DEMO_CAMPAIGN,
    DEMO_CHART,
    DEMO_RESOLUTION_M,
    Shore,
    Stack,
    campaign_world,
    pick_points,
)
from usvd.charts import load_chart
from usvd.mission.store import DB_NAME, MissionStore

TARGETS_M = {"breeze": 1.0, "calm": 0.5}
RECEIVERS = {"standalone": None, "rtk": "0.02:0.02"}  # `usvd sim --gps` (None: its default)
FIGURES = ("true_m", "drift_m", "hold_m", "receiver_m", "record_err_m")


def _pct(values, q) -> float | None:
    return round(float(np.percentile(values, q)), 3) if len(values) else None


def run_stations(workdir: Path, calm: bool, n: int, seed: int, speedup: float, timeout_s: float,
                 say, gps: str | None = None) -> list[dict]:  # fmt: skip
    """One run: `n` stations sampled on the demo lake; a row per sample (see the module)."""
    workdir.mkdir(parents=True, exist_ok=True)
    world, truth_file = campaign_world(DEMO_CHART, DEMO_CAMPAIGN, workdir)
    datum = load_chart(DEMO_CHART, DEMO_RESOLUTION_M).datum
    cells = pick_points(world, n, clearance_m=world.safety_m + 3 * world.resolution, seed=seed)
    stack = Stack(
        workdir, world, speedup=speedup, seed=seed, vessel_id="bench", datum=datum,
        truth_file=truth_file, chart_file=DEMO_CHART,
        sim_args=(["--calm"] if calm else []) + ([f"--gps={gps}"] if gps else []),
    )  # fmt: skip
    stations: dict[str, tuple[float, float]] = {}
    with stack:
        stack.start_sim()
        truth = TruthTrack(stack.truth_port, datum)
        stack.start_daemon()
        shore = Shore(stack.vessel_id, f"tcp/127.0.0.1:{stack.zenoh_port}")
        try:
            # the planner's compiled code loads first: minutes on a loaded machine
            if not shore.wait(lambda: shore.latest_status() is not None, 300.0):
                raise SystemExit("no status from the daemon within 300 s")
            for i, cell in enumerate(cells):
                lat, lon = stack.cell_latlon(cell)
                payload = {"task_id": f"st{i}", "lat": lat, "lon": lon}
                reply = shore.rpc("sample_add", payload, timeout_s=60.0)
                if not reply.get("ok"):
                    raise SystemExit(f"station refused: {reply}")
                stations[f"st{i}"] = stack.frame.to_enu(lat, lon)
            t0 = time.monotonic()
            while len(shore.kinds("sample_taken")) < n and time.monotonic() - t0 < timeout_s:
                if stack.daemon.poll() is not None or stack.sim.poll() is not None:
                    raise SystemExit(f"a subprocess died; see the logs in {workdir}")
                time.sleep(0.5)
            say(f"  {len(shore.kinds('sample_taken'))}/{n} sampled in "
                f"{time.monotonic() - t0:.0f} s")  # fmt: skip
            time.sleep(1.0)  # the last "SIM pump off"
            runs, navs = truth.pumped(), truth.pumped(nav=True)
        finally:
            truth.close()
            shore.close()
    with MissionStore(workdir / "state" / DB_NAME) as store:
        records = [r for r in store.samples() if r.status == "ok"]
    if len(records) != len(runs):
        say(f"  {len(records)} samples but {len(runs)} pump runs: matched in order")
    rows = []
    for rec, run, nav in zip(records, runs, navs, strict=False):
        if not len(run) or not len(nav):
            continue
        row = split_off_station(run, nav, stations[rec.task_id])
        row["record_err_m"], _ = off_station(run, stack.frame.to_enu(rec.lat, rec.lon))
        rows.append({"task_id": rec.task_id} | {k: round(row[k], 3) for k in FIGURES}
                    | {"stray_m": rec.stray_m, "marked": "strayed" in rec.pump_result})
    return rows


def summary(rows: list[dict], target_m: float) -> dict:
    """p50 / p95 of each figure of `rows`, and whether the p95s meet `target_m`."""
    out: dict = {"samples": len(rows), "strayed": sum(bool(r.get("marked")) for r in rows)}
    for key in FIGURES:
        values = [r[key] for r in rows]
        out[key] = {"p50": _pct(values, 50), "p95": _pct(values, 95)}
    p95s = [out[k]["p95"] for k in ("true_m", "drift_m")]
    out["target_p95_m"] = target_m
    out["met"] = bool(rows) and all(p is not None and p <= target_m for p in p95s)
    return out


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="usvd bench station", description=__doc__.splitlines()[0])
    parser.add_argument("--stations", type=int, default=10, help="stations per run")
    parser.add_argument("--seed", type=int, default=1, help="the demo's seed: its breeze")
    parser.add_argument("--speedup", type=float, default=10.0, help="simulator speed-up")
    parser.add_argument("--timeout", type=float, default=600.0, help="per run, seconds")
    parser.add_argument("--only", choices=tuple(TARGETS_M), help="one of the two waters")
    parser.add_argument(
        "--receivers", nargs="+", choices=tuple(RECEIVERS), default=list(RECEIVERS),
        help="the boat's GPS receivers, a run each (default both: standalone, rtk)",
    )  # fmt: skip
    parser.add_argument("--json", action="store_true", help="one JSON line, no table")
    parser.add_argument("--keep", type=Path, help="keep each run's files (logs, store) here")
    args = parser.parse_args(argv)
    say = (lambda *a: None) if args.json else (lambda *a: print(*a, flush=True))
    out = {}
    for water in [args.only] if args.only else list(TARGETS_M):
        for receiver in args.receivers:
            name = f"{water}/{receiver}"
            say(f"{name}: {args.stations} stations on the demo lake (speed-up x{args.speedup:g})")
            with tempfile.TemporaryDirectory(prefix="usvd-bench-station-") as tmp:
                workdir = args.keep / water / receiver if args.keep else Path(tmp)
                calm, gps = water == "calm", RECEIVERS[receiver]
                rows = run_stations(workdir, calm, args.stations, args.seed, args.speedup,
                                    args.timeout, say, gps)  # fmt: skip
            for r in rows:
                say(f"  {r['task_id']:<5} true {r['true_m']:5.2f} m  drift {r['drift_m']:5.2f} m"
                    f"  hold {r['hold_m']:5.2f} m  receiver {r['receiver_m']:5.2f} m  "
                    f"record off the truth {r['record_err_m']:5.2f} m  "
                    f"stray {r['stray_m'] or 0:4.2f} m"
                    f"{' (marked)' if r['marked'] else ''}")  # fmt: skip
            out[name] = {"rows": rows, **summary(rows, TARGETS_M[water])}
            say("  " + json.dumps({k: v for k, v in out[name].items() if k != "rows"}))
    if args.json:
        print(json.dumps(out))
    return 0 if all(v["met"] for v in out.values()) else 1
