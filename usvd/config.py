"""The daemon's configuration: pydantic models for `config/usvd.toml`, loading, overrides, checks.

`load_config(path, overrides)` is the one way in: the embedded defaults (so `usvd run` with no
file works against the simulator), then the TOML file, then command-line overrides (dotted keys).
Everything is validated before the daemon starts; unknown keys are errors, and every error is
reported with its dotted key path (and the file line where it can be found), so a bad file never
starts the daemon half-configured.

`usvd config check FILE` and `usvd config show [FILE]` are `main(argv)` here.
"""

from __future__ import annotations

import argparse
import ipaddress
import json
import math
import os
import re
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from usvd.instruments.config import InstrumentList, WaterDepthConfig
from usvd.mavsign import key_file_problem, read_key

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

PositiveFloat = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegFloat = Annotated[float, Field(ge=0, allow_inf_nan=False)]
FailsafeAction = Literal["continue", "pause", "hold", "rtl", "abort"]
# what the daemon can plan with: the paper's hybrid, or global A* re-planned from scratch
PLANNER_ALGORITHMS = ("hybrid", "astar")

# pymavlink connection strings we accept: PREFIX:HOST:PORT, or a serial device (+ `baud`).
_MAVLINK_NET = re.compile(r"^(tcp|tcpin|udp|udpin|udpout|udpbcast):([^:\s]+):(\d{1,5})$")
_SERIAL = re.compile(r"^(/dev/\S+|COM\d+)$")
# Zenoh endpoints: PROTOCOL/ADDRESS[#CONFIG], e.g. tcp/127.0.0.1:7447, tls/host:7447.
_ZENOH_ENDPOINT = re.compile(r"^(tcp|udp|tls|quic|ws|unixsock-stream|serial|vsock)/[^\s#]+(#\S*)?$")
# A vessel id is one Zenoh key chunk: no '/', wildcards or verbatim markers.
_VESSEL_ID = re.compile(r"^[A-Za-z0-9_.\-]+$")
# Where a daemon or router listens when `zenoh.listen` is empty (Zenoh's own default would be
# every interface, tcp/[::]:0); shore tools listen nowhere and connect here by default.
LOOPBACK_LISTEN = "tcp/127.0.0.1:7447"
_TLS = ("tls", "quic")


def is_loopback(endpoint: str) -> bool:
    """Whether a Zenoh endpoint's address is this machine only (127.0.0.0/8, ::1, localhost)."""
    _, _, address = endpoint.partition("/")
    host = address.split("#", 1)[0]
    if host.startswith("["):
        host = host[1 : host.find("]")]
    elif host.count(":") == 1:
        host = host.rsplit(":", 1)[0]
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", validate_assignment=True, frozen=False)


class MavlinkConfig(_Section):
    """The autopilot link (pymavlink connection string)."""

    url: str = Field(
        "tcp:127.0.0.1:5760",
        description="tcp:HOST:PORT, udpin:HOST:PORT, udpout:HOST:PORT or a serial device",
    )
    baud: int = Field(57600, gt=0, description="serial baud rate (serial devices only)")
    source_system: int = Field(1, ge=1, le=255, description="our MAVLink system id")
    source_component: int = Field(191, ge=1, le=255, description="MAV_COMP_ID_ONBOARD_COMPUTER")
    heartbeat_timeout_s: PositiveFloat = Field(3.0, description="autopilot link lost after this")
    signing_key_file: str = Field(
        "",
        description="MAVLink 2 signing key: 64 hex digits (a passphrase only with a warning),"
        " mode 0600; empty = unsigned",
    )

    @field_validator("signing_key_file")
    @classmethod
    def _key_readable(cls, v: str) -> str:
        if v:
            if not Path(v).is_file():
                raise ValueError(f"file not found: {v}")
            problem = key_file_problem(v)
            if problem:
                raise ValueError(problem)
            read_key(v)  # ValueError: empty, hex digits of another length
        return v

    @field_validator("url")
    @classmethod
    def _url(cls, v: str) -> str:
        m = _MAVLINK_NET.match(v)
        if m:
            if not 1 <= int(m.group(3)) <= 65535:
                raise ValueError(f"port {m.group(3)} out of range 1..65535")
            return v
        if _SERIAL.match(v):
            return v
        raise ValueError(
            "expected tcp:HOST:PORT, tcpin:HOST:PORT, udpin:HOST:PORT, udpout:HOST:PORT "
            f"or a serial device such as /dev/ttyAMA0, got {v!r}"
        )

    @property
    def is_serial(self) -> bool:
        return bool(_SERIAL.match(self.url))


