"""`usvd demo`: a whole sampling campaign on one machine, over the real protocols.

Starts the simulated boat and ArduPilot-like autopilot (`usvd sim`, MAVLink over TCP) on a GIS
lake (`examples/lake.geojson`: three islands, a no-go zone) with reefs that the chart does not
show, starts the daemon (`usvd run`, the GeoJSON as its chart) as a separate process, and acts
as the shore: it loads a QGroundControl campaign (`examples/lake.plan`, eight stations) over
Zenoh, prints the order the boat planned over water against the file's order, follows status,
path and events, and ends when every station is sampled and the boat is home and disarmed. It
runs in the simulator's seeded current and breeze, records the boat's true track
(`sim.clearance.TruthTrack`) and prints its minimum clearance to land and reefs. Then it writes
a PNG (chart, reefs the boat found, the path it travelled, the samples) and a JSON summary.
Everything runs with a simulator speed-up; subprocesses are stopped on exit and on Ctrl-C.

`Stack` (the processes) and `Shore` (the Zenoh client) are reused by the end-to-end tests and
`usvd bench daemon`.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import math
import os
import re
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from itertools import combinations
from pathlib import Path
from typing import Any

import numpy as np
import zenoh
from scipy import ndimage
from shapely.geometry import Point
from shapely.geometry.base import BaseGeometry

from sim.clearance import TruthTrack, clearance, split_off_station
from sim.sonde import free_udp_url, sonde_instrument
from sim.world import World
from usvd.bus import rpc_call
from usvd.campaign.files import CampaignFileError, read_campaign
from usvd.charts import Chart, load_chart
from usvd.config import ZenohConfig, load_config, to_toml
from usvd.geo import LocalFrame
from usvd.grid import FREE, OBSTACLE, UNKNOWN, ChartError, OccupancyGrid
from usvd.messages import MapSnapshot, keys
from usvd.shore import campaign_payload, open_session
from usvd.water.store import WATER_DB_NAME, WaterStore

HOME = (-35.363261, 149.165230)  # ArduPilot SITL's CMAC home; the chart datum
EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
DEMO_CHART = EXAMPLES / "lake.geojson"  # a lake as QGIS writes it: three islands, a no-go beach
DEMO_CAMPAIGN = EXAMPLES / "lake.plan"  # eight stations as QGroundControl writes them
DEMO_RESOLUTION_M, DEMO_SAFETY_M = 2.0, 3.0
REEF_RADIUS_M = 6.0  # the reefs the demo hides from the chart
PYTHON = sys.executable


def free_port() -> int:
    """A TCP port free on loopback right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def launch_cell(world: World) -> tuple[int, int]:
    """The charted-water cell farthest from any obstacle in the start's water.

    The boat waits there, disarmed, for the autopilot's EKF (about 40 s) while the seeded breeze
    makes it drift; from the lake's own start cell, a few metres off the shore, it could go
    aground before the daemon may arm it.
    """
    free = world.truth.cells == FREE
    labels, _ = ndimage.label(free)
    region = (labels == labels[world.start]) & (world.chart.cells == FREE)
    clearance = np.where(region, ndimage.distance_transform_edt(free), 0.0)
    r, c = np.unravel_index(int(np.argmax(clearance)), clearance.shape)
    return int(r), int(c)


def pick_points(world: World, n: int, clearance_m: float, seed: int = 0) -> list[tuple[int, int]]:
    """`n` sampling cells spread over charted open water reachable from the start.

    Cells are FREE on the chart and in the truth, `clearance_m` from any truth obstacle, in the
    start's connected water; chosen by farthest-point sampling from the start, so the boat
    crosses the lake (and meets what the chart does not show).
    """
    truth = world.truth
    clear = truth.inflated(clearance_m).cells == FREE
    clear &= world.chart.cells == FREE
    labels, _ = ndimage.label(truth.inflated(world.safety_m).cells == FREE)
    region = clear & (labels == labels[world.start])
    cells = np.argwhere(region)
    if len(cells) < n:
        raise ValueError(f"only {len(cells)} candidate sampling cells in {world.name}")
    rng = np.random.default_rng(seed)
    cells = cells[rng.permutation(len(cells))[: min(len(cells), 4000)]]
    chosen = [np.array(world.start)]
    d = np.full(len(cells), np.inf)
    for _ in range(n):
        d = np.minimum(d, np.hypot(*(cells - chosen[-1]).T))
        chosen.append(cells[int(np.argmax(d))])
    return [(int(r), int(c)) for r, c in chosen[1:]]


