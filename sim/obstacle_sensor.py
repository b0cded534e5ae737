"""Forward 90 degree range sensor: ray casting on the truth grid -> MAVLink OBSTACLE_DISTANCE.

The paper's boat sees a 90 degree fan ahead of it (section II-B, Fig. 6). We cast one ray per
OBSTACLE_DISTANCE element: 72 rays, element `i` at body angle `angle_offset + i * increment_f`
(degrees, clockwise from the bow, MAV_FRAME_BODY_FRD), i.e. -45, -43.75, ..., +43.75 - the
convention ArduPilot's AP_Proximity_MAV uses to read the message. Each ray is sampled at a
fixed step (a tenth of a cell, at most 25 cm; vectorised over rays and samples); the first
sample inside an OBSTACLE cell - or off the chart, which is treated as shore - is then refined
by bisection to the cell edge. Distances are in centimetres; a ray
that hits nothing within range reports `max_distance + 1` ("no obstacle"), as MAVLink defines.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from usvd.grid import OBSTACLE, OccupancyGrid

N_ELEMENTS = 72  # OBSTACLE_DISTANCE.distances length
MAV_DISTANCE_SENSOR_LASER = 0
MAV_FRAME_BODY_FRD = 12
REFINE_STEPS = 8  # bisection steps after the first blocked sample: step / 256 precision


@dataclass(frozen=True)
class ObstacleScan:
    """One sweep, already in OBSTACLE_DISTANCE units."""

    distances_cm: np.ndarray  # uint16[72]
    min_distance_cm: int
    max_distance_cm: int
    increment_f: float  # degrees
    angle_offset: float  # degrees, element 0, clockwise from the bow

    def mavlink_fields(self, time_usec: int) -> dict:
        """Keyword arguments for pymavlink's `obstacle_distance_encode`/`_send`."""
        return {
            "time_usec": time_usec,
            "sensor_type": MAV_DISTANCE_SENSOR_LASER,
            "distances": [int(d) for d in self.distances_cm],
            "increment": max(1, int(round(self.increment_f))),
            "min_distance": self.min_distance_cm,
            "max_distance": self.max_distance_cm,
            "increment_f": self.increment_f,
            "angle_offset": self.angle_offset,
            "frame": MAV_FRAME_BODY_FRD,
        }


class ObstacleSensor:
    """Ray-casting forward range sensor over a truth OccupancyGrid."""

    def __init__(
        self,
        truth: OccupancyGrid,
        max_range: float = 30.0,
        min_range: float = 0.3,
        fov_deg: float = 90.0,
        step: float | None = None,
        noise_sigma: float = 0.0,
        seed: int = 0,
    ) -> None:
        if not (0 < min_range < max_range) or not math.isfinite(max_range):
            raise ValueError(f"need 0 < min_range < max_range, got {min_range}, {max_range}")
        if not 0 < fov_deg <= 360:
            raise ValueError(f"fov_deg must be in (0, 360], got {fov_deg}")
        self.truth = truth
        self.max_range, self.min_range = float(max_range), float(min_range)
        self.increment_f = fov_deg / N_ELEMENTS
        self.angle_offset = -fov_deg / 2
        self.step = step if step is not None else min(0.25, truth.resolution / 10)
        self.noise_sigma = noise_sigma
        self._rng = np.random.default_rng(seed)
        # ray directions relative to the bow (radians, clockwise) and sample distances
        self._angles = np.radians(self.angle_offset + self.increment_f * np.arange(N_ELEMENTS))
        self._ranges = np.arange(self.step, self.max_range + self.step / 2, self.step)
        # obstacles with a blocked border: a point off the chart is clipped onto the border
        self._solid = np.pad(truth.cells == OBSTACLE, 1, constant_values=True)

    def _blocked(self, east: np.ndarray, north: np.ndarray) -> np.ndarray:
        """True where a point lies in an OBSTACLE cell or off the chart."""
        g = self.truth
        h, w = g.shape
        # non-negative after the clip, so truncation is the floor
        rows = ((north - g.origin[1]) / g.resolution + 1.5).clip(0, h + 1).astype(np.intp)
        cols = ((east - g.origin[0]) / g.resolution + 1.5).clip(0, w + 1).astype(np.intp)
        return self._solid[rows, cols]

    def distances(self, x: float, y: float, heading: float) -> np.ndarray:
        """Metres to the first obstacle along each ray (inf where none within range)."""
        return self.cast(x, y, heading + self._angles)

    def cast(self, x: float, y: float, bearing: np.ndarray) -> np.ndarray:
        """Metres to the first obstacle along rays of compass `bearing` (radians) from (x, y),
        inf where none lies within range."""
        sin_b, cos_b = np.sin(bearing), np.cos(bearing)
        blocked = self._blocked(
            x + np.outer(sin_b, self._ranges), y + np.outer(cos_b, self._ranges)
        )
        hit = blocked.any(axis=1)
        first = np.argmax(blocked, axis=1)[hit]
        # refine each hit between the last clear sample and the first blocked one (bisection)
        hi = self._ranges[first]
        lo = np.where(first > 0, self._ranges[np.maximum(first - 1, 0)], 0.0)
        sh, ch = sin_b[hit], cos_b[hit]
        for _ in range(REFINE_STEPS):
            mid = 0.5 * (lo + hi)
            inside = self._blocked(x + sh * mid, y + ch * mid)
            hi, lo = np.where(inside, mid, hi), np.where(inside, lo, mid)
        out = np.full(len(bearing), np.inf)
        out[hit] = hi
        return out

    def scan(self, x: float, y: float, heading: float) -> ObstacleScan:
        """A sweep from (x east, y north) with compass heading (radians) as OBSTACLE_DISTANCE."""
        d = self.distances(x, y, heading)
        if self.noise_sigma > 0:
            d = d + self.noise_sigma * self._rng.standard_normal(N_ELEMENTS)
        min_cm, max_cm = int(round(self.min_range * 100)), int(round(self.max_range * 100))
        cm = np.where(np.isfinite(d), np.round(d * 100), max_cm + 1)
        cm = np.clip(cm, min_cm, max_cm + 1).astype(np.uint16)
        return ObstacleScan(cm, min_cm, max_cm, self.increment_f, self.angle_offset)