class AccessConfig(_Section):
    """Who may do what on the session, by TLS certificate common name or user name.

    Enforced by Zenoh's own access control (`usvd.access`), default deny. All lists empty:
    only processes on this machine (loopback links) get in, as operators - unless
    `zenoh.insecure` is set, which turns access control off.
    """

    operators: list[str] = Field(default_factory=list, description="put cmd/**, query rpc/**")
    viewers: list[str] = Field(default_factory=list, description="read status, pose, path, ...")
    routers: list[str] = Field(default_factory=list, description="relays that enforce their own")
    vessels: list[str] = Field(default_factory=list, description="(router) usv/<name>/** only")
    revoked_file: str = Field(
        "", description="`usvd certs revoke`'s revoked.json: names in it get nothing"
    )

    @field_validator("operators", "viewers", "routers", "vessels")
    @classmethod
    def _names(cls, v: list[str]) -> list[str]:
        bad = [n for n in v if not _VESSEL_ID.match(n)]
        if bad:
            raise ValueError(f"names are letters, digits, '_', '.', '-' only: {bad}")
        return v

    @field_validator("revoked_file")
    @classmethod
    def _revocation_list(cls, v: str) -> str:
        if v:
            from usvd.certs import CertError, load_revoked

            try:
                load_revoked(v)
            except CertError as e:
                raise ValueError(str(e)) from None
        return v

    def revoked(self) -> set[str]:
        """The names the revocation list names (read now: a new list counts at restart)."""
        if not self.revoked_file:
            return set()
        from usvd.certs import load_revoked

        return set(load_revoked(self.revoked_file))

    @property
    def empty(self) -> bool:
        return not (self.operators or self.viewers or self.routers or self.vessels)


