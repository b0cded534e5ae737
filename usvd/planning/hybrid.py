"""The paper's hybrid planner: A* globally, the improved APF locally, A* again when APF cannot.

Fig. 2 and Tables 3 and 5, split into steps a boat can call one at a time:

- `plan(known, start, goal)`: the global path, A* (eq. 1-2) on the known map with obstacles
  inflated by the safety distance and UNKNOWN cells passable, smoothed by Table 4.
- `update(known, position, plan, changed_cells)`: after the sensor changed some cells. When the
  path ahead is still consistent with the map it returns None (keep going). Otherwise the
  boat's position is the local start x_r and the path point at the detection boundary is the
  local target x_s (section III-C); Table 3: if x_s is in an obstacle, or the improved APF
  (eq. 9-13 with the random escape) finds no local path, the map is updated and A* re-plans
  (the sensor-based self-learning, section III-D); otherwise the APF local path replaces the
  global path from x_r to x_s, and the path ahead is smoothed (Table 4).
- `run(env, rng)`: the online loop of Fig. 2 over `usvd.planning.online.Surroundings`: follow
  the path in short moves, look before entering unknown cells, `update` after every look.

Where this departs from the paper, and why:

- When local planning starts. The paper (Fig. 2, Table 5 step 3, section III-C) plans a local
  path whenever the next global path point x_{r+1} lies in an unknown area. Here the boat first
  looks at the unknown cells ahead (`run`), and a local path is planned only when the sensor
  shows the path ahead blocked (`update`). While nothing on it is blocked, the smoothed global
  path through the revealed cells is still collision-free and shortest among the paths
  Table 4 can give, so a local APF path could at best match it, at the cost of its planning
  time and of 0.5-cell zig-zags; the paper's own rule for a map that stays consistent with the
  sensor (section III-A) is to keep and smooth the global path. An obstruction seen far ahead
  is remembered and acted on once it is within `react_fraction` (default 0.5) of the
  detection range, so that x_s on the detection boundary tends to lie beyond an obstacle of
  moderate size rather than on it (where Table 3 L1 would turn the repair into an A*
  re-plan).
- The boat moves in steps of at most `move_step` cells (default 1) and looks ahead after each,
  where the paper moves from path point to path point.
- Clearance (optional, `clearance`; off by default and in the paper benchmarks): A* and the
  smoothing also weigh how close the path runs to obstacles beyond the safety distance
  (`usvd.planning.clearance`), so that a boat that drifts or cuts a corner off the route still
  keeps the safety distance where the water is wide enough. The paper minimises path length
  only and so plans along the inflated boundary. The APF local paths are as the paper's; their
  smoothing keeps the clearance they have.
"""

from __future__ import annotations

import math
from contextlib import contextmanager
from dataclasses import dataclass, field, replace

import numpy as np

from usvd.grid import OccupancyGrid
from usvd.planning.apf import REACHED, ApfParams, ApfWalker
from usvd.planning.astar import astar_search, path_length
from usvd.planning.clearance import Clearance
from usvd.planning.geometry import first_blocked_segment_nb, segment_cells, segment_free_nb
from usvd.planning.online import InflatedMap, RunStats, Surroundings, at_goal, cell_of
from usvd.planning.smoothing import smooth_path

DEFAULT_DETECTION_RANGE = math.sqrt(100.0 / math.pi)  # cells: the paper's 25-cell sector


@dataclass
class Plan:
    """A path from where the boat was when it was made to the goal, and how it came about.

    The counts are cumulative since the first `plan` call of a mission.
    """

    points: np.ndarray  # (N, 2) (row, col) cells, points[0] = the position it starts from
    goal: tuple[int, int]
    reason: str
    feasible: bool = True  # False: no path to the goal on the known map
    resolution: float = 1.0
    astar_calls: int = 0
    apf_calls: int = 0
    escapes: int = 0
    replans: int = 0
    local_paths: int = 0
    nodes_expanded: int = 0
    escape_points: list[tuple[float, float]] = field(default_factory=list)
    workspace: InflatedMap | None = field(default=None, repr=False)
    # where the path ahead is known to be blocked, not yet close enough to act on:
    # [segment index, row, col]
    obstruction: np.ndarray | None = field(default=None, repr=False)

    @property
    def length(self) -> float:
        """Length in cells."""
        return path_length(self.points)

    @property
    def length_m(self) -> float:
        return self.length * self.resolution


@contextmanager
def _opened(blocked: np.ndarray, cells):
    """Temporarily unblock `cells` (the boat's own cell, the goal) for a query."""
    h, w = blocked.shape
    cells = [c for c in cells if 0 <= c[0] < h and 0 <= c[1] < w]
    saved = [bool(blocked[c]) for c in cells]
    for c in cells:
        blocked[c] = False
    try:
        yield blocked
    finally:
        for c, v in zip(cells, saved, strict=True):
            blocked[c] = v


