"""Every JSON payload on the Zenoh bus, defined once for the boat and the shore.

Each payload carries `"schema": 1`. Commands from shore are validated strictly (`parse_command`
and friends): not UTF-8, not JSON, JSON `NaN`/`Infinity`, a non-object, unknown fields, numbers
as strings or out of range are all rejected with a message naming the field. Outgoing messages
write non-finite floats as `null` so a glitch in a filter never produces invalid JSON.

Key expressions (prefix `usv/<vessel_id>`) are built by `keys(vessel_id)`.
"""

from __future__ import annotations

import base64
import json
import re
import zlib
from dataclasses import dataclass
from typing import Annotated, Any, Literal, TypeVar

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from usvd import timebase
from usvd.grid import OccupancyGrid

SCHEMA = 1
VERBS = ("pause", "resume", "hold", "rtl", "abort")
READ_VERBS = ("samples", "tasks", "water")  # rpc verbs that only read: no command_accepted event
FLEET_VERBS = ("fleet_lease", "distances")  # the fleet service's (usvd.fleet): no accepted event
RPC_VERBS = (
    *VERBS, "sample_add", "sample_cancel", "campaign_load", "bottles_reset", *READ_VERBS,
    *FLEET_VERBS,
)  # fmt: skip
TASK_ID = re.compile(r"^[A-Za-z0-9_.\-]{1,64}$")
INT64 = (-(2**63), 2**63 - 1)  # what the task store (SQLite INTEGER) can hold


class CommandRejected(ValueError):
    """A command that changes nothing; `reason` is what the sender is told, `data` more of it
    for the rpc reply (e.g. the refused stations of a campaign)."""

    def __init__(self, reason: str, **data: Any) -> None:
        super().__init__(reason)
        self.reason = reason
        self.data = data


@dataclass(frozen=True)
class Keys:
    """The key expressions of one vessel."""

    prefix: str

    @property
    def status(self) -> str:
        return f"{self.prefix}/status"

    @property
    def pose(self) -> str:
        return f"{self.prefix}/pose"

    @property
    def path(self) -> str:
        return f"{self.prefix}/path"

    @property
    def map(self) -> str:
        return f"{self.prefix}/map"

    @property
    def map_delta(self) -> str:
        return f"{self.prefix}/map/delta"

    @property
    def events(self) -> str:
        return f"{self.prefix}/events"

    @property
    def water(self) -> str:
        return f"{self.prefix}/water"

    @property
    def alive(self) -> str:
        return f"{self.prefix}/alive"

    @property
    def cmd_all(self) -> str:
        return f"{self.prefix}/cmd/**"

    def cmd(self, verb: str) -> str:
        return f"{self.prefix}/cmd/{verb}"

    def sample(self, task_id: str) -> str:
        return f"{self.prefix}/cmd/sample/{task_id}"

    @property
    def rpc_all(self) -> str:
        return f"{self.prefix}/rpc/*"

    def rpc(self, verb: str) -> str:
        return f"{self.prefix}/rpc/{verb}"

    @property
    def shore_all(self) -> str:
        return f"{self.prefix}/shore/*"

    def shore(self, name: str) -> str:
        return f"{self.prefix}/shore/{name}"

    @property
    def claim_all(self) -> str:
        return f"{self.prefix}/claim/*"

    def claim(self, name: str) -> str:
        """A daemon's liveliness claim on the vessel id (`usvd.claim`)."""
        return f"{self.prefix}/claim/{name}"


def keys(vessel_id: str) -> Keys:
    """The key expressions under `usv/<vessel_id>`."""
    return Keys(f"usv/{vessel_id}")


# --- base models -------------------------------------------------------------------------------
class _In(BaseModel):
    """A command from shore: strict, unknown fields rejected, `schema` must be 1 if given."""

    model_config = ConfigDict(extra="forbid", populate_by_name=True, strict=True)
    schema_version: Literal[1] = Field(SCHEMA, alias="schema")


