"""`usvd samples list|export`: the sample records of the state directory, as a table, GeoJSON
or CSV.

Reads the store without recovery, so it is safe while the daemon runs (a task it is working on
stays active). Every record is exported, failed and interrupted ones too, with its status, unless
`--ok-only`, in the order the samples were begun. Each UTC time says where it came from
(`*_utc_source`: gps, system, system_unsynced - a clock not to be believed - or unknown, for
records from before usvd kept it); `duration_s` is the mission clock's (`usvd.timebase`).
The water over each sample's pump time (the record's `water`: {quantity: {mean, min, max, n,
unit}}, from `usvd.water.store.WaterStore.stats`) is in columns `<quantity>_mean`, `_min`,
`_max`, `_n` and `_unit`, one set for each quantity any record has (empty where a record has
none), and as the same properties and the whole `water` object in the GeoJSON.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from usvd.config import ConfigError, load_config
from usvd.mission.store import DB_NAME, MissionStore, SampleRecord
from usvd.water.placed import PLACE_FIELDS

WATER_STATS = ("mean", "min", "max", "n", "unit")

CSV_FIELDS = [
    "sample_id",
    "task_id",
    "status",
    *PLACE_FIELDS,
    "depth_m",
    "started_utc",
    "started_utc_source",
    "ended_utc",
    "ended_utc_source",
    "started_mission_s",
    "duration_s",
    "pump_result",
    "confirmed_by",
    "rack",
    "bottle",
]


def _iso(t: float | None) -> str | None:
    if t is None:
        return None
    return datetime.fromtimestamp(t, tz=timezone.utc).isoformat(timespec="milliseconds")


def water_of(r: SampleRecord) -> dict[str, dict]:
    """The record's per-quantity statistics over its pump time ({} for records without)."""
    water = getattr(r, "water", None)
    return water if isinstance(water, dict) else {}


def water_columns(records: list[SampleRecord]) -> list[str]:
    """`<quantity>_<stat>` for every quantity of any record, in the order first seen."""
    quantities = dict.fromkeys(q for r in records for q in water_of(r))
    return [f"{q}_{stat}" for q in quantities for stat in WATER_STATS]


def record_row(r: SampleRecord) -> dict[str, Any]:
    """One record as flat fields (the CSV columns; also the GeoJSON properties)."""
    cov = r.cov if len(r.cov) >= 2 and len(r.cov[0]) >= 2 else [[None, None], [None, None]]
    water = {
        f"{q}_{stat}": stats.get(stat)
        for q, stats in water_of(r).items()
        if isinstance(stats, dict)
        for stat in WATER_STATS
    }
    return {
        "sample_id": r.sample_id,
        "task_id": r.task_id,
        "status": r.status,
        "lat": r.lat,
        "lon": r.lon,
        "x": r.x,
        "y": r.y,
        "cov_xx": cov[0][0],
        "cov_xy": cov[0][1],
        "cov_yy": cov[1][1],
        "depth_m": r.depth_m,
        "started_utc": _iso(r.started),
        "started_utc_source": r.started_source,
        "ended_utc": _iso(r.ended),
        "ended_utc_source": None if r.ended is None else r.ended_source,
        "started_mission_s": r.started_mission,
        "duration_s": None if r.duration_s is None else round(r.duration_s, 3),
        "pump_result": r.pump_result,
        "confirmed_by": r.confirmed_by,
        "rack": r.rack,
        "bottle": r.bottle,
        **water,
    }


def to_geojson(records: list[SampleRecord]) -> dict[str, Any]:
    """A FeatureCollection of Points ([lon, lat], WGS84) with each record's fields."""
    features = []
    for r in records:
        props = record_row(r)
        props["cov"] = r.cov
        if water_of(r):
            props["water"] = water_of(r)
        features.append(
            {
                "type": "Feature",
                "id": r.sample_id,
                "geometry": {"type": "Point", "coordinates": [r.lon, r.lat]},
                "properties": props,
            }
        )
    return {"type": "FeatureCollection", "features": features}


def write_csv(records: list[SampleRecord], path: Path) -> None:
    """The records as CSV (columns `CSV_FIELDS` and `water_columns`; empty for a missing
    value)."""
    with path.open("w", newline="", encoding="utf-8") as f:
        w = csv.DictWriter(f, fieldnames=CSV_FIELDS + water_columns(records), restval="")
        w.writeheader()
        for r in records:
            w.writerow({k: ("" if v is None else v) for k, v in record_row(r).items()})


def _state_dir(args: argparse.Namespace) -> Path:
    if args.state_dir:
        return Path(args.state_dir)
    return load_config(args.config).state_path()


def main(argv: list[str]) -> int:
    """`usvd samples list|export [--state-dir DIR | --config FILE] ...`."""
    parser = argparse.ArgumentParser(prog="usvd samples", description=__doc__.splitlines()[0])
    parser.add_argument("--state-dir", help="state directory (default: from the config)")
    parser.add_argument("--config", help="config file whose state_dir to use")
    parser.add_argument("--ok-only", action="store_true", help="only samples whose pump ran")
    sub = parser.add_subparsers(dest="action", required=True)
    sub.add_parser("list", help="print the sample records")
    exp = sub.add_parser("export", help="write GeoJSON and/or CSV")
    exp.add_argument("--geojson", type=Path, help="GeoJSON output file")
    exp.add_argument("--csv", type=Path, help="CSV output file")
    args = parser.parse_args(argv)
    if args.action == "export" and not (args.geojson or args.csv):
        parser.error("export needs --geojson FILE and/or --csv FILE")
    try:
        state_dir = _state_dir(args)
    except ConfigError as e:
        print(e, file=sys.stderr)
        return 1
    if not (state_dir / DB_NAME).is_file():
        print(f"usvd samples: no sample store in {state_dir}", file=sys.stderr)
        return 1
    with MissionStore(state_dir / DB_NAME) as store:
        records = store.samples()
    if args.ok_only:
        records = [r for r in records if r.status == "ok"]
    if args.action == "list":
        for r in records:
            row = record_row(r)
            print(
                f"{row['started_utc']} ({r.started_source})  {r.task_id:<16} {r.status:<11} "
                f"{r.lat:.7f} {r.lon:.7f}  {row['duration_s'] or '-':>7} s  {r.pump_result}"
            )
        print(f"{len(records)} sample record(s)")
        return 0
    try:
        if args.geojson:
            args.geojson.write_text(json.dumps(to_geojson(records), indent=1) + "\n")
        if args.csv:
            write_csv(records, args.csv)
    except OSError as e:
        print(f"usvd samples: cannot write {e.filename}: {e.strerror}", file=sys.stderr)
        return 1
    written = ", ".join(str(p) for p in (args.geojson, args.csv) if p)
    print(f"{len(records)} sample record(s) -> {written}")
    return 0
