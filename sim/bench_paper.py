"""`usvd bench paper`: the paper's experiments (Tables 7, 8 and 9) with our planners.

Every planner drives through the same world (truth + chart with unknown regions, forward
90 degree sensor, see `sim.harness`) from the same start to the same target, `--runs` times
with seeds 0, 1, ... after one uncounted warm-up run; planning time excludes the simulation.
For each planner: best / mean / worst / standard deviation of planning time (all runs) and
distance (successful runs), success rate, collisions with the truth map, Welch's t-test
against the hybrid (scipy.stats.ttest_ind, equal_var=False), and the distance over the
oracle: the smoothed optimal path on the fully revealed truth. `hybrid+clear` is the hybrid
with the clearance cost the daemon plans with (not in the paper). The paper's own figures
(MATLAB R2016b on a Xeon E5-2620 v3) are printed beside ours.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
import warnings
from pathlib import Path

import numpy as np
from scipy import stats as scistats

from sim.harness import run_planner
from sim.plots import plot_run
from sim.world import World, get_world
from usvd.control.route import DEFAULT_CLEARANCE
from usvd.planning.astar import astar_search, path_length
from usvd.planning.registry import PLANNERS, PlannerUnavailable, load_planner
from usvd.planning.smoothing import smooth_path

# Bench rows that are a registered planner with other parameters: the hybrid as the daemon runs
# it, with the clearance cost (`usvd.planning.clearance`, config defaults; not in the paper)
VARIANTS = {"hybrid+clear": ("hybrid", {"clearance": DEFAULT_CLEARANCE})}
HYBRIDS = ["hybrid", "hybrid+clear"]
DEFAULT_PLANNERS = {
    "paper30": ["astar_replan", "apf", "improved_apf", "pbpf", *HYBRIDS, "dstar_lite", "aco"],
    "paper80": ["aco", *HYBRIDS, "dstar_lite", "astar_replan", "improved_apf", "pbpf", "apf"],
}

# The paper's figures: Table 8 (30 runs on its 30x30 map), Table 7 (the traditional APF,
# one run, no distance: it did not reach the target) and Table 9 (80x80, one run each).
PAPER = {
    "paper30": {
        "astar_replan": {"time": (1.3050, 1.3882, 1.4693, 0.0328), "dist": (360.9160,) * 3 + (0,)},
        "apf": {"time": (0.4269,), "dist": None},
        "improved_apf": {
            "time": (0.3233, 0.4836, 0.5930, 0.0828),
            "dist": (423.0, 514.8, 615.0, 44.594),
        },
        "pbpf": {
            "time": (1.8326, 1.9185, 2.0371, 0.0567),
            "dist": (349.3550, 371.7431, 402.8790, 17.1334),
        },
        "hybrid": {
            "time": (0.4952, 0.5082, 0.5752, 0.0192),
            "dist": (360.4957, 360.9243, 360.9390, 0.0035),
        },
    },
    "paper80": {
        "aco": {"time": (2055.63,), "dist": (1153.3815,)},
        "hybrid": {"time": (21.5233,), "dist": (1184.3271,)},
    },
}
FIGURE = {
    ("paper30", "astar_replan"): "Fig. 8",
    ("paper30", "apf"): "Fig. 9",
    ("paper30", "improved_apf"): "Fig. 10",
    ("paper30", "pbpf"): "Fig. 11",
    ("paper30", "hybrid"): "Fig. 12",
    ("paper80", "aco"): "Fig. 13",
    ("paper80", "hybrid"): "Fig. 14(a)",
}


def oracle_path(world: World) -> tuple[np.ndarray, float]:
    """The smoothed optimal path on the fully revealed truth (inflated), and the seconds."""
    _oracle_search(world)  # warm-up: load the compiled kernels before timing
    t0 = time.perf_counter()
    path = _oracle_search(world)
    return path, time.perf_counter() - t0


def _oracle_search(world: World) -> np.ndarray:
    blocked = world.truth.inflated(world.safety_m).cells == 1
    result = astar_search(blocked, world.start, world.goal)
    if result.path is None:
        raise RuntimeError(f"{world.name}: the goal is unreachable even on the truth")
    return smooth_path(np.asarray(result.path, dtype=np.float64), blocked)


def summary(values: list[float]) -> dict[str, float] | None:
    """best / mean / worst / std (population std, as a table of runs), None when empty."""
    if not values:
        return None
    arr = np.asarray(values, dtype=np.float64)
    return {
        "best": float(arr.min()),
        "mean": float(arr.mean()),
        "worst": float(arr.max()),
        "std": float(arr.std()),
    }


def welch_p(a: list[float], b: list[float]) -> float | None:
    """Two-sided p-value of Welch's t-test, None when it is undefined."""
    if len(a) < 2 or len(b) < 2:
        return None
    if np.ptp(a) == 0 and np.ptp(b) == 0:  # all equal (np.std can leave ~1e-13 of rounding)
        return 0.0 if np.mean(a) != np.mean(b) else 1.0
    with warnings.catch_warnings():  # nearly identical samples: scipy warns, p is still fine
        warnings.simplefilter("ignore", RuntimeWarning)
        return float(scistats.ttest_ind(a, b, equal_var=False).pvalue)


