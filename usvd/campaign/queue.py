"""The boat's queue as an ordering problem: which stops can be reached over water, and the
order that visits them in the least distance (`usvd.campaign.ordering`).

Plain data in and out (local metres, an `OccupancyGrid`); the daemon's ordering service
(`usvd.services.ordering`) runs `plan_queue` in an executor. The map is the planner's: the
known map with obstacles inflated by the safety distance, UNKNOWN passable. A stop inside the
safety margin (on water) is reached from the nearest clear cell, as the route planner does, and
that last bit of way is added to its distances (other stops are taken at their cell's centre).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from usvd.campaign.ordering import order_stations, path_length, water_distances
from usvd.grid import OBSTACLE, OccupancyGrid


@dataclass(frozen=True)
class Stop:
    """A queued task as the ordering sees it. `chain`: stops with the same chain keep their
    `seq` order (a campaign loaded with --keep-order); `front`: put back at the queue front."""

    task_id: str
    x: float
    y: float
    priority: int = 0
    seq: int = 0
    front: bool = False
    chain: str | None = None


@dataclass
class QueuePlan:
    """Stops in visiting order, the leg into each (metres), and the planned distances: of this
    order, and of `previous` (the order given, e.g. the queue's before) on the same map."""

    order: list[str]
    legs_m: dict[str, float]
    distance_m: float
    previous_m: float
    refused: dict[str, str] = field(default_factory=dict)  # task id -> why


def plan_queue(
    known: OccupancyGrid,
    safety_m: float,
    stops: Sequence[Stop],
    start_xy: tuple[float, float] | None,
    end_xy: tuple[float, float] | None = None,
    *,
    previous: Sequence[str] = (),
    keep_order: bool = False,
    time_limit_s: float = 1.0,
    max_cells: int = 40_000,
) -> QueuePlan:
    """Order `stops` from `start_xy` (the boat, or the point it is heading to) to `end_xy`
    (home, when it will go home). Stops that cannot be reached over water from the start (from
    the first stop without a start) are left out and named in `refused`. `previous`: the ids in
    the queue's current order (for the old distance). `keep_order`: no solver, the `previous`
    order (then arrival), e.g. to cost it."""
    water = _Water(known, safety_m)
    blocked, labels, place = water.blocked, water.labels, water.place
    refused: dict[str, str] = {}
    if blocked.all():
        return QueuePlan(
            [], {}, 0.0, 0.0, {s.task_id: "no water clear of obstacles" for s in stops}
        )

    ends = [xy for xy in (start_xy, end_xy) if xy is not None]
    placed_ends = [place(xy) for xy in ends]
    kept: list[tuple[Stop, tuple[int, int], float]] = []
    for s in stops:
        p = place((s.x, s.y))
        if p is None:
            refused[s.task_id] = "off the chart, on land or in a no-go zone"
        else:
            kept.append((s, *p))
    origin = placed_ends[0] if start_xy is not None else None
    what = "the boat"
    if origin is None and kept:  # no start, or the boat is off the chart / on land
        origin, what = (kept[0][1], 0.0), f"station {kept[0][0].task_id}"
        start_xy = None
    if origin is not None:
        home = labels[origin[0]]
        for s, cell, _ in kept:
            if labels[cell] != home:
                refused[s.task_id] = f"cannot be reached over water from {what}"
        kept = [k for k in kept if k[0].task_id not in refused]
    if not kept:
        return QueuePlan([], {}, 0.0, 0.0, refused)

    first = start_xy if start_xy is not None else (kept[0][0].x, kept[0][0].y)
    nodes = [(*origin, first), *((cell, off, (s.x, s.y)) for s, cell, off in kept)]
    end = None
    if end_xy is not None and placed_ends[-1] is not None and labels[placed_ends[-1][0]] == home:
        nodes.append((*placed_ends[-1], end_xy))
        end = len(nodes) - 1
    dist = _distances(known, blocked, nodes, max_cells)

    index = {s.task_id: i + 1 for i, (s, _, _) in enumerate(kept)}
    rank = {t: k for k, t in enumerate(previous)}
    seq = {s.task_id: s.seq for s, _, _ in kept}
    by_previous = sorted(index, key=lambda t: (rank.get(t, len(rank)), seq[t]))

    def group_key(s: Stop) -> tuple[bool, int]:
        return (not s.front, -s.priority)

    keys = sorted({group_key(s) for s, _, _ in kept})
    groups = [
        [index[t] for t in by_previous if group_key(kept[index[t] - 1][0]) == k] for k in keys
    ]
    if keep_order:
        order = [n for g in groups for n in g]
    else:
        chains: dict[str, list[int]] = {}
        for s, _, _ in sorted(kept, key=lambda k: k[0].seq):
            if s.chain is not None:
                chains.setdefault(f"{s.chain}/{group_key(s)}", []).append(index[s.task_id])
        result = order_stations(dist, groups, 0, end, list(chains.values()), time_limit_s)
        order = result.order
    ids = {i: t for t, i in index.items()}
    tail = [end] if end is not None else []
    path = [0, *order, *tail]
    legs = {ids[b]: float(dist[a, b]) for a, b in zip(path, path[1:], strict=False) if b in ids}
    return QueuePlan(
        [ids[i] for i in order],
        legs,
        path_length(dist, path),
        path_length(dist, [0, *[n for g in groups for n in g], *tail]),
        refused,
    )


class _Water:
    """The planner's map for distances: obstacles inflated, the water's connected parts, and
    where a point is reached from."""

    def __init__(self, known: OccupancyGrid, safety_m: float) -> None:
        self.known = known
        self.blocked = known.inflated(safety_m).cells == OBSTACLE
        self.labels = ndimage.label(~self.blocked)[0]
        self._nearest = None if self.blocked.all() else ndimage.distance_transform_edt(
            self.blocked, return_indices=True)[1]  # fmt: skip

    def place(self, xy: tuple[float, float]) -> tuple[tuple[int, int], float] | None:
        """The clear cell a point is reached from, and the way from there to the point."""
        known, blocked = self.known, self.blocked
        h, w = blocked.shape
        r, c = known.cell_of(*xy)
        if not (0 <= r < h and 0 <= c < w) or known.cells[r, c] == OBSTACLE:
            return None
        if not blocked[r, c]:
            return (r, c), 0.0
        if self._nearest is None:
            return None
        cell = (int(self._nearest[0][r, c]), int(self._nearest[1][r, c]))
        cx, cy = known.cell_to_xy(*cell)
        return cell, math.hypot(xy[0] - cx, xy[1] - cy)


def distance_matrix(
    known: OccupancyGrid,
    safety_m: float,
    start_xy: tuple[float, float],
    points: Sequence[tuple[float, float]],
    max_cells: int = 40_000,
) -> tuple[np.ndarray, dict[int, str]]:
    """Metres over water between the start (index 0) and `points` (1..K), as `plan_queue`
    measures them; inf where there is no way. `refused`: point index (0-based in `points`)
    -> why it cannot be reached from the start."""
    water = _Water(known, safety_m)
    n = len(points)
    dist = np.full((n + 1, n + 1), np.inf)
    np.fill_diagonal(dist, 0.0)
    origin = water.place(start_xy)
    if origin is None:
        return dist, {i: "the boat is off the water of its chart" for i in range(n)}
    refused: dict[int, str] = {}
    nodes, where = [(*origin, start_xy)], [0]
    for i, xy in enumerate(points):
        p = water.place(xy)
        if p is None:
            refused[i] = "off the chart, on land or in a no-go zone"
        elif water.labels[p[0]] != water.labels[origin[0]]:
            refused[i] = "cannot be reached over water from the boat"
        else:
            nodes.append((*p, xy))
            where.append(i + 1)
    d = _distances(known, water.blocked, nodes, max_cells)
    dist[np.ix_(where, where)] = d
    return dist, refused


def _distances(known: OccupancyGrid, blocked: np.ndarray, nodes, max_cells: int) -> np.ndarray:
    """Metres between the nodes (clear cell, way from it to the point, the point): between
    the points themselves where the line between their cells is clear, else over the cells
    plus each point's way to its clear cell."""
    cells = np.array([n[0] for n in nodes])
    off = np.array([n[1] for n in nodes])
    pts = np.array([n[2] for n in nodes], dtype=float)
    d = water_distances(blocked, cells, known.resolution, max_cells)
    centres = cells[:, ::-1] * known.resolution
    straight = np.hypot(*(centres[:, None, :] - centres[None, :, :]).transpose(2, 0, 1))
    at_cell = off == 0
    clear = np.isclose(d, straight) & at_cell[:, None] & at_cell[None, :]
    exact = np.hypot(*(pts[:, None, :] - pts[None, :, :]).transpose(2, 0, 1))
    d = np.where(clear, exact, d + off[:, None] + off[None, :])
    np.fill_diagonal(d, 0.0)
    return d
