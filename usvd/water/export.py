"""The stored water readings as CSV and GeoJSON, written page by page (a day is millions of
readings: never all in memory).

CSV: one row per reading, columns `CSV_FIELDS`, empty for an unplaced reading's position.
GeoJSON: a FeatureCollection of Points ([lon, lat], WGS84), one per placed reading, with the
reading's fields as properties (an unplaced reading has no point: it is in the CSV only, and
counted in what `write_geojson` returns).
"""

from __future__ import annotations

import csv
import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from usvd.water.placed import PLACE_FIELDS
from usvd.water.store import PAGE_MAX, StoredReading, WaterStore

CSV_FIELDS = [
    "time_mission_s",
    "quantity",
    "value",
    "unit",
    "instrument",
    *PLACE_FIELDS,
]


def each_reading(
    store: WaterStore,
    since: float | None = None,
    until: float | None = None,
    quantity: str | None = None,
) -> Iterator[StoredReading]:
    """Every stored reading in the range, in time order, a page at a time."""
    cursor = None
    while True:
        page, cursor = store.readings(since, until, quantity, limit=PAGE_MAX, after=cursor)
        yield from page
        if cursor is None:
            return


def reading_row(r: StoredReading) -> dict[str, Any]:
    """One reading as flat fields (the CSV columns; also the GeoJSON properties)."""
    row: dict[str, Any] = {"time_mission_s": r.time}
    row.update((f, getattr(r, f)) for f in CSV_FIELDS[1:])
    return row


def write_csv(readings: Iterator[StoredReading], path: Path) -> int:
    """The readings as CSV; returns how many were written."""
    n = 0
    with path.open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(CSV_FIELDS)
        for r in readings:
            w.writerow(["" if v is None else v for v in reading_row(r).values()])
            n += 1
    return n


def write_geojson(readings: Iterator[StoredReading], path: Path) -> tuple[int, int]:
    """The placed readings as a GeoJSON FeatureCollection, one feature a line; returns
    (features written, unplaced readings left out)."""
    n = unplaced = 0
    with path.open("w", encoding="utf-8") as f:
        f.write('{"type": "FeatureCollection", "features": [\n')
        for r in readings:
            if r.lat is None or r.lon is None:
                unplaced += 1
                continue
            feature = {
                "type": "Feature",
                "id": r.id,
                "geometry": {"type": "Point", "coordinates": [r.lon, r.lat]},
                "properties": reading_row(r),
            }
            f.write((",\n" if n else "") + json.dumps(feature, separators=(",", ":")))
            n += 1
        f.write("\n]}\n")
    return n, unplaced
