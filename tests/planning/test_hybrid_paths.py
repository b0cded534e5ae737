"""Speed work on the hybrid planner keeps its paths: the bench's seeded runs, bit for bit.

`usvd bench paper` runs the hybrid on paper30 and paper80 with seeds 0..29 (and 30 as its
warm-up), with and without the clearance cost. `data/hybrid_paths.npz` holds, for each of those
runs, the path the boat drove and the planner's effort counts, recorded with the planner as it
was before its speed-ups (main at 39dda7e). A change that moves any point by any amount, or that
makes the planner search or re-plan differently, fails here. Re-record only for an intended
change of behaviour: `python -m tests.planning.test_hybrid_paths`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sim.harness import run_planner
from sim.world import get_world
from usvd.control.route import DEFAULT_CLEARANCE
from usvd.planning.hybrid import HybridPlanner

DATA = Path(__file__).with_name("data") / "hybrid_paths.npz"
WORLDS = ("paper30", "paper80")
SEEDS = range(31)
COUNTS = ("astar_calls", "apf_calls", "escapes", "replans", "local_paths", "nodes_expanded")
SETTINGS = {"paper": None, "clearance": DEFAULT_CLEARANCE}


def _runs(world_name: str, setting: str) -> dict[str, np.ndarray]:
    """Path and counts of every seeded run, keyed as in the data file."""
    world = get_world(world_name)
    planner = HybridPlanner(clearance=SETTINGS[setting])
    out = {}
    for seed in SEEDS:
        stats = run_planner(planner, world, seed=seed)
        key = f"{world_name}/{setting}/{seed}"
        out[f"{key}/path"] = stats.path
        out[f"{key}/counts"] = np.array([getattr(stats, c) for c in COUNTS] + [stats.success])
    return out


@pytest.fixture(scope="module")
def recorded() -> dict[str, np.ndarray]:
    with np.load(DATA) as data:
        return dict(data)


def test_the_record_covers_every_bench_run(recorded):
    assert len(recorded) == len(WORLDS) * len(SETTINGS) * len(SEEDS) * 2
    # the clearance cost changes the route somewhere, so the two settings are really compared
    for w in WORLDS:
        assert any(
            not np.array_equal(recorded[f"{w}/paper/{s}/path"], recorded[f"{w}/clearance/{s}/path"])
            for s in SEEDS
        )


@pytest.mark.parametrize("setting", SETTINGS)
@pytest.mark.parametrize("world_name", WORLDS)
def test_paths_and_effort_equal_the_recorded_ones(recorded, world_name, setting):
    for key, now in _runs(world_name, setting).items():
        before = recorded[key]
        assert now.shape == before.shape, f"{key}: {now.shape} points, recorded {before.shape}"
        assert np.array_equal(now, before), f"{key} differs from the recorded run"


if __name__ == "__main__":
    DATA.parent.mkdir(exist_ok=True)
    runs = {k: v for w in WORLDS for s in SETTINGS for k, v in _runs(w, s).items()}
    np.savez_compressed(DATA, **runs)
    print(f"wrote {len(runs)} arrays to {DATA} ({DATA.stat().st_size} bytes)")
