"""`usvd bench water`: the water store's size per hour and per day, and its insert rate.

A boat with four quantities at 10 Hz (issue 15's sizing: one day must fit in 200 MB) runs a
lawn-mower track; its readings are appended to a fresh `WaterStore` the way the daemon does,
one batch per second of readings. The size is measured on a store of `--hours` of readings
(written in batches of an hour: the same rows and pages, without a day of fsyncs), after a
checkpoint, the file's bytes; the insert rate with `--seconds` batches of one second each,
each committed with the store's `synchronous=FULL`. Also reported: the read of one sample's
statistics (two minutes of pump time) from the full store, and the time `usvd data export`
takes on that store (run as the command, in a subprocess): CSV and GeoJSON of every reading,
and a GeoTIFF of one quantity at 2 m over the open-water chart the state directory records.
"""

from __future__ import annotations

import argparse
import math
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from usvd.config import ChartConfig, Config
from usvd.daemon import load_chart
from usvd.geo import LocalFrame
from usvd.mapstore import MapMemory, chart_identity
from usvd.obstacles import ScanMapper
from usvd.water.placed import PlacedReading
from usvd.water.store import WATER_DB_NAME, WaterStore

RATE_HZ = 10
DATUM = (47.0, 8.0)
QUANTITIES = (
    ("depth", "m", "echosounder"),
    ("temperature", "degC", "sonde"),
    ("ph", "pH", "sonde"),
    ("dissolved_oxygen", "mg/L", "sonde"),
)


def synthetic_day(seconds: int, start: float = 0.0, seed: int = 5) -> Iterator[list[PlacedReading]]:
    """One batch per second: RATE_HZ readings of each quantity along a 1.5 m/s lawn-mower
    track over a 600 m x 400 m lake, with a slowly varying covariance and noisy values."""
    rng = np.random.default_rng(seed)
    frame = LocalFrame(*DATUM)
    for s in range(int(seconds)):
        t = start + s + np.arange(RATE_HZ) / RATE_HZ
        d = 1.5 * t
        lane, along = np.divmod(d, 600.0)
        x = np.where(lane % 2 == 0, along, 600.0 - along)
        y = (lane * 10.0) % 400.0
        lat, lon = frame.to_geodetic(x, y)
        sd = 0.3 + 0.2 * np.sin(t / 300.0) ** 2
        batch = []
        for q, unit, inst in QUANTITIES:
            vals = 5.0 + 3.0 * np.sin(x / 50.0) + rng.normal(0, 0.05, RATE_HZ)
            for i in range(RATE_HZ):
                batch.append(
                    PlacedReading(
                        float(t[i]),
                        q,
                        float(vals[i]),
                        unit,
                        inst,
                        float(x[i]),
                        float(y[i]),
                        float(lat[i]),
                        float(lon[i]),
                        float(sd[i] ** 2),
                        0.01 * float(sd[i]),
                        float(sd[i] ** 2) * 1.1,
                    )
                )
        yield batch


def _size(path: Path) -> int:
    return sum(p.stat().st_size for p in path.parent.glob(path.name + "*"))


def measure(hours: float, seconds: int, directory: Path) -> dict:
    """Size of `hours` of readings; rate of `seconds` one-second batches; a sample's stats."""
    db = directory / "size" / WATER_DB_NAME
    db.parent.mkdir()
    n = 0
    t0 = time.perf_counter()
    with WaterStore(db) as store:
        remaining = int(hours * 3600)
        hour = []
        for batch in synthetic_day(remaining):
            hour += batch
            if len(hour) >= 3600 * RATE_HZ * len(QUANTITIES):
                store.append(hour)
                n += len(hour)
                hour = []
        store.append(hour)
        n += len(hour)
        build_s = time.perf_counter() - t0
        store._db.execute("PRAGMA wal_checkpoint(TRUNCATE)")
        t1 = time.perf_counter()
        stats = store.stats(hours * 1800, hours * 1800 + 120)
        stats_ms = (time.perf_counter() - t1) * 1e3
    size = _size(db)
    rate_db = directory / "rate" / WATER_DB_NAME
    rate_db.parent.mkdir()
    commits = []
    with WaterStore(rate_db) as store:
        for batch in synthetic_day(seconds):
            t = time.perf_counter()
            store.append(batch)
            commits.append(time.perf_counter() - t)
    per_batch = len(QUANTITIES) * RATE_HZ
    c = np.array(commits) * 1e3
    return {
        "readings": n,
        "bytes": size,
        "bytes_per_reading": size / n,
        "mb_per_hour": size / hours / 3600 * 3600 / 1e6,
        "mb_per_day": size / hours * 24 / 1e6,
        "bulk_insert_per_s": n / build_s,
        "batch_ms_p50": float(np.percentile(c, 50)),
        "batch_ms_p99": float(np.percentile(c, 99)),
        "insert_per_s_1s_batches": per_batch * len(c) / (c.sum() / 1e3),
        "stats_ms": stats_ms,
        "stats_n": sum(v["n"] for v in stats.values()),
    }