class _Out(BaseModel):
    """A message from the boat: `schema` always written, NaN/inf written as null."""

    model_config = ConfigDict(extra="forbid", populate_by_name=True, ser_json_inf_nan="null")
    schema_version: Literal[1] = Field(SCHEMA, alias="schema")

    def to_json(self) -> bytes:
        """The payload bytes (UTF-8 JSON, `schema` included)."""
        return self.model_dump_json(by_alias=True, fallback=_jsonable).encode()


class _Stamped(_Out):
    """A message stamped when it is made (`usvd.timebase`): `time` is UTC seconds from
    `time_source` (gps, system, or system_unsynced: not to be believed), `mission_time` the
    mission clock (the autopilot's time; null before it gave one)."""

    time: float = 0.0
    time_source: str = ""
    mission_time: float | None = None

    @model_validator(mode="before")
    @classmethod
    def _stamp(cls, data: Any) -> Any:
        if isinstance(data, dict) and "time" not in data:
            t = timebase.DEFAULT.now()
            data = {"time": t.utc, "time_source": t.utc_source, "mission_time": t.mission_s,
                    **data}  # fmt: skip
        return data


def _jsonable(v: Any) -> Any:
    """numpy scalars / arrays and other strays in `data` fields, made JSON-friendly."""
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    return str(v)


Lat = Annotated[float, Field(ge=-90, le=90, allow_inf_nan=False)]
Lon = Annotated[float, Field(ge=-180, le=180, allow_inf_nan=False)]
Seconds = Annotated[float, Field(ge=0, le=86400, allow_inf_nan=False)]
TaskId = Annotated[str, Field(pattern=TASK_ID.pattern)]


# --- commands (shore -> boat) ------------------------------------------------------------------
class SampleCommand(_In):
    """Add or update a sampling point: payload of `cmd/sample/<task_id>` and `rpc/sample_add`.

    On `cmd/sample/<task_id>` the id comes from the key (a `task_id` field must match it).
    """

    task_id: TaskId | None = None
    lat: Lat
    lon: Lon
    depth_m: Annotated[float, Field(ge=0, le=1000, allow_inf_nan=False)] | None = None
    hold_s: Seconds | None = None
    pump_s: Annotated[float, Field(gt=0, le=3600, allow_inf_nan=False)] | None = None
    priority: Annotated[int, Field(ge=INT64[0], le=INT64[1])] = 0
    # a fleet station (usvd.fleet): its fleet campaign and assignment epoch, given together
    campaign: TaskId | None = None
    epoch: Annotated[int, Field(ge=0, le=INT64[1])] | None = None

    @model_validator(mode="after")
    def _fleet_pair(self) -> SampleCommand:
        if (self.campaign is None) != (self.epoch is None):
            raise ValueError("campaign and epoch go together (a fleet station)")
        return self


class CancelCommand(_In):
    """Payload of `rpc/sample_cancel` (a DELETE on `cmd/sample/<task_id>` needs none)."""

    task_id: TaskId
    reason: Annotated[str, Field(max_length=200)] | None = None


class VerbCommand(_In):
    """Payload of `cmd/<verb>` / `rpc/<verb>` for pause, resume, hold, rtl, abort (may be
    empty)."""

    reason: Annotated[str, Field(max_length=200)] | None = None


class CampaignStation(SampleCommand):
    """One station of `rpc/campaign_load`: a sampling point with its id, and where it is in
    the file it came from (line, `features[i]`, `mission.items[i]`) for the boat's answer."""

    task_id: TaskId
    where: Annotated[str, Field(max_length=200)] = ""


class CampaignCommand(_In):
    """Payload of `rpc/campaign_load`: a campaign's stations (parsed on the shore side by
    `usvd.campaign.files`), loaded all at once or not at all."""

    name: TaskId
    file: Annotated[str, Field(max_length=300)] = ""
    stations: Annotated[list[CampaignStation], Field(min_length=1, max_length=1000)]
    keep_order: bool = False
    cruise_speed_m_s: Annotated[float, Field(gt=0, le=50, allow_inf_nan=False)] | None = None
    return_home: bool = False


