"""Campaign files -> stations: QGroundControl `.plan`, Mission Planner `.waypoints`, GeoJSON
points and CSV. Read on the shore side; the boat gets the stations as JSON (`rpc/campaign_load`).

Mapping (the same for `.plan` and `.waypoints`, MAV_CMD numbers as ArduPilot's):
- NAV_WAYPOINT (16) and NAV_LOITER_TIME (19): a station, hold = param1 s (0: the daemon's
  `mission.hold_still_s`); NAV_LOITER_UNLIM (17) with a position: a station (default hold);
- DO_CHANGE_SPEED (178): the campaign's cruise speed, param2 m/s (-1 or 0: no change);
- RTL (20), or a last waypoint at the planned home (within HOME_M): come home at the end;
- any other command, and QGroundControl's complex items (survey grids), are refused with their
  item and name; `partial=True` skips them with a warning instead.

GeoJSON: Point features, properties `id`, `hold_s`, `pump_s`, `depth_m`, `priority` (all
optional). CSV: a header with `id,lat,lon` and optional `hold_s,pump_s,depth_m,priority`
(other columns are ignored, with a warning); an empty cell is "not given".

Every problem names the file, where (line, `features[i]`, `mission.items[i]`) and why; all of a
file's problems are collected and raised together as `CampaignFileError`. Whether a station is
on the chart, on land, in a no-go zone or reachable is the boat's check: only it has the chart.
Station ids come from the file, else `<name>-<n>` (n counts the file's stations from 1), so
loading the same file again names the same tasks.
"""

from __future__ import annotations

import csv
import io
import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from usvd.geo import LocalFrame
from usvd.messages import TASK_ID

MAX_BYTES = 4_000_000  # a campaign of thousands of stations is well under this
MAX_STATIONS = 1000
HOME_M = 3.0  # a last waypoint this close to the planned home is "come home", not a station

NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TIME, NAV_RTL, DO_CHANGE_SPEED = 16, 17, 19, 20, 178
STATION_COMMANDS = (NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TIME)
CSV_COLUMNS = ("id", "lat", "lon", "hold_s", "pump_s", "depth_m", "priority")
FORMATS = ("plan", "waypoints", "geojson", "csv")


class CampaignFileError(ValueError):
    """A campaign file that cannot be loaded: every problem, each naming file, where and why."""

    def __init__(self, path: str | Path, problems: list[str]) -> None:
        self.path, self.problems = str(path), problems
        super().__init__("\n".join(f"{path}: {p}" for p in problems))


@dataclass(frozen=True)
class Station:
    """One station as the file gives it; `where` says where in the file (for messages)."""

    task_id: str
    lat: float
    lon: float
    where: str
    hold_s: float | None = None
    pump_s: float | None = None
    depth_m: float | None = None
    priority: int = 0


@dataclass
class Campaign:
    """A file's stations in file order, and what the file says about the whole campaign."""

    name: str
    stations: list[Station]
    cruise_speed_m_s: float | None = None
    return_home: bool = False
    warnings: list[str] = field(default_factory=list)


def default_name(path: str | Path) -> str:
    """A campaign name from the file name: its stem in task-id characters (at most 50)."""
    stem = re.sub(r"[^A-Za-z0-9_.\-]+", "-", Path(path).stem).strip("-.") or "campaign"
    return stem[:50]


def command_name(cmd: int) -> str:
    """MAV_CMD_NAV_WAYPOINT -> NAV_WAYPOINT; an unknown number as 'command N'."""
    entry = mavlink.enums["MAV_CMD"].get(cmd)
    return entry.name.removeprefix("MAV_CMD_") if entry is not None else f"command {cmd}"