def bench_world(
    world: World,
    planners: list[str],
    runs: int,
    max_seconds: float,
    png_dir: Path | None,
    log=print,
) -> tuple[dict, dict]:
    """Run every planner on `world`; returns (JSON entries, raw per-run samples)."""
    oracle, oracle_s = oracle_path(world)
    oracle_m = path_length(oracle) * world.resolution
    entries: dict = {}
    samples: dict = {}
    for name in planners:
        try:
            base, params = VARIANTS.get(name, (name, {}))
            planner = load_planner(base, **params)
        except PlannerUnavailable as exc:
            log(f"  skipping {name}: {exc}")
            continue
        times, dists, results = [], [], []
        run_planner(planner, world, seed=runs)  # warm-up run, not counted (compiled kernels)
        started = time.perf_counter()
        for seed in range(runs):
            stats = run_planner(planner, world, seed=seed)
            results.append(stats)
            times.append(stats.planning_time_s)
            if stats.success:
                dists.append(stats.length_m)
            if time.perf_counter() - started > max_seconds and seed + 1 < runs:
                log(f"  {name}: stopped after {seed + 1} runs (--max-seconds {max_seconds:g})")
                break
        dist = summary(dists)
        entries[name] = {
            "runs": len(results),
            "success_rate": sum(r.success for r in results) / len(results),
            "collisions": int(sum(r.collisions for r in results)),
            "time_s": summary(times),
            "distance_m": dist,
            "oracle_ratio": dist["mean"] / oracle_m if dist else None,
        }
        samples[name] = {"time": times, "dist": dists, "results": results}
        if png_dir is not None:
            shown = next((r for r in results if r.success), results[0])
            fig = FIGURE.get((world.name, name), "")
            plot_run(
                world,
                shown,
                png_dir / f"{world.name}_{name}.png",
                title=f"{world.name}: {name} ({fig + ' style' if fig else 'ours'})",
                oracle=oracle,
            )
    entries["oracle"] = {
        "runs": 1,
        "success_rate": 1.0,
        "collisions": 0,
        "time_s": summary([oracle_s]),
        "distance_m": summary([oracle_m]),
        "oracle_ratio": 1.0,
    }
    return entries, samples


def _fmt(v: float | None, digits: int = 4) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    return f"{v:.{digits}f}"


def _p(v: float | None) -> str:
    if v is None:
        return "-"
    return f"{v:.2e}{'(+)' if v < 0.05 else ''}"


