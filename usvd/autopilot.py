"""The MAVLink link to the autopilot (ArduPilot Rover, boat frame), driven from asyncio.

Threading choice: a reader thread blocks in `select()` on the link and parses *every* message
the moment its bytes arrive, then hands them to the event loop in batches with
`call_soon_threadsafe` (one wake-up per batch, not per message). The loop keeps the newest of
each type in `latest` and passes every message, in order, to subscribers (the estimator wants
each GPS and IMU sample, not only the last). A non-blocking `recv` polled from the loop would
read only at the loop's tick, so a 10 Hz loop would fall behind a 50 Hz IMU stream and act on
stale positions; the thread never waits for the loop.

All writes go through one lock (pymavlink's sequence counter is not thread safe); they are a few
dozen bytes on a non-blocking socket, so they never stall the loop. The same code drives real
ArduPilot Rover SITL (`tcp:127.0.0.1:5760`), a telemetry radio or `udpin:0.0.0.0:14550`.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import os
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from usvd import mavsign
from usvd.clocks import Clocks
from usvd.clocks import SourceClock as LinkClock  # the clock the converters below take
from usvd.estimation import mavlink as to_input
from usvd.estimation.inputs import FIX_2D, Measurement
from usvd.mission.battery import BatteryLevel

os.environ.setdefault("MAVLINK20", "1")  # MAVLink 2: OBSTACLE_DISTANCE needs its extensions
from pymavlink import mavutil  # noqa: E402

mavutil.set_dialect("ardupilotmega")
mavlink = mavutil.mavlink

log = logging.getLogger(__name__)

# Rover custom modes (Rover/mode.h)
ROVER_MODES: dict[str, int] = {
    "MANUAL": 0,
    "ACRO": 1,
    "STEERING": 3,
    "HOLD": 4,
    "LOITER": 5,
    "FOLLOW": 6,
    "SIMPLE": 7,
    "AUTO": 10,
    "RTL": 11,
    "SMART_RTL": 12,
    "GUIDED": 15,
    "INITIALISING": 16,
}
MODE_NAMES = {v: k for k, v in ROVER_MODES.items()}

# SET_POSITION_TARGET_*: ignore velocity, acceleration (Rover drops targets without the
# ACC_IGNORE bits 0x1C0), yaw and yaw rate -> position only.
POSITION_ONLY_MASK = 0x0DF8
# ... ignore position, acceleration and yaw rate -> speed and heading (Rover: a negative vx with
# a heading drives astern, GCS_MAVLINK_Rover::handle_set_position_target_global_int)
SPEED_HEADING_MASK = 0x09C7

# message -> rate in Hz asked with MAV_CMD_SET_MESSAGE_INTERVAL. Not OBSTACLE_DISTANCE: ArduPilot
# has no stream of it (DENIED); scanners on the vehicle send it and ArduPilot forwards it.
DEFAULT_RATES: dict[str, float] = {
    "HEARTBEAT": 1.0,
    "VFR_HUD": 2.0,  # the throttle: the estimator's speed through the water (throttle.py)
    "GPS_RAW_INT": 5.0,
    "SCALED_IMU": 20.0,
    "ATTITUDE": 20.0,
    "GLOBAL_POSITION_INT": 10.0,
    "EKF_STATUS_REPORT": 2.0,
    "SYS_STATUS": 1.0,
    "BATTERY_STATUS": 1.0,  # consumed charge: the mission's battery check (usvd.mission.battery)
    "HOME_POSITION": 0.5,
    "SYSTEM_TIME": 1.0,
    "DISTANCE_SENSOR": 5.0,  # the proximity sectors: 8 per round (usvd.services.inputs)
    "RELAY_STATUS": 2.0,  # confirms the sampling pump (usvd.pump)
    "WATER_DEPTH": 2.0,  # id 11038, in Rover's EXTRA3: a boat's echosounder (usvd.services.water)
}

MISSION_REPLIES = frozenset({"MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ACK"})
# parameters read from the autopilot on every (re)connection (PARAM_REQUEST_READ)
READ_PARAMS = ("BATT_CAPACITY",)  # mAh, what Rover's remaining % is of

_NOT_AUTOPILOT_TYPES = frozenset(
    {
        mavlink.MAV_TYPE_GCS,
        mavlink.MAV_TYPE_GIMBAL,
        mavlink.MAV_TYPE_ADSB,
        mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
    }
)


class CommandError(RuntimeError):
    """A command the autopilot refused or never acknowledged; carries its STATUSTEXT words."""

    def __init__(self, command: str, result: str, texts: list[str]) -> None:
        words = "; ".join(texts)
        super().__init__(f"{command}: {result}" + (f" ({words})" if words else ""))
        self.command, self.result, self.texts = command, result, texts


@dataclass(frozen=True)
class RaySet:
    """One scan (OBSTACLE_DISTANCE, DISTANCE_SENSOR): rays around the bow (or north), metres.

    `angles` are radians clockwise from the bow when `earth_frame` is False (MAV_FRAME_BODY_FRD,
    ArduPilot's default), else clockwise from north. `ranges` is +inf where the ray saw nothing
    out to `max_range` and NaN where the ray carries no reading (UINT16_MAX). `beam_rad`: the
    width of each ray's beam (the echo came from somewhere across it); `range_sigma`: the
    range's 1-sigma error in metres (0: not given); `forward`: the forward scanner's fan
    (OBSTACLE_DISTANCE), which the configured field of view cuts (not rangefinders and
    proximity sectors looking every way); `arc`: for a wide beam fanned into rays, which
    rays' ends carry its arc's evidence (`usvd.obstacles`; None: all).
    """

    time: float
    angles: np.ndarray
    ranges: np.ndarray
    min_range: float
    max_range: float
    earth_frame: bool = False
    beam_rad: float = 0.0
    range_sigma: float = 0.0
    forward: bool = True
    arc: np.ndarray | None = None  # per ray: its end is in the weighed middle of a wide arc


# --- conversions to estimator inputs ---
def estimator_input(
    msg, clock: LinkClock, heading_sigma: float = to_input.ATTITUDE_SIGMA_RAD
) -> Measurement | None:
    """GPS_RAW_INT -> GpsFix, SCALED_IMU / RAW_IMU -> Imu, ATTITUDE -> Heading, the autopilot's
    HEARTBEAT -> Propulsion, its VFR_HUD -> Throttle, else None (units:
    `usvd.estimation.mavlink`).

    Times come from the message (time_usec / time_boot_ms) through `clock`; a GPS message
    without a fix is timed by arrival (in an outage ArduPilot freezes its time_usec, and the
    filter refuses it for its fix type anyway), as are a HEARTBEAT and a VFR_HUD, which carry
    no time.
    """
    mtype = msg.get_type()
    if mtype == "GPS_RAW_INT":
        t = clock.usec(msg.time_usec) if msg.fix_type >= FIX_2D else clock.now()
        return to_input.gps_fix(msg, t)
    if mtype == "SCALED_IMU":
        return to_input.imu_sample(msg, clock.ms(msg.time_boot_ms))
    if mtype == "RAW_IMU":
        return to_input.imu_sample(msg, clock.usec(msg.time_usec))
    if mtype == "ATTITUDE":
        return to_input.attitude(msg, clock.ms(msg.time_boot_ms), heading_sigma)
    if is_autopilot_heartbeat(msg):
        return to_input.propulsion(msg, clock.now())
    if mtype == "VFR_HUD":
        return to_input.throttle(msg, clock.now())
    return None


def obstacle_rays(msg, clock: LinkClock) -> RaySet:
    """OBSTACLE_DISTANCE -> RaySet (cm -> m; max_distance+1 = clear; UINT16_MAX = no reading)."""
    d = np.asarray(msg.distances, dtype=np.float64)
    inc = msg.increment_f if msg.increment_f > 0 else float(msg.increment)
    n = d.size
    angles = np.radians(msg.angle_offset + inc * np.arange(n))
    ranges = d / 100.0
    ranges[d > msg.max_distance] = np.inf
    ranges[d == 65535] = np.nan
    ranges[d < msg.min_distance] = np.nan
    if inc <= 0:  # no increment: unused ray slots
        ranges[:] = np.nan
    earth = msg.frame in (mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_LOCAL_NED)
    return RaySet(
        time=clock.usec(msg.time_usec),
        angles=angles,
        ranges=ranges,
        min_range=msg.min_distance / 100.0,
        max_range=msg.max_distance / 100.0,
        earth_frame=earth,
        beam_rad=math.radians(max(inc, 0.0)),
    )


def battery_level(sys_status, battery_status, capacity_mah: float | None) -> BatteryLevel:
    """SYS_STATUS (mV, cA, %) and BATTERY_STATUS (consumed mAh, cA, cell mV) -> BatteryLevel in
    volts, amperes and mAh; -1 / UINT16_MAX ("not known") -> None. Either message may be None;
    BATTERY_STATUS's figures win where both say (it is the monitor's own)."""
    pct = volts = amps = consumed = None
    if sys_status is not None:
        if sys_status.battery_remaining >= 0:
            pct = float(sys_status.battery_remaining)
        if sys_status.voltage_battery not in (0, 65535):
            volts = sys_status.voltage_battery / 1000.0
        if sys_status.current_battery >= 0:
            amps = sys_status.current_battery / 100.0
    if battery_status is not None:
        if battery_status.battery_remaining >= 0:
            pct = float(battery_status.battery_remaining)
        if battery_status.current_consumed >= 0:
            consumed = float(battery_status.current_consumed)
        if battery_status.current_battery >= 0:
            amps = battery_status.current_battery / 100.0
        cells = [v for v in battery_status.voltages if v not in (0, 65535)]
        if cells:
            volts = sum(cells) / 1000.0
    if capacity_mah is not None and not (math.isfinite(capacity_mah) and capacity_mah > 0):
        capacity_mah = None  # BATT_CAPACITY 0 (not set) or garbage: not known
    return BatteryLevel(pct, consumed, capacity_mah, amps, volts)


def mode_name(custom_mode: int) -> str:
    return MODE_NAMES.get(custom_mode, f"MODE{custom_mode}")


def is_autopilot_heartbeat(msg) -> bool:
    return (
        msg.get_type() == "HEARTBEAT"
        and msg.type not in _NOT_AUTOPILOT_TYPES
        and msg.autopilot != mavlink.MAV_AUTOPILOT_INVALID
    )


def ekf_has_position(msg) -> bool:
    """EKF_STATUS_REPORT says the EKF holds an absolute horizontal position (arming is safe)."""
    flags = int(msg.flags)
    return bool(flags & mavlink.EKF_POS_HORIZ_ABS) and not flags & mavlink.EKF_CONST_POS_MODE


def _enum_name(enum: str, value: int) -> str:
    entry = mavlink.enums.get(enum, {}).get(value)
    return entry.name if entry is not None else str(value)


# --- the link ---
Subscriber = Callable[[object], None]
LinkCallback = Callable[[bool], None]


class AutopilotLink:
    """A MAVLink connection to one autopilot, used from an asyncio loop.

    `start()` opens it (in the reader thread, retrying until the autopilot answers), sends our
    HEARTBEAT at 1 Hz, asks for the streams on every (re)connection and watches the autopilot's
    heartbeat: `on_link(False)` after `heartbeat_timeout` seconds without one, `on_link(True)`
    when it returns. A dropped TCP link is reopened.
    """

    def __init__(
        self,
        url: str,
        *,
        source_system: int = 1,
        source_component: int = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER,
        baud: int = 57600,
        heartbeat_timeout: float = 3.0,
        rates: dict[str, float] | None = None,
        command_timeout: float = 1.0,
        command_retries: int = 3,
        signing_key: bytes | None = None,
        signing_state: mavsign.SigningState | None = None,
    ) -> None:
        self.url = url
        self.signing_key = signing_key  # MAVLink 2 signing (usvd.mavsign); None = unsigned
        # the stream timestamps, kept across reconnects (and, in a file, restarts): no replays
        self.signing_state = signing_state or mavsign.SigningState()
        self._rejected_before = 0  # unsigned / badly signed frames dropped by closed connections
        self.source_system, self.source_component, self.baud = source_system, source_component, baud
        self.heartbeat_timeout = heartbeat_timeout
        self.rates = dict(DEFAULT_RATES if rates is None else rates)
        self.command_timeout, self.command_retries = command_timeout, command_retries
        self.clocks = Clocks()  # one per component; the mission clock is the autopilot's
        self.clock = self.clocks.autopilot
        self.latest: dict[str, object] = {}
        self.params: dict[str, float] = {}  # READ_PARAMS as the autopilot last said them
        self.statustexts: deque[tuple[float, int, str]] = deque(maxlen=50)
        self.target_system = 0
        self.target_component = 0
        self.connected = False
        self.mode = "UNKNOWN"
        self.mode_requests: dict[str, float] = {}  # mode -> when DO_SET_MODE last asked for it
        self.armed = False
        self.messages_received = 0
        self._subscribers: list[Subscriber] = []
        self._link_callbacks: list[LinkCallback] = []
        self._conn = None
        self._write_lock = threading.Lock()
        self._pending: list[object] = []
        self._pending_lock = threading.Lock()
        self._drain_scheduled = False
        self._stop = threading.Event()
        self._reconnect = threading.Event()
        self._thread: threading.Thread | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._tasks: list[asyncio.Task] = []
        self._acks: dict[int, asyncio.Future] = {}
        self._param_replies: dict[str, asyncio.Future] = {}  # `param`'s PARAM_VALUE, by name
        self._command_lock: asyncio.Lock | None = None
        self._mission_lock: asyncio.Lock | None = None
        self._mission_replies: asyncio.Queue | None = None  # a download's MISSION_* answers
        self._last_heartbeat = -math.inf  # loop monotonic time
        self._link_up_event: asyncio.Event | None = None
        self._ekf_event: asyncio.Event | None = None

    # --- hooks ----------------------------------------------------------------------------
    def subscribe(self, handler: Subscriber) -> None:
        """Call `handler(msg)` on the loop for every autopilot message, in arrival order."""
        self._subscribers.append(handler)

    def on_link(self, callback: LinkCallback) -> None:
        """Call `callback(True/False)` on the loop when the autopilot heartbeat comes or goes."""
        self._link_callbacks.append(callback)

    # --- lifecycle --------------------------------------------------------------------------
    async def start(self) -> None:
        self._loop = asyncio.get_running_loop()
        self._command_lock = asyncio.Lock()
        self._mission_lock = asyncio.Lock()
        self._link_up_event = asyncio.Event()
        self._ekf_event = asyncio.Event()
        self._thread = threading.Thread(target=self._reader, name="mavlink-reader", daemon=True)
        self._thread.start()
        self._tasks = [
            asyncio.create_task(self._heartbeat_task(), name="mavlink-heartbeat"),
            asyncio.create_task(self._watch_task(), name="mavlink-watch"),
        ]

    async def close(self) -> None:
        self._stop.set()
        for task in self._tasks:
            task.cancel()
        for task in self._tasks:
            with contextlib.suppress(asyncio.CancelledError):
                await task
        if self._thread is not None:
            await asyncio.get_running_loop().run_in_executor(None, self._thread.join, 5.0)
        for fut in self._acks.values():
            if not fut.done():
                fut.cancel()
        self.signing_state.close()

    async def wait_connected(self, timeout: float | None = None) -> None:
        """Wait for the autopilot's heartbeat (raises TimeoutError)."""
        assert self._link_up_event is not None, "start() first"
        await asyncio.wait_for(self._link_up_event.wait(), timeout)

    async def wait_ekf_position(self, timeout: float | None = None) -> None:
        """Wait until EKF_STATUS_REPORT has POS_HORIZ_ABS set and CONST_POS_MODE clear."""
        assert self._ekf_event is not None, "start() first"
        await asyncio.wait_for(self._ekf_event.wait(), timeout)

    @property
    def heartbeat_age(self) -> float:
        """Seconds since the autopilot's last HEARTBEAT (inf before the first)."""
        return time.monotonic() - self._last_heartbeat

    @property
    def rejected_messages(self) -> int:
        """Frames dropped for a missing or invalid MAVLink 2 signature (signing on only)."""
        conn = self._conn
        return self._rejected_before + (mavsign.rejected(conn.mav) if conn is not None else 0)

    @property
    def ekf_ok(self) -> bool:
        return self._ekf_event is not None and self._ekf_event.is_set()

    # --- reader thread -----------------------------------------------------------------------
    def _open(self):
        delay = 0.2
        while not self._stop.is_set():
            try:
                conn = mavutil.mavlink_connection(
                    self.url,
                    baud=self.baud,
                    source_system=self.source_system,
                    source_component=self.source_component,
                    retries=0,
                    autoreconnect=False,
                )
            except OSError as exc:
                log.debug("cannot open %s: %s", self.url, exc)
                self._stop.wait(delay)
                delay = min(delay * 2, 2.0)
                continue
            if self.signing_key is not None:
                mavsign.enable(conn.mav, self.signing_key, state=self.signing_state)
            # pymavlink prints and swallows TCP EOF/reset; take those hooks to reconnect cleanly
            if hasattr(conn, "handle_eof"):
                conn.handle_eof = self._reconnect.set
                conn.handle_disconnect = self._reconnect.set
            return conn
        return None

    def _reader(self) -> None:
        while not self._stop.is_set():
            conn = self._open()
            if conn is None:
                return
            self._reconnect.clear()
            with self._write_lock:
                self._conn = conn
            synced = time.monotonic()
            try:
                while not (self._stop.is_set() or self._reconnect.is_set()):
                    if self.signing_key is not None and time.monotonic() - synced >= 1.0:
                        self.signing_state.sync(conn.mav)
                        synced = time.monotonic()
                    if not conn.select(0.2):
                        continue
                    batch = []
                    while True:
                        msg = conn.recv_msg()
                        if msg is None:
                            break
                        if msg.get_type() != "BAD_DATA":
                            batch.append(msg)
                    if batch:
                        self._hand_over(batch)
            except OSError as exc:
                log.info("mavlink link %s dropped: %s", self.url, exc)
            finally:
                with self._write_lock:
                    self._conn = None
                    self._rejected_before += mavsign.rejected(conn.mav)
                    if self.signing_key is not None:
                        self.signing_state.sync(conn.mav)
                with contextlib.suppress(OSError):
                    conn.close()
            if not self._stop.is_set():
                self._stop.wait(0.2)

    def _hand_over(self, batch: list) -> None:
        with self._pending_lock:
            self._pending.extend(batch)
            if self._drain_scheduled:
                return
            self._drain_scheduled = True
        loop = self._loop
        if loop is not None and not loop.is_closed():
            with contextlib.suppress(RuntimeError):  # loop closed while we read
                loop.call_soon_threadsafe(self._drain)

    # --- on the loop ---------------------------------------------------------------------------
    def _drain(self) -> None:
        with self._pending_lock:
            batch, self._pending = self._pending, []
            self._drain_scheduled = False
        for msg in batch:
            self._dispatch(msg)

    def _dispatch(self, msg) -> None:
        mtype = msg.get_type()
        src = msg.get_srcSystem()
        if mtype == "HEARTBEAT" and is_autopilot_heartbeat(msg):
            if self.target_system == 0:
                self.target_system, self.target_component = src, msg.get_srcComponent()
                self.clocks.set_autopilot(src, self.target_component)
            if src == self.target_system:
                self._heartbeat(msg)
        if src != self.target_system:
            return  # another GCS, a gimbal, ourselves echoed by a router
        self.messages_received += 1
        if self.clocks.is_autopilot(msg):  # not a scanner's HEARTBEAT or a gimbal's ATTITUDE
            self.latest[mtype] = msg
        if mtype == "COMMAND_ACK":
            fut = self._acks.get(msg.command)
            if fut is not None and not fut.done() and msg.result != mavlink.MAV_RESULT_IN_PROGRESS:
                fut.set_result(msg)
        elif mtype == "STATUSTEXT":
            text = msg.text if isinstance(msg.text, str) else msg.text.decode(errors="replace")
            self.statustexts.append((time.monotonic(), msg.severity, text.rstrip("\x00")))
        elif mtype == "EKF_STATUS_REPORT":
            assert self._ekf_event is not None
            if ekf_has_position(msg):
                self._ekf_event.set()
            else:
                self._ekf_event.clear()
        elif mtype == "SYSTEM_TIME":
            self.clocks.of(msg).system_time(msg.time_unix_usec, msg.time_boot_ms)
            conn = self._conn
            if conn is not None and self.clocks.is_autopilot(msg):
                mavsign.follow_utc(conn.mav, msg.time_unix_usec)  # signing starts from it
        elif mtype in MISSION_REPLIES and self._mission_replies is not None:
            self._mission_replies.put_nowait(msg)
        elif mtype == "PARAM_VALUE":
            if msg.param_id in READ_PARAMS:
                self.params[msg.param_id] = float(msg.param_value)
            waiter = self._param_replies.pop(msg.param_id, None)
            if waiter is not None and not waiter.done():
                waiter.set_result(float(msg.param_value))
        for handler in self._subscribers:
            try:
                handler(msg)
            except Exception:  # one bad handler must not stop the link
                log.exception("mavlink subscriber failed on %s", mtype)

    def _heartbeat(self, msg) -> None:
        self._last_heartbeat = time.monotonic()
        self.mode = mode_name(msg.custom_mode)
        self.armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        if not self.connected:
            self.connected = True
            assert self._link_up_event is not None
            self._link_up_event.set()
            self._tasks.append(asyncio.ensure_future(self._request_streams()))
            self._notify_link(True)

    def _notify_link(self, up: bool) -> None:
        for cb in self._link_callbacks:
            try:
                cb(up)
            except Exception:
                log.exception("link callback failed")

    async def _watch_task(self) -> None:
        while True:
            await asyncio.sleep(0.2)
            quiet = time.monotonic() - self._last_heartbeat
            if self.connected and quiet > self.heartbeat_timeout:
                self.connected = False
                assert self._link_up_event is not None and self._ekf_event is not None
                self._link_up_event.clear()
                self._ekf_event.clear()
                log.warning("autopilot heartbeat lost (%.1f s)", quiet)
                self._notify_link(False)
                if self.url.startswith("tcp:"):
                    self._reconnect.set()  # a half-open TCP link never says it died

    async def _heartbeat_task(self) -> None:
        while True:
            self.send(
                "heartbeat",
                mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                mavlink.MAV_AUTOPILOT_INVALID,
                0,
                0,
                mavlink.MAV_STATE_ACTIVE,
            )
            await asyncio.sleep(1.0)

    async def _request_streams(self) -> None:
        """REQUEST_DATA_STREAM first (it resets per-message intervals), then one interval each."""
        self.send(
            "request_data_stream",
            self.target_system,
            self.target_component,
            mavlink.MAV_DATA_STREAM_ALL,
            2,
            1,
        )
        await asyncio.sleep(0.05)
        for name in READ_PARAMS:
            self.send("param_request_read", self.target_system, self.target_component,
                      name.encode(), -1)  # fmt: skip
        for name, hz in self.rates.items():
            msg_id = getattr(mavlink, f"MAVLINK_MSG_ID_{name}", None)
            if msg_id is None or hz <= 0:
                continue
            try:
                await self.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / hz)
            except CommandError as exc:
                log.info("stream %s at %.1f Hz not set: %s", name, hz, exc)
            except asyncio.CancelledError:
                raise
            if not self.connected:
                return

    def battery(self) -> BatteryLevel:
        """The battery as the autopilot last reported it (`battery_level`)."""
        latest = self.latest
        capacity = self.params.get("BATT_CAPACITY")
        return battery_level(latest.get("SYS_STATUS"), latest.get("BATTERY_STATUS"), capacity)

    def measurement(self, msg) -> Measurement | None:
        """The estimator input in `msg` (see `estimator_input`), one gyro source only.

        Only the autopilot's own component is the boat's GPS, IMU and heading (a gimbal sends
        ATTITUDE too). ArduPilot streams RAW_IMU with the RAW_SENSORS group as well as the
        SCALED_IMU we ask for: once SCALED_IMU has been seen, RAW_IMU is not fed again.
        """
        if not self.clocks.is_autopilot(msg):
            return None
        if msg.get_type() == "RAW_IMU" and "SCALED_IMU" in self.latest:
            return None
        return estimator_input(msg, self.clock)

    # --- sending ----------------------------------------------------------------------------------
    def send(self, what: str, *args) -> bool:
        """Encode and write one message (`what` = pymavlink's `<name>_send` stem). False if down."""
        with self._write_lock:
            conn = self._conn
            if conn is None:
                return False
            try:
                getattr(conn.mav, f"{what}_send")(*args)
            except OSError as exc:
                log.info("mavlink write failed: %s", exc)
                self._reconnect.set()
                return False
        return True

    async def command(self, command: int, *params: float, retries: int | None = None):
        """COMMAND_LONG with up to 7 params; return the accepted COMMAND_ACK.

        Retries (confirmation counter incremented) when no ACK arrives within the timeout;
        raises CommandError on a refusal or silence, with the STATUSTEXTs the autopilot sent.
        """
        assert self._command_lock is not None and self._loop is not None, "start() first"
        name = _enum_name("MAV_CMD", command)
        values = [float(p) for p in params] + [0.0] * (7 - len(params))
        attempts = 1 + (self.command_retries if retries is None else retries)
        async with self._command_lock:
            started = time.monotonic()
            for confirmation in range(attempts):
                if command == mavlink.MAV_CMD_DO_SET_MODE:  # when it goes on the wire
                    self.mode_requests[mode_name(int(values[1]))] = time.monotonic()
                fut = self._loop.create_future()
                self._acks[command] = fut
                self.send(
                    "command_long",
                    self.target_system,
                    self.target_component,
                    command,
                    confirmation,
                    *values,
                )
                try:
                    ack = await asyncio.wait_for(fut, self.command_timeout)
                except asyncio.TimeoutError:
                    continue
                finally:
                    self._acks.pop(command, None)
                if ack.result == mavlink.MAV_RESULT_ACCEPTED:
                    return ack
                await asyncio.sleep(0.1)  # the reason often follows the ACK
                raise CommandError(
                    name, _enum_name("MAV_RESULT", ack.result), self._texts_since(started)
                )
            raise CommandError(name, "no COMMAND_ACK", self._texts_since(started))

    async def download(self, mission_type: int) -> list:
        """The autopilot's items of `mission_type` (MAV_MISSION_TYPE_*) by the mission
        protocol: MISSION_REQUEST_LIST -> MISSION_COUNT, MISSION_REQUEST_INT -> MISSION_ITEM_INT
        for each, MISSION_ACK at the end. Each request is repeated after `command_timeout`
        without an answer, `command_retries` times; raises CommandError on silence or a
        MISSION_ACK refusing the download. Only awaits: the loop goes on meanwhile."""
        assert self._mission_lock is not None, "start() first"
        name = f"mission download ({_enum_name('MAV_MISSION_TYPE', mission_type)})"
        async with self._mission_lock:
            self._mission_replies = replies = asyncio.Queue()
            try:
                count = await self._mission_ask(
                    replies, "MISSION_COUNT", name, "mission_request_list", mission_type
                )
                items = []
                for seq in range(count.count):
                    items.append(
                        await self._mission_ask(
                            replies,
                            "MISSION_ITEM_INT",
                            name,
                            "mission_request_int",
                            seq,
                            mission_type,
                            seq=seq,
                        )
                    )
            finally:
                self._mission_replies = None
            ts, tc = self.target_system, self.target_component
            self.send("mission_ack", ts, tc, mavlink.MAV_MISSION_ACCEPTED, mission_type)
            return items

    async def _mission_ask(
        self, replies: asyncio.Queue, answer: str, name: str, what: str, *args, seq=None
    ):
        """Send `what` (with the target ids and `args`) until `answer` for the request's
        mission type (and `seq`) arrives."""
        mission_type = args[-1]
        loop = asyncio.get_running_loop()
        for _ in range(1 + self.command_retries):
            self.send(what, self.target_system, self.target_component, *args)
            end = loop.time() + self.command_timeout
            while (left := end - loop.time()) > 0:
                try:
                    msg = await asyncio.wait_for(replies.get(), left)
                except asyncio.TimeoutError:
                    break
                if getattr(msg, "mission_type", 0) != mission_type:
                    continue
                if msg.get_type() == "MISSION_ACK":
                    result = _enum_name("MAV_MISSION_RESULT", msg.type)
                    raise CommandError(name, result, [])
                if msg.get_type() == answer and (seq is None or msg.seq == seq):
                    return msg
        raise CommandError(name, f"no {answer}", [])

    async def param(self, name: str, value: float | None = None) -> float:
        """The autopilot's parameter `name` (PARAM_REQUEST_READ), or set to `value` first
        (PARAM_SET): the value of the PARAM_VALUE it answers with. Asked again after
        `command_timeout` without one, `command_retries` times; CommandError on silence, or
        when the value that stays is not `value` (ArduPilot answers a refused set with the old
        one)."""
        assert self._loop is not None, "start() first"
        if value is not None and not math.isfinite(value):
            raise ValueError(f"{name} must be finite, got {value}")
        started = time.monotonic()
        for _ in range(1 + self.command_retries):
            fut = self._loop.create_future()
            self._param_replies[name] = fut
            if value is None:
                self.send("param_request_read", self.target_system, self.target_component,
                          name.encode(), -1)  # fmt: skip
            else:
                self.send("param_set", self.target_system, self.target_component, name.encode(),
                          float(value), mavlink.MAV_PARAM_TYPE_REAL32)  # fmt: skip
            try:
                got = await asyncio.wait_for(fut, self.command_timeout)
            except asyncio.TimeoutError:
                continue
            finally:
                self._param_replies.pop(name, None)
            # PARAM_VALUE carries a float32: compare at its precision
            if value is not None and abs(got - value) > 1e-6 * max(1.0, abs(value)):
                raise CommandError(f"PARAM_SET {name}={value:g}", f"it stays {got:g}",
                                   self._texts_since(started))  # fmt: skip
            return got
        what = "PARAM_REQUEST_READ" if value is None else "PARAM_SET"
        raise CommandError(f"{what} {name}", "no PARAM_VALUE", self._texts_since(started))

    def _texts_since(self, t0: float) -> list[str]:
        return [text for t, _, text in self.statustexts if t >= t0 - 0.5]

    async def arm(self, arm: bool = True) -> None:
        await self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0 if arm else 0.0)

    async def set_mode(self, name: str) -> None:
        """Switch Rover mode by name (GUIDED, HOLD, LOITER, RTL, ...) with DO_SET_MODE."""
        try:
            custom = ROVER_MODES[name.upper()]
        except KeyError:
            raise ValueError(f"unknown Rover mode {name!r}") from None
        await self.command(
            mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, custom
        )
        self.mode = name.upper()

    async def set_relay(self, relay: int, on: bool) -> None:
        """MAV_CMD_DO_SET_RELAY: the sampling pump."""
        await self.command(mavlink.MAV_CMD_DO_SET_RELAY, relay, 1.0 if on else 0.0)

    async def set_speed(self, speed_mps: float) -> None:
        """MAV_CMD_DO_CHANGE_SPEED (ground speed) for GUIDED/AUTO."""
        await self.command(mavlink.MAV_CMD_DO_CHANGE_SPEED, 1.0, speed_mps, -1.0)

    def drive_on_heading(self, speed_mps: float, heading_rad: float) -> bool:
        """Drive at `speed_mps` (negative: astern) keeping the compass heading `heading_rad`,
        in GUIDED (SET_POSITION_TARGET_GLOBAL_INT, velocity and yaw: Rover takes the sign of
        vx as the direction). Rover holds it for GUID_TIMEOUT (3 s): repeat it while wanted."""
        if not (math.isfinite(speed_mps) and math.isfinite(heading_rad)):
            raise ValueError(f"speed and heading must be finite, got {speed_mps}, {heading_rad}")
        return self._position_target(SPEED_HEADING_MASK, vx=speed_mps, yaw=heading_rad)

    def goto(self, lat: float, lon: float) -> bool:
        """Position target in GUIDED (SET_POSITION_TARGET_GLOBAL_INT, position-only mask)."""
        if not (math.isfinite(lat) and math.isfinite(lon)):
            raise ValueError(f"target must be finite, got {lat}, {lon}")
        return self._position_target(
            POSITION_ONLY_MASK, int(round(lat * 1e7)), int(round(lon * 1e7))
        )

    def _position_target(
        self, mask: int, lat_e7: int = 0, lon_e7: int = 0, vx: float = 0.0, yaw: float = 0.0
    ) -> bool:
        """SET_POSITION_TARGET_GLOBAL_INT with the fields `mask` leaves in (the rest zero)."""
        boot_ms = int(self.clock.now() * 1000) & 0xFFFFFFFF
        return self.send(
            "set_position_target_global_int",
            boot_ms,
            self.target_system,
            self.target_component,
            mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            mask,
            lat_e7, lon_e7, 0.0,
            vx, 0.0, 0.0,
            0.0, 0.0, 0.0,
            yaw, 0.0,
        )  # fmt: skip
