"""A chart as the boat uses it: the grid, the datum it is placed at, and its no-go zones.

No-go zones are OBSTACLE in the grid (planned around and refused like land) and also a layer
of their own (`nogo`: the zone's number per cell), so a check can say "in no-go zone 'harbour'"
rather than "on land".
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pyproj

from usvd.geo import LocalFrame
from usvd.grid import OccupancyGrid

SITL_HOME = (-35.363261, 149.165230)  # ArduPilot SITL's home (CMAC): picture charts' datum
_GEOD = pyproj.Geod(ellps="WGS84")


@dataclass
class Chart:
    """`grid` in local metres around `datum` (lat, lon); GIS charts add `nogo` (uint16 zone
    number per cell, 0 = none; zone k is `zones[k - 1]`) and `summary` (CRS, area, islands)."""

    grid: OccupancyGrid
    datum: tuple[float, float]
    nogo: np.ndarray | None = None
    zones: tuple[str, ...] = ()
    summary: dict = field(default_factory=dict)

    @property
    def frame(self) -> LocalFrame:
        return LocalFrame(*self.datum)

    def zone_at(self, row: int, col: int) -> str | None:
        """The no-go zone cell (row, col) lies in, or None."""
        if self.nogo is None or not (
            0 <= row < self.nogo.shape[0] and 0 <= col < self.nogo.shape[1]
        ):
            return None
        k = int(self.nogo[row, col])
        return self.zones[k - 1] if k else None

    def distance_off_m(self, lat: float, lon: float) -> float:
        """Metres from (lat, lon) to the chart (0 on it): `distance_off_m` of its grid."""
        return distance_off_m(self.grid, self.frame, lat, lon)


def distance_off_m(grid: OccupancyGrid, frame: LocalFrame, lat: float, lon: float) -> float:
    """Metres from (lat, lon) to the rectangle `grid` covers around `frame`'s datum (0 on it),
    along the Earth: the point is placed by its geodesic distance and bearing from the grid's
    centre, so the figure holds for a boat on another continent as for one just off the edge."""
    h, w = grid.shape
    cx, cy = grid.cell_to_xy((h - 1) / 2, (w - 1) / 2)
    clat, clon = frame.to_geodetic(cx, cy)
    az, _, dist = _GEOD.inv(clon, clat, lon, lat)
    dx, dy = dist * math.sin(math.radians(az)), dist * math.cos(math.radians(az))
    half_w, half_h = w * grid.resolution / 2, h * grid.resolution / 2
    return math.hypot(max(abs(dx) - half_w, 0.0), max(abs(dy) - half_h, 0.0))
