"""The stored water readings as CSV and GeoJSON, written a page at a time (a day is millions of
readings: never all in memory, never a Python object each - the store formats the text).

CSV: one row per reading, columns `CSV_FIELDS`, empty for an unplaced reading's position.
GeoJSON: a FeatureCollection of Points ([lon, lat], WGS84), one per placed reading, with the
reading's fields as properties (an unplaced reading has no point: it is in the CSV only, and
counted in what `write_geojson` returns).
"""

from __future__ import annotations

from pathlib import Path

from usvd.water.store import FIELDS, WaterStore

CSV_FIELDS = list(FIELDS)

Span = tuple[float | None, float | None, str | None]  # since, until, quantity


def write_csv(store: WaterStore, span: Span, path: Path) -> int:
    """The readings in `span` as CSV; returns how many were written."""
    n = 0
    with path.open("w", encoding="utf-8", newline="") as f:
        f.write(",".join(CSV_FIELDS) + "\r\n")
        for lines in store.text_pages("csv", *span):
            f.write("\r\n".join(lines) + "\r\n")
            n += len(lines)
    return n


def write_geojson(store: WaterStore, span: Span, path: Path) -> tuple[int, int]:
    """The placed readings in `span` as a GeoJSON FeatureCollection, one feature a line;
    returns (features written, unplaced readings left out)."""
    n = 0
    with path.open("w", encoding="utf-8") as f:
        f.write('{"type": "FeatureCollection", "features": [\n')
        for features in store.text_pages("geojson", *span):
            f.write((",\n" if n else "") + ",\n".join(features))
            n += len(features)
        f.write("\n]}\n")
    return n, store.unplaced(*span)