class ZenohConfig(_Section):
    """The shore link: a Zenoh session (peer with no router by default), closed by default."""

    mode: Literal["peer", "client", "router"] = "peer"
    connect: list[str] = Field(default_factory=list, description="endpoints to connect to")
    listen: list[str] = Field(
        default_factory=list,
        description=f"endpoints to listen on; empty = {LOOPBACK_LISTEN} (a client: nowhere)",
    )
    multicast_scouting: bool = Field(False, description="find peers by UDP multicast")
    insecure: bool = Field(
        False, description="allow plain links off this machine (and, nobody listed, no ACL)"
    )
    lease_s: PositiveFloat = Field(10.0, description="link lease: a dead link is noticed after")
    # TLS (for tls/ endpoints); empty = not used
    tls_root_ca_certificate: str = ""
    tls_connect_certificate: str = ""
    tls_connect_private_key: str = ""
    tls_listen_certificate: str = ""
    tls_listen_private_key: str = ""
    tls_enable_mtls: bool = False
    # user/password authentication; empty = not used
    user: str = ""
    password_file: str = Field("", description="file holding our password (first line)")
    dictionary_file: str = Field("", description="user:password lines accepted from others")
    access: AccessConfig = Field(default_factory=AccessConfig)

    @field_validator("connect", "listen")
    @classmethod
    def _endpoints(cls, v: list[str]) -> list[str]:
        bad = [e for e in v if not _ZENOH_ENDPOINT.match(e)]
        if bad:
            raise ValueError(
                f"not a Zenoh endpoint (PROTO/ADDRESS, e.g. tcp/127.0.0.1:7447): {bad}"
            )
        return v

    @field_validator(
        "tls_root_ca_certificate",
        "tls_connect_certificate",
        "tls_connect_private_key",
        "tls_listen_certificate",
        "tls_listen_private_key",
        "password_file",
        "dictionary_file",
    )
    @classmethod
    def _file_exists(cls, v: str) -> str:
        if v and not Path(v).is_file():
            raise ValueError(f"file not found: {v}")
        return v

    @model_validator(mode="after")
    def _user_has_password(self) -> ZenohConfig:
        if bool(self.user) != bool(self.password_file):
            raise ValueError("user and password_file go together: set both or neither")
        return self

    @model_validator(mode="after")
    def _tls_pairs(self) -> ZenohConfig:
        for side in ("connect", "listen"):
            cert, key = (
                getattr(self, f"tls_{side}_certificate"),
                getattr(self, f"tls_{side}_private_key"),
            )
            if bool(cert) != bool(key):
                raise ValueError(f"tls_{side}_certificate and tls_{side}_private_key go together")
        if self.tls_connect_certificate and not self.tls_enable_mtls:
            raise ValueError(
                "tls_connect_certificate is only presented with tls_enable_mtls = true"
            )
        return self

    @model_validator(mode="after")
    def _closed_by_default(self) -> ZenohConfig:
        """No plain, unauthenticated link off this machine unless `insecure` says so."""
        if self.insecure:
            return self
        tls_listen = bool(self.tls_listen_certificate and self.tls_listen_private_key)
        for key, endpoints, tls_ok, auth_ok, needs in (
            ("listen", self.listen, tls_listen, bool(self.dictionary_file),
             "tls_listen_certificate/_private_key, or dictionary_file"),
            ("connect", self.connect, bool(self.tls_root_ca_certificate), bool(self.user),
             "tls_root_ca_certificate, or user/password_file"),
        ):  # fmt: skip
            bad = [
                e
                for e in endpoints
                if not (is_loopback(e) or auth_ok or (tls_ok and e.split("/")[0] in _TLS))
            ]
            if bad:
                raise ValueError(
                    f"zenoh.{key} {', '.join(bad)}: not loopback, and neither TLS nor "
                    f"user/password ({needs}); set zenoh.insecure = true to allow it"
                )
        return self

    def password(self) -> str:
        """The password read from `password_file` (empty when not configured)."""
        if not self.password_file:
            return ""
        lines = Path(self.password_file).read_text().splitlines()
        return lines[0].strip() if lines else ""


class ChartConfig(_Section):
    """The lake chart and where it sits on the Earth."""

    file: str = Field(
        "",
        description="GeoJSON/GeoPackage/Shapefile/.plan or .txt/.map/.png/.npy; empty = open water",
    )
    datum_lat: float | None = Field(None, ge=-90, le=90, allow_inf_nan=False)
    datum_lon: float | None = Field(None, ge=-180, le=180, allow_inf_nan=False)
    resolution_m: PositiveFloat = 1.0
    origin_x_m: float = Field(0.0, allow_inf_nan=False, description="east of datum, cell (0,0)")
    origin_y_m: float = Field(0.0, allow_inf_nan=False, description="north of datum, cell (0,0)")
    open_water_size_m: PositiveFloat = Field(
        400.0, description="side of the square open-water chart centred on the datum (no file)"
    )
    safety_distance_m: NonNegFloat = Field(3.0, description="obstacle inflation (paper: 3 m)")

    @field_validator("file")
    @classmethod
    def _chart_exists(cls, v: str) -> str:
        if v and not Path(v).is_file():
            raise ValueError(f"chart file not found: {v}")
        return v

    @model_validator(mode="after")
    def _datum_pair(self) -> ChartConfig:
        if (self.datum_lat is None) != (self.datum_lon is None):
            raise ValueError("chart.datum_lat and chart.datum_lon are set together or not at all")
        return self

    @property
    def path(self) -> Path | None:
        return Path(self.file) if self.file else None

    @property
    def datum(self) -> tuple[float, float] | None:
        """The datum set (lat, lon), or None: a GIS chart's centre, else SITL's home."""
        return None if self.datum_lat is None else (self.datum_lat, self.datum_lon)

    def portable(self) -> dict:
        """This section as plain data with the file absolute: the same chart loaded again from
        another directory (kept in the state directory for `usvd data export`)."""
        c = self.model_dump()
        if c["file"]:
            c["file"] = str(Path(c["file"]).resolve())
        return c