class Stack:
    """The simulator and the daemon as subprocesses, with their files in `workdir`."""

    def __init__(
        self,
        workdir: str | Path,
        world: World,
        *,
        speedup: float = 10.0,
        seed: int = 1,
        vessel_id: str = "demo",
        mission: dict[str, Any] | None = None,
        extra: dict[str, Any] | None = None,
        sim_args: list[str] | None = None,
        datum: tuple[float, float] = HOME,
        truth_file: Path | None = None,
        chart_file: Path | None = None,
    ) -> None:
        """`truth_file` / `chart_file`: files the simulator / the daemon read themselves (a GIS
        lake, placed at `datum`); by default the world's cells, written here."""
        self.workdir = Path(workdir)
        self.workdir.mkdir(parents=True, exist_ok=True)
        self.world, self.speedup, self.seed, self.vessel_id = world, speedup, seed, vessel_id
        self.datum = datum
        self.frame = LocalFrame(*datum)
        self.truth_file = truth_file or self.workdir / "truth.npy"
        self.chart_file = chart_file or self.workdir / "chart.npy"
        if truth_file is None:
            np.save(self.truth_file, world.truth.cells)
        if chart_file is None:
            np.save(self.chart_file, world.chart.cells)
        self.zenoh_port = free_port()
        self.sim_port: int | None = None
        self.truth_port: int | None = None  # a spare simulator port for `sim.clearance`
        self.sim: subprocess.Popen | None = None
        self.daemon: subprocess.Popen | None = None
        self.dashboard: subprocess.Popen | None = None
        self.mission = {
            "capture_radius_m": 2.0,
            "hold_still_s": 5.0,
            "pump_s": 5.0,
            "cruise_speed_m_s": 2.0,
            **(mission or {}),
        }
        self.extra = extra or {}
        self.sim_args = list(sim_args or [])
        self.notify_socket: str | None = None
        self._logs: list = []

    # --- processes --------------------------------------------------------------------------
    def _log(self, name: str):
        f = open(self.workdir / f"{name}.log", "ab")  # noqa: SIM115 - closed in close()
        self._logs.append(f)
        return f

    def start_sim(self, port: int = 0, timeout_s: float = 60.0) -> int:
        """Start `usvd sim` on the world; return its MAVLink TCP port (said within
        `timeout_s`)."""
        r, c = self.world.start
        cmd = [
            PYTHON, "-m", "usvd.cli", "sim",
            "--truth", str(self.truth_file),
            "--resolution", str(self.world.resolution),
            "--start", f"{r},{c}",
            f"--home={self.datum[0]},{self.datum[1]}",  # '=': a negative latitude is no option
            "--listen", f"tcp:127.0.0.1:{port}",
            "--listen", "tcp:127.0.0.1:0",  # the truth track's (sim.clearance.TruthTrack)
            "--speedup", str(self.speedup),
            "--seed", str(self.seed),
            *self.sim_args,
        ]  # fmt: skip
        self.sim = subprocess.Popen(
            cmd, stdout=subprocess.PIPE, stderr=self._log("sim"), cwd=self.workdir
        )
        self.sim_port, self.truth_port = _wait_listening(self.sim, 2, timeout_s=timeout_s)
        return self.sim_port

    def config_file(self, mavlink_port: int | None = None) -> Path:
        port = mavlink_port or self.sim_port
        overrides = {
            "vessel_id": self.vessel_id,
            "state_dir": str(self.workdir / "state"),
            "mavlink.url": f"tcp:127.0.0.1:{port}",
            "zenoh.mode": "peer",
            "zenoh.listen": [f"tcp/127.0.0.1:{self.zenoh_port}"],
            "zenoh.multicast_scouting": False,
            "chart.file": str(self.chart_file),
            "chart.datum_lat": self.datum[0],
            "chart.datum_lon": self.datum[1],
            "chart.resolution_m": self.world.resolution,
            "chart.safety_distance_m": self.world.safety_m,
            "sensor.range_m": 30.0,  # the simulator's forward sensor
            **{f"mission.{k}": v for k, v in self.mission.items()},
            **self.extra,
        }
        path = self.workdir / "usvd.toml"
        path.write_text(to_toml(load_config(None, overrides)))
        return path

    def start_daemon(self, mavlink_port: int | None = None, env: dict | None = None) -> None:
        """Start `usvd run` against the simulator (or another MAVLink port, e.g. a proxy)."""
        cfg = self.config_file(mavlink_port)
        self.daemon = subprocess.Popen(
            [PYTHON, "-m", "usvd.cli", "run", "--config", str(cfg)],
            stdout=self._log("daemon"),
            stderr=subprocess.STDOUT,
            cwd=self.workdir,
            env={**os.environ, **(env or {})},
        )

    def wait_listening(self, timeout_s: float = 60.0) -> bool:
        """Until the daemon's Zenoh listener takes connections; False if the daemon exited or
        `timeout_s` passed. A shore session opened before that connects only at Zenoh's next
        connect retry (1 s, then 2 s, then every 4 s): up to 4 s of nothing heard."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end and self.daemon is not None and self.daemon.poll() is None:
            try:
                socket.create_connection(("127.0.0.1", self.zenoh_port), timeout=1.0).close()
                return True
            except OSError:
                time.sleep(0.05)
        return False

    def start_dashboard(self, http: str = "127.0.0.1:0") -> str:
        """Start (or restart) `usvd shore serve` on the daemon's Zenoh endpoint; the page's
        URL."""
        if self.dashboard is not None:
            self.stop(self.dashboard)
            self.dashboard.stdout.close()
        endpoint = f"tcp/127.0.0.1:{self.zenoh_port}"
        self.dashboard, url = start_dashboard(endpoint, http, self._log("dashboard"))
        return url

    def stop(self, proc: subprocess.Popen | None, sig: int = signal.SIGTERM) -> int | None:
        """Signal a process and wait for it (kill after 10 s); its exit code."""
        if proc is None or proc.poll() is not None:
            return None if proc is None else proc.returncode
        proc.send_signal(sig)
        try:
            return proc.wait(10.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            return proc.wait(5.0)

    def close(self) -> None:
        self.stop(self.dashboard)
        self.stop(self.daemon)
        self.stop(self.sim)
        for proc in (self.sim, self.dashboard):
            if proc is not None and proc.stdout is not None:
                proc.stdout.close()
        for f in self._logs:
            f.close()
        self._logs.clear()

    def __enter__(self) -> Stack:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- geometry -------------------------------------------------------------------------------
    def frame_datum(self) -> tuple[float, float]:
        """The chart datum (lat, lon) shared by the simulator and the daemon."""
        return self.datum

    def cell_latlon(self, cell: tuple[int, int]) -> tuple[float, float]:
        x, y = self.world.truth.cell_to_xy(*cell)
        return self.frame.to_geodetic(x, y)


def _wait_lines(
    proc: subprocess.Popen, pattern: bytes, count: int, timeout_s: float, what: str
) -> list[bytes]:
    """Read `proc`'s stdout (to its end, in a thread, so the pipe never fills) until `count`
    lines match `pattern`; each match's first group."""
    found: list[bytes] = []

    def read() -> None:
        for raw in proc.stdout:  # type: ignore[union-attr]
            m = re.search(pattern, raw)
            if m:
                found.append(m.group(1))

    threading.Thread(target=read, daemon=True).start()
    end = time.monotonic() + timeout_s
    while time.monotonic() < end and len(found) < count:
        if proc.poll() is not None:
            raise RuntimeError(f"{what} exited with {proc.returncode} before it was ready")
        time.sleep(0.05)
    if len(found) < count:
        raise RuntimeError(f"{what} did not say where it listens")
    return found[:count]


