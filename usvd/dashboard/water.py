"""The water layers' data for the page: each boat's placed readings of a quantity, kept as they
come from the boat's `rpc/water` pages, packed for the browser, and the interpolated surface.

Plain data (no Zenoh, no HTTP). A history only grows: the bridge asks the boat for the pages
after the last reading it holds (`cursor`), and the page asks for what it has not got yet
(`since_index`), so a survey's 100,000 readings cross the network once. Readings go to the page
as little-endian float32 arrays in base64 (x, y in chart metres, value, time): 16 bytes a
reading instead of ~250 of JSON. A reading without a position is counted, not drawn.
"""

from __future__ import annotations

import base64
import math
import threading
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from usvd.charts.chart import Chart as PlacedChart
from usvd.grid import OccupancyGrid
from usvd.water.surface import SurfaceError, interpolate

SURFACE_PIXELS = 250_000  # the page's surface grid at most this many pixels
COLUMNS = ("x", "y", "value", "time")


def _b64(a: np.ndarray) -> str:
    return base64.b64encode(np.ascontiguousarray(a, dtype="<f4").tobytes()).decode("ascii")


def _finite(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


@dataclass
class QuantityHistory:
    """One boat's placed readings of one quantity, in the order the boat's pages gave them."""

    quantity: str
    unit: str = ""
    cursor: int | None = None  # the last reading's id: the next pages are after it
    unplaced: int = 0
    bad: int = 0  # rows that were not a reading (counted, left out)
    _cols: dict[str, list[np.ndarray]] = field(default_factory=dict)
    _n: int = 0
    # pages are added in the bridge's fetch thread while a page's ask packs in another
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def add_page(self, rows: list[Any]) -> int:
        """Take one `rpc/water` page's readings; returns how many were placed and kept."""
        keep: dict[str, list[float]] = {c: [] for c in COLUMNS}
        for r in rows:
            if isinstance(r, dict) and isinstance(r.get("id"), int):  # asked for: never again
                self.cursor = max(self.cursor or 0, r["id"])
            if not isinstance(r, dict) or not all(_finite(r.get(k)) for k in ("value", "time")):
                self.bad += 1
                continue
            if r.get("quantity") != self.quantity:
                self.bad += 1
                continue
            if not (_finite(r.get("x")) and _finite(r.get("y"))):
                self.unplaced += 1
                continue
            if not self.unit and isinstance(r.get("unit"), str):
                self.unit = r["unit"]
            for c in COLUMNS:
                keep[c].append(float(r[c]))
        n = len(keep["x"])
        if n:
            with self._lock:
                for c in COLUMNS:
                    self._cols.setdefault(c, []).append(np.array(keep[c], dtype=np.float64))
                self._n += n
        return n

    def __len__(self) -> int:
        return self._n

    def column(self, name: str) -> np.ndarray:
        with self._lock:
            parts = self._cols.get(name, [])
            if len(parts) > 1:  # fold the pages into one array (kept so)
                self._cols[name] = parts = [np.concatenate(parts)]
            return parts[0] if parts else np.zeros(0)

    def packed(self, since_index: int = 0) -> dict[str, Any]:
        """The readings from `since_index` on, for the page (see the module docstring)."""
        with self._lock:
            total = self._n
        start = min(max(0, since_index), total)
        out: dict[str, Any] = {
            "quantity": self.quantity,
            "unit": self.unit,
            "start": start,
            "total": total,
            "unplaced": self.unplaced,
        }
        for c in COLUMNS:
            out[c] = _b64(self.column(c)[start:total])
        v = self.column("value")[:total]
        out["min"], out["max"] = (float(v.min()), float(v.max())) if len(v) else (None, None)
        return out


def surface(
    quantity: QuantityHistory,
    cells: np.ndarray,
    geometry: dict[str, Any],
    max_distance_m: float = 50.0,
) -> dict[str, Any]:
    """The interpolated surface of the history over the boat's map (land masked), for the page:
    a float32 grid (row 0 north, NaN where nothing was measured or on land) and where it sits.
    SurfaceError when there is nothing to interpolate."""
    if not len(quantity):
        raise SurfaceError(f"no placed reading of {quantity.quantity} yet")
    grid = OccupancyGrid(
        cells & 3, geometry["resolution_m"], (geometry["origin_x_m"], geometry["origin_y_m"])
    )
    chart = PlacedChart(grid, (geometry["datum_lat"], geometry["datum_lon"]))
    rows, cols = cells.shape
    area = rows * cols * grid.resolution**2
    res = max(grid.resolution, math.sqrt(area / SURFACE_PIXELS))
    s = interpolate(
        chart, quantity.column("x"), quantity.column("y"), quantity.column("value"), res,
        max_distance_m,
    )  # fmt: skip
    vals = s.values[np.isfinite(s.values)]
    h, w = s.values.shape
    return {
        "quantity": quantity.quantity,
        "unit": quantity.unit,
        "rows": h,
        "cols": w,
        "west": s.west,
        "north": s.north,
        "resolution_m": s.resolution,
        "values": _b64(s.values),
        "min": float(vals.min()) if len(vals) else None,
        "max": float(vals.max()) if len(vals) else None,
        "readings": s.readings,
    }
