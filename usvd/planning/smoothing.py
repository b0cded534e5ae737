"""Optimal path smoothing by line-of-sight shortcuts (paper section III-E, Table 4).

From the anchor x_k, look forward along the path while the straight line x_k -> x_m stays free;
at the first x_m whose line passes through an obstacle, the last visible point x_{m-1} becomes
the next anchor and the line x_k -> x_{m-1} replaces the path between them (Table 4 L2-L6);
repeat until the target (L7-L8).

The safety distance is kept by checking lines against a grid whose obstacles are ALREADY inflated
by it (`OccupancyGrid.inflated(safety_m)`): a line is accepted only when every cell it touches
(conservative supercover, see `usvd.planning.geometry`) is free there, so the smoothed path keeps
the same clearance as the cells of the path it replaces, and never cuts a corner. Each shortcut
replaces a polyline by a straight line between the same points, so the path never gets longer.

Not in the paper: with a clearance field (`usvd.planning.clearance`, the cost A* kept clear of
obstacles with), a free line is accepted only when it also (a) costs no more than the part of
the path it replaces, by the same measure A* minimised (length times 1 + penalty, integrated
along the lines), and (b) comes no closer to an obstacle than that part of the path did, less
`CLEARANCE_SLACK` cells (the grid's own precision: an 8-connected staircase along a contour is
that far from its chord). So smoothing does not cut back into the clearance A* kept. Without a
field, Table 4 as the paper has it.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from usvd.planning.clearance import ClearanceField, line_cost_nb
from usvd.planning.geometry import check_blocked, segment_free_nb, segment_is_free

__all__ = ["smooth_path", "segment_is_free"]

CLEARANCE_SLACK = 0.5  # cells a shortcut may come closer to obstacles than the path it replaces
_EPS = 1e-9


@njit(cache=True, nogil=True)
def _anchors(blocked, pts):
    """Indices of the points Table 4 keeps: first, each anchor x_{m-1}, last."""
    n = pts.shape[0]
    keep = np.empty(n, dtype=np.int64)
    keep[0] = 0
    k = 1
    anchor = 0
    while anchor < n - 1:
        m = anchor + 1  # the path's own next step is always kept as it is
        r0, c0 = pts[anchor, 0], pts[anchor, 1]
        while m + 1 < n and segment_free_nb(blocked, r0, c0, pts[m + 1, 0], pts[m + 1, 1]):
            m += 1
        keep[k] = m
        k += 1
        anchor = m
    return keep[:k]


@njit(cache=True, nogil=True)
def _anchors_clear(blocked, dist, penalty, pts, slack):
    """`_anchors` with the clearance rules (a) and (b) of the module docstring."""
    n = pts.shape[0]
    step_cost = np.empty(max(n - 1, 0))
    step_least = np.empty(max(n - 1, 0))
    for i in range(n - 1):
        step_cost[i], step_least[i] = line_cost_nb(
            dist, penalty, pts[i, 0], pts[i, 1], pts[i + 1, 0], pts[i + 1, 1]
        )
    keep = np.empty(n, dtype=np.int64)
    keep[0] = 0
    k = 1
    anchor = 0
    while anchor < n - 1:
        m = anchor + 1
        r0, c0 = pts[anchor, 0], pts[anchor, 1]
        cost, least = step_cost[anchor], step_least[anchor]  # the path anchor..m
        while m + 1 < n:
            cost += step_cost[m]
            least = min(least, step_least[m])
            r1, c1 = pts[m + 1, 0], pts[m + 1, 1]
            if not segment_free_nb(blocked, r0, c0, r1, c1):
                break
            line, line_least = line_cost_nb(dist, penalty, r0, c0, r1, c1)
            if line > cost + _EPS or line_least < least - slack:
                break
            m += 1
        keep[k] = m
        k += 1
        anchor = m
    return keep[:k]


def smooth_path(points, blocked: np.ndarray, field: ClearanceField | None = None) -> np.ndarray:
    """Table 4 shortcutting of a (row, col) path against an inflated `blocked` grid.

    `points` is an (N, 2) array or a list of cells; returns the kept points as an (M, 2) float
    array with the first and last point unchanged. Lines it adds touch only free cells; the
    input's own steps are kept as given. `field`: the clearance A* planned with (see the
    module docstring), or None for the paper's rule alone.
    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] == 0:
        raise ValueError(f"points must be a non-empty (N, 2) array of (row, col), got {pts.shape}")
    if not np.isfinite(pts).all():
        raise ValueError("points must be finite")
    pts = np.ascontiguousarray(pts)
    blocked = check_blocked(blocked)
    if field is None:
        return pts[_anchors(blocked, pts)]
    if field.dist.shape != blocked.shape:
        raise ValueError(f"clearance field {field.dist.shape} differs from grid {blocked.shape}")
    return pts[_anchors_clear(blocked, field.dist, field.penalty, pts, CLEARANCE_SLACK)]