def _wait_line(proc: subprocess.Popen, pattern: bytes, timeout_s: float, what: str) -> bytes:
    """The first group of the first line of `proc`'s stdout that matches `pattern`."""
    return _wait_lines(proc, pattern, 1, timeout_s, what)[0]


def _wait_listening(proc: subprocess.Popen, n: int, timeout_s: float) -> list[int]:
    """The ports of the simulator's first `n` lines `listening on tcp:HOST:PORT`."""
    pattern = rb"listening on tcp:[\d.]+:(\d+)"
    return [int(p) for p in _wait_lines(proc, pattern, n, timeout_s, "simulator")]


def start_dashboard(connect: str, http: str, stderr: Any = None) -> tuple[subprocess.Popen, str]:
    """`usvd shore serve` connected to the Zenoh endpoint `connect`, serving on `http`
    (HOST:PORT, port 0 = any); the process and the page's URL."""
    cmd = [
        PYTHON, "-m", "usvd.cli", "shore", "serve", "--connect", connect,
        "--no-multicast-scouting", "--http", http,
    ]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=stderr)
    try:
        url = _wait_line(proc, rb"dashboard on (http://\S+)", 60.0, "usvd shore serve")
    except RuntimeError:
        proc.kill()
        proc.wait()
        raise
    return proc, url.decode()