class FleetLeaseCommand(_In):
    """Payload of `rpc/fleet_lease` (`usvd.mission.lease`): the fleet service's renewal. `grants`:
    the stations the boat may start (id -> epoch); `held`: every station it holds."""

    fleet: Annotated[str, Field(max_length=200)]
    grants: Annotated[dict[TaskId, Annotated[int, Field(ge=0)]], Field(max_length=1000)]
    held: Annotated[dict[TaskId, Annotated[int, Field(ge=0)]], Field(max_length=10000)]


class FleetReleaseCommand(_In):
    """Payload of the fleet service's `rpc/release` (`usvd.fleet.service`): a station in doubt
    (its boat lost while holding it) an operator puts back for reassignment."""

    campaign: TaskId
    station: TaskId


class DistancePoint(_In):
    id: TaskId
    lat: Lat
    lon: Lon


class DistancesCommand(_In):
    """Payload of `rpc/distances`: points whose distances over water the boat's planner gives,
    from the boat and between each other (`usvd.campaign.queue.distance_matrix`)."""

    points: Annotated[list[DistancePoint], Field(min_length=1, max_length=1000)]
class WaterQuery(_In):
    """`rpc/water`: the stored readings with `since <= time <= until` (mission clock, s; null:
    no bound) of one `quantity` (null: all), a page of at most `limit`, after the cursor
    `after` (the reply's `next`, absent on the last page; null: from the start)."""

    since: float | None = Field(None, allow_inf_nan=False)
    until: float | None = Field(None, allow_inf_nan=False)
    quantity: str | None = Field(None, min_length=1, max_length=64)
    limit: int = Field(1000, ge=1, le=10_000)
    after: int | None = Field(None, ge=0, le=INT64[1])


class EmptyCommand(_In):
    """Payload of read-only rpc verbs (`samples`, `tasks`)."""


# --- replies -----------------------------------------------------------------------------------
class RpcReply(BaseModel):
    """Reply of every `rpc/<verb>`: `{"schema":1,"ok":true, ...}` or `{"ok":false,"error":...}`.

    Extra fields carry the result (e.g. `task_id`, `result`, `samples`).
    """

    model_config = ConfigDict(extra="allow", populate_by_name=True, ser_json_inf_nan="null")
    schema_version: Literal[1] = Field(SCHEMA, alias="schema")
    ok: bool
    error: str | None = None

    def to_json(self) -> bytes:
        return self.model_dump_json(by_alias=True, exclude_none=True, fallback=_jsonable).encode()


class QueuePlanMsg(BaseModel):
    """The queue's plan in `rpc/tasks`: what is left of the visiting order, planned on the
    boat's map. Bottles and battery left are filled by the resources' accounting when the
    boat has it (None: not known)."""

    model_config = ConfigDict(extra="forbid", ser_json_inf_nan="null")
    distance_m: float | None = Field(None, description="planned distance over water left")
    time_s: float | None = Field(None, description="driving at cruise speed, holds and pumping")
    planned_at: float | None = Field(None, description="when the order was computed (UNIX s)")
    reason: str | None = Field(None, description="why it was last ordered")
    keep_order: bool = False
    bottles_left: int | None = None
    battery_pct_left: float | None = None


# --- telemetry (boat -> shore) -----------------------------------------------------------------
class Pose(BaseModel):
    """The fused estimate: WGS84 and local ENU metres around the chart datum."""

    model_config = ConfigDict(extra="forbid", ser_json_inf_nan="null")
    time: float
    lat: float
    lon: float
    x: float
    y: float
    heading_deg: float
    speed_m_s: float
    yaw_rate_deg_s: float | None = None
    cov_xy: list[list[float]] | None = Field(None, description="2x2 position covariance, m^2")
    heading_std_deg: float | None = None