def read_campaign(
    path: str | Path, name: str | None = None, partial: bool = False, fmt: str | None = None
) -> Campaign:
    """The stations of a campaign file (format from `fmt`, else the suffix, else the content).

    Raises CampaignFileError naming every problem; nothing is loaded from a file with one.
    """
    path = Path(path)
    name = name or default_name(path)
    if not TASK_ID.match(name) or len(name) > 50:
        raise CampaignFileError(path, [f"campaign name {name!r}: use 1-50 letters, digits, _.-"])
    try:
        size = path.stat().st_size
        if size > MAX_BYTES:
            raise CampaignFileError(
                path, [f"{size / 1e6:.1f} MB: a campaign file may be at most {MAX_BYTES / 1e6} MB"]
            )
        raw = path.read_bytes()
    except OSError as exc:
        raise CampaignFileError(path, [f"cannot read: {exc.strerror or exc}"]) from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise CampaignFileError(path, [f"not UTF-8 text (byte {exc.start})"]) from None
    reader = _Reader(path, name, partial)
    fmt = fmt or _format_of(path, text)
    if fmt not in FORMATS:
        raise CampaignFileError(
            path, [f"unknown campaign format {fmt!r}: expected one of {', '.join(FORMATS)}"]
        )
    getattr(reader, fmt)(text)
    return reader.done()


def _format_of(path: Path, text: str) -> str:
    suffix = path.suffix.lower()
    head = text.lstrip()[:200]
    if head.startswith("QGC WPL"):
        return "waypoints"
    if suffix in (".plan", ".waypoints", ".geojson", ".csv"):
        return suffix[1:]
    if head.startswith("{"):
        return "plan" if '"fileType"' in text[:2000] or '"mission"' in text else "geojson"
    if suffix in (".json",):
        return "geojson"
    return "csv"


