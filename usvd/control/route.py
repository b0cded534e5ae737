"""Routes in metres from the configured planner: the paper's hybrid, or A* re-planned from scratch.

`RoutePlanner` turns the steps of `usvd.planning.hybrid.HybridPlanner` (in cells) into routes of
waypoints in local metres that the follower drives:

- `plan(known, start_xy, goal_xy)`: the global path (Table 5 step 2: A* on the known map with
  obstacles inflated by the safety distance, UNKNOWN passable, smoothed by Table 4; by default
  also kept clear of obstacles beyond the safety distance where the water allows, which the
  paper does not do: `usvd.planning.clearance`). The boat and
  the sampling point are real positions, not cell centres: a boat that drifted inside the safety
  margin starts from the nearest cell outside it, a point close to the shore (inside the margin,
  but on water) is reached by a last short leg from the nearest clear cell (in both, the nearest
  that a straight leg reaches without touching the land), and the route runs from the boat
  itself to the point itself.
- `update(known, position_xy, route, changed_cells, leg)`: after the sensor changed cells.
  "hybrid" (Fig. 2 / Table 3): the route stands while the path ahead is clear; when it is
  blocked, an improved-APF local path from the boat to the detection boundary replaces that part
  (checked against the inflated map and smoothed), or A* re-plans when there is none.
  "astar" (the baseline): A* re-plans from scratch as soon as the path ahead is blocked. Either
  way a boat caught inside the margin of a found obstacle re-plans from the nearest clear cell.

Threading: `update` mutates the planner's record (`Route.plan` and its incrementally inflated
workspace), so calls for one route must not overlap, and must get a snapshot of the grid, not
the grid the event loop keeps writing (the daemon runs them one at a time in a one-thread
executor). What the loop reads of a route (`waypoints`, `is_clear`) is a copy made with it.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np

from usvd.config import PLANNER_ALGORITHMS, PlannerConfig
from usvd.grid import OBSTACLE, UNKNOWN, OccupancyGrid
from usvd.planning.apf import ApfParams
from usvd.planning.clearance import Clearance
from usvd.planning.hybrid import HybridPlanner, Plan
from usvd.planning.online import InflatedMap, cell_of
from usvd.planning.smoothing import segment_is_free

ALGORITHMS = PLANNER_ALGORITHMS  # what `planner.algorithm` may name
_PLANNER = PlannerConfig()
DEFAULT_CLEARANCE = Clearance(_PLANNER.clearance_m, _PLANNER.clearance_weight)  # config defaults
WAY_OUT_CELLS = 400  # clear cells tried, nearest first, for a straight leg out of the margin
COUNTS = ("astar_calls", "apf_calls", "escapes", "replans", "local_paths", "nodes_expanded")


class NoRoute(ValueError):
    """No way from the boat to the point on the known map (the message says why)."""


@dataclass(frozen=True)
class Route:
    """Waypoints in local metres (N x 2, x east / y north), first = the boat, last = the goal.

    `reason` is the planner's own word for how the path came about ("initial", "local APF
    path", "re-plan: ..."), `counts` its effort since the task's first plan (A* calls, APF
    calls, escapes, re-plans, local paths, nodes expanded). `pending`: an obstruction of the
    path ahead is known but not yet within reach; `update` should be called again as the boat
    moves, even with no new cells.
    """

    waypoints: np.ndarray
    length_m: float
    planning_time_s: float
    planner: str
    reason: str
    counts: dict[str, int]
    blocked: np.ndarray  # copy of the inflated map it was checked against (True = keep out)
    grid: OccupancyGrid  # placement of `blocked` (resolution, origin)
    plan: Plan = dataclasses.field(repr=False)  # the planner's record; owned by the planner
    offset: int = 0  # waypoints before plan.points[0] (1 when leaving the margin first)
    pending: bool = False

    @property
    def nodes_expanded(self) -> int:
        return self.counts["nodes_expanded"]

    def is_clear(self, p: tuple[float, float], q: tuple[float, float]) -> bool:
        """True when the straight line p-q (metres) stays out of the inflated obstacles."""
        return segment_is_free(self.blocked, self.grid.xy_to_cell(*p), self.grid.xy_to_cell(*q))

    def segment(self, leg: int) -> int:
        """The plan segment under waypoint leg `leg` (waypoint leg -> leg + 1)."""
        return int(np.clip(leg - self.offset, 0, max(len(self.plan.points) - 2, 0)))


def _nearest_free(
    blocked: np.ndarray, cell: tuple[int, int], known: OccupancyGrid, at: tuple[float, float]
) -> tuple[int, int] | None:
    """The unblocked cell nearest to `cell` (itself if free) that a straight leg from `at` (the
    boat or the point, in cells) reaches without touching an obstacle of `known`; the
    nearest one of all when none of the nearest WAY_OUT_CELLS does; None if all are blocked.

    In a pocket of the shore the nearest clear cell can lie past a corner of the land."""
    r, c = cell
    if not blocked[r, c]:
        return cell
    free = np.argwhere(~blocked)
    if not len(free):
        return None
    d2 = ((free - (r, c)) ** 2).sum(axis=1)
    k = min(WAY_OUT_CELLS, len(free))
    near = np.argpartition(d2, k - 1)[:k]
    nearest = free[near[np.argsort(d2[near], kind="stable")]]
    land = known.blocked()
    for q in nearest:
        if segment_is_free(land, at, q):
            return int(q[0]), int(q[1])
    return int(nearest[0, 0]), int(nearest[0, 1])


class RoutePlanner:
    """The configured planner ("hybrid" or "astar") in local metres; see the module docstring."""

    def __init__(
        self,
        algorithm: str = "hybrid",
        safety_m: float = 3.0,
        params: ApfParams | None = None,
        detection_range: float | None = None,
        seed: int = 0,
        clearance: Clearance | None = DEFAULT_CLEARANCE,
    ) -> None:
        """`detection_range`: radius of the local planner's detection zone, cells. `clearance`:
        how the route keeps clear of obstacles beyond the safety distance
        (`usvd.planning.clearance`); None = the paper's shortest path on the inflated map."""
        if algorithm not in ALGORITHMS:
            raise ValueError(f"unknown planner {algorithm!r}; known: {', '.join(ALGORITHMS)}")
        self.algorithm, self.safety_m = algorithm, float(safety_m)
        # react_fraction 1: a boat keeps moving while a repair is computed and adopted (a tick
        # or two), so it acts on an obstruction as soon as it is inside the detection zone
        self.hybrid = HybridPlanner(
            params, detection_range, self.safety_m, react_fraction=1.0, seed=seed,
            clearance=clearance,
        )  # fmt: skip

    def plan(
        self, known: OccupancyGrid, start_xy: tuple[float, float], goal_xy: tuple[float, float]
    ) -> Route:
        """The global route from the boat to the point.

        Raises NoRoute when either end is off the chart, the goal is on an obstacle, or the goal
        cannot be reached through known water and unknown cells.
        """
        t0 = time.perf_counter()
        h, w = known.shape
        start, goal = known.cell_of(*start_xy), known.cell_of(*goal_xy)
        for name, xy, (r, c) in (("start", start_xy, start), ("goal", goal_xy, goal)):
            if not (0 <= r < h and 0 <= c < w):
                raise NoRoute(f"{name} {xy} is off the chart")
        if known.cells[goal] == OBSTACLE:
            raise NoRoute(f"goal {goal_xy} is on an obstacle")
        ws = InflatedMap(known, self.safety_m, self.hybrid.clearance)
        s = _nearest_free(ws.blocked, start, known, known.xy_to_cell(*start_xy))
        g = _nearest_free(ws.blocked, goal, known, known.xy_to_cell(*goal_xy))
        if s is None or g is None:
            raise NoRoute("no cell of the chart is clear of obstacles")
        first = known.xy_to_cell(*start_xy) if s == start else s
        plan = self.hybrid.plan(known, first, g, workspace=ws)
        if not plan.feasible:
            raise NoRoute(f"goal {goal_xy} cannot be reached from {start_xy}")
        return self._route(known, plan, start_xy, goal_xy, t0)

    def update(
        self,
        known: OccupancyGrid,
        position_xy: tuple[float, float],
        route: Route,
        changed_cells: np.ndarray,
        leg: int,
    ) -> tuple[Route, bool]:
        """Take in the cells that changed in `known` since the route was made or last updated.

        Returns (route, replanned): a new route when the path ahead had to change, else the
        same route with its copy of the inflated map refreshed. `leg` is the follower's current
        leg (waypoint leg -> leg + 1). Raises NoRoute when no way is left.
        """
        t0 = time.perf_counter()
        pos = known.xy_to_cell(*position_xy)
        plan, seg = route.plan, route.segment(leg)
        if self.algorithm == "hybrid":
            new = self.hybrid.update(known, pos, plan, changed_cells, seg)
        else:
            new = self._astar_update(known, pos, plan, changed_cells, seg)
        ws = plan.workspace
        here = cell_of(pos)
        if new is not None and not new.feasible and ws.blocked[here]:
            # the boat is inside the margin of what it found: leave by the nearest clear cell
            s = _nearest_free(ws.blocked, here, known, pos)
            if s is not None:
                new = self.hybrid.replan(new, s, "re-plan: boat inside the safety margin")
        goal_xy = (float(route.waypoints[-1, 0]), float(route.waypoints[-1, 1]))
        if new is None:
            kept = dataclasses.replace(
                route, blocked=ws.blocked.copy(), grid=known, pending=plan.obstruction is not None
            )
            return kept, False
        if not new.feasible:
            raise NoRoute(f"goal {goal_xy} cannot be reached from {position_xy}: {new.reason}")
        return self._route(known, new, position_xy, goal_xy, t0), True

    def _astar_update(
        self, known: OccupancyGrid, pos: tuple[float, float], plan: Plan, changed, seg: int
    ) -> Plan | None:
        """The baseline: A* from scratch (on the updated map) when the path ahead is blocked."""
        ws = plan.workspace
        if ws.apply(known, changed).shape[0] == 0:
            return None
        here = cell_of(pos)
        if ws.blocked[here]:
            s = _nearest_free(ws.blocked, here, known, pos)
            if s is None:
                return dataclasses.replace(plan, feasible=False, reason="no clear cell left")
            return self.hybrid.replan(plan, s, "re-plan: boat inside the safety margin")
        ahead = np.vstack([pos, plan.points[seg + 1 :]])
        if all(segment_is_free(ws.blocked, p, q) for p, q in zip(ahead, ahead[1:], strict=False)):
            return None
        return self.hybrid.replan(plan, pos, "re-plan: path ahead blocked")

    def _route(self, known: OccupancyGrid, plan: Plan, start_xy, goal_xy, t0: float) -> Route:
        """The plan's cells as metres, from the boat's own position to the point itself."""
        cells = np.asarray(plan.points, dtype=float)
        xy = np.stack(
            (
                known.origin[0] + cells[:, 1] * known.resolution,
                known.origin[1] + cells[:, 0] * known.resolution,
            ),
            axis=1,
        )
        at_boat = np.allclose(cells[0], known.xy_to_cell(*start_xy))
        body = xy[1:] if at_boat else xy  # the plan starts where the boat is, or at a clear cell
        if len(body) and known.cell_of(*body[-1]) == known.cell_of(*goal_xy):
            body = body[:-1]  # the goal cell's centre -> the point itself
        pts = np.vstack((np.asarray(start_xy, float), body, np.asarray(goal_xy, float)))
        length = float(np.hypot(*np.diff(pts, axis=0).T).sum())
        return Route(
            waypoints=pts,
            length_m=length,
            planning_time_s=time.perf_counter() - t0,
            planner=self.algorithm,
            reason=plan.reason,
            counts={k: int(getattr(plan, k)) for k in COUNTS},
            blocked=plan.workspace.blocked.copy(),
            grid=known,
            plan=plan,
            offset=0 if at_boat else 1,
            pending=plan.obstruction is not None,
        )


def warm_up() -> None:
    """Run the planner's compiled parts once on a tiny map (numba loads or compiles them).

    The first call of each holds the GIL for hundreds of milliseconds (seconds when it
    compiles), so the daemon calls this before its control loop starts ticking.
    """
    for clearance in (None, DEFAULT_CLEARANCE):  # the paper's path length, and with clearance
        g = OccupancyGrid(np.full((16, 16), UNKNOWN, dtype=np.uint8), 1.0)
        g.cells[0, 0] = OBSTACLE
        rp = RoutePlanner("hybrid", safety_m=1.0, detection_range=6.0, clearance=clearance)
        route = rp.plan(g, (1.0, 8.0), (14.0, 8.0))
        g.cells[5:12, 7] = OBSTACLE  # a wall across the path: APF around it, or A* again
        rp.update(g, (3.0, 8.0), route, np.argwhere(g.cells == OBSTACLE), 0)
