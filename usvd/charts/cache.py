"""Rasterised GIS charts kept on disk, keyed by the file's hash, the resolution and the datum.

A 5 km lake at 2 m is millions of cells; rasterising it takes seconds, reading it back a
fraction of one. The key covers everything the cells depend on (and this format's version),
so an edited file, another resolution or another datum never reads a stale grid. A cache file
that cannot be read is ignored and written again.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import tempfile
import zipfile
from pathlib import Path

import numpy as np

from usvd.charts.chart import Chart
from usvd.grid import OccupancyGrid

VERSION = 1


def cache_key(digest: str, resolution: float, datum: tuple[float, float] | None) -> str:
    """The cache key of a file (its SHA-256) at a resolution and datum (None: its centre)."""
    text = json.dumps([VERSION, digest, float(resolution), None if datum is None else list(datum)])
    return hashlib.sha256(text.encode()).hexdigest()[:32]


def _path(cache_dir: Path, key: str) -> Path:
    return Path(cache_dir) / f"chart-{key}.npz"


def load(cache_dir: Path, key: str) -> Chart | None:
    """The cached chart under `key`, or None (absent or unreadable)."""
    path = _path(cache_dir, key)
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            grid = OccupancyGrid(z["cells"], meta["resolution"], tuple(meta["origin"]))
            return Chart(
                grid, tuple(meta["datum"]), z["nogo"], tuple(meta["zones"]), meta["summary"]
            )
    except (OSError, ValueError, KeyError, zipfile.BadZipFile, json.JSONDecodeError):
        return None


def save(cache_dir: Path, key: str, chart: Chart) -> None:
    """Write `chart` under `key` (atomically: a reader never sees half a file)."""
    cache_dir = Path(cache_dir)
    cache_dir.mkdir(parents=True, exist_ok=True)
    meta = {
        "resolution": chart.grid.resolution,
        "origin": list(chart.grid.origin),
        "datum": list(chart.datum),
        "zones": list(chart.zones),
        "summary": chart.summary,
    }
    fd, tmp = tempfile.mkstemp(dir=cache_dir, suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            np.savez_compressed(f, cells=chart.grid.cells, nogo=chart.nogo, meta=json.dumps(meta))
        os.replace(tmp, _path(cache_dir, key))
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