class ApfConfig(_Section):
    """Improved APF parameters (the paper's Table 6)."""

    k_att: PositiveFloat = Field(15.0, description="attraction gain coefficient")
    k_rep: PositiveFloat = Field(4.2, description="repulsion gain coefficient")
    m: PositiveFloat = Field(2.0, description="repulsion correction factor index")
    influence_distance: PositiveFloat = Field(2.5, description="obstacle influence distance d")
    step: PositiveFloat = Field(0.5, description="simulation step size l")


class PlannerConfig(_Section):
    """Which planner the daemon runs (`usvd.control.route`) and its parameters."""

    algorithm: str = "hybrid"
    detection_cells: int = Field(5, ge=1, description="detection zone Z, cells a side (Table 6)")
    clearance_m: NonNegFloat = Field(
        5.0, description="prefer water this much beyond the safety distance (0 = paper's shortest)"
    )
    clearance_weight: NonNegFloat = Field(
        4.0, description="cost of a metre at the safety margin, in metres of open water, minus 1"
    )
    apf: ApfConfig = Field(default_factory=ApfConfig)

    @field_validator("algorithm")
    @classmethod
    def _known(cls, v: str) -> str:
        if v not in PLANNER_ALGORITHMS:
            raise ValueError(f"unknown planner {v!r}; known: {', '.join(PLANNER_ALGORITHMS)}")
        return v


class SensorConfig(_Section):
    """The forward obstacle sensor."""

    range_m: PositiveFloat = 10.0
    fov_deg: float = Field(90.0, gt=0, le=360, allow_inf_nan=False)
    distance_sensor_range_m: PositiveFloat = Field(
        10.0, description="DISTANCE_SENSOR scans (rangefinders, proximity sectors) mapped this far"
    )


class FenceConfig(_Section):
    """The autopilot's geofence (`usvd.fence`): read, kept on the map as no-go."""

    read: bool = Field(True, description="read the autopilot's fence (mission protocol FENCE)")
    reread_s: PositiveFloat = Field(10.0, description="read it again this often (mission clock)")


class MissionConfig(_Section):
    """Driving to sampling points and taking samples."""

    cruise_speed_m_s: PositiveFloat = 1.5
    capture_radius_m: PositiveFloat = 2.0
    hold_still_s: NonNegFloat = Field(10.0, description="station-keep this long before pumping")
    sample_radius_m: PositiveFloat = Field(
        0.5, description="pump only after hold_still_s this close to the station"
    )
    pump_relay: int = Field(0, ge=0, le=15, description="autopilot relay driving the pump")
    pump_s: PositiveFloat = Field(30.0, description="pump run time per sample")
    pump_attempts: int = Field(3, ge=1, le=100, description="pump starts before the task fails")
    bottles: int = Field(0, ge=0, le=100_000, description="sample bottles in the rack; 0 = none")
    return_home: bool = Field(
        True, description="go home, hold and disarm when the queue is empty, the rack full or "
        "the battery low",
    )  # fmt: skip
    home_lat: float = Field(0.0, ge=-90, le=90, allow_inf_nan=False)
    home_lon: float = Field(
        0.0, ge=-180, le=180, allow_inf_nan=False,
        description="home; both 0 = where the boat armed (the autopilot's home)",
    )  # fmt: skip
    battery_reserve_pct: float = Field(
        20.0, ge=0, lt=100, allow_inf_nan=False, description="capacity kept for the unexpected"
    )
    battery_prior_mah_per_m: PositiveFloat = Field(
        6.0, description="charge per metre driven until the boat has learned its own"
    )
    battery_prior_mah_per_s: PositiveFloat = Field(
        1.5, description="charge per second holding station until learned"
    )
    battery_distance_factor: float = Field(
        1.5, ge=1, le=10, allow_inf_nan=False,
        description="straight-line distance x this, where the planner has no route",
    )  # fmt: skip

    @property
    def home(self) -> tuple[float, float] | None:
        """`home_lat`, `home_lon`, or None for where the boat armed."""
        return (
            None if (self.home_lat, self.home_lon) == (0.0, 0.0) else (self.home_lat, self.home_lon)
        )