class PoseMsg(_Out, Pose):
    """`usv/<v>/pose` (~10 Hz)."""

    vessel_id: str


class LinkHealth(BaseModel):
    model_config = ConfigDict(extra="forbid", ser_json_inf_nan="null")
    autopilot: bool = False
    autopilot_age_s: float | None = Field(None, description="since the last autopilot HEARTBEAT")
    gps_fix: int | None = Field(None, description="GPS_RAW_INT.fix_type")
    satellites: int | None = None
    shore: bool | None = Field(None, description="a shore client's liveliness token is seen")
    autopilot_rejected: int | None = Field(
        None, description="MAVLink frames dropped for a missing/invalid signature (signing on)"
    )
    shore_reads_refused: int | None = Field(
        None,
        description="shore reads (map, rpc/samples, rpc/tasks) refused: over a sender's "
        "rate, the read queue full, a bad payload",
    )


class PumpStatus(BaseModel):
    """The sampling pump's relay as the autopilot reports it (RELAY_STATUS)."""

    model_config = ConfigDict(extra="forbid")
    relay: int = Field(description="mission.pump_relay")
    present: bool | None = Field(None, description="the autopilot has it (None: not known)")
    on: bool | None = None
    relay_status: bool = Field(False, description="the autopilot streams RELAY_STATUS")


class BottlesStatus(BaseModel):
    """The sample-bottle rack on the boat (`mission.bottles`)."""

    model_config = ConfigDict(extra="forbid")
    rack: int = Field(description="which rack: counts up with every `bottles reset`")
    bottles: int
    used: int
    left: int
    full: bool


class StorageStatus(BaseModel):
    """The state directory's file system (`usvd.storage`): below `min_free_bytes` the boat
    takes no new work and finishes what it holds."""

    model_config = ConfigDict(extra="forbid")
    free_bytes: int
    min_free_bytes: int
    low: bool
    recovery_pending: bool = Field(
        False, description="crash recovery waits for room to be written (no task starts)"
    )


class BatteryState(BaseModel):
    """The battery as the autopilot reports it, and what the boat learned it uses."""

    model_config = ConfigDict(extra="forbid", ser_json_inf_nan="null")
    remaining_pct: float | None = None
    voltage_v: float | None = None
    current_a: float | None = None
    consumed_mah: float | None = None
    capacity_mah: float | None = Field(None, description="the autopilot's BATT_CAPACITY")
    left_mah: float | None = None
    reserve_mah: float | None = Field(None, description="mission.battery_reserve_pct of it")
    mah_per_m: float | None = Field(None, description="charge per metre driven")
    mah_per_s: float | None = Field(None, description="charge per second holding station")
    consumption: str = Field("", description="learned, or the config's prior until learned")
    learned_m: float = Field(0.0, description="metres of driving behind mah_per_m (weighted)")
    learned_s: float = Field(0.0, description="seconds of holding behind mah_per_s (weighted)")
    route_factor: float = Field(1.0, description="metres driven per metre planned (learned)")


class LoopStats(BaseModel):
    """Control-loop timing, milliseconds."""

    model_config = ConfigDict(extra="forbid", ser_json_inf_nan="null")
    period_ms_mean: float | None = None
    period_ms_p99: float | None = None
    jitter_ms: float | None = None
    plan_ms_last: float | None = None
    plan_ms_max: float | None = None
    loops: int = 0


class ClockHealth(BaseModel):
    """One MAVLink component's clock (`usvd.clocks`): stamps used, and stamps timed by their
    arrival instead, by reason (zero, unix_before_system_time, far_from_arrival)."""

    model_config = ConfigDict(extra="forbid", ser_json_inf_nan="null")
    source: str = Field(description="sysid/compid of the component")
    autopilot: bool = Field(False, description="the autopilot: its time is the mission clock")
    stamps: int = 0
    by_arrival: dict[str, int] = Field(default_factory=dict)


