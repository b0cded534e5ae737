"""The contract between an online planner and the world it drives through.

An online planner starts with a chart (`known`: free, obstacle and UNKNOWN cells) and learns
the rest from a forward sensor as it moves, like the boat in the paper (section III-A, Fig. 2).
It knows nothing of how the world is simulated: it only reads `known`, asks to move in straight
lines and to look around. The simulation harness (`sim.harness.Explorer`) and, on the boat,
the daemon implement `Surroundings`.

Who fills what in `RunStats`: the planner fills its own effort counts (A* calls, APF calls,
escapes, re-plans, escape points, nodes expanded) and `reason`; the harness fills `success`,
`path`, `length_m`, `planning_time_s` (wall time of `run` minus the time spent inside the
environment's calls), `collisions`, `moves`, `senses` and `known`. Planners never time
themselves.

Positions are (row, col) in cells, possibly fractional (see `usvd.grid` for the conventions);
headings are radians from the +col axis toward +row, as in `OccupancyGrid.sector_mask`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np
from numba import njit

from usvd.grid import OBSTACLE, OccupancyGrid
from usvd.planning.clearance import Clearance, ClearanceField, edge_cells


class StepLimitExceeded(RuntimeError):
    """Raised by an environment when a planner used up its budget of moves and looks.

    Planners let it propagate: the harness records the run as a failure.
    """


@runtime_checkable
class Surroundings(Protocol):
    """What an online planner may see and do."""

    known: OccupancyGrid
    """The chart plus everything the sensor revealed so far. Planners read it, never write."""

    position: tuple[float, float]
    """Where the boat is, (row, col) in cells, fractional."""

    goal: tuple[int, int]
    """The target cell."""

    safety_m: float
    """Safety distance to keep from obstacles, metres (the paper: 3 m); planners inflate by it."""

    sensor_range: float
    """Depth of the forward detection sector in cells (the paper's detection zone, Table 6)."""

    def move_to(self, point: tuple[float, float]) -> np.ndarray:
        """Drive straight to `point`, then look ahead in the direction of travel.

        Returns the (K, 2) int array of (row, col) cells whose value in `known` changed.
        """
        ...

    def sense(self, heading: float | None = None) -> np.ndarray:
        """Look without moving: toward `heading` (default: the last direction of travel).

        Returns the cells of `known` that changed, like `move_to`.
        """
        ...


@dataclass
class RunStats:
    """Outcome and effort of one online run (see the module docstring for who fills what)."""

    success: bool = False
    path: np.ndarray = field(default_factory=lambda: np.empty((0, 2)))
    length_m: float = math.inf
    planning_time_s: float = 0.0
    collisions: int = 0
    astar_calls: int = 0
    apf_calls: int = 0
    escapes: int = 0
    replans: int = 0
    local_paths: int = 0  # times an APF local path replaced part of the global path
    nodes_expanded: int = 0
    escape_points: list[tuple[float, float]] = field(default_factory=list)
    moves: int = 0
    senses: int = 0
    reason: str = ""
    known: OccupancyGrid | None = None  # the map as the planner left it (for plots)

    def count(self, other: RunStats) -> None:
        """Add another record's effort counts into this one (for planners built from parts)."""
        self.astar_calls += other.astar_calls
        self.apf_calls += other.apf_calls
        self.escapes += other.escapes
        self.replans += other.replans
        self.local_paths += other.local_paths
        self.nodes_expanded += other.nodes_expanded
        self.escape_points.extend(other.escape_points)


@runtime_checkable
class OnlinePlanner(Protocol):
    """A planner that drives from `env.position` to `env.goal` through unknown water."""

    name: str

    def run(self, env: Surroundings, rng: np.random.Generator) -> RunStats:
        """Drive to the goal (or give up) and return the effort counts and a reason."""
        ...


def cell_of(position: tuple[float, float]) -> tuple[int, int]:
    """The cell containing a fractional (row, col) position."""
    return (int(math.floor(position[0] + 0.5)), int(math.floor(position[1] + 0.5)))


def at_goal(position: tuple[float, float], goal: tuple[int, int], tol: float = 0.5) -> bool:
    """True when `position` is within `tol` cells of the goal cell's centre."""
    return math.hypot(position[0] - goal[0], position[1] - goal[1]) <= tol + 1e-9


class InflatedMap:
    """The known map's obstacles grown by the safety distance, kept up to date as cells change.

    `blocked` equals `(known.inflated(safety_m).cells == OBSTACLE)`; `apply` updates it from the
    cells a sensor changed by stamping the safety footprint around new obstacles, so a reveal
    costs time in the cells it changed, not in the size of the lake. With an active
    `clearance`, `field` is the cost of being near obstacles beyond that
    (`usvd.planning.clearance`, not in the paper), kept up to date the same way; else None.
    """

    def __init__(
        self, known: OccupancyGrid, safety_m: float, clearance: Clearance | None = None
    ) -> None:
        self.safety_m = float(safety_m)
        # the footprint inflated() grows: centre distance (as its exact EDT has it, to the last
        # bit) minus half a cell below the safety distance
        res = known.resolution
        reach = int(math.ceil(self.safety_m / res + 0.5))
        di, dj = np.mgrid[-reach : reach + 1, -reach : reach + 1]
        near = np.sqrt((di * res) ** 2 + (dj * res) ** 2) - res / 2 < self.safety_m
        near[reach, reach] = True
        self._di, self._dj = di[near], dj[near]
        self._obstacle = known.cells == OBSTACLE
        self.blocked = self._inflated()
        self.field = (
            ClearanceField(self._obstacle, res, self.safety_m, clearance)
            if clearance is not None and clearance.active
            else None
        )

    def _inflated(self) -> np.ndarray:
        """The obstacles' footprints: `known.inflated(safety_m)`'s obstacles, exactly."""
        blocked = self._obstacle.copy()
        _stamp_blocked(blocked, edge_cells(self._obstacle), self._di, self._dj)
        return blocked

    def apply(self, known: OccupancyGrid, changed: np.ndarray) -> np.ndarray:
        """Take in `changed` (K, 2) cells of `known`; return the cells that became blocked."""
        changed = np.asarray(changed, dtype=np.intp).reshape(-1, 2)
        if changed.shape[0] == 0:
            return changed
        rows, cols = changed[:, 0], changed[:, 1]
        now_obstacle = known.cells[rows, cols] == OBSTACLE
        was_obstacle = self._obstacle[rows, cols]
        if not (now_obstacle.any() or was_obstacle.any()):
            return changed[:0]  # only unknown cells turned free: nothing to grow
        self._obstacle[rows, cols] = now_obstacle
        if (was_obstacle & ~now_obstacle).any():
            # an obstacle was cleared: the footprints of others may overlap, so start over
            before = self.blocked
            self.blocked = self._inflated()
            if self.field is not None:
                self.field.rebuild(self._obstacle)
            return np.argwhere(self.blocked & ~before)
        new = changed[now_obstacle & ~was_obstacle]
        if new.shape[0] == 0:
            return new
        if self.field is not None:
            self.field.add(new)
        return _stamp_blocked(self.blocked, np.ascontiguousarray(new), self._di, self._dj)


@njit(cache=True, nogil=True)
def _stamp_blocked(blocked, cells, di, dj):
    """Block each cell's footprint (offsets di, dj); the (M, 2) cells that were free before."""
    h, w = blocked.shape
    fresh = np.empty((cells.shape[0] * di.size, 2), dtype=np.intp)
    n = 0
    for i in range(cells.shape[0]):
        for k in range(di.size):
            r, c = cells[i, 0] + di[k], cells[i, 1] + dj[k]
            if 0 <= r < h and 0 <= c < w and not blocked[r, c]:
                blocked[r, c] = True
                fresh[n, 0], fresh[n, 1] = r, c
                n += 1
    return fresh[:n]