class Shore:
    """A shore client: Zenoh session to the daemon, everything it publishes kept in lists."""

    def __init__(self, vessel_id: str, endpoint: str, **zenoh_keys: Any) -> None:
        """Connect to `endpoint`; `zenoh_keys` are more `[zenoh]` keys (mode, TLS files, ...)."""
        self.vessel_id = vessel_id
        self.keys = keys(vessel_id)
        self.session = open_session(ZenohConfig(connect=[endpoint], **zenoh_keys))
        self.lock = threading.Lock()
        self.events: list[dict] = []
        self.status: list[dict] = []
        self.paths: list[dict] = []
        self.poses: list[dict] = []
        self.deltas: list[dict] = []
        self.water: list[dict] = []  # usv/<v>/water: the latest water values, 1 Hz
        self.arrivals: dict[str, list[float]] = {"status": [], "pose": []}
        self._subs = [
            self.session.declare_subscriber(self.keys.events, self._keep(self.events)),
            self.session.declare_subscriber(self.keys.status, self._keep(self.status, "status")),
            self.session.declare_subscriber(self.keys.path, self._keep(self.paths)),
            self.session.declare_subscriber(self.keys.pose, self._keep(self.poses, "pose")),
            self.session.declare_subscriber(self.keys.map_delta, self._keep(self.deltas)),
            self.session.declare_subscriber(self.keys.water, self._keep(self.water)),
        ]

    def _keep(self, into: list, stamp: str | None = None) -> Callable:
        def cb(sample: zenoh.Sample) -> None:
            now = time.time()
            data = json.loads(sample.payload.to_bytes())
            with self.lock:
                into.append(data)
                if stamp:
                    self.arrivals[stamp].append(now)

        return cb

    def rpc(self, verb: str, payload: dict | None = None, timeout_s: float = 30.0) -> dict:
        """The daemon's reply to `rpc/<verb>`; the wait is long because a loaded machine (CI on
        both cores) can take over 10 s to answer the first one: a reply ends it at once."""
        return rpc_call(self.session, self.vessel_id, verb, payload, timeout_s)

    def put(self, key: str, payload: bytes | str) -> None:
        self.session.put(key, payload)

    def delete(self, key: str) -> None:
        self.session.delete(key)

    def kinds(self, kind: str) -> list[dict]:
        with self.lock:
            return [e for e in self.events if e["kind"] == kind]

    def latest_status(self) -> dict | None:
        with self.lock:
            return self.status[-1] if self.status else None

    def wait(self, predicate: Callable[[], bool], timeout_s: float, step_s: float = 0.1) -> bool:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if predicate():
                return True
            time.sleep(step_s)
        return predicate()

    def map(self) -> MapSnapshot | None:
        for reply in self.session.get(self.keys.map, timeout=10.0):
            if reply.ok is not None:
                return MapSnapshot.model_validate_json(reply.ok.payload.to_bytes())
        return None

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()
        self.session.close()