def keep_chart(state_dir: Path) -> None:
    """Record an open-water chart around the track in `state_dir`, as the daemon does."""
    cfg = Config(
        state_dir=str(state_dir),
        chart=ChartConfig(
            datum_lat=DATUM[0], datum_lon=DATUM[1], resolution_m=2.0, open_water_size_m=1400.0
        ),
    )
    grid = load_chart(cfg).grid
    memory = MapMemory.open(
        state_dir, grid.copy(), ScanMapper(grid), chart_identity(grid, DATUM), "",
        chart_config=cfg.chart.portable(),
    )  # fmt: skip
    memory.restore()
    memory._db.close()


def time_export(state_dir: Path, *args: str) -> tuple[float, str]:
    """Seconds `usvd data export --state-dir STATE_DIR ARGS` took, and what it printed."""
    cmd = [sys.executable, "-m", "usvd.cli", "data", "export", "--state-dir", str(state_dir)]
    t = time.perf_counter()
    p = subprocess.run([*cmd, *args], capture_output=True, text=True, check=False)
    elapsed = time.perf_counter() - t
    if p.returncode:
        raise RuntimeError(f"usvd data export failed: {p.stderr.strip()}")
    return elapsed, p.stdout.strip()


def exports(state_dir: Path) -> list[tuple[str, float, str, int]]:
    """(what, seconds, the command's output, bytes written) of each export of the store."""
    keep_chart(state_dir)
    out = state_dir / "out"
    out.mkdir()
    rows = []
    for what, args, files in (
        ("csv", ["--csv", str(out / "w.csv")], ["w.csv"]),
        ("geojson", ["--geojson", str(out / "w.geojson")], ["w.geojson"]),
        ("geotiff", ["--geotiff", str(out / "t.tif"), "--quantity", "temperature",
                     "--resolution", "2"], ["t.tif"]),
    ):  # fmt: skip
        secs, printed = time_export(state_dir, *args)
        size = sum((out / f).stat().st_size for f in files)
        rows.append((what, secs, printed, size))
        for f in files:
            (out / f).unlink()
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="usvd bench water", description=__doc__.splitlines()[0])
    parser.add_argument("--hours", type=float, default=24.0, help="hours of readings to size")
    parser.add_argument("--seconds", type=int, default=300, help="one-second batches to time")
    parser.add_argument("--dir", type=Path, help="where to write the stores (default: a temp dir)")
    parser.add_argument("--no-export", action="store_true", help="skip timing usvd data export")
    args = parser.parse_args(argv)
    if not (args.hours > 0 and math.isfinite(args.hours)) or args.seconds < 1:
        parser.error("--hours must be > 0 and --seconds >= 1")
    with tempfile.TemporaryDirectory(dir=args.dir) as d:
        r = measure(args.hours, args.seconds, Path(d))
        timed = [] if args.no_export else exports(Path(d) / "size")
    print(
        f"water store: {len(QUANTITIES)} quantities at {RATE_HZ} Hz, {args.hours:g} h = "
        f"{r['readings']:,} readings"
    )
    print(f"  size          {r['bytes']:,} bytes = {r['bytes_per_reading']:.1f} B/reading")
    print(f"  per hour      {r['mb_per_hour']:.1f} MB")
    print(f"  per day       {r['mb_per_day']:.1f} MB (limit 200 MB)")
    print(f"  bulk insert   {r['bulk_insert_per_s']:,.0f} readings/s (hour batches)")
    print(
        f"  1 s batches   {args.seconds} x {len(QUANTITIES) * RATE_HZ} readings, commit "
        f"p50 {r['batch_ms_p50']:.1f} ms, p99 {r['batch_ms_p99']:.1f} ms "
        f"(synchronous=FULL), {r['insert_per_s_1s_batches']:,.0f} readings/s"
    )
    print(f"  sample stats  2 min of pump time ({r['stats_n']} readings) in {r['stats_ms']:.1f} ms")
    for what, secs, printed, size in timed:
        print(f"  export {what:<8} {secs:6.1f} s, {size / 1e6:,.1f} MB: {printed}")
    return 0