class WaterValue(BaseModel):
    """The latest reading of one quantity from one instrument (mission-clock `time`)."""

    model_config = ConfigDict(extra="forbid", ser_json_inf_nan="null")
    instrument: str
    quantity: str
    value: float
    unit: str
    time: float


class InstrumentStatus(BaseModel):
    """One water instrument (`usvd.instruments.latest`): readings made, drops by reason, its
    latest values, their age; stale (nothing for its `stale_s`, or never) or unhealthy (its
    port is not open; WATER_DEPTH's last `healthy` was 0)."""

    model_config = ConfigDict(extra="forbid", ser_json_inf_nan="null")
    name: str
    readings: int = 0
    dropped: dict[str, int] = Field(default_factory=dict)
    latest: list[WaterValue] = Field(default_factory=list)
    age_s: float | None = None
    stale: bool = True
    unhealthy: bool = False
    port: dict[str, Any] | None = Field(None, description="url, connected, opens, losses, error")
    healthy: bool | None = Field(None, description="WATER_DEPTH: the last message's flag")
    no_temperature: int | None = Field(None, description="WATER_DEPTH without a temperature")


class WaterMsg(_Stamped):
    """`usv/<v>/water` (1 Hz): the latest value of each quantity of each instrument."""

    vessel_id: str
    values: list[WaterValue] = Field(default_factory=list)


class StatusMsg(_Stamped):
    """`usv/<v>/status` (~2 Hz, and answered by the status queryable)."""

    vessel_id: str
    mission_state: str
    resume_to: str | None = None
    mode: str | None = Field(None, description="autopilot mode name, e.g. GUIDED")
    armed: bool = False
    pose: Pose | None = None
    battery_v: float | None = None
    battery_pct: float | None = None
    links: LinkHealth = Field(default_factory=LinkHealth)
    current_task: str | None = None
    queue_length: int = 0
    samples_taken: int = 0
    loop: LoopStats = Field(default_factory=LoopStats)
    clocks: list[ClockHealth] = Field(
        default_factory=list, description="per-component clocks, the autopilot's first"
    )
    waiting_for: str | None = Field(None, description="what the daemon waits for, if anything")
    pump: PumpStatus | None = None
    bottles: BottlesStatus | None = Field(None, description="the rack; None without one")
    battery: BatteryState | None = None
    instruments: list[InstrumentStatus] = Field(
        default_factory=list, description="water instruments (usvd.services.water)"
    )
    storage: StorageStatus | None = None


class Waypoint(BaseModel):
    model_config = ConfigDict(extra="forbid", ser_json_inf_nan="null")
    lat: float
    lon: float
    x: float
    y: float


class PathMsg(_Stamped):
    """`usv/<v>/path`, on every (re)plan."""

    vessel_id: str
    task_id: str | None = None
    reason: str = Field(description="why it was planned: task_start, map_changed, resume, ...")
    planner: str
    planner_reason: str = Field(
        "", description="the planner's own word: initial, local APF path, re-plan: ..."
    )
    counts: dict[str, int] = Field(
        default_factory=dict, description="planner effort: astar_calls, apf_calls, escapes, ..."
    )
    planning_ms: float
    length_m: float
    waypoints: list[Waypoint]


class EventMsg(_Stamped):
    """`usv/<v>/events`: state changes, samples, obstacles, re-plans, rejected commands,
    faults."""

    vessel_id: str
    seq: int = 0
    kind: str = Field(description="e.g. command_rejected, command_accepted, state, sample_taken")
    severity: Literal["info", "warning", "error"] = "info"
    message: str = ""
    key: str | None = Field(None, description="the key expression a command came on")
    reason: str | None = None
    task_id: str | None = None
    data: dict[str, Any] = Field(default_factory=dict)