# --- the picture and the summary ---
def draw(
    path: Path,
    world: World,
    known: np.ndarray | None,
    track: np.ndarray,
    points: list[tuple[float, float]],
    samples: list[tuple[float, float]],
    water: dict[str, tuple[str, np.ndarray, np.ndarray, np.ndarray]] | None = None,
) -> None:
    """Chart (grey unknown), obstacles found on the way (red), the track, the samples; and a
    panel beside it for each quantity in `water` ({quantity: (unit, x, y, value)}: the placed
    readings), the track coloured by it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    g = world.chart
    h, w = g.shape
    r, (x0, y0) = g.resolution, g.origin
    extent = (x0 - r / 2, x0 + (w - 0.5) * r, y0 - r / 2, y0 + (h - 0.5) * r)
    rgb = np.ones((h, w, 3))
    rgb[g.cells == OBSTACLE] = (0.25, 0.2, 0.15)
    rgb[g.cells == 2] = (0.75, 0.75, 0.75)
    if known is not None:
        found = (known == OBSTACLE) & (g.cells != OBSTACLE)
        seen = (known == FREE) & (g.cells == 2)
        rgb[seen] = (0.9, 0.95, 1.0)
        rgb[found] = (0.85, 0.1, 0.1)
    water = {q: w for q, w in (water or {}).items() if len(w[1])}
    fig, axes = plt.subplots(1, 1 + len(water), figsize=(8 + 7 * len(water), 8), squeeze=False)
    ax = axes[0, 0]
    ax.imshow(rgb, origin="lower", extent=extent, interpolation="nearest")
    if len(track):
        ax.plot(track[:, 0], track[:, 1], "-", color="tab:blue", lw=1.2, label="path travelled")
    if points:
        p = np.asarray(points)
        ax.plot(p[:, 0], p[:, 1], "o", mfc="none", mec="k", ms=12, label="sampling points")
    if samples:
        s = np.asarray(samples)
        ax.plot(s[:, 0], s[:, 1], "*", color="gold", mec="k", ms=14, label="samples taken")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_title(f"usvd demo on {world.name}: grey = unknown on the chart, red = found")
    ax.legend(loc="lower right")
    for wax, (quantity, (unit, x, y, value)) in zip(axes[0, 1:], water.items(), strict=True):
        wax.imshow(rgb, origin="lower", extent=extent, interpolation="nearest")
        dots = wax.scatter(x, y, c=value, s=4, cmap="viridis")
        fig.colorbar(dots, ax=wax, shrink=0.6, label=f"{quantity} ({unit})")
        wax.set_title(f"{quantity} along the track: {len(value)} readings placed")
        wax.set_xlabel("east (m)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def placed_water(
    state_dir: Path, quantities: tuple[str, ...]
) -> dict[str, tuple[str, np.ndarray, np.ndarray, np.ndarray]]:
    """The daemon's placed readings of `quantities` from its water store: for `draw`."""
    if not (state_dir / WATER_DB_NAME).exists():
        return {}
    with WaterStore.open(state_dir) as store:
        units = store.quantities()
        return {q: (units[q], *store.placed(quantity=q)) for q in quantities if q in units}


def hidden_reefs(
    chart: Chart, stations: list[tuple[float, float]], n: int = 3
) -> list[BaseGeometry]:
    """Reefs no chart shows: discs on open water halfway between the closest pairs of stations,
    where the boat's way is likely to pass, clear of the shore and of every station."""
    grid = chart.grid
    clear = ndimage.distance_transform_edt(grid.cells == FREE) * grid.resolution
    pairs = sorted(combinations(stations, 2), key=lambda ab: math.dist(*ab))
    reefs: list[BaseGeometry] = []
    for a, b in pairs:
        mid = ((a[0] + b[0]) / 2, (a[1] + b[1]) / 2)
        r, c = grid.cell_of(*mid)
        if not grid.in_bounds(r, c) or clear[r, c] < REEF_RADIUS_M + 15.0:
            continue
        if min(math.dist(mid, s) for s in stations) < 25.0:
            continue
        if any(math.dist(mid, reef.centroid.coords[0]) < 60.0 for reef in reefs):
            continue
        reefs.append(Point(mid).buffer(REEF_RADIUS_M))
        if len(reefs) == n:
            break
    return reefs