class _Reader:
    """Collects stations, campaign settings and problems while one file is read."""

    def __init__(self, path: Path, name: str, partial: bool) -> None:
        self.path, self.name, self.partial = path, name, partial
        self.campaign = Campaign(name, [])
        self.problems: list[str] = []

    def problem(self, where: str, why: str) -> None:
        self.problems.append(f"{where}: {why}" if where else why)

    def done(self) -> Campaign:
        c = self.campaign
        if not self.problems and not c.stations:
            self.problem("", "no stations in the file")
        if len(c.stations) > MAX_STATIONS:
            self.problem("", f"{len(c.stations)} stations: at most {MAX_STATIONS} per campaign")
        seen: dict[str, str] = {}
        for s in c.stations:
            if s.task_id in seen:
                self.problem(s.where, f"id {s.task_id!r} is also the id of {seen[s.task_id]}")
            seen.setdefault(s.task_id, s.where)
        if self.problems:
            raise CampaignFileError(self.path, self.problems)
        return c

    # --- fields -----------------------------------------------------------------------------
    def number(self, where: str, what: str, v: Any, lo: float, hi: float) -> float | None:
        """A finite number in [lo, hi] (a problem otherwise, returning None)."""
        if isinstance(v, str):
            try:
                v = float(v.strip())
            except ValueError:
                self.problem(where, f"{what} {v!r} is not a number")
                return None
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            self.problem(where, f"{what} {v!r} is not a number")
            return None
        if not math.isfinite(v):
            self.problem(where, f"{what} is {v} (a finite number is needed)")
            return None
        if not lo <= v <= hi:
            self.problem(where, f"{what} {v:g} is out of range [{lo:g}, {hi:g}]")
            return None
        return float(v)

    def add(self, where: str, lat: Any, lon: Any, props: dict[str, Any]) -> None:
        """A station at (lat, lon) with optional id / hold_s / pump_s / depth_m / priority."""
        n = len(self.campaign.stations) + 1
        before = len(self.problems)
        if lat is None or lon is None:
            self.problem(where, "no position")
            return
        la = self.number(where, "lat", lat, -90, 90)
        lo = self.number(where, "lon", lon, -180, 180)
        if la is not None and lo is not None and abs(la) < 1e-9 and abs(lo) < 1e-9:
            self.problem(where, "position 0, 0 (no position given?)")
        opt: dict[str, Any] = {}
        for key, hi in (("hold_s", 86400), ("pump_s", 3600), ("depth_m", 1000)):
            v = props.get(key)
            if v is not None and v != "":
                opt[key] = self.number(where, key, v, 0, hi)
        if opt.get("pump_s") == 0:
            self.problem(where, "pump_s 0: a sample needs the pump to run")
        pr = props.get("priority")
        if pr is not None and pr != "":
            try:
                if isinstance(pr, bool) or float(pr) != int(float(pr)):
                    raise ValueError
                opt["priority"] = int(float(pr))
            except (TypeError, ValueError, OverflowError):
                self.problem(where, f"priority {pr!r} is not a whole number")
        tid = props.get("id")
        tid = f"{self.name}-{n}" if tid is None or str(tid).strip() == "" else str(tid).strip()
        if not TASK_ID.match(tid):
            self.problem(where, f"id {tid!r}: use 1-64 letters, digits, '_', '.', '-'")
        if len(self.problems) == before:
            self.campaign.stations.append(Station(tid, la, lo, where, **opt))

    # --- QGroundControl .plan and Mission Planner .waypoints --------------------------------
    def mission_item(
        self, where: str, cmd: int, params: list[Any], last: bool, home: tuple | None
    ) -> None:
        """One MAVLink mission item (the mapping of the module docstring)."""
        lat, lon = params[4], params[5]
        if cmd in STATION_COMMANDS:
            hold = None
            if cmd != NAV_LOITER_UNLIM:
                hold = self.number(f"{where} (param1)", "hold", params[0], 0, 86400) or None
            props = {"hold_s": hold}  # 0 s: the daemon's own hold
            if last and home is not None and self._at(home, lat, lon):
                self.campaign.return_home = True
                return
            self.add(f"{where} ({command_name(cmd)})", lat, lon, props)
        elif cmd == NAV_RTL:
            self.campaign.return_home = True
        elif cmd == DO_CHANGE_SPEED:
            v = self.number(f"{where} (DO_CHANGE_SPEED)", "speed (param2)", params[1], -1, 50)
            if v is not None and v > 0:
                self.campaign.cruise_speed_m_s = v
        else:
            self.unsupported(where, f"{command_name(cmd)} ({cmd}) is not a command usvd does")

    def unsupported(self, where: str, why: str) -> None:
        if self.partial:
            self.campaign.warnings.append(f"{self.path}: {where}: {why}: skipped (--partial)")
        else:
            self.problem(where, f"{why} (--partial skips it)")

    def _at(self, home: tuple, lat: Any, lon: Any) -> bool:
        try:
            x, y = LocalFrame(float(home[0]), float(home[1])).to_enu(float(lat), float(lon))
        except (TypeError, ValueError):
            return False
        return math.hypot(x, y) <= HOME_M

    def plan(self, text: str) -> None:
        doc = self.json(text)
        if doc is None:
            return
        mission = doc.get("mission") if isinstance(doc, dict) else None
        items = mission.get("items") if isinstance(mission, dict) else None
        if not isinstance(items, list):
            self.problem("", "not a QGroundControl plan: no mission.items list")
            return
        home = mission.get("plannedHomePosition")
        home = tuple(home[:2]) if isinstance(home, list) and len(home) >= 2 else None
        for i, item in enumerate(items):
            where = f"mission.items[{i}]"
            if not isinstance(item, dict):
                self.problem(where, "not an object")
                continue
            if item.get("type") == "ComplexItem":
                kind = item.get("complexItemType", "?")
                self.unsupported(
                    where,
                    f"complex item {kind!r} (a survey grid): usvd does not expand them; "
                    "give its waypoints as stations",
                )
                continue
            cmd, params = item.get("command"), item.get("params")
            if not isinstance(cmd, int) or not isinstance(params, list) or len(params) != 7:
                self.problem(where, "a SimpleItem needs an integer command and 7 params")
                continue
            self.mission_item(where, cmd, params, i == len(items) - 1, home)

    def waypoints(self, text: str) -> None:
        lines = text.splitlines()
        if not lines or not lines[0].strip().startswith("QGC WPL"):
            self.problem("line 1", "expected the header 'QGC WPL 110'")
            return
        rows = [(n, ln) for n, ln in enumerate(lines[1:], start=2) if ln.strip()]
        home = None
        for k, (n, ln) in enumerate(rows):
            where = f"line {n}"
            f = ln.strip().split("\t")
            if len(f) != 12:
                self.problem(where, f"{len(f)} tab-separated fields, expected 12")
                continue
            try:
                cmd = int(f[3])
            except ValueError:
                self.problem(where, f"command {f[3]!r} is not a whole number")
                continue
            params = [f[4], f[5], f[6], f[7], f[8], f[9]]
            if k == 0:  # row 0 is home
                try:
                    home = (float(f[8]), float(f[9]))
                except ValueError:
                    self.problem(where, "home position is not a number")
                continue
            self.mission_item(where, cmd, [*params, f[10]], k == len(rows) - 1, home)

    # --- GeoJSON and CSV --------------------------------------------------------------------
    def json(self, text: str) -> Any:
        def no_constant(c: str) -> Any:
            raise ValueError(f"{c} is not valid JSON")

        try:
            return json.loads(text, parse_constant=no_constant)
        except json.JSONDecodeError as e:
            self.problem(f"line {e.lineno}", f"not JSON: {e.msg} (column {e.colno})")
        except ValueError as e:
            self.problem("", str(e))
        return None

    def geojson(self, text: str) -> None:
        doc = self.json(text)
        if doc is None:
            return
        if isinstance(doc, dict) and doc.get("type") == "Feature":
            doc = {"type": "FeatureCollection", "features": [doc]}
        crs = doc.get("crs") if isinstance(doc, dict) else None
        name = str((crs or {}).get("properties", {}).get("name", "")) if crs else ""
        if crs and not any(k in name.upper() for k in ("CRS84", "4326")):
            self.problem("crs", f"declares {name or crs!r}: GeoJSON stations must be WGS84 lon/lat")
            return
        feats = doc.get("features") if isinstance(doc, dict) else None
        if not isinstance(feats, list):
            self.problem("", "not GeoJSON: no FeatureCollection with a features list")
            return
        for i, feat in enumerate(feats):
            where = f"features[{i}]"
            geom = feat.get("geometry") if isinstance(feat, dict) else None
            if not isinstance(geom, dict) or geom.get("type") != "Point":
                kind = geom.get("type") if isinstance(geom, dict) else None
                self.problem(where, f"geometry {kind}, expected a Point")
                continue
            xy = geom.get("coordinates")
            if not isinstance(xy, list) or len(xy) < 2:
                self.problem(where, "a Point needs [lon, lat] coordinates")
                continue
            props = feat.get("properties") or {}
            if not isinstance(props, dict):
                self.problem(where, "properties must be an object")
                continue
            self.add(where, xy[1], xy[0], props)

    def csv(self, text: str) -> None:
        try:
            dialect = csv.Sniffer().sniff(text[:4096], delimiters=",;\t")
        except csv.Error:
            dialect = csv.excel
        rows = csv.reader(io.StringIO(text), dialect)
        try:
            header = [h.strip().lower() for h in next(rows)]
        except (StopIteration, csv.Error):
            self.problem("line 1", "no header (expected id,lat,lon[,hold_s,pump_s,...])")
            return
        missing = [c for c in ("id", "lat", "lon") if c not in header]
        if missing:
            self.problem(
                "line 1",
                f"missing column {', '.join(repr(m) for m in missing)} "
                f"(the header has: {', '.join(header) or 'nothing'})",
            )
            return
        extra = [h for h in header if h not in CSV_COLUMNS]
        if extra:
            self.campaign.warnings.append(f"{self.path}: columns ignored: {', '.join(extra)}")
        try:
            for row in rows:
                n = rows.line_num
                if not any(v.strip() for v in row):
                    continue
                if len(row) != len(header):
                    self.problem(f"line {n}", f"{len(row)} fields, the header has {len(header)}")
                    continue
                props = dict(zip(header, (v.strip() for v in row), strict=True))
                self.add(f"line {n}", props["lat"], props["lon"], props)
                if len(self.problems) > 50:
                    self.problem("", "too many problems: stopped reading")
                    return
        except csv.Error as e:
            self.problem(f"line {rows.line_num}", f"not CSV: {e}")
