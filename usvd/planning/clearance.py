"""Keeping clear of obstacles where the water allows: a cost that decays away from them.

NOT in the paper. The paper keeps its safety distance only by inflating obstacles (section II-A)
and then looks for the shortest path (A*, eq. 1-2; smoothing, Table 4), so its route runs along
the inflated boundary: exactly the safety distance from the land wherever the land is in the way.
A real boat on that route, in wind and current and cutting the corner after it, passes closer
(measured on ArduPilot SITL: 1.5 m from an island with a 3 m safety distance). So, like the
inflation layer of ROS 2 Nav2's costmap, cells beyond the hard safety distance get a cost that
decays with their distance from the nearest obstacle:

    penalty(d) = weight * exp(-k (d - safety))   for safety <= d < safety + band, k = 3 / band
    penalty(d) = 0                                beyond the band

(d: distance from the cell's centre to the nearest obstacle cell's edge, as `grid.inflated`
measures it; at the band's edge the penalty has fallen to 5 % of `weight`, and is cut to 0).
A step of length L into a cell costs L * (1 + penalty) in A* (`usvd.planning.astar`), so the
planner takes a metre along the margin as worth 1 + weight metres of open water: it keeps
clear where a small detour allows, and still goes through a narrow passage when that is the only
way (the hard safety distance stays the inflation's). With `band_m = 0` nothing changes: the
paper's pure path length, which the paper benchmarks use.

`ClearanceField` holds, per cell, that distance (cells, capped at the band's outer edge) and the
penalty, and is kept up to date as the sensor reveals obstacles (`usvd.planning.online
.InflatedMap`), by stamping each new obstacle's footprint: d is a minimum over obstacles, so a
stamp is exact. The line checks `line_cost_nb` give smoothing (`usvd.planning.smoothing`) the
cost and the closest approach of a straight line, sampled bilinearly between cell centres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

DECAY = 3.0  # penalty falls by e^-DECAY across the band (Nav2's cost_scaling_factor * band)
SAMPLE_CELLS = 0.25  # spacing of the samples along a line, cells


@dataclass(frozen=True)
class Clearance:
    """How much the planner prefers water away from obstacles, beyond the safety distance.

    `band_m`: width of the zone beyond the safety distance where the cost applies (0 = off, the
    paper's shortest path). `weight`: the penalty at the edge of the safety margin, in metres of
    detour per metre travelled there.
    """

    band_m: float
    weight: float

    def __post_init__(self) -> None:
        for name in ("band_m", "weight"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"clearance {name} must be a non-negative number, got {value}")

    @property
    def active(self) -> bool:
        return self.band_m > 0 and self.weight > 0


class ClearanceField:
    """Per-cell distance to the nearest obstacle (cells, capped) and the A* step penalty."""

    def __init__(
        self, obstacle: np.ndarray, resolution: float, safety_m: float, clearance: Clearance
    ) -> None:
        self.safety = safety_m / resolution  # cells
        self.band = clearance.band_m / resolution
        self.weight = float(clearance.weight)
        self.cap = self.safety + self.band
        self.rate = DECAY / self.band if self.band > 0 else 0.0
        # the footprint of one obstacle: offsets and their edge distances, out to the cap
        reach = int(math.ceil(self.cap + 0.5))
        di, dj = np.mgrid[-reach : reach + 1, -reach : reach + 1]
        d = np.sqrt(di**2 + dj**2) - 0.5  # as scipy's exact EDT has it, to the last bit
        d[reach, reach] = -0.5
        near = d < self.cap
        self._di, self._dj, self._d = di[near], dj[near], d[near]
        # penalty(d) is a function of d alone: a stamp lowers d to a footprint value, whose
        # penalty is computed here once, by the same expression as `rebuild`'s
        self._d_penalty = self._penalty(self._d)
        self.rebuild(obstacle)

    def rebuild(self, obstacle: np.ndarray) -> None:
        """Recompute everything from an obstacle mask (after an obstacle was cleared).

        d is capped, so the footprints of the obstacle cells give it exactly, as an exact
        Euclidean distance transform would (-0.5 on an obstacle), in time that grows with the
        obstacles' edges, not with the whole grid (see `edge_cells`)."""
        self.dist = np.full(obstacle.shape, self.cap)
        self.penalty = np.zeros(obstacle.shape)  # penalty(cap) = 0
        centre = int(np.argmin(self._d))  # the offset (0, 0), d = -0.5
        self.dist[obstacle], self.penalty[obstacle] = self._d[centre], self._d_penalty[centre]
        self.add(edge_cells(obstacle))

    def add(self, cells: np.ndarray) -> None:
        """Take in new obstacle cells (K, 2): stamp their footprints (d is a minimum)."""
        if cells.shape[0] == 0:
            return
        cells = np.ascontiguousarray(cells, dtype=np.int64)
        _stamp(self.dist, self.penalty, cells, self._di, self._dj, self._d, self._d_penalty)

    def _penalty(self, d: np.ndarray) -> np.ndarray:
        inside = np.maximum(d - self.safety, 0.0)
        return np.where(d < self.cap, self.weight * np.exp(-self.rate * inside), 0.0)


def edge_cells(obstacle: np.ndarray) -> np.ndarray:
    """(K, 2) obstacle cells with a 4-neighbour on the grid that is not an obstacle.

    The obstacle cell nearest to any other cell is one of these (from a nearer-than-all cell, a
    step toward that cell along its longer axis stays on the grid and gets nearer, so it is not
    an obstacle): stamping their footprints gives every distance that stamping all would.
    """
    inner = obstacle.copy()
    inner[1:] &= obstacle[:-1]
    inner[:-1] &= obstacle[1:]
    inner[:, 1:] &= obstacle[:, :-1]
    inner[:, :-1] &= obstacle[:, 1:]
    return np.argwhere(obstacle & ~inner)


@njit(cache=True, nogil=True)
def _stamp(dist, penalty, cells, di, dj, d, d_penalty):
    """Lower `dist` to each cell's footprint distances `d` (offsets di, dj) where they are
    less, setting `penalty` there to the footprint's `d_penalty`; the rest stays as it is."""
    h, w = dist.shape
    for i in range(cells.shape[0]):
        r0, c0 = cells[i, 0], cells[i, 1]
        for k in range(d.size):
            r, c = r0 + di[k], c0 + dj[k]
            if 0 <= r < h and 0 <= c < w and d[k] < dist[r, c]:
                dist[r, c] = d[k]
                penalty[r, c] = d_penalty[k]


@njit(cache=True, inline="always")
def _bilinear(a, r, c):
    h, w = a.shape
    r = min(max(r, 0.0), h - 1.0)
    c = min(max(c, 0.0), w - 1.0)
    r0, c0 = int(r), int(c)
    r1, c1 = min(r0 + 1, h - 1), min(c0 + 1, w - 1)
    fr, fc = r - r0, c - c0
    top = a[r0, c0] * (1 - fc) + a[r0, c1] * fc
    bottom = a[r1, c0] * (1 - fc) + a[r1, c1] * fc
    return top * (1 - fr) + bottom * fr


@njit(cache=True, nogil=True)
def line_cost_nb(dist, penalty, r0, c0, r1, c1):
    """(integral of 1 + penalty along the line, in cells; least distance on it) of p-q."""
    length = math.sqrt((r1 - r0) ** 2 + (c1 - c0) ** 2)
    n = max(1, int(math.ceil(length / SAMPLE_CELLS)))
    total = 0.0
    least = np.inf
    prev = 0.0
    for k in range(n + 1):
        t = k / n
        r, c = r0 + t * (r1 - r0), c0 + t * (c1 - c0)
        p = _bilinear(penalty, r, c)
        least = min(least, _bilinear(dist, r, c))
        if k > 0:
            total += 0.5 * (prev + p)
        prev = p
    return length + total * length / n, least
