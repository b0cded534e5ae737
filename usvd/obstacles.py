"""Forward range-sensor scans (OBSTACLE_DISTANCE rays) -> occupancy-grid updates.

Each ray is cast from the estimated position along its bearing: the cells it crosses before its
range are evidence of water, the cell at its end is evidence of an obstacle when the ray hit
something inside the sensor's range. The pose is an estimate (decimetres, a degree or two off),
so a single ray can land a cell beside the truth; the mapper therefore keeps a small per-cell
evidence count (a clamped integer log-odds) and flips a cell only when the evidence says so:

- charted obstacles (land) never change;
- UNKNOWN cells (where the chart could not see) become water on the first clear pass and an
  obstacle on the second scan that hits them (a real obstacle is hit by scan after scan, ten
  a second; a pose error seldom lands twice in the same wrong cell);
- charted water needs three hits to become an obstacle (an uncharted boat or buoy), and any
  cell flips back after a few clear passes;
- a hit in charted water right next to charted land is taken for the land itself;
- a hit is placed where the ray's beam (`RaySet.beam_rad`) is at most `HIT_ARC_CELLS` cells
  wide at its range; the water stops two range sigmas short of it (`RaySet.range_sigma`).

Wide beams (a proximity sensor's 45 degree sectors, a sonar): a reading d over a beam of width
w says two things, "free up to d over the whole beam" and "an obstacle somewhere on the arc of
radius d across the beam". The first is weighed as for a narrow ray (MISS for every cell the
beam's rays cross short of d). The second is spread over the arc's middle half
(`RaySet.arc`; `usvd.scans.ARC_MIDDLE`): every cell there gets ARC, a third of a narrow ray's
HIT, because one of the n cells of the arc holds the echo, not each of them; the outer
quarters get nothing, because there a flat wall seen at an angle puts open water on the arc
(a reading along the centre ray, as Rover's SITL proximity gives, lies on the wall only at
the middle; an echo off the middle comes under the middle of a sector as the boat moves and
turns). A single arc can therefore never make an obstacle (charted water needs 7 arcs net of
its clear passes, unknown water 5): a cell becomes one when arc after arc, from the boat's
moving positions and headings, passes through it while no beam clears it. Water that only one
arc happened to cross is crossed by the next scans' free beams (the boat moved; an adjacent
sector sees past it) and goes back; the wall itself stays on every arc. At 5 rounds a second
(the rate the daemon asks for) and 1.5 m/s that maps the wall ahead of the bow 8.7 m away with
DISTANCE_SENSOR scans mapped to 10 m (`sensor.distance_sensor_range_m`), against 2.4 m when a
wide beam placed no hit (`usvd bench beams`); the price is a wall drawn up to a cell thick on
the boat's side where it was seen obliquely.

No-go cells (the outside of the autopilot's geofence, `set_no_go`) are obstacles the scans
never change, like charted land; when the fence changes, the cells it frees get back the value
their evidence gives (else the chart's). Held cells (`hold`: what the autopilot's own avoidance
stopped the boat for, seen by its proximity) are obstacles at once and fixed the same way until
`release`: the autopilot stops the boat there whatever our other sensors say (a forward lidar
looks through the geofence Rover's proximity reports, and its clear passes would undo the
hold in a second).

Every scan is processed with numpy over all rays and samples at once (half-cell steps); a cell
gets at most one vote per scan, a hit's rather than a clear pass's when its ray ends in it.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from usvd.autopilot import RaySet
from usvd.grid import FREE, OBSTACLE, UNKNOWN, OccupancyGrid

HIT_DEPTH_M = 0.01  # hit point 1 cm (the range resolution) past the range: inside the cell
HIT, MISS, ARC = 3, -1, 1  # evidence per scan: a narrow hit, a clear pass, a wide beam's arc
OCCUPIED_AT, FREE_AT = 3, -1  # a cell becomes OBSTACLE at >= 3, FREE at <= -1
LOW, HIGH = -6, 9  # clamp: a cell can always change its mind in a few scans
PRIOR = {FREE: -4, UNKNOWN: -2}  # charted water: 3 hits to flip; unknown: 2 hits, or 1 pass
HIT_ARC_CELLS = 2.0  # a beam wider than this at the hit's range places no hit


def ray_bearings(rays: RaySet, yaw: float) -> np.ndarray:
    """ENU bearings (radians counter-clockwise from east) of a scan's rays.

    `yaw` is the boat's heading in the same ENU sense; the scan's angles are clockwise from the
    bow (body frame) or from north (earth frame).
    """
    if rays.earth_frame:
        return np.pi / 2 - rays.angles
    return yaw - rays.angles


class ScanMapper:
    """Turns scans into changes of a grid that started as `chart` (see the module docstring)."""

    def __init__(self, chart: OccupancyGrid) -> None:
        self.chart = chart.cells
        self.land = chart.cells == OBSTACLE
        self.no_go = np.zeros(chart.shape, dtype=bool)  # the fence's outside (set_no_go)
        self.held = np.zeros(chart.shape, dtype=bool)  # what the autopilot stopped for (hold)
        self.fixed = self.land.copy()  # cells no scan changes: land, no-go and held
        # a hit in charted water touching charted land is the land, seen from a pose a few
        # decimetres off: it is not a new obstacle
        self.explained = ndimage.binary_dilation(self.fixed, np.ones((3, 3), bool)) & ~self.fixed
        self.explained &= chart.cells == FREE
        self.evidence = np.where(chart.cells == FREE, PRIOR[FREE], PRIOR[UNKNOWN]).astype(np.int8)

    def apply(
        self, grid: OccupancyGrid, rays: RaySet, x: float, y: float, yaw: float, arc: int = ARC
    ) -> np.ndarray:
        """Update `grid` in place from one scan taken at (x, y) metres heading `yaw` (ENU rad);
        `arc`: the vote of a wide beam's arc.

        Returns the (row, col) cells whose value changed, shape (K, 2).
        """
        return self._commit(grid, self._votes(grid, rays, x, y, yaw, HIT, arc))

    def hold(self, grid: OccupancyGrid, rays: RaySet, x: float, y: float, yaw: float) -> np.ndarray:
        """One scan of what the autopilot's avoidance stopped the boat for: its water as ever,
        and the cells it hits (a narrow ray's end, the middle of a wide beam's arc) obstacles
        at once that no scan changes until `release` (the autopilot stops the boat there
        whatever the other sensors see: a forward lidar looks through a geofence the
        proximity reports). Returns the (row, col) cells whose value changed."""
        votes = self._votes(grid, rays, x, y, yaw, HIGH, HIGH)
        hit = np.concatenate([c for c, v in votes if v == HIGH] + [np.empty(0, np.intp)])
        changed = self._commit(grid, votes)  # a hit's HIGH always makes an obstacle
        self.held.reshape(-1)[hit[~self.fixed.reshape(-1)[hit]]] = True
        self.fixed = self.land | self.no_go | self.held
        return changed

    def release(self, grid: OccupancyGrid) -> np.ndarray:
        """Let the scans decide again on the cells `hold` fixed (they get the value their
        evidence gives). Returns the (row, col) cells whose value changed."""
        old, self.held = self.held, np.zeros_like(self.held)
        self.fixed = self.land | self.no_go
        return self._unfix(grid, old & ~self.fixed)

    def _votes(
        self,
        grid: OccupancyGrid,
        rays: RaySet,
        x: float,
        y: float,
        yaw: float,
        hit: int,
        arc: int,
    ) -> list[tuple[np.ndarray, int]]:
        """One scan's evidence: (flat cells, vote) for the narrow ends, the arcs, the water."""
        valid = ~np.isnan(rays.ranges)
        if not valid.any():
            return []
        on_arc = np.ones(valid.sum(), bool) if rays.arc is None else rays.arc[valid]
        bearing = ray_bearings(rays, yaw)[valid]
        rng = rays.ranges[valid]
        hits = np.isfinite(rng) & (rng <= rays.max_range)
        reach = np.where(hits, rng, rays.max_range)
        step = grid.resolution / 2
        s = np.arange(0.0, rays.max_range + step, step)
        # water samples stop half a cell (or two range sigmas) short of the hit
        short = max(step, 2.0 * rays.range_sigma)
        free = s[None, :] <= (reach - np.where(hits, short, 0.0))[:, None]
        narrow = reach * rays.beam_rad <= HIT_ARC_CELLS * grid.resolution
        ux, uy = np.cos(bearing)[:, None], np.sin(bearing)[:, None]
        water = _cells(grid, (x + ux * s)[free], (y + uy * s)[free])
        d = rng + min(HIT_DEPTH_M, grid.resolution / 4)
        votes = []
        for sel, vote in ((hits & narrow, hit), (hits & ~narrow & on_arc, arc)):
            if sel.any():
                ends = _cells(
                    grid, x + np.cos(bearing[sel]) * d[sel], y + np.sin(bearing[sel]) * d[sel]
                )
                water = np.setdiff1d(water, ends, assume_unique=True)  # the hit's cell: a hit
                votes.append((ends[~self.explained.ravel()[ends]], vote))
        votes.append((water, MISS))
        return votes

    def _commit(self, grid: OccupancyGrid, votes: list[tuple[np.ndarray, int]]) -> np.ndarray:
        """Add `votes` to the evidence and flip the cells it decides, but for the fixed ones
        (land, no-go and held). Returns the (row, col) cells whose value changed."""
        evidence = self.evidence.reshape(-1)  # views: cells as flat indices, row * width + col
        for cells, vote in votes:
            evidence[cells] = np.clip(evidence[cells].astype(np.int16) + vote, LOW, HIGH)
        if not votes:
            return np.empty((0, 2), dtype=np.intp)
        cells = np.unique(np.concatenate([c for c, _ in votes]))
        if not len(cells):
            return np.empty((0, 2), dtype=np.intp)
        e, now = evidence[cells], grid.cells.reshape(-1)[cells]
        new = np.where(e >= OCCUPIED_AT, OBSTACLE, np.where(e <= FREE_AT, FREE, now))
        new = np.where(self.fixed.reshape(-1)[cells], now, new)
        changed = new != now
        r, c = np.divmod(cells, grid.shape[1])
        for value in (FREE, OBSTACLE):
            sel = changed & (new == value)
            grid.mark(r[sel], c[sel], value)
        return np.stack((r[changed], c[changed]), axis=1)

    def set_no_go(self, grid: OccupancyGrid, no_go: np.ndarray) -> np.ndarray:
        """Make `no_go` (bool, grid shape) the cells the boat may not enter: obstacles the
        scans never change. Cells it no longer holds get the value their evidence says (else
        the chart's). Returns the (row, col) cells whose value changed, shape (K, 2)."""
        old, self.no_go = self.no_go, np.asarray(no_go, dtype=bool).copy()
        self.fixed = self.land | self.no_go | self.held
        enter = np.nonzero(self.no_go & (grid.cells != OBSTACLE))
        grid.mark(*enter, OBSTACLE)
        freed = self._unfix(grid, old & ~self.fixed)
        return np.concatenate((np.stack(enter, axis=1), freed)).astype(np.intp)

    def _unfix(self, grid: OccupancyGrid, cells: np.ndarray) -> np.ndarray:
        """`cells` (bool, grid shape), no longer fixed, get the value their evidence says
        (else the chart's). Returns the (row, col) cells whose value changed."""
        r, c = np.nonzero(cells)
        e = self.evidence[r, c]
        learned = np.where(
            e >= OCCUPIED_AT, OBSTACLE, np.where(e <= FREE_AT, FREE, self.chart[r, c])
        )
        changed = []
        for value in (FREE, OBSTACLE, UNKNOWN):
            sel = (learned == value) & (grid.cells[r, c] != value)
            grid.mark(r[sel], c[sel], value)
            changed.append(np.stack((r[sel], c[sel]), axis=1))
        return np.concatenate(changed).astype(np.intp)


def _cells(grid: OccupancyGrid, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """Unique on-grid cells containing the points, as flat indices (row * width + col): a
    1-D unique is several times cheaper than one over (row, col) pairs, and scans come at
    the sensor's rate."""
    rows = np.floor((ys - grid.origin[1]) / grid.resolution + 0.5).astype(np.intp)
    cols = np.floor((xs - grid.origin[0]) / grid.resolution + 0.5).astype(np.intp)
    h, w = grid.shape
    ok = (rows >= 0) & (rows < h) & (cols >= 0) & (cols < w)
    return np.unique(rows[ok] * w + cols[ok])