class MapSnapshot(_Stamped):
    """`usv/<v>/map` queryable reply: the whole grid, zlib-compressed uint8 cells, base64.

    `cells[row, col]` with the conventions of `usvd.grid` (row 0 = south edge).
    """

    vessel_id: str
    version: int
    rows: int
    cols: int
    resolution_m: float
    origin_x_m: float
    origin_y_m: float
    datum_lat: float
    datum_lon: float
    encoding: Literal["zlib+base64/uint8/row-major"] = "zlib+base64/uint8/row-major"
    cells: str
    revealed: str | None = Field(
        None, description="same encoding, 1 where the sensor changed the chart's cell"
    )
    fence: dict[str, Any] | None = Field(
        None,
        description="the autopilot's geofence in force, as QGroundControl's geoFence object "
        "(polygons: inclusion + [lat, lon] vertices; circles: inclusion + center + radius)",
    )

    @classmethod
    def from_cells(
        cls, cells: np.ndarray, revealed: np.ndarray | None = None, **fields: Any
    ) -> MapSnapshot:
        """The snapshot of a (rows, cols) uint8 cell array (and the revealed mask, same shape);
        `fields` fill the rest."""
        rows, cols = np.shape(cells)
        mask = None if revealed is None else _pack(np.reshape(revealed, (rows, cols)))
        return cls(rows=rows, cols=cols, cells=_pack(cells), revealed=mask, **fields)

    @classmethod
    def from_grid(
        cls, grid: OccupancyGrid, *, vessel_id: str, datum_lat: float, datum_lon: float
    ) -> MapSnapshot:
        """The snapshot of an OccupancyGrid (its version, resolution and origin)."""
        return cls.from_cells(
            grid.cells,
            vessel_id=vessel_id,
            version=grid.version,
            resolution_m=grid.resolution,
            origin_x_m=grid.origin[0],
            origin_y_m=grid.origin[1],
            datum_lat=datum_lat,
            datum_lon=datum_lon,
        )

    def to_cells(self) -> np.ndarray:
        """The cells as a fresh (rows, cols) uint8 array."""
        return self._unpack(self.cells)

    def to_revealed(self) -> np.ndarray:
        """The revealed mask as a (rows, cols) bool array (all False when not sent)."""
        if self.revealed is None:
            return np.zeros((self.rows, self.cols), dtype=bool)
        return self._unpack(self.revealed).astype(bool)

    def _unpack(self, packed: str) -> np.ndarray:
        raw = zlib.decompress(base64.b64decode(packed))
        return np.frombuffer(raw, dtype=np.uint8).reshape(self.rows, self.cols).copy()


def _pack(a: np.ndarray) -> str:
    """A 2-D array as zlib-compressed uint8 bytes, base64 (the snapshot's encoding)."""
    data = np.ascontiguousarray(a, dtype=np.uint8).tobytes()
    return base64.b64encode(zlib.compress(data, 6)).decode("ascii")


class MapDelta(_Stamped):
    """`usv/<v>/map/delta`: cells that changed since `base_version` (now at `version`)."""

    vessel_id: str
    base_version: int
    version: int
    rows: list[int]
    cols: list[int]
    values: list[int]

    @classmethod
    def from_changes(
        cls,
        before: np.ndarray,
        after: np.ndarray,
        *,
        vessel_id: str,
        base_version: int,
        version: int,
    ) -> MapDelta:
        """The cells that differ between two same-shape grids (`after` values)."""
        rows, cols = np.nonzero(before != after)
        return cls(
            vessel_id=vessel_id,
            base_version=base_version,
            version=version,
            rows=rows.tolist(),
            cols=cols.tolist(),
            values=after[rows, cols].tolist(),
        )

    def apply(self, cells: np.ndarray) -> None:
        """Write the changed cells into `cells` (in place)."""
        cells[np.asarray(self.rows, dtype=np.intp), np.asarray(self.cols, dtype=np.intp)] = (
            np.asarray(self.values, dtype=np.uint8)
        )


# --- the fleet service (shore -> dashboards) ----------------------------------------------------
class _FleetPart(BaseModel):
    model_config = ConfigDict(extra="forbid", ser_json_inf_nan="null")