def _first_obstruction(blocked: np.ndarray, pts: np.ndarray, near: np.ndarray):
    """Where the polyline `pts` first touches a blocked cell: (segment index, point), or None.

    Only segments whose bounding box comes within a cell of the `near` cells are checked:
    the path was free before those cells were blocked.
    """
    if pts.shape[0] < 2 or near.shape[0] == 0:
        return None
    lo, hi = near.min(axis=0) - 1.5, near.max(axis=0) + 1.5
    k = first_blocked_segment_nb(blocked, pts, lo[0], lo[1], hi[0], hi[1])
    if k < 0:
        return None
    a, b = pts[k], pts[k + 1]
    cells = segment_cells(a, b)
    h, w = blocked.shape
    inside = (cells[:, 0] >= 0) & (cells[:, 0] < h) & (cells[:, 1] >= 0) & (cells[:, 1] < w)
    cells = cells[inside]
    cells = cells[blocked[cells[:, 0], cells[:, 1]]] if cells.size else cells
    d = b - a
    span = float(d @ d)
    if cells.shape[0] == 0 or span == 0.0:
        return int(k), a.copy()  # off the grid, or a zero-length step
    t = ((cells - a) @ d / span).min() - 0.5 / math.sqrt(span)
    return int(k), a + min(max(t, 0.0), 1.0) * d


def _all_free(blocked: np.ndarray, pts: np.ndarray) -> bool:
    return first_blocked_segment_nb(blocked, pts, -np.inf, -np.inf, np.inf, np.inf) < 0


def _boundary_point(pts: np.ndarray, radius: float) -> tuple[np.ndarray, int]:
    """The path point at the detection boundary: where `pts` first leaves the circle of
    `radius` around pts[0] (section III-C), and the index of the segment it lies on.
    The last point when the whole path is inside."""
    origin = pts[0]
    dist = np.hypot(*(pts - origin).T)
    outside = np.flatnonzero(dist > radius)
    if outside.size == 0:
        return pts[-1].copy(), pts.shape[0] - 2
    j = int(outside[0])  # pts[j-1] inside (or on) the circle, pts[j] outside
    a, b = pts[j - 1], pts[j]
    # solve |a + t (b - a) - origin| = radius for t in [0, 1]
    d, f = b - a, a - origin
    qa, qb, qc = d @ d, 2 * f @ d, f @ f - radius * radius
    t = (-qb + math.sqrt(max(qb * qb - 4 * qa * qc, 0.0))) / (2 * qa)
    return a + min(max(t, 0.0), 1.0) * d, j - 1


def _nearest_segment(pts: np.ndarray, p: np.ndarray) -> int:
    """Index of the segment of `pts` closest to point `p` (the first one on ties)."""
    if pts.shape[0] < 2:
        return 0
    a, b = pts[:-1], pts[1:]
    d = b - a
    dd = np.maximum((d * d).sum(axis=1), 1e-12)
    t = np.clip(((p - a) * d).sum(axis=1) / dd, 0.0, 1.0)
    proj = a + t[:, None] * d
    return int(np.argmin(np.hypot(*(proj - p).T)))


