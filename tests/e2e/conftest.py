"""End-to-end fixtures: the simulator and the daemon as real processes, a Zenoh shore client.

The simulator runs here without current and wind (`--calm`). These tests are about the daemon
over the real protocols, not about disturbances (those are tested in tests/sim), and in the
seeded breeze a disarmed boat drifts 0.1-0.25 m/s - as a real one does: ArduPilot has no anchor.
It stays disarmed at least until the EKF is ready (40 s simulated) and in practice until the
daemon is up and has a task: from the lake's start cell, 4 m off the shore, the default seed
puts it aground at t = 55 s, i.e. 5.5 s of wall time at x10, which a loaded machine can take
just to start the daemon. The boat then plans from the shore, or the run sees a collision.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from pathlib import Path

import pytest

from sim.demo import Shore, Stack, pick_points
from sim.world import World, random_lake

SPEEDUP = 10.0
SIM_ARGS = ("--calm",)


REANCHOR = "estimator: "  # the daemon's event line: "estimator: imu: reanchor"


@pytest.fixture(autouse=True)
def no_reanchor(request, tmp_path_factory):
    """A run without injected faults must not make the estimator re-anchor (its model could
    not follow the boat): every daemon log written during the test is read at teardown, from
    where it stood when the test began. Tests that cut the GPS or the link are marked
    `faults`."""
    base = tmp_path_factory.getbasetemp()
    before = {p: p.stat().st_size for p in base.rglob("daemon.log")}
    yield
    if request.node.get_closest_marker("faults"):
        return
    found = []
    for path in base.rglob("daemon.log"):
        with open(path, "rb") as fh:
            fh.seek(before.get(path, 0))
            text = fh.read().decode(errors="replace")
        found += [f"{path.parent.name}: {ln}" for ln in text.splitlines()
                  if REANCHOR in ln and "reanchor" in ln]  # fmt: skip
    assert not found, "the estimator re-anchored without an injected fault:\n" + "\n".join(found)


@pytest.fixture(scope="session")
def small_lake():
    """A 100 m lake of 2 m cells whose chart hides some obstacles."""
    return random_lake(50, 4, resolution=2.0)


def new_stack(workdir: Path, world: World, **kw) -> Stack:
    """A Stack for these tests: speed-up SPEEDUP, calm water (plus any `sim_args` given), and
    the boat staying where it is when its queue is empty (`mission.return_home = false`: these
    tests drive it and look at it there), unless a test's `mission` says otherwise."""
    kw["sim_args"] = [*SIM_ARGS, *kw.get("sim_args", ())]
    kw["mission"] = {"return_home": False, **(kw.get("mission") or {})}
    return Stack(workdir, world, **{"speedup": SPEEDUP, **kw})


def add_points(stack: Stack, shore: Shore, world: World, n: int, seed: int, prefix: str = "k"):
    """`n` well-spread sampling points added through rpc/sample_add; their task ids."""
    cells = pick_points(world, n, clearance_m=world.safety_m + 4.0, seed=seed)
    ids = []
    for i, cell in enumerate(cells):
        lat, lon = stack.cell_latlon(cell)
        reply = shore.rpc("sample_add", {"task_id": f"{prefix}{i}", "lat": lat, "lon": lon})
        assert reply["ok"], reply
        ids.append(f"{prefix}{i}")
    return ids


def shore_of(stack: Stack) -> Shore:
    """A shore on the stack's daemon, opened once the daemon listens (if it is running): it
    hears the first status at once rather than at Zenoh's next connect retry."""
    stack.wait_listening()
    return Shore(stack.vessel_id, f"tcp/127.0.0.1:{stack.zenoh_port}")


@contextlib.contextmanager
def running_stack(workdir: Path, world: World, **kw) -> Iterator[tuple[Stack, Shore]]:
    """Simulator and daemon started, a shore that has heard a status; all stopped at exit."""
    stack = new_stack(workdir, world, **kw)
    shore = None
    try:
        stack.start_sim()
        stack.start_daemon()
        shore = shore_of(stack)
        assert shore.wait(lambda: shore.latest_status() is not None, 60), "no daemon status"
        yield stack, shore
    finally:
        if shore is not None:
            shore.close()
        stack.close()


@pytest.fixture
def make_stack(tmp_path):
    """Factory: a Stack (processes stopped at teardown, whatever happens) and its shore."""
    made: list[tuple[Stack, list[Shore]]] = []

    def make(world, **kw) -> Stack:
        stack = new_stack(tmp_path / f"stack{len(made)}", world, **kw)
        made.append((stack, []))
        return stack

    def shore(stack: Stack) -> Shore:
        s = shore_of(stack)
        for st, shores in made:
            if st is stack:
                shores.append(s)
        return s

    make.shore = shore
    yield make
    for stack, shores in made:
        for s in shores:
            s.close()
        stack.close()


TAIL_LINES = 40


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item, call):
    """A failed e2e test's report carries what its processes wrote meanwhile: every sim and
    daemon log written to during the test, its collisions and its last lines (CI keeps no
    files, and these say why a boat stopped)."""
    report = yield
    if call.when != "call" or not report.failed:
        return report
    base = item.config._tmp_path_factory.getbasetemp()
    for path in sorted(base.rglob("*.log")):
        if path.stem not in ("sim", "daemon") or path.stat().st_mtime < call.start:
            continue
        lines = path.read_text(errors="replace").splitlines()
        hits = [ln for ln in lines if "collision" in ln][-10:]
        text = "\n".join([*hits, "...", *lines[-TAIL_LINES:]])
        report.sections.append((f"{path.parent.name}/{path.name}", text))
    return report