class CampaignConfig(_Section):
    """Ordering the queue over water (`usvd.campaign`)."""

    order_time_s: PositiveFloat = Field(
        1.0, description="the routing solver's time limit for 100 stations (scaled by count)"
    )
    matrix_cells: int = Field(
        40_000, ge=100, description="distances are searched on blocks of at most this many cells"
    )
    reorder_interval_s: PositiveFloat = Field(
        30.0, description="re-order for revealed obstacles at most this often"
    )


class FleetConfig(_Section):
    """One campaign for several boats (`usvd.fleet`): the fleet service's allocation and the
    leases that keep each station sampled once. The boat reads `lease_s`; the rest is the
    fleet service's."""

    name: str = Field(
        "fleet", pattern=r"^[A-Za-z0-9_.\-]{1,64}$",
        description="the fleet service's key prefix usv/<name>/ (no boat may have this id)",
    )  # fmt: skip
    vessels: list[str] = Field(
        default_factory=list, description="the fleet's boats; empty: every boat alive"
    )
    store: str = Field("", description="the fleet's SQLite file; empty: STATE_DIR/fleet.sqlite3")
    lease_s: PositiveFloat = Field(
        20.0, description="a fleet station starts only within this of the last renewal"
    )
    lease_margin_s: NonNegFloat = Field(
        5.0, description="clock drift and delivery: reassign after lease_s + this"
    )
    renew_s: PositiveFloat = Field(3.0, description="leases renewed (and boats polled) this often")
    rpc_timeout_s: PositiveFloat = Field(5.0, description="a boat's answer waited for this long")
    lease_stations: int = Field(
        1, ge=1, le=100, description="unstarted stations granted to a boat at a time"
    )
    reassign_after_s: PositiveFloat = Field(
        300.0, description="a boat that finishes nothing for this long loses its stations"
    )
    allocate_time_s: PositiveFloat = Field(5.0, description="the allocation solver's time limit")
    in_doubt_after_s: PositiveFloat = Field(
        1800.0, description="a station a lost boat held fails (in doubt, not reassigned) after "
        "this without its answer: > lease_s + lease_margin_s + rpc_timeout_s, the last moment it "
        "could start it, plus a station's longest time (a 2 km leg at 1.5 m/s, hold, 3 pumpings)",
    )  # fmt: skip

    @model_validator(mode="after")
    def _doubt_after_the_lease(self) -> FleetConfig:
        start_by = self.lease_s + self.lease_margin_s + self.rpc_timeout_s
        if self.in_doubt_after_s <= start_by:
            raise ValueError(
                f"in_doubt_after_s ({self.in_doubt_after_s:g}) must exceed lease_s + "
                f"lease_margin_s + rpc_timeout_s ({start_by:g}): a boat may start a station "
                "until then"
            )
        return self


class FailsafeConfig(_Section):
    """What the mission does when a link or the GPS goes away."""

    on_autopilot_link_loss: FailsafeAction = "pause"
    on_gps_lost: FailsafeAction = "hold"
    gps_lost_timeout_s: PositiveFloat = 5.0
    on_shore_link_loss: FailsafeAction = "continue"
    shore_link_timeout_s: PositiveFloat = 60.0