def print_table(world: World, entries: dict, samples: dict, log=print) -> None:
    """Tables 8 / 9 as text: ours first, then the paper's row beside it."""
    log(
        f"\n== {world.name}: {world.truth.shape[0]}x{world.truth.shape[1]}, start {world.start},"
        f" target {world.goal}, {world.resolution:g} m cells =="
    )
    head = (
        f"{'planner':<13}{'runs':>5}{'succ':>6}{'coll':>5}"
        f"{'t best ms':>11}{'t mean ms':>11}{'t worst ms':>11}{'t std ms':>10}{'t-test':>12}"
        f"{'d best m':>10}{'d mean m':>10}{'d worst m':>10}{'d std':>9}{'t-test':>12}{'/oracle':>9}"
    )
    log(head)
    hyb = samples.get("hybrid")
    for name, e in entries.items():
        t, d = e["time_s"], e["distance_m"] or {}
        s = samples.get(name)
        pt = pd = None
        if s is not None and hyb is not None and name != "hybrid":
            pt, pd = welch_p(s["time"], hyb["time"]), welch_p(s["dist"], hyb["dist"])
        log(
            f"{name:<13}{e['runs']:>5}{e['success_rate']:>6.2f}{e['collisions']:>5}"
            f"{t['best'] * 1e3:>11.2f}{t['mean'] * 1e3:>11.2f}{t['worst'] * 1e3:>11.2f}"
            f"{t['std'] * 1e3:>10.2f}{_p(pt):>12}"
            f"{_fmt(d.get('best'), 1):>10}{_fmt(d.get('mean'), 1):>10}{_fmt(d.get('worst'), 1):>10}"
            f"{_fmt(d.get('std'), 2):>9}{_p(pd):>12}{_fmt(e['oracle_ratio']):>9}"
        )
        paper = PAPER.get(world.name, {}).get(name)
        if paper:
            pt_ = "/".join(f"{v * 1e3:.1f}" for v in paper["time"])
            pdist = "/".join(f"{v:.1f}" for v in paper["dist"]) if paper["dist"] else "not reached"
            log(f"{'  paper':<13} time ms (best/mean/worst/std) {pt_}; distance m {pdist}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="usvd bench paper", description=__doc__.split("\n")[0])
    parser.add_argument("--runs", type=int, default=30, help="seeded runs per planner (30)")
    parser.add_argument("--json", type=Path, help="write the results as JSON here")
    parser.add_argument("--png-dir", type=Path, help="write one PNG per planner per world here")
    parser.add_argument("--worlds", default="paper30,paper80", help="comma-separated worlds")
    parser.add_argument("--planners", help="comma-separated planners (default: per world)")
    parser.add_argument(
        "--max-seconds",
        type=float,
        default=300.0,
        help="stop a planner's runs on a world after this much wall time (at least one run)",
    )
    args = parser.parse_args(argv)
    if args.runs < 1:
        parser.error("--runs must be at least 1")
    worlds = [w for w in args.worlds.split(",") if w]
    chosen = [p for p in args.planners.split(",") if p] if args.planners else None
    for name in chosen or []:
        if name not in PLANNERS and name not in VARIANTS:
            known = ", ".join([*PLANNERS, *VARIANTS])
            parser.error(f"unknown planner {name!r}; known: {known}")
    out: dict = {"worlds": {}}
    for world_name in worlds:
        try:
            world = get_world(world_name)
        except ValueError as exc:
            parser.error(str(exc))
        planners = chosen or DEFAULT_PLANNERS.get(world_name, list(PLANNERS))
        print(
            f"running {', '.join(planners)} on {world_name}, {args.runs} runs each ...", flush=True
        )
        entries, samples = bench_world(world, planners, args.runs, args.max_seconds, args.png_dir)
        print_table(world, entries, samples)
        out["worlds"][world_name] = entries
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=2) + "\n", encoding="utf-8")
        print(f"\nwrote {args.json}")
    if args.png_dir:
        print(f"wrote pictures to {args.png_dir}/")
    return 0


if __name__ == "__main__":
    sys.exit(main())