def write_truth(chart_file: Path, chart: Chart, reefs: list[BaseGeometry], out: Path) -> Path:
    """The lake as it really is: the GeoJSON chart's features and the reefs as land."""
    doc = json.loads(chart_file.read_text(encoding="utf-8"))
    for k, reef in enumerate(reefs, 1):
        lat, lon = chart.frame.to_geodetic(*np.asarray(reef.exterior.coords).T)
        ring = [[round(float(x), 8), round(float(y), 8)] for x, y in zip(lon, lat, strict=True)]
        doc["features"].append({
            "type": "Feature",
            "properties": {"name": f"reef {k}", "usvd": "land"},
            "geometry": {"type": "Polygon", "coordinates": [ring]},
        })  # fmt: skip
    out.write_text(json.dumps(doc), encoding="utf-8")
    return out


def campaign_world(chart_file: Path, campaign_file: Path, workdir: Path) -> tuple[World, Path]:
    """The demo's lake from a GeoJSON chart and a campaign on it: the truth (the chart plus
    hidden reefs, written to a GeoJSON the simulator reads) and the world the demo draws, in
    which the reefs are what the chart does not know (UNKNOWN)."""
    chart = load_chart(chart_file, DEMO_RESOLUTION_M)
    stations = [chart.frame.to_enu(s.lat, s.lon) for s in read_campaign(campaign_file).stations]
    truth_file = write_truth(
        chart_file, chart, hidden_reefs(chart, stations), workdir / "truth.geojson"
    )
    truth = load_chart(truth_file, DEMO_RESOLUTION_M, datum=chart.datum).grid
    cells = chart.grid.cells.copy()
    cells[(truth.cells == OBSTACLE) & (cells == FREE)] = UNKNOWN
    known = OccupancyGrid(cells, truth.resolution, truth.origin)
    first = truth.cell_of(*stations[0])
    world = World(chart_file.stem, truth, known, first, first, truth.resolution, DEMO_SAFETY_M)
    return dataclasses.replace(world, start=launch_cell(world)), truth_file


def water_per_sample(shore: Shore) -> dict[str, dict]:
    """Each sample taken's water over its pump time (`rpc/samples`): task id -> quantity ->
    mean, min, max, n, unit."""
    reply = shore.rpc("samples")
    return {
        s["task_id"]: dict(sorted(s.get("water", {}).items()))
        for s in reply.get("samples", [])
        if s["status"] == "ok"
    }


