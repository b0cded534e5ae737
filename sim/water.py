"""The simulated lake's water: seeded fields of depth, temperature, pH, dissolved oxygen and
conductivity, in the truth grid's local metres, and the instrument noise of what measures them.

- depth: zero at the shore, deeper away from it (`MAX_DEPTH_M` out in the open water, reached
  over `SHELF_M` of distance from land), with seeded features: shoals and holes a few tens of
  metres across. Distances to land come from the truth grid (scipy's exact EDT), values between
  cell centres are interpolated bilinearly, so the field is continuous;
- temperature, pH, dissolved oxygen and conductivity: a seeded linear gradient across the lake
  plus a plume (an inflow: warmer, lower in oxygen and pH, higher in conductivity) spreading
  from a seeded point on the water, a Gaussian in the distance from it.

Everything is a pure function of (x, y) for a given truth grid and seed, so a test can ask
what the simulator's instruments should have seen at a sample's position.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from usvd.grid import OBSTACLE, OccupancyGrid

MAX_DEPTH_M = 12.0  # out in the open water
SHELF_M = 40.0  # the distance from land over which the bottom falls away (e-folding)
FEATURES = 6  # shoals and holes
PLUME_SIGMA_M = 35.0

# the quantities the sonde and echosounder measure: (unit, base value, gradient per 100 m,
# plume amplitude, 1-sigma instrument noise)
QUANTITIES: dict[str, tuple[str, float, float, float, float]] = {
    "temperature": ("degC", 16.0, 0.6, 3.0, 0.05),
    "ph": ("pH", 7.9, 0.08, -0.6, 0.02),
    "dissolved_oxygen": ("mg/L", 9.0, -0.3, -2.5, 0.08),
    "conductivity": ("uS/cm", 420.0, 15.0, 380.0, 2.0),
}
DEPTH_NOISE_M = (0.02, 0.005)  # echosounder: 2 cm + 0.5 % of the depth, 1 sigma


@dataclass(frozen=True)
class _Feature:
    x: float
    y: float
    sigma: float
    height: float  # metres up (a shoal) or down (a hole, negative)


class LakeFields:
    """The water of the lake `truth` (land: OBSTACLE cells), seeded."""

    def __init__(self, truth: OccupancyGrid, seed: int = 0) -> None:
        self.truth = truth
        rng = np.random.default_rng(seed + 9001)
        water = truth.cells != OBSTACLE
        self._shore_m = ndimage.distance_transform_edt(water) * truth.resolution
        rows, cols = np.nonzero(water)
        if len(rows) == 0:
            raise ValueError("the lake has no water")

        def water_point() -> tuple[float, float]:
            k = int(rng.integers(len(rows)))
            return truth.cell_to_xy(rows[k], cols[k])

        self._features = []
        for _ in range(FEATURES):
            x, y = water_point()
            height = float(rng.uniform(2.0, 4.0)) * (1 if rng.random() < 0.5 else -1)
            self._features.append(_Feature(x, y, float(rng.uniform(10.0, 25.0)), height))
        self.plume = water_point()
        angle = rng.uniform(0, 2 * math.pi)
        self._gradient_dir = (math.cos(angle), math.sin(angle))
        h, w = truth.shape
        self._centre = truth.cell_to_xy((h - 1) / 2, (w - 1) / 2)

    def depth(self, x: float, y: float) -> float:
        """Metres of water under (x, y): 0 on land and at the shore."""
        r, c = self.truth.xy_to_cell(x, y)
        shore = float(
            ndimage.map_coordinates(self._shore_m, [[r], [c]], order=1, mode="nearest")[0]
        )
        if shore <= 0:
            return 0.0
        d = MAX_DEPTH_M * (1 - math.exp(-shore / SHELF_M))
        for f in self._features:
            d -= f.height * math.exp(-((x - f.x) ** 2 + (y - f.y) ** 2) / (2 * f.sigma**2))
        return max(d, 0.1)  # a shoal leaves a little water over it

    def value(self, quantity: str, x: float, y: float) -> float:
        """`quantity` (a key of QUANTITIES) at (x, y), in its unit."""
        _, base, per_100m, plume, _ = QUANTITIES[quantity]
        ex, ey = self._gradient_dir
        along = (x - self._centre[0]) * ex + (y - self._centre[1]) * ey
        px, py = self.plume
        near = math.exp(-((x - px) ** 2 + (y - py) ** 2) / (2 * PLUME_SIGMA_M**2))
        return base + per_100m * along / 100.0 + plume * near

    def unit(self, quantity: str) -> str:
        return "m" if quantity == "depth" else QUANTITIES[quantity][0]

    def noise(self, quantity: str, value: float) -> float:
        """The 1-sigma noise of the simulator's instrument measuring `value` of `quantity`."""
        if quantity == "depth":
            return DEPTH_NOISE_M[0] + DEPTH_NOISE_M[1] * value
        return QUANTITIES[quantity][4]

    def at(self, quantity: str, x: float, y: float) -> float:
        """`depth` or any of QUANTITIES at (x, y)."""
        return self.depth(x, y) if quantity == "depth" else self.value(quantity, x, y)
