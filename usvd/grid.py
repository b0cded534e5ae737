"""The lake as an occupancy grid: FREE / OBSTACLE / UNKNOWN cells, chart files, sensor reveals.

Conventions, stated once and used everywhere:

- `cells[row, col]`, uint8, values `FREE=0`, `OBSTACLE=1`, `UNKNOWN=2`.
- Local metres (ENU, around the chart datum): `x` east `= origin_x + col * resolution`,
  `y` north `= origin_y + row * resolution`; a cell's coordinates are those of its centre.
  So row 0 is the southern edge of the chart.
- Chart *files* that are pictures (ASCII, PNG, Moving AI `.map`) are drawn north-up: their
  first line / top pixel row is the northern edge, so loading flips them. `.npy` files hold the
  `cells` array as is. `read_cells` gives a file's cells in file order (first line = row 0),
  which is what the Moving AI scenarios index.
- Planning treats UNKNOWN as passable (the paper's rule, section II-A) until the sensor reveals it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy import ndimage

FREE, OBSTACLE, UNKNOWN = 0, 1, 2

ASCII_CODES = {".": FREE, "#": OBSTACLE, "?": UNKNOWN}
ASCII_CHARS = {v: k for k, v in ASCII_CODES.items()}
# Moving AI: '.' and 'G' passable, everything else blocked.
MOVINGAI_PASSABLE = frozenset(".G")


class ChartError(ValueError):
    """A chart file that cannot be read: the message names the file, line and problem."""

    def __init__(self, path: str | Path, problem: str, line: int | None = None) -> None:
        where = f"{path}:{line}" if line is not None else str(path)
        super().__init__(f"{where}: {problem}")
        self.path, self.line, self.problem = str(path), line, problem


@dataclass
class OccupancyGrid:
    """A grid of FREE / OBSTACLE / UNKNOWN cells placed in local metres."""

    cells: np.ndarray
    resolution: float = 1.0
    origin: tuple[float, float] = (0.0, 0.0)
    _version: int = field(default=0, repr=False, compare=False)

    def __post_init__(self) -> None:
        cells = np.asarray(self.cells)
        if cells.ndim != 2 or cells.size == 0:
            raise ValueError(f"grid cells must be a non-empty 2-D array, got shape {cells.shape}")
        if cells.dtype != np.uint8:
            if not np.isin(cells, (FREE, OBSTACLE, UNKNOWN)).all():
                raise ValueError("grid cells must be FREE=0, OBSTACLE=1 or UNKNOWN=2")
            cells = cells.astype(np.uint8)
        elif cells.max() > UNKNOWN:
            raise ValueError("grid cells must be FREE=0, OBSTACLE=1 or UNKNOWN=2")
        if not (math.isfinite(self.resolution) and self.resolution > 0):
            raise ValueError(
                f"resolution must be a positive number of metres, got {self.resolution}"
            )
        self.cells = np.ascontiguousarray(cells)
        self.origin = (float(self.origin[0]), float(self.origin[1]))

    # --- shape and coordinates -------------------------------------------------------------
    @property
    def shape(self) -> tuple[int, int]:
        return self.cells.shape  # type: ignore[return-value]

    @property
    def version(self) -> int:
        """Incremented on every change made through this class (reveals, marks)."""
        return self._version

    def continue_version(self, version: int) -> None:
        """Count on from `version` (a map restored from disk keeps its numbering)."""
        self._version = max(self._version, int(version))

    def copy(self) -> OccupancyGrid:
        return OccupancyGrid(self.cells.copy(), self.resolution, self.origin)

    def in_bounds(self, row: float, col: float) -> bool:
        """True when the (possibly fractional) cell position lies on the grid."""
        h, w = self.shape
        return -0.5 <= row < h - 0.5 and -0.5 <= col < w - 0.5

    def cell_to_xy(self, row: float, col: float) -> tuple[float, float]:
        """Centre of cell (row, col) in local metres (x east, y north)."""
        return (self.origin[0] + col * self.resolution, self.origin[1] + row * self.resolution)

    def xy_to_cell(self, x: float, y: float) -> tuple[float, float]:
        """Fractional cell position of local point (x, y); round it for the cell index."""
        return ((y - self.origin[1]) / self.resolution, (x - self.origin[0]) / self.resolution)

    def cell_of(self, x: float, y: float) -> tuple[int, int]:
        """Index of the cell containing local point (x, y) (may be off the grid)."""
        r, c = self.xy_to_cell(x, y)
        return (int(math.floor(r + 0.5)), int(math.floor(c + 0.5)))

    # --- views used by planners ------------------------------------------------------------
    def blocked(self, unknown_passable: bool = True) -> np.ndarray:
        """Bool array, True where a planner may not go."""
        if unknown_passable:
            return self.cells == OBSTACLE
        return self.cells != FREE

    def inflated(self, safety_m: float) -> OccupancyGrid:
        """A copy with every cell closer than `safety_m` to an obstacle marked OBSTACLE.

        Clearance of a cell centre is measured to the nearest obstacle cell's edge (centre
        distance minus half a cell), as the paper draws a safety circle around each obstacle and
        rounds it up to whole cells (section II-A). With 10 m cells and 3 m, nothing grows.
        """
        if safety_m < 0 or not math.isfinite(safety_m):
            raise ValueError(f"safety distance must be >= 0 metres, got {safety_m}")
        obstacle = self.cells == OBSTACLE
        out = self.copy()
        if safety_m == 0 or not obstacle.any():
            return out
        dist = ndimage.distance_transform_edt(~obstacle, sampling=self.resolution)
        grow = (dist - self.resolution / 2 < safety_m) & ~obstacle
        out.cells[grow] = OBSTACLE
        return out

    # --- sensing ---------------------------------------------------------------------------
    def sector_mask(
        self,
        row: float,
        col: float,
        heading: float,
        radius_cells: float,
        fov: float = math.pi / 2,
    ) -> np.ndarray:
        """Bool mask of the cells a forward sensor sees from (row, col).

        `heading` is the direction of travel in grid terms, radians from the +col axis toward
        +row (so, in local metres, counter-clockwise from east). The sector is `fov` wide (the
        paper's 90 degrees, Fig. 6) and `radius_cells` deep; the cell the boat is in is always seen.
        """
        h, w = self.shape
        r0, r1 = (
            max(0, int(math.floor(row - radius_cells))),
            min(h, int(math.ceil(row + radius_cells)) + 1),
        )
        c0, c1 = (
            max(0, int(math.floor(col - radius_cells))),
            min(w, int(math.ceil(col + radius_cells)) + 1),
        )
        mask = np.zeros(self.shape, dtype=bool)
        if r0 >= r1 or c0 >= c1:
            return mask
        rr, cc = np.mgrid[r0:r1, c0:c1]
        dr, dc = rr - row, cc - col
        dist = np.hypot(dr, dc)
        bearing = np.arctan2(dr, dc) - heading
        off = np.abs((bearing + np.pi) % (2 * np.pi) - np.pi)
        # a cell is seen when any part of it is inside the sector: allow half a cell of slack
        slack = np.arctan2(0.5, np.maximum(dist, 0.5))
        seen = (dist <= radius_cells + 0.5) & (off <= fov / 2 + slack)
        seen |= dist <= 0.75  # the boat's own cell
        mask[r0:r1, c0:c1] = seen
        return mask

    def square_mask(self, row: int, col: int, half: int = 2) -> np.ndarray:
        """Bool mask of the (2*half+1)^2 cells around (row, col): the paper's 5x5 zone (Table 6)."""
        mask = np.zeros(self.shape, dtype=bool)
        h, w = self.shape
        mask[
            max(0, row - half) : min(h, row + half + 1), max(0, col - half) : min(w, col + half + 1)
        ] = True
        return mask

    def mark(self, rows: np.ndarray, cols: np.ndarray, value: int) -> int:
        """Set cells to `value` (e.g. obstacles from a range sensor); return how many changed."""
        if value not in (FREE, OBSTACLE, UNKNOWN):
            raise ValueError(f"cell value must be FREE, OBSTACLE or UNKNOWN, got {value}")
        rows, cols = np.asarray(rows, dtype=np.intp), np.asarray(cols, dtype=np.intp)
        h, w = self.shape
        ok = (rows >= 0) & (rows < h) & (cols >= 0) & (cols < w)
        rows, cols = rows[ok], cols[ok]
        changed = int(np.count_nonzero(self.cells[rows, cols] != value))
        if changed:
            self.cells[rows, cols] = value
            self._version += 1
        return changed

    # --- text form ---------------------------------------------------------------------------
    @classmethod
    def from_ascii(cls, text: str, resolution: float = 1.0, origin=(0.0, 0.0)) -> OccupancyGrid:
        """Grid from the ASCII form (`.` free, `#` obstacle, `?` unknown), drawn north-up."""
        return cls(np.flipud(parse_ascii(text, "<text>")), resolution, origin)

    def to_ascii(self) -> str:
        """The ASCII form, north-up (the inverse of `from_ascii`)."""
        return "\n".join("".join(ASCII_CHARS[int(v)] for v in row) for row in np.flipud(self.cells))


# --- chart files ----------------------------------------------------------------------------
def parse_ascii(text: str, path: str | Path = "<text>") -> np.ndarray:
    """Cells of the ASCII form in file order (first line = row 0). Blank lines are skipped."""
    rows: list[list[int]] = []
    width = None
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.rstrip("\r").strip()
        if not line:
            continue
        bad = next((ch for ch in line if ch not in ASCII_CODES), None)
        if bad is not None:
            raise ChartError(path, f"unexpected character {bad!r} (use '.', '#' or '?')", lineno)
        if width is None:
            width = len(line)
        elif len(line) != width:
            raise ChartError(path, f"row has {len(line)} cells, expected {width}", lineno)
        rows.append([ASCII_CODES[ch] for ch in line])
    if not rows:
        raise ChartError(path, "no grid rows")
    return np.array(rows, dtype=np.uint8)


def _parse_movingai(text: str, path: str | Path) -> np.ndarray:
    lines = text.splitlines()
    header: dict[str, str] = {}
    i = 0
    while i < len(lines):
        line = lines[i].strip()
        i += 1
        if line == "map":
            break
        parts = line.split()
        if len(parts) != 2:
            raise ChartError(path, f"bad header line {line!r}", i)
        header[parts[0]] = parts[1]
    else:
        raise ChartError(path, "no 'map' line after the header")
    try:
        height, width = int(header["height"]), int(header["width"])
    except (KeyError, ValueError):
        raise ChartError(path, "header needs integer 'height' and 'width'") from None
    body = [ln.rstrip("\r\n") for ln in lines[i : i + height]]
    if len(body) < height:
        raise ChartError(path, f"expected {height} map rows, found {len(body)}", i + len(body))
    cells = np.empty((height, width), dtype=np.uint8)
    for r, line in enumerate(body):
        line = line.rstrip("\r")
        if len(line) != width:
            raise ChartError(path, f"row has {len(line)} cells, expected {width}", i + r + 1)
        cells[r] = [FREE if ch in MOVINGAI_PASSABLE else OBSTACLE for ch in line]
    return cells


def _read_png(path: Path) -> np.ndarray:
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as img:
            grey = np.asarray(img.convert("L"), dtype=np.uint8)
    except (UnidentifiedImageError, OSError) as exc:
        raise ChartError(path, f"not a readable image ({exc})") from None
    # black obstacle / white free / grey unknown
    cells = np.full(grey.shape, UNKNOWN, dtype=np.uint8)
    cells[grey < 64] = OBSTACLE
    cells[grey > 191] = FREE
    return cells


def read_cells(path: str | Path) -> np.ndarray:
    """A chart file's cells in file order (first line / top pixel row = row 0).

    Formats by suffix: `.map` (Moving AI), `.npy`, `.png`, anything else the ASCII form.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if not path.is_file():
        raise ChartError(path, "no such file")
    if suffix == ".npy":
        try:
            cells = np.load(path, allow_pickle=False)
        except (ValueError, OSError) as exc:
            raise ChartError(path, f"not a numpy array file ({exc})") from None
        if cells.ndim != 2 or not np.isin(cells, (FREE, OBSTACLE, UNKNOWN)).all():
            raise ChartError(
                path, "array must be 2-D with values 0 (free), 1 (obstacle), 2 (unknown)"
            )
        return cells.astype(np.uint8)
    if suffix == ".png":
        return _read_png(path)
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise ChartError(path, f"not a text file ({exc.reason})") from None
    if suffix == ".map":
        return _parse_movingai(text, path)
    return parse_ascii(text, path)


def load_grid(
    path: str | Path, resolution: float = 1.0, origin: tuple[float, float] = (0.0, 0.0)
) -> OccupancyGrid:
    """Load a chart file as a grid; picture formats are north-up (see the module docstring)."""
    cells = read_cells(path)
    if Path(path).suffix.lower() != ".npy":
        cells = np.flipud(cells)
    return OccupancyGrid(cells, resolution, origin)


def save_grid(grid: OccupancyGrid, path: str | Path) -> None:
    """Write a grid in the format named by the suffix (`.npy`, `.png`, else ASCII)."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".npy":
        np.save(path, grid.cells)
    elif suffix == ".png":
        from PIL import Image

        grey = np.choose(np.flipud(grid.cells), [255, 0, 128]).astype(np.uint8)
        Image.fromarray(grey, mode="L").save(path)
    else:
        path.write_text(grid.to_ascii() + "\n", encoding="utf-8")
