"""Line of sight on the grid: which cells a straight segment touches (conservative supercover).

Points are (row, col) in cell units, cell (r, c) being the closed square
[r - 0.5, r + 0.5] x [c - 0.5, c + 0.5]. A segment touches every cell whose square it meets,
including cells it only grazes at an edge or a corner. So a segment through a corner point
touches all four cells around it and, like A*'s diagonal rule, can never cut an obstacle's
corner. Boundary cases are decided with a small tolerance on the side of touching.
Cells off the grid count as blocked.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_EPS = 1e-9  # touching within this distance counts as touching (the conservative side)


@njit(cache=True, inline="always")
def _col_range(c0, c1):
    lo, hi = min(c0, c1), max(c0, c1)
    return int(math.ceil(lo - 0.5 - _EPS)), int(math.floor(hi + 0.5 + _EPS))


@njit(cache=True, inline="always")
def _row_span(c, r0, c0, r1, c1):
    """First and last row the segment touches inside column c."""
    rlo, rhi = min(r0, r1), max(r0, r1)
    dc = c1 - c0
    if abs(dc) > 1e-12:
        # the part of the segment inside column c's strip, mapped to rows
        lo = max(min(c0, c1), c - 0.5)
        hi = min(max(c0, c1), c + 0.5)
        slope = (r1 - r0) / dc
        ya, yb = r0 + (lo - c0) * slope, r0 + (hi - c0) * slope
        rlo, rhi = max(rlo, min(ya, yb)), min(rhi, max(ya, yb))
    return int(math.ceil(rlo - 0.5 - _EPS)), int(math.floor(rhi + 0.5 + _EPS))


@njit(cache=True, nogil=True)
def segment_free_nb(blocked, r0, c0, r1, c1):
    """numba kernel of `segment_is_free` for callers that are compiled themselves."""
    h, w = blocked.shape
    ca, cb = _col_range(c0, c1)
    if ca < 0 or cb >= w:
        return False
    for c in range(ca, cb + 1):
        ra, rb = _row_span(c, r0, c0, r1, c1)
        if ra < 0 or rb >= h:
            return False
        for r in range(ra, rb + 1):
            if blocked[r, c]:
                return False
    return True


@njit(cache=True, nogil=True)
def first_blocked_segment_nb(blocked, pts, lo_r, lo_c, hi_r, hi_c):
    """Index k of the first segment pts[k]-pts[k+1] of a polyline that touches a blocked cell,
    among those whose bounding box meets the box [lo_r, hi_r] x [lo_c, hi_c]; -1 when none.
    (An infinite box checks every segment.)"""
    for k in range(pts.shape[0] - 1):
        r0, c0, r1, c1 = pts[k, 0], pts[k, 1], pts[k + 1, 0], pts[k + 1, 1]
        if max(r0, r1) < lo_r or min(r0, r1) > hi_r or max(c0, c1) < lo_c or min(c0, c1) > hi_c:
            continue
        if not segment_free_nb(blocked, r0, c0, r1, c1):
            return k
    return -1


@njit(cache=True, nogil=True)
def _segment_cells(r0, c0, r1, c1):
    ca, cb = _col_range(c0, c1)
    count = 0
    for c in range(ca, cb + 1):
        ra, rb = _row_span(c, r0, c0, r1, c1)
        count += max(0, rb - ra + 1)
    out = np.empty((count, 2), dtype=np.int64)
    k = 0
    for c in range(ca, cb + 1):
        ra, rb = _row_span(c, r0, c0, r1, c1)
        for r in range(ra, rb + 1):
            out[k, 0], out[k, 1] = r, c
            k += 1
    return out


def _point(p, name: str) -> tuple[float, float]:
    try:
        r, c = (float(v) for v in p)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a (row, col) pair of numbers, got {p!r}") from None
    if not (math.isfinite(r) and math.isfinite(c)):
        raise ValueError(f"{name} must be finite, got {p!r}")
    return r, c


def check_blocked(blocked: np.ndarray) -> np.ndarray:
    """`blocked` as a 2-D bool array, or a ValueError saying what is wrong with it."""
    arr = np.asarray(blocked)
    if arr.dtype != np.bool_ or arr.ndim != 2 or arr.size == 0:
        raise ValueError(
            f"blocked must be a non-empty 2-D bool array, got {arr.dtype} with shape {arr.shape}"
        )
    return arr


def segment_is_free(blocked: np.ndarray, p, q) -> bool:
    """True when every cell the segment p-q touches is on the grid and not blocked."""
    (r0, c0), (r1, c1) = _point(p, "p"), _point(q, "q")
    return bool(segment_free_nb(check_blocked(blocked), r0, c0, r1, c1))


def segment_cells(p, q) -> np.ndarray:
    """(K, 2) int array of the cells the segment p-q touches (may lie off any grid)."""
    (r0, c0), (r1, c1) = _point(p, "p"), _point(q, "q")
    return _segment_cells(r0, c0, r1, c1)