class HybridPlanner:
    """A* + improved APF with sensor-based self-learning (the paper's method)."""

    name = "hybrid"

    def __init__(
        self,
        params: ApfParams | None = None,
        detection_range: float | None = None,
        safety_m: float | None = None,
        local_max_iter: int = 400,
        move_step: float = 1.0,
        react_fraction: float = 0.5,
        seed: int = 0,
        clearance: Clearance | None = None,
    ) -> None:
        """`detection_range` (cells) and `safety_m` default to the environment's in `run`
        (`DEFAULT_DETECTION_RANGE` and 0 m when `plan` is called directly). `move_step` is the
        longest single move `run` makes, in cells. A known obstruction of the path is acted on
        once it is within `react_fraction` of the detection range. `seed` seeds the escape
        choices of `update` calls made outside `run`. `clearance`: keep clear of obstacles
        beyond the safety distance (see the module docstring); None = the paper's shortest path."""
        self.params = ApfParams() if params is None else params
        for name, value in (("detection_range", detection_range), ("safety_m", safety_m)):
            if value is not None and not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a non-negative number, got {value}")
        if not (math.isfinite(move_step) and move_step > 0):
            raise ValueError(f"move_step must be a positive number of cells, got {move_step}")
        if not (0 < react_fraction <= 1):
            raise ValueError(f"react_fraction must be in (0, 1], got {react_fraction}")
        if int(local_max_iter) != local_max_iter or local_max_iter < 1:
            raise ValueError(f"local_max_iter must be a positive integer, got {local_max_iter}")
        self.detection_range = detection_range
        self.safety_m = safety_m
        self.local_max_iter = int(local_max_iter)
        self.move_step = float(move_step)
        self.react_fraction = float(react_fraction)
        self.rng = np.random.default_rng(seed)
        self.clearance = clearance

    # --- Table 5 step 2: the global path ------------------------------------------------------
    def plan(
        self,
        known: OccupancyGrid,
        start: tuple[float, float],
        goal: tuple[int, int],
        safety_m: float | None = None,
        workspace: InflatedMap | None = None,
    ) -> Plan:
        """Global A* path from `start` (fractional cell) to `goal` on `known`, smoothed.

        `workspace`: the inflated `known` when the caller made it already (e.g. to move a start
        or goal out of the safety margin first); `plan` then uses it instead of inflating again.
        """
        if workspace is None:
            safety = self.safety_m if safety_m is None else safety_m
            workspace = InflatedMap(known, 0.0 if safety is None else safety, self.clearance)
        goal = (int(goal[0]), int(goal[1]))
        h, w = known.shape
        for what, (r, c) in (("start", cell_of(start)), ("goal", goal)):
            if not (0 <= r < h and 0 <= c < w):
                raise ValueError(f"{what} {(r, c)} is off the {h}x{w} grid")
        empty = Plan(np.empty((0, 2)), goal, "", resolution=known.resolution, workspace=workspace)
        return self._global(workspace, np.asarray(start, dtype=np.float64), empty, "initial")

    def replan(self, plan: Plan, start: tuple[float, float], reason: str) -> Plan:
        """Table 3's A* re-plan from `start` to the goal on the plan's workspace, as `update`
        makes one (counts carried over); for callers that know better where to start from,
        e.g. the nearest cell outside the safety margin when the boat drifted into it."""
        if plan.workspace is None:
            raise ValueError("plan has no workspace: make it with HybridPlanner.plan")
        return self._global(plan.workspace, np.asarray(start, dtype=np.float64), plan, reason)

    def _global(self, ws: InflatedMap, start: np.ndarray, base: Plan, reason: str) -> Plan:
        """A* from the boat's cell to the goal on the workspace, smoothed (Table 4)."""
        goal = base.goal
        s = cell_of(start)
        with _opened(ws.blocked, [s, goal]) as blocked:
            penalty = None if ws.field is None else ws.field.penalty
            res = astar_search(blocked, s, goal, penalty)
            counts = dict(
                astar_calls=base.astar_calls + 1,
                nodes_expanded=base.nodes_expanded + res.nodes_expanded,
            )
            if res.path is None:
                return replace(
                    base,
                    points=start[None, :].copy(),
                    reason=f"{reason}: no path to the goal on the known map",
                    feasible=False,
                    **counts,
                )
            cells = np.asarray(res.path, dtype=np.float64)
            pts = cells if np.allclose(cells[0], start) else np.vstack([start, cells])
            pts = smooth_path(pts, blocked, ws.field)
        return replace(base, points=pts, reason=reason, feasible=True, **counts)

    # --- Fig. 2 / Table 3: after the sensor changed cells --------------------------------------
    def update(
        self,
        known: OccupancyGrid,
        position: tuple[float, float],
        plan: Plan,
        changed_cells: np.ndarray,
        segment: int | None = None,
    ) -> Plan | None:
        """Re-plan the part ahead if the changed cells block it; None when still valid.

        An infeasible plan stays as it is (call `plan` again to retry from scratch).

        `segment` is the index of the plan segment the boat is on, when the caller knows it
        (otherwise the nearest segment to `position`).
        """
        ws = plan.workspace
        if ws is None:
            raise ValueError("plan has no workspace: make it with HybridPlanner.plan")
        newly_blocked = ws.apply(known, changed_cells)
        if not plan.feasible or (newly_blocked.shape[0] == 0 and plan.obstruction is None):
            return None
        pos = np.asarray(position, dtype=np.float64)
        k = _nearest_segment(plan.points, pos) if segment is None else int(segment)
        ahead = np.vstack([pos, plan.points[k + 1 :]])
        if newly_blocked.shape[0]:
            with _opened(ws.blocked, [cell_of(pos)]) as blocked:
                found = _first_obstruction(blocked, ahead, newly_blocked)
            if found is not None:
                seg, point = k + found[0], found[1]
                # keep the obstruction that comes first along the path
                old = plan.obstruction
                if old is None or (seg, math.dist(plan.points[seg], point)) < (
                    int(old[0]),
                    math.dist(plan.points[int(old[0])], old[1:]),
                ):
                    plan.obstruction = np.array([seg, point[0], point[1]])
        if plan.obstruction is None:
            return None
        # act once the obstruction is well inside the detection zone, so that the local
        # target on the zone's boundary lies beyond an obstacle that is not too long
        if math.dist(pos, plan.obstruction[1:]) > self._react_range():
            return None
        return self._repair(ws, ahead, plan)

    def _detection_range(self) -> float:
        return DEFAULT_DETECTION_RANGE if self.detection_range is None else self.detection_range

    def _react_range(self) -> float:
        return self.react_fraction * self._detection_range()

    def _repair(self, ws: InflatedMap, ahead: np.ndarray, plan: Plan) -> Plan:
        """Table 3: a local APF path from x_r to x_s, or an A* re-plan when there is none."""
        x_r = ahead[0]
        x_s, j = _boundary_point(ahead, self._detection_range())
        plan = replace(plan, replans=plan.replans + 1, obstruction=None)
        with _opened(ws.blocked, [cell_of(x_r), plan.goal]) as blocked:
            if blocked[cell_of(x_s)]:  # L1: the local target is in an obstacle
                return self._global(ws, x_r, plan, "re-plan: local target in an obstacle")
            # L5: improved APF from x_r to x_s
            walker = ApfWalker(x_r, x_s, self.params, self.rng, True, True, self.local_max_iter)
            status = walker.advance(blocked)
            escapes = walker.escape_points
            plan = replace(
                plan,
                apf_calls=plan.apf_calls + 1,
                escapes=plan.escapes + escapes.shape[0],
                escape_points=plan.escape_points + [tuple(map(float, p)) for p in escapes],
            )
            if status != REACHED:  # L6: no local path
                return self._global(ws, x_r, plan, "re-plan: no local path")
            # L10: the local path replaces x_r..x_s, then the path ahead is smoothed
            rest = ahead[j + 1 :]
            if rest.shape[0] and np.allclose(rest[0], x_s):
                rest = rest[1:]
            pts = smooth_path(np.vstack([walker.points, rest]), blocked, ws.field)
            if not _all_free(blocked, pts):  # the old path beyond x_s is blocked too
                return self._global(ws, x_r, plan, "re-plan: path beyond the local target blocked")
        return replace(
            plan,
            points=pts,
            reason="local APF path",
            feasible=True,
            local_paths=plan.local_paths + 1,
        )

    # --- the online loop -------------------------------------------------------------------------
    def run(self, env: Surroundings, rng: np.random.Generator) -> RunStats:
        """Drive `env` to its goal: follow the plan, look ahead, re-plan when needed."""
        self.rng = rng
        saved = self.detection_range
        if self.detection_range is None:
            self.detection_range = env.sensor_range
        try:
            return self._run(env)
        finally:
            self.detection_range = saved

    def _run(self, env: Surroundings) -> RunStats:
        safety = env.safety_m if self.safety_m is None else self.safety_m
        plan = self.plan(env.known, env.position, env.goal, safety)
        seg = 0
        while plan.feasible and not at_goal(env.position, env.goal):
            pos = np.asarray(env.position, dtype=np.float64)
            target = plan.points[seg + 1]
            gap = float(np.hypot(*(target - pos)))
            last = gap <= self.move_step
            nxt = target if last else pos + (target - pos) * (self.move_step / gap)
            heading = math.atan2(nxt[0] - pos[0], nxt[1] - pos[1])
            # Fig. 2: the next point is in an unknown area: detect forward before going on
            cells = env.known.cells
            if not segment_free_nb(cells, pos[0], pos[1], nxt[0], nxt[1]):
                new = None
                for turn in (0.0, math.pi / 4, -math.pi / 4):
                    changed = env.sense(heading + turn)
                    new = self.update(env.known, env.position, plan, changed, seg) or new
                    if new is not None or segment_free_nb(cells, pos[0], pos[1], nxt[0], nxt[1]):
                        break
                if new is not None:
                    plan, seg = new, 0
                    continue
            changed = env.move_to((float(nxt[0]), float(nxt[1])))
            if last:
                seg += 1
            new = self.update(env.known, env.position, plan, changed, seg)
            if new is not None:
                plan, seg = new, 0
        return RunStats(
            astar_calls=plan.astar_calls,
            apf_calls=plan.apf_calls,
            escapes=plan.escapes,
            replans=plan.replans,
            local_paths=plan.local_paths,
            nodes_expanded=plan.nodes_expanded,
            escape_points=list(plan.escape_points),
            reason=plan.reason if not plan.feasible else "",
        )