class StorageConfig(_Section):
    """The state directory's free space (`usvd.storage`)."""

    min_free_bytes: int = Field(
        8 * 1024 * 1024, ge=0, description="below this free, no new work is taken"
    )
    reserve_bytes: int = Field(
        4 * 1024 * 1024, ge=0, description="a file kept for the work held, freed when low"
    )


class LoopConfig(_Section):
    """Control-loop and publishing rates."""

    rate_hz: PositiveFloat = 10.0
    status_hz: PositiveFloat = 2.0
    pose_hz: PositiveFloat = 10.0


class Config(_Section):
    """The whole daemon configuration (`config/usvd.toml`)."""

    vessel_id: str = "usv1"
    state_dir: str = Field(
        "", description="empty = $STATE_DIRECTORY (systemd) or ~/.local/state/usvd"
    )
    mavlink: MavlinkConfig = Field(default_factory=MavlinkConfig)
    zenoh: ZenohConfig = Field(default_factory=ZenohConfig)
    chart: ChartConfig = Field(default_factory=ChartConfig)
    planner: PlannerConfig = Field(default_factory=PlannerConfig)
    sensor: SensorConfig = Field(default_factory=SensorConfig)
    fence: FenceConfig = Field(default_factory=FenceConfig)
    mission: MissionConfig = Field(default_factory=MissionConfig)
    campaign: CampaignConfig = Field(default_factory=CampaignConfig)
    fleet: FleetConfig = Field(default_factory=FleetConfig)
    failsafe: FailsafeConfig = Field(default_factory=FailsafeConfig)
    storage: StorageConfig = Field(default_factory=StorageConfig)
    loop: LoopConfig = Field(default_factory=LoopConfig)
    # water instruments (usvd.instruments): NMEA 0183 ones, and the autopilot's WATER_DEPTH
    instruments: InstrumentList = Field(default_factory=list)
    water_depth: WaterDepthConfig = Field(default_factory=WaterDepthConfig)

    @field_validator("vessel_id")
    @classmethod
    def _vessel(cls, v: str) -> str:
        if not _VESSEL_ID.match(v):
            raise ValueError(f"vessel id must be letters, digits, '_', '.', '-' only, got {v!r}")
        return v

    def state_path(self) -> Path:
        """The state directory: `state_dir`, else systemd's $STATE_DIRECTORY, else XDG state."""
        if self.state_dir:
            return Path(self.state_dir)
        if os.environ.get("STATE_DIRECTORY"):
            return Path(os.environ["STATE_DIRECTORY"].split(":")[0])
        base = os.environ.get("XDG_STATE_HOME") or str(Path.home() / ".local" / "state")
        return Path(base) / "usvd"


# --- errors ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ConfigIssue:
    """One problem: the dotted key path, what is wrong, and the file line when known."""

    key: str
    message: str
    line: int | None = None

    def __str__(self) -> str:
        where = f" (line {self.line})" if self.line else ""
        return f"{self.key or '<file>'}: {self.message}{where}"


class ConfigError(ValueError):
    """The configuration is not usable; `issues` lists every problem found."""

    def __init__(self, source: str, issues: list[ConfigIssue]) -> None:
        self.source, self.issues = source, issues
        body = "\n".join(f"  {i}" for i in issues)
        super().__init__(f"{source}: {len(issues)} error(s)\n{body}")


def _key_line(text: str, key: str) -> int | None:
    """Best-effort line of a dotted key in TOML text: its `[table]` header, then `name =`."""
    parts = key.split(".")
    lines = text.splitlines()
    for split in range(len(parts) - 1, -1, -1):
        table, rest = parts[:split], parts[split:]
        if not rest or any(p.isdigit() for p in rest[1:]):
            continue
        name = rest[0]
        in_table = not table
        for n, raw in enumerate(lines, 1):
            s = raw.strip()
            header = re.match(r"^\[\s*([^\]]+?)\s*\]", s)
            if header:
                in_table = header.group(1).replace(" ", "").split(".") == table
                continue
            if in_table and re.match(rf"^{re.escape(name)}\s*=", s):
                return n
    return None