class FleetStationState(_FleetPart):
    """One station of a fleet campaign as the fleet's store has it. `order`: its place (1, 2,
    ...) in its boat's stations still to do, in visiting order (None once done, failed or
    unassigned)."""

    station_id: str
    campaign: str
    lat: float
    lon: float
    status: Literal["unassigned", "assigned", "done", "failed", "cancelled"]
    boat: str | None = None
    order: int | None = None
    epoch: int | None = None
    started: bool = False
    in_doubt: bool = False
    note: str = ""


class FleetBoatState(_FleetPart):
    """A boat as the fleet service sees it: its link, why it is unfit (None: fit), its last
    lease answer's state and position [lat, lon], its stations still to do and the estimate
    of the time they take (s, from its position now)."""

    alive: bool
    unfit: str | None = None
    state: str | None = None
    position: list[float] | None = None
    remaining: int = 0
    remaining_s: float | None = None


class FleetCampaignState(_FleetPart):
    """A campaign's progress: its stations by outcome."""

    name: str
    status: str
    stations: int
    done: int
    failed: int
    cancelled: int = 0


class FleetEvent(_FleetPart):
    """One event of the fleet's store (assigned, reassigned, released, in_doubt, boat_unfit,
    campaign_done, ...), numbered by the store."""

    seq: int
    utc: float
    kind: str
    message: str
    campaign: str | None = None
    station: str | None = None
    boat: str | None = None


class FleetStatusMsg(_Stamped):
    """`usv/<fleet>/status` (each round of the fleet service, and answered by its `status`
    queryable): what a fleet map shows. `eta_s`: the fleet's estimate of the time left, the
    largest of the boats' `remaining_s` (None with nothing assigned); `events`: the store's
    last ones, so a dashboard that joins late still lists them."""

    fleet: str
    campaigns: list[FleetCampaignState] = Field(default_factory=list)
    boats: dict[str, FleetBoatState] = Field(default_factory=dict)
    stations: list[FleetStationState] = Field(default_factory=list)
    eta_s: float | None = None
    events: list[FleetEvent] = Field(default_factory=list)


# --- parsing -----------------------------------------------------------------------------------
M = TypeVar("M", bound=BaseModel)


def _reject_constant(name: str) -> Any:
    raise CommandRejected(f"{name} is not valid JSON (numbers must be finite)")


def parse_json(payload: bytes | None, allow_empty: bool = False) -> dict[str, Any]:
    """The payload as a JSON object; CommandRejected saying why not."""
    if not payload:
        if allow_empty:
            return {}
        raise CommandRejected("empty payload (expected a JSON object)")
    try:
        text = bytes(payload).decode("utf-8")
    except UnicodeDecodeError:
        raise CommandRejected("payload is not UTF-8 text") from None
    if allow_empty and not text.strip():
        return {}
    try:
        data = json.loads(text, parse_constant=_reject_constant)
    except json.JSONDecodeError as e:
        raise CommandRejected(
            f"payload is not JSON: {e.msg} at line {e.lineno} col {e.colno}"
        ) from None
    if not isinstance(data, dict):
        raise CommandRejected(f"payload must be a JSON object, got {type(data).__name__}")
    return data


def validation_reason(err: ValidationError) -> str:
    """One line naming each bad field."""
    parts = []
    for e in err.errors():
        field = ".".join(str(p) for p in e["loc"]) or "payload"
        msg = "unknown field" if e["type"] == "extra_forbidden" else e["msg"]
        parts.append(f"{field}: {msg}")
    return "; ".join(parts)


def parse_command(model: type[M], payload: bytes | None, allow_empty: bool = False) -> M:
    """Validate a command payload into `model`; CommandRejected naming the bad fields."""
    data = parse_json(payload, allow_empty=allow_empty)
    try:
        return model.model_validate(data)
    except ValidationError as e:
        raise CommandRejected(validation_reason(e)) from None