def run_demo(
    workdir: Path,
    speedup: float,
    seed: int,
    timeout_s: float,
    out_png: Path,
    quiet: bool = False,
    dashboard: str | None = None,
    chart_file: Path = DEMO_CHART,
    campaign_file: Path = DEMO_CAMPAIGN,
) -> dict:
    """The campaign, from loading it to the boat at home and disarmed; with `dashboard`
    (HOST:PORT) also `usvd shore serve` there, kept up after the mission until Ctrl-C."""
    workdir.mkdir(parents=True, exist_ok=True)
    world, truth_file = campaign_world(chart_file, campaign_file, workdir)
    datum = load_chart(chart_file, DEMO_RESOLUTION_M).datum
    say = (lambda *a: None) if quiet else (lambda *a: print(*a, flush=True))
    hidden = int(((world.truth.cells == OBSTACLE) & (world.chart.cells == UNKNOWN)).sum())
    say(f"lake {chart_file.name}: {world.truth.shape[1]}x{world.truth.shape[0]} cells of "
        f"{world.resolution:g} m, {hidden} reef cells no chart shows")  # fmt: skip
    sonde = free_udp_url()  # the boat's sonde (`usvd sim --nmea`), beside its echosounder
    stack = Stack(
        workdir, world, speedup=speedup, seed=seed, mission={"return_home": True},
        datum=datum, truth_file=truth_file, chart_file=chart_file, sim_args=["--nmea", sonde],
        extra={"instruments": [sonde_instrument(sonde, speedup)]},
    )  # fmt: skip
    with stack:
        port = stack.start_sim()
        say(f"simulated autopilot on tcp:127.0.0.1:{port} (speed-up x{speedup:g})")
        truth = TruthTrack(stack.truth_port, datum)
        stack.start_daemon()
        if dashboard:
            say(f"dashboard: {stack.start_dashboard(dashboard)}")
        stack.wait_listening()
        shore = Shore(stack.vessel_id, f"tcp/127.0.0.1:{stack.zenoh_port}")
        try:
            if not shore.wait(lambda: shore.latest_status() is not None, 60.0):
                raise RuntimeError("no status from the daemon within 60 s")
            payload = campaign_payload(str(campaign_file), None, False, False)
            reply = shore.rpc("campaign_load", payload, timeout_s=60.0)
            if not reply.get("ok"):
                raise RuntimeError(f"campaign refused: {reply.get('error')}")
            stations = {st["task_id"]: st for st in payload["stations"]}
            points = [stack.frame.to_enu(st["lat"], st["lon"]) for st in stations.values()]
            planned, in_file = reply["planned_distance_m"], reply["previous_distance_m"]
            say(
                f"shore: campaign {reply['campaign']} loaded, {reply['stations']} stations, "
                f"visiting order {' '.join(reply['order'])}"
            )
            say(f"shore: {planned:.0f} m planned over water, against {in_file:.0f} m in the "
                f"file's order ({planned / in_file:.2f}x)")  # fmt: skip
            true_off: list[float] = []

            def truth_off(i: int, task_id: str) -> dict:
                """Sample i's water by the simulator's truth and by the autopilot: the i-th run
                of the pump (its "SIM pump off" comes before the daemon hears the relay is
                off); `sim.clearance.split_off_station`."""
                runs, navs = truth.pumped(), truth.pumped(nav=True)
                run = runs[i] if i < len(runs) else np.empty((0, 2))
                nav = navs[i] if i < len(navs) else np.empty((0, 2))
                st = stations[task_id]
                return split_off_station(run, nav, stack.frame.to_enu(st["lat"], st["lon"]))

            t0 = time.monotonic()
            shown, last_state = 0, None
            while time.monotonic() - t0 < timeout_s:
                taken = shore.kinds("sample_taken")
                st = shore.latest_status() or {}
                state = st.get("mission_state")
                if state != last_state:
                    task = st.get("current_task")
                    say(
                        f"[{time.monotonic() - t0:5.1f} s] {state}" + (f" ({task})" if task else "")
                    )
                    last_state = state
                for i, e in enumerate(taken[shown:], start=shown):
                    off = truth_off(i, e["task_id"])
                    say(f"[{time.monotonic() - t0:5.1f} s] sample taken for {e['task_id']}: "
                        f"{e['data']['error_m']:.2f} m from the station by the estimate, "
                        f"{off['true_m']:.2f} m by truth (drifted up to {off['drift_m']:.2f} m "
                        f"while pumping; held {off['hold_m']:.2f} m off by the autopilot's "
                        f"own position, its receiver {off['receiver_m']:.2f} m off the "
                        "truth)")  # fmt: skip
                    true_off.append(off["true_m"])
                shown = len(taken)
                if len(taken) >= len(stations) and state == "home" and not st.get("armed"):
                    break
                if stack.daemon.poll() is not None or stack.sim.poll() is not None:
                    raise RuntimeError("a subprocess died; see the logs in " + str(workdir))
                time.sleep(0.2)
            elapsed = time.monotonic() - t0
            snap = shore.map()
            with shore.lock:
                track = np.array([(p["x"], p["y"]) for p in shore.poses])
                replans = sum(1 for e in shore.events if e["kind"] == "replan")
                loop = (shore.status[-1] if shore.status else {}).get("loop", {})
            st = shore.latest_status() or {}
            taken = shore.kinds("sample_taken")
            visited = [e["task_id"] for e in taken]
            samples = [stack.frame.to_enu(e["data"]["lat"], e["data"]["lon"]) for e in taken]
            known = snap.to_cells() if snap is not None else None
            found = 0
            if known is not None:
                found = int(((known == OBSTACLE) & (world.chart.cells == UNKNOWN)).sum())
            executed = truth.points()
            draw(out_png, world, known, executed if len(executed) else track, points, samples,
                 water=placed_water(stack.workdir / "state", ("depth", "temperature")))  # fmt: skip
            charted = float(clearance(world.chart, executed).min(initial=math.inf))
            anywhere = float(clearance(world.truth, executed).min(initial=math.inf))
            say(f"visited in order {' '.join(visited)}; home: {st.get('mission_state') == 'home'}, "
                f"armed: {st.get('armed')}")  # fmt: skip
            say(f"minimum clearance of the executed track (simulator truth): {charted:.2f} m "
                f"to charted land, {anywhere:.2f} m to any obstacle, reefs included "
                f"(safety distance {world.safety_m:g} m)")  # fmt: skip
            water = water_per_sample(shore)
            for task_id, means in water.items():
                said = (f"{q} {m['mean']:.2f} {m['unit']} (n={m['n']})" for q, m in means.items())
                say(f"water at {task_id}: " + ", ".join(said))
            summary = {
                "chart": str(chart_file),
                "campaign": str(campaign_file),
                "samples_taken": len(taken),
                "samples_requested": len(stations),
                "order_planned": reply["order"],
                "order_visited": visited,
                "planned_distance_m": round(planned, 1),
                "file_order_distance_m": round(in_file, 1),
                "home": st.get("mission_state") == "home" and not st.get("armed"),
                "max_error_m": max((e["data"]["error_m"] for e in taken), default=None),
                "max_true_error_m": max(true_off, default=None),
                "elapsed_s": round(elapsed, 1),
                "speedup": speedup,
                "track_length_m": float(np.hypot(*np.diff(track, axis=0).T).sum())
                if len(track) > 1
                else 0.0,
                "reef_cells_found": found,
                "reef_cells_hidden": hidden,
                "replans": replans,
                "min_clearance_charted_m": round(charted, 2),
                "min_clearance_any_m": round(anywhere, 2),
                "safety_distance_m": world.safety_m,
                "loop": loop,
                "water_per_sample": water,
                "png": str(out_png),
            }
            if dashboard:
                say("campaign over; the dashboard stays up until Ctrl-C")
                with contextlib.suppress(KeyboardInterrupt):
                    while stack.dashboard.poll() is None:
                        time.sleep(0.5)
        finally:
            truth.close()
            shore.close()
    return summary


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="usvd demo", description=__doc__.splitlines()[0])
    parser.add_argument("--speedup", type=float, default=10.0, help="simulator speed-up")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--timeout", type=float, default=300.0, help="give up after, seconds")
    parser.add_argument("--state-dir", help="keep files here (default: a temporary directory)")
    parser.add_argument("--png", default="usvd-demo.png", help="picture to write")
    parser.add_argument("--summary", default="usvd-demo.json", help="summary JSON to write")
    parser.add_argument("--dashboard", action="store_true", help="also serve the shore dashboard")
    parser.add_argument("--http", default="127.0.0.1:8765", help="the dashboard's HOST:PORT")
    parser.add_argument("--chart", type=Path, default=DEMO_CHART, help="the lake, a GeoJSON file")
    parser.add_argument(
        "--campaign", type=Path, default=DEMO_CAMPAIGN, help="stations: .plan, .waypoints, CSV..."
    )
    args = parser.parse_args(argv)
    png, summary_file = Path(args.png).resolve(), Path(args.summary).resolve()

    def interrupted(signum, frame):  # SIGTERM like Ctrl-C: unwind and stop the subprocesses
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, interrupted)
    with tempfile.TemporaryDirectory(prefix="usvd-demo-") as tmp:
        workdir = Path(args.state_dir) if args.state_dir else Path(tmp)
        try:
            summary = run_demo(
                workdir,
                args.speedup,
                args.seed,
                args.timeout,
                png,
                dashboard=args.http if args.dashboard else None,
                chart_file=args.chart.resolve(),
                campaign_file=args.campaign.resolve(),
            )
        except KeyboardInterrupt:
            print("interrupted: subprocesses stopped", file=sys.stderr)
            return 130
        except (RuntimeError, ChartError, CampaignFileError) as exc:
            print(f"usvd demo: {exc}", file=sys.stderr)
            return 1
    summary_file.write_text(json.dumps(summary, indent=2) + "\n")
    print(json.dumps(summary, indent=2))
    print(f"wrote {png} and {summary_file}")
    done = summary["samples_taken"] == summary["samples_requested"] and summary["home"]
    return 0 if done and math.isfinite(summary["elapsed_s"]) else 1