def _issues_from(err: ValidationError, text: str | None) -> list[ConfigIssue]:
    issues = []
    for e in err.errors():
        key = ".".join(str(p) for p in e["loc"])
        msg = e["msg"].removeprefix("Value error, ")
        if e["type"] == "extra_forbidden":
            msg = "unknown key"
        line = _key_line(text, key) if text else None
        issues.append(ConfigIssue(key, msg, line))
    return sorted(issues, key=lambda i: i.line or 0)


# --- loading -----------------------------------------------------------------------------------
def _set_dotted(data: dict[str, Any], key: str, value: Any) -> None:
    node = data
    *parents, leaf = key.split(".")
    for p in parents:
        child = node.setdefault(p, {})
        if not isinstance(child, dict):
            raise ConfigError("overrides", [ConfigIssue(key, f"{p!r} is not a table")])
        node = child
    node[leaf] = value


def read_toml(path: str | Path) -> tuple[dict[str, Any], str]:
    """The TOML file as a dict and its text; a syntax error is a ConfigError with the line."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise ConfigError(str(path), [ConfigIssue("", f"cannot read: {e.strerror}")]) from e
    try:
        return tomllib.loads(text), text
    except tomllib.TOMLDecodeError as e:
        m = re.search(r"line (\d+)", str(e))
        line = int(m.group(1)) if m else None
        issue = ConfigIssue("", f"TOML syntax error: {e}", line)
        raise ConfigError(str(path), [issue]) from e


def load_config(path: str | Path | None = None, overrides: dict[str, Any] | None = None) -> Config:
    """Defaults <- TOML file (if any) <- overrides (dotted keys, e.g. {"mavlink.url": ...}).

    Raises ConfigError listing every problem (dotted key, message, line) - never a partial
    config.
    """
    data: dict[str, Any] = {}
    text = None
    source = str(path) if path is not None else "<defaults>"
    if path is not None:
        data, text = read_toml(path)
    for key, value in (overrides or {}).items():
        _set_dotted(data, key, value)
    try:
        return Config.model_validate(data)
    except ValidationError as e:
        raise ConfigError(source, _issues_from(e, text)) from None


# --- command-line overrides (used by `usvd run`) ----------------------------------------------
def add_override_args(parser: argparse.ArgumentParser) -> None:
    """Add --mavlink, --zenoh-connect, --zenoh-listen, --vessel-id, --state-dir, --chart."""
    g = parser.add_argument_group("config overrides (take precedence over the file)")
    g.add_argument("--mavlink", metavar="URL", help="mavlink.url, e.g. tcp:127.0.0.1:5760")
    g.add_argument(
        "--zenoh-connect",
        metavar="ENDPOINT",
        action="append",
        help="zenoh.connect endpoint (repeat or comma-separate); replaces the file's list",
    )
    g.add_argument(
        "--zenoh-listen",
        metavar="ENDPOINT",
        action="append",
        help="zenoh.listen endpoint (repeat or comma-separate); replaces the file's list",
    )
    g.add_argument("--zenoh-mode", choices=["peer", "client", "router"], help="zenoh.mode")
    g.add_argument(
        "--no-multicast-scouting",
        action="store_true",
        default=None,
        help="zenoh.multicast_scouting = false",
    )
    g.add_argument("--vessel-id", help="vessel_id")
    g.add_argument("--state-dir", metavar="DIR", help="state_dir")
    g.add_argument("--chart", metavar="FILE", help="chart.file")


def overrides_from_args(args: argparse.Namespace) -> dict[str, Any]:
    """The dotted-key overrides given on the command line (absent flags are left out)."""

    def endpoints(values: list[str] | None) -> list[str] | None:
        if values is None:
            return None
        return [e.strip() for v in values for e in v.split(",") if e.strip()]

    found = {
        "mavlink.url": getattr(args, "mavlink", None),
        "zenoh.connect": endpoints(getattr(args, "zenoh_connect", None)),
        "zenoh.listen": endpoints(getattr(args, "zenoh_listen", None)),
        "zenoh.mode": getattr(args, "zenoh_mode", None),
        "zenoh.multicast_scouting": False if getattr(args, "no_multicast_scouting", None) else None,
        "vessel_id": getattr(args, "vessel_id", None),
        "state_dir": getattr(args, "state_dir", None),
        "chart.file": getattr(args, "chart", None),
    }
    return {k: v for k, v in found.items() if v is not None}


# --- TOML output (`usvd config show`) ----------------------------------------------------------
def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        if isinstance(v, float) and not math.isfinite(v):
            raise ValueError("non-finite numbers are not written")
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} as TOML")


def _toml_key(k: str) -> str:
    """A key bare when TOML allows it, else quoted (an XDR transducer name like `C1.T`)."""
    return k if re.fullmatch(r"[A-Za-z0-9_-]+", k) else json.dumps(k)


def to_toml(config: Config) -> str:
    """The config as TOML text that `load_config` reads back to an equal Config."""
    out: list[str] = []

    def is_tables(v: Any) -> bool:  # an array of tables: `[[instruments]]`
        return isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v)

    def table(prefix: str, data: dict[str, Any], header: str | None = None) -> None:
        if header is not None:
            out.append(f"\n{header}")
        for k, v in data.items():
            if v is not None and not isinstance(v, dict) and not is_tables(v):
                out.append(f"{_toml_key(k)} = {_toml_value(v)}")
        for k, v in data.items():
            name = f"{prefix}.{_toml_key(k)}" if prefix else _toml_key(k)
            if isinstance(v, dict):
                table(name, v, f"[{name}]")
            elif is_tables(v):
                for item in v:  # its sub-tables follow each [[name]], belonging to it
                    table(name, item, f"[[{name}]]")

    table("", config.model_dump())
    return "\n".join(out).lstrip("\n") + "\n"


def config_warnings(cfg: Config) -> list[str]:
    """What is allowed but weak (a signing passphrase instead of a key), as sentences."""
    f = cfg.mavlink.signing_key_file
    warning = read_key(f).warning if f else None
    return [f"mavlink.signing_key_file: {warning}"] if warning else []


# --- `usvd config ...` -------------------------------------------------------------------------
def check_chart(config: Config, source: str) -> None:
    """Read and rasterise `chart.file` as the daemon will: a ConfigError naming `chart.file`
    (with the file's feature and reason) when it is not a usable chart."""
    from usvd.charts import load_chart
    from usvd.grid import ChartError

    c = config.chart
    if c.path is None:
        return
    try:
        load_chart(c.path, c.resolution_m, datum=c.datum, origin=(c.origin_x_m, c.origin_y_m))
    except ChartError as exc:
        raise ConfigError(source, [ConfigIssue("chart.file", str(exc))]) from None


def main(argv: list[str]) -> int:
    """`usvd config check FILE` | `usvd config show [FILE] [overrides]`."""
    parser = argparse.ArgumentParser(prog="usvd config", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="action", required=True)
    check = sub.add_parser("check", help="validate a config file; list every error")
    check.add_argument("file")
    show = sub.add_parser("show", help="print the effective config (defaults <- file <- flags)")
    show.add_argument("file", nargs="?")
    add_override_args(show)
    args = parser.parse_args(argv)
    try:
        if args.action == "check":
            cfg = load_config(args.file)
            check_chart(cfg, args.file)
            for warning in config_warnings(cfg):
                print(f"{args.file}: warning: {warning}", file=sys.stderr)
            print(f"{args.file}: OK")
        else:
            print(to_toml(load_config(args.file, overrides_from_args(args))), end="")
    except ConfigError as e:
        print(e, file=sys.stderr)
        return 1
    return 0
