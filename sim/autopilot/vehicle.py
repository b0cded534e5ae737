"""A simulated ArduPilot Rover (boat frame) that speaks real MAVLink 2 (`usvd sim`).

It behaves, towards a companion computer, the way Rover SITL (`--model motorboat`) does, as
read in Rover's sources (Rover/GCS_MAVLink_Rover.cpp, mode_guided.cpp, mode_loiter.cpp,
failsafe.cpp) and libraries/GCS_MAVLink/GCS_Common.cpp:

- TCP server, one client per port (5760 by default; accepts the next client after one leaves),
  or UDP (`udpin:` waits for a peer, `udp:`/`udpout:` sends to one); ardupilotmega dialect.
- HEARTBEAT 1 Hz as MAV_TYPE_SURFACE_BOAT / MAV_AUTOPILOT_ARDUPILOTMEGA, custom_mode = Rover mode
  number, base_mode = CUSTOM_MODE_ENABLED | GUIDED_ENABLED (autopilot modes) | SAFETY_ARMED.
  Boots in INITIALISING (16), then MANUAL; GPS fix after `gps_fix_s`, EKF using GPS after
  `ekf_s` (EKF_STATUS_REPORT: POS_HORIZ_ABS set, CONST_POS_MODE clear), home set then.
- Streams in Rover's groups at SRx-like rates; REQUEST_DATA_STREAM sets a group's rate and resets
  the per-message intervals of that group; MAV_CMD_SET_MESSAGE_INTERVAL sets one message, and
  is DENIED with "No ap_message for mavlink id (N)" for a message Rover never sends
  (OBSTACLE_DISTANCE, 330). SYSTEM_TIME's UNIX time is 0 until the first GPS fix.
- MAVLink routing between its links (`sim.routing`, as ArduPilot's): the forward scanner is a
  component of its own (`sim.scanner`, compid 158, UNIX-stamped scans by default) on a serial
  port of the autopilot, and its HEARTBEAT and OBSTACLE_DISTANCE reach the other links only
  through that forwarding - to a link once something has been heard on it.
- Every COMMAND_LONG / COMMAND_INT addressed to us gets a COMMAND_ACK with Rover's result codes.
- GUIDED: SET_POSITION_TARGET_GLOBAL_INT (position only: type_mask 0x0DF8) drives there with the
  autopilot's own guidance, then station-keeps (boats loiter within LOIT_RADIUS).
- HOLD stops the motors (the boat drifts), LOITER keeps station, RTL returns home and loiters;
  the GCS failsafe (FS_GCS_ENABLE, off by default) switches to HOLD.

What is simulated rather than real: the boat (`sim.boat`), GPS / gyro / heading noise
(`sim.sensors`), the forward range sensor (`sim.obstacle_sensor`, inside the simulated scanner
component rather than on a real serial port), SIMSTATE (truth), a sampling pump on
relay 0 / servo 9 (which relays exist: RELAYn_FUNCTION, `sim.relays`), and collisions with the
truth map (reported as STATUSTEXT "SIM collision").
Time is simulated: `speedup` runs it faster than the wall clock; every interval, timeout and
rate in this module is in simulated seconds.
"""

from __future__ import annotations

import argparse
import errno
import math
import os
import select
import signal
import socket
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

from sim.autopilot import streams  # noqa: E402
from sim.autopilot.angles import bearing  # noqa: E402
from sim.autopilot.commands import Commands  # noqa: E402
from sim.autopilot.guidance import Guidance  # noqa: E402
from sim.autopilot.modes import (  # noqa: E402
    AUTO,
    HOLD,
    INITIALISING,
    MANUAL,
    MODE_NAMES,
    POSITION_MODES,
    RTL,
)
from sim.autopilot.params import ROVER_PARAMS, param_error  # noqa: E402
from sim.autopilot.telemetry import Telemetry  # noqa: E402
from sim.boat import Boat, BoatParams, BoatState, Environment  # noqa: E402
from sim.ekf import EkfCheck, SimEkf  # noqa: E402
from sim.obstacle_sensor import ObstacleSensor  # noqa: E402
from sim.relays import Relays, relay_params  # noqa: E402
from sim.routing import Router  # noqa: E402
from sim.scanner import STAMPS, Scanner  # noqa: E402
from sim.sensors import GpsModel, HeadingModel, ImuModel  # noqa: E402
from usvd import mavsign  # noqa: E402
from usvd.estimation.inputs import FIX_3D  # noqa: E402
from usvd.geo import LocalFrame  # noqa: E402
from usvd.grid import FREE, OccupancyGrid, load_grid  # noqa: E402

MAX_OUT_BUFFER = 256 * 1024  # bytes queued per link before stream messages are dropped


@dataclass
class SimConfig:
    """Simulation flags (the ArduPilot parameters live in `SimAutopilot.params`)."""

    speedup: float = 1.0
    seed: int = 0
    dt: float = 0.02  # physics and control step (50 Hz, Rover's loop rate)
    boot_s: float = 1.0  # INITIALISING before MANUAL
    gps_fix_s: float = 10.0
    ekf_s: float = 40.0
    stream_rate_hz: float = 1.0  # initial rate of every stream group (SRx_* defaults)
    sensor_range_m: float = 30.0
    sensor_noise_m: float = 0.0
    disturbances: bool = True  # seeded light current and breeze
    gps_sigma_m: float = 1.0
    gps_bias_sigma_m: float = 0.5
    gps_outages: tuple[tuple[float, float], ...] = ()  # (start, end) s: receiver off
    pump_relay: int = 0
    pump_servo: int = 9
    scanner_stamp: str = "unix"  # the scanner component's time_usec: "unix" or "boot"
    scanner_rate_hz: float = 10.0
    scanner_clock_offset_s: float = 0.0  # its UNIX clock minus the GPS's
    params: dict[str, float] = field(default_factory=dict)  # overrides of ROVER_PARAMS
    signing_key: bytes | None = None  # MAVLink 2 signing on every link (usvd.mavsign)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.speedup) and self.speedup > 0):
            raise ValueError(f"speedup must be a positive number, got {self.speedup}")
        if not 0 <= self.gps_fix_s <= self.ekf_s:
            raise ValueError("need 0 <= gps_fix_s <= ekf_s")
        if not (math.isfinite(self.stream_rate_hz) and self.stream_rate_hz >= 0):
            raise ValueError(f"stream rate must be >= 0 Hz, got {self.stream_rate_hz}")
        if self.scanner_stamp not in STAMPS:
            raise ValueError(f"scanner stamp must be unix or boot, got {self.scanner_stamp!r}")
        if not (math.isfinite(self.scanner_rate_hz) and self.scanner_rate_hz > 0):
            raise ValueError(f"scanner rate must be > 0 Hz, got {self.scanner_rate_hz}")
        if not math.isfinite(self.scanner_clock_offset_s):
            raise ValueError("the scanner's clock offset must be a finite number")
        unknown = set(self.params) - set(ROVER_PARAMS)
        if unknown:
            raise ValueError(f"unknown parameter(s): {', '.join(sorted(unknown))}")
        for name, value in self.params.items():
            error = param_error(name, float(value))
            if error:
                raise ValueError(error)


# --- links ----------------------------------------------------------------------------------
class Link:
    """One MAVLink channel: a socket, its own parser/encoder and its own message intervals."""

    def __init__(self, url: str, sysid: int, compid: int) -> None:
        self.url = url
        self.signing_key: bytes | None = None  # MAVLink 2 signing (usvd.mavsign)
        self.rejected = 0  # frames dropped for a missing / invalid signature, earlier parsers
        self.mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.new_parser()
        self.out = bytearray()
        self.intervals: dict[str, float] = {}  # message name -> seconds (0 = off)
        self.next_due: dict[str, float] = {}
        self.stream_rates: dict[int, float] = {}

    def new_parser(self) -> None:
        """A fresh parser/encoder (a new TCP client), signing with our key if we have one."""
        if self.signing_key is not None:
            self.rejected += mavsign.rejected(self.mav)
        self.mav = mavlink.MAVLink(None, self.mav.srcSystem, self.mav.srcComponent)
        self.mav.robust_parsing = True
        if self.signing_key is not None:
            mavsign.enable(self.mav, self.signing_key)

    # the transport: subclasses
    def fileno(self) -> int:
        raise NotImplementedError

    def connected(self) -> bool:
        raise NotImplementedError

    def read(self) -> bytes:
        raise NotImplementedError

    def flush(self) -> None:
        raise NotImplementedError

    def close(self) -> None:
        raise NotImplementedError

    def has_room(self, droppable: bool = False) -> bool:
        """Connected, and for telemetry that may be dropped, the peer is keeping up (else it
        is dropped, as on a full UART)."""
        return self.connected() and not (droppable and len(self.out) > MAX_OUT_BUFFER)

    def send(self, msg: mavlink.MAVLink_message, droppable: bool = False) -> None:
        if self.has_room(droppable):
            self.send_bytes(msg.pack(self.mav))

    def send_bytes(self, data: bytes, droppable: bool = False) -> None:
        """Write a packed message (a forwarded one keeps its sender's ids and sequence)."""
        if not self.has_room(droppable):
            return
        self.out += data
        if len(self.out) > 4 * MAX_OUT_BUFFER:
            self.out.clear()

    def wants_write(self) -> bool:
        return bool(self.out) and self.connected()


class TcpServerLink(Link):
    """`tcp:HOST:PORT`: a listening socket serving one client at a time (the SITL convention)."""

    def __init__(self, host: str, port: int, sysid: int, compid: int) -> None:
        self.server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.server.bind((host, port))
        self.server.listen(1)
        self.server.setblocking(False)
        self.host, self.port = self.server.getsockname()[:2]
        super().__init__(f"tcp:{self.host}:{self.port}", sysid, compid)
        self.client: socket.socket | None = None

    def fileno(self) -> int:
        return self.client.fileno() if self.client else self.server.fileno()

    def connected(self) -> bool:
        return self.client is not None

    def read(self) -> bytes:
        if self.client is None:
            try:
                self.client, _ = self.server.accept()
            except OSError:
                return b""
            self.client.setblocking(False)
            self.client.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self.out.clear()
            self.new_parser()
            return b""
        try:
            data = self.client.recv(65536)
        except BlockingIOError:
            return b""
        except OSError:
            data = b""
        if not data:
            self._drop_client()
        return data

    def _drop_client(self) -> None:
        if self.client is not None:
            self.client.close()
        self.client = None
        self.out.clear()

    def flush(self) -> None:
        if self.client is None or not self.out:
            return
        try:
            sent = self.client.send(self.out)
        except BlockingIOError:
            return
        except OSError:
            self._drop_client()
            return
        del self.out[:sent]

    def close(self) -> None:
        self._drop_client()
        self.server.close()


class UdpLink(Link):
    """`udpin:HOST:PORT` waits for a peer and answers the last sender; `udp:`/`udpout:`
    sends to HOST:PORT from an ephemeral port (the SITL `--out` convention)."""

    def __init__(self, kind: str, host: str, port: int, sysid: int, compid: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        if kind == "udpin":
            self.sock.bind((host, port))
            self.peer: tuple[str, int] | None = None
            self.host, self.port = self.sock.getsockname()[:2]
        else:
            self.sock.bind(("0.0.0.0" if host not in ("127.0.0.1", "localhost") else host, 0))
            self.peer = (host, port)
            self.host, self.port = host, port
        super().__init__(f"{kind}:{self.host}:{self.port}", sysid, compid)
        self.kind = kind

    def fileno(self) -> int:
        return self.sock.fileno()

    def connected(self) -> bool:
        return self.peer is not None

    def read(self) -> bytes:
        chunks = []
        while True:
            try:
                data, addr = self.sock.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # ICMP port unreachable from a peer that went away
                break
            if self.kind == "udpin":
                self.peer = addr[:2]
            chunks.append(data)
        return b"".join(chunks)

    def flush(self) -> None:
        """Datagrams go out as they are sent: nothing is queued."""

    def send_bytes(self, data: bytes, droppable: bool = False) -> None:
        if self.peer is None:
            return
        try:
            self.sock.sendto(data, self.peer)
        except BlockingIOError:
            pass  # datagram dropped, as on a busy radio
        except OSError as exc:
            if exc.errno not in (errno.ECONNREFUSED, errno.EHOSTUNREACH):
                raise

    def close(self) -> None:
        self.sock.close()


def open_link(url: str, sysid: int = 1, compid: int = 1) -> Link:
    """Open `tcp:HOST:PORT`, `udpin:HOST:PORT`, `udp:HOST:PORT` or `udpout:HOST:PORT`."""
    try:
        kind, host, port_s = url.split(":")
        port = int(port_s)
    except ValueError:
        raise ValueError(
            f"bad link {url!r}: use tcp:HOST:PORT, udpin:HOST:PORT or udp:HOST:PORT"
        ) from None
    if not 0 <= port <= 65535:
        raise ValueError(f"bad port in {url!r}")
    if kind in ("tcp", "tcpin"):
        return TcpServerLink(host, port, sysid, compid)
    if kind in ("udpin", "udp", "udpout"):
        return UdpLink("udpin" if kind == "udpin" else "udp", host, port, sysid, compid)
    raise ValueError(f"bad link {url!r}: use tcp:, udpin: or udp:")


# --- the simulated vehicle ------------------------------------------------------------------
class SimAutopilot:
    """Boat + sensors + Rover's modes and MAVLink handling, on one simulated clock.

    Use in-process with `add_link()` and `run()` (or `step()`), or through `main()` (`usvd sim`).
    """

    def __init__(
        self,
        truth: OccupancyGrid,
        start_xy: tuple[float, float],
        heading: float,
        home: tuple[float, float],
        config: SimConfig | None = None,
        boat_params: BoatParams | None = None,
        env: Environment | None = None,
        log: Callable[[str], None] | None = None,
    ) -> None:
        self.config = cfg = config or SimConfig()
        self.params = dict(ROVER_PARAMS)
        self.params.update(cfg.params)
        self.frame = LocalFrame(*home)
        self.truth = truth
        if env is None:
            env = Environment.breezy(cfg.seed) if cfg.disturbances else Environment.calm()
        state = BoatState(x=start_xy[0], y=start_xy[1], heading=heading % (2 * math.pi))
        self.boat = Boat(boat_params or BoatParams(), env, truth, state)
        self.sensor = ObstacleSensor(
            truth, cfg.sensor_range_m, noise_sigma=cfg.sensor_noise_m, seed=cfg.seed + 7
        )
        self.gps = GpsModel(
            self.frame,
            seed=cfg.seed + 11,
            sigma_m=cfg.gps_sigma_m,
            bias_sigma_m=cfg.gps_bias_sigma_m,
            outages=cfg.gps_outages,
        )
        self.imu = ImuModel(seed=cfg.seed + 13)
        self.compass = HeadingModel(seed=cfg.seed + 17, sigma_rad=math.radians(1.0))
        self.log = log or (lambda text: print(text, file=sys.stderr, flush=True))
        self.links: list[Link] = []
        self.t = 0.0
        self.mode = INITIALISING
        self.armed = False
        self.gps_fix = None  # the receiver's latest fix (sim.sensors GpsFix)
        self._gps_fix_t = 0.0
        self._next_gps = 0.0
        self.ekf = SimEkf(cfg.ekf_s, seed=cfg.seed + 23)
        self.ekf_check = EkfCheck()
        self.home: tuple[float, float] | None = None  # ENU metres
        self.guidance = Guidance(self, heading)  # what the current mode does with the boat
        # outputs and payload
        self.throttle = 0.0
        self.steering = 0.0
        self.relays = Relays(self.params)  # RELAYn_FUNCTION say which exist
        self.servo_pwm: dict[int, int] = {cfg.pump_servo: 1100}
        self.pump_on = False
        # failsafe
        self.gcs_seen: float | None = None
        self._fs_bits = False
        self._fs_start = 0.0
        self.failsafe = False
        # battery (mAh used) and a few counters
        self.mah_used = 0.0
        self.current_a = 0.0
        self._next_prearm = 30.0
        self._last_text: list[str] = []  # recent STATUSTEXTs (in-process inspection)
        self._stop = threading.Event()
        self._unix0 = time.time()  # SYSTEM_TIME: the UNIX time of boot
        # the scanner on a serial port of its own; ArduPilot's routing forwards what it sends
        self.scanner = Scanner(
            self.sensor,
            self.sysid,
            self._unix0,
            stamp=cfg.scanner_stamp,
            rate_hz=cfg.scanner_rate_hz,
            clock_offset_s=cfg.scanner_clock_offset_s,
        )
        if cfg.signing_key is not None:  # a component on a signed network signs too
            mavsign.enable(self.scanner.mav, cfg.signing_key, link_id=1)
        self.router = Router(self.sysid, mavlink.MAV_COMP_ID_AUTOPILOT1)
        self.telemetry = Telemetry(self, cfg.seed + 19)  # what it says on its links
        self.commands = Commands(self)  # what it obeys

    @classmethod
    def from_world(
        cls, world, home: tuple[float, float], config: SimConfig | None = None, **kw
    ) -> SimAutopilot:
        """Place a `sim.world.World` with its chart datum at `home`; start at its start cell,
        heading for its goal."""
        sx, sy = world.truth.cell_to_xy(*world.start)
        gx, gy = world.truth.cell_to_xy(*world.goal)
        return cls(world.truth, (sx, sy), bearing(sx, sy, gx, gy), home, config, **kw)

    # --- links -----------------------------------------------------------------------------
    @property
    def sysid(self) -> int:
        return int(self.params["SYSID_THISMAV"])

    def add_link(self, url: str) -> Link:
        link = open_link(url, self.sysid, mavlink.MAV_COMP_ID_AUTOPILOT1)
        if self.config.signing_key is not None:
            link.signing_key = self.config.signing_key
            link.new_parser()
        for stream in streams.STREAMS:
            streams.set_stream_rate(link, stream, self.config.stream_rate_hz, self.t)
        link.intervals["HEARTBEAT"] = 1.0
        self.links.append(link)
        return link

    def _scanner_step(self) -> None:
        """The scanner's messages due now, routed as if they came in on its serial port."""
        s = self.boat.state
        port = self.scanner.port
        heard = self.router.heard_beyond(port)
        for msg in self.scanner.step(self.t, s.x, s.y, s.heading, heard):
            if self.router.check_and_forward(port, msg):
                self.commands.handle(port, msg)

    def close(self) -> None:
        for link in self.links:
            link.close()
        self.links.clear()

    def stop(self) -> None:
        self._stop.set()

    # --- the clock -------------------------------------------------------------------------
    def run(self, duration: float | None = None) -> None:
        """Step in (sped-up) real time, serving the links, until `stop()` or `duration` sim s."""
        speedup = self.config.speedup
        wall0, sim0 = time.monotonic(), self.t
        while not self._stop.is_set():
            if duration is not None and self.t - sim0 >= duration:
                break
            due = wall0 + (self.t - sim0) / speedup
            now = time.monotonic()
            if now - due > 0.5:  # overloaded: stretch simulated time rather than burst
                wall0 += now - due
                due = now
            self.poll(max(0.0, due - now))
            if time.monotonic() >= due:
                self.step()

    def poll(self, timeout: float) -> None:
        """Wait up to `timeout` wall seconds for link traffic; handle what arrives."""
        if not self.links:
            time.sleep(timeout)
            return
        writers = [lk for lk in self.links if lk.wants_write()]
        try:
            readable, writable, _ = select.select(self.links, writers, [], timeout)
        except InterruptedError:
            return
        for link in writable:
            link.flush()
        for link in readable:
            data = link.read()
            if not data:
                continue
            try:
                msgs = link.mav.parse_buffer(data) or []
            except mavlink.MAVError:
                msgs = []
            for msg in msgs:
                if self.router.check_and_forward(link, msg):
                    self.commands.handle(link, msg)
        for link in self.links:
            link.flush()

    def step(self) -> None:
        """One control + physics step of `dt` simulated seconds, then due telemetry."""
        dt = self.config.dt
        self.t += dt
        self._timeline()
        self._update_gps()
        self._update_ekf()
        self._failsafe_check()
        self.throttle, self.steering = self.guidance.update(dt)
        throttle, steering = (self.throttle, self.steering) if self.armed else (0.0, 0.0)
        hit = self.boat.step(dt, throttle, steering)
        if hit is not None:
            self.statustext(mavlink.MAV_SEVERITY_CRITICAL, f"SIM {hit.describe()}")
        self._update_battery(dt, throttle, steering)
        self._scanner_step()
        self.telemetry.send_due()

    # --- boot, GPS, EKF ----------------------------------------------------------------------
    def _timeline(self) -> None:
        cfg = self.config
        if self.mode == INITIALISING and self.t >= cfg.boot_s:
            self.mode = MANUAL
            self.statustext(mavlink.MAV_SEVERITY_INFO, "ArduRover V4.5.7 (usvd sim)")
            self.statustext(mavlink.MAV_SEVERITY_INFO, "Frame: BOAT")
        if not self.armed and self.t >= self._next_prearm:
            self._next_prearm = self.t + 30.0
            reason = self.arming_blocker()
            if reason:
                self.statustext(mavlink.MAV_SEVERITY_CRITICAL, f"PreArm: {reason}")

    def _update_gps(self) -> None:
        if self.t + 1e-9 < self._next_gps or self.t < self.config.gps_fix_s:
            return
        self._next_gps = self.t + 1.0 / self.gps.rate_hz
        s = self.boat.state
        ve, vn = self.boat.ground_velocity()
        had = self.gps_fix is not None and self.gps_fix.fix_type >= FIX_3D
        lock = bool(self.params["SIM_GPS1_ENABLE"])
        self.gps_fix = self.gps.measure(self.t, s.x, s.y, ve, vn, lock=lock)
        if self.gps_fix.fix_type >= FIX_3D:
            self._gps_fix_t = self.t  # AP_GPS keeps the last fix's time while there is none
        if had != (self.gps_fix.fix_type >= FIX_3D):
            self.log(f"[sim t={self.t:7.2f}] GPS receiver {'lost' if had else 'has'} its fix")

    def _update_ekf(self) -> None:
        """The EKF's GPS use and Rover's EKF failsafe (`sim.ekf`)."""
        fix_3d = self.gps_fix is not None and self.gps_fix.fix_type >= FIX_3D
        aligned = self.ekf.origin_set
        for text in self.ekf.update(self.t, self.config.dt, fix_3d, self._gps_xy()):
            self.statustext(mavlink.MAV_SEVERITY_INFO, text)
        if self.ekf.origin_set and not aligned:
            self.home = self.position()
            self.statustext(mavlink.MAV_SEVERITY_INFO, "Home set")
            for link in self.links:
                self.telemetry.send(link, "HOME_POSITION")
        if not self.ekf.origin_set:
            return
        change = self.ekf_check.update(self.t, self.armed, self.ekf.position_ok)
        if change == "failsafe":
            self.statustext(mavlink.MAV_SEVERITY_CRITICAL, "EKF variance")
            self.statustext(mavlink.MAV_SEVERITY_CRITICAL, "EKF failsafe!")
            if self.mode in POSITION_MODES and self.params["FS_EKF_ACTION"] == 1:
                self.set_mode(HOLD)
        elif change == "cleared":
            self.statustext(mavlink.MAV_SEVERITY_CRITICAL, "EKF failsafe cleared")

    @property
    def ekf_ready(self) -> bool:
        """The EKF has a horizontal position to navigate with."""
        return self.ekf.position_ok

    def _gps_xy(self) -> tuple[float, float]:
        """Where GPS puts the boat (ENU metres): the truth plus the receiver's slow bias."""
        s = self.boat.state
        return (s.x + float(self.gps.bias[0]), s.y + float(self.gps.bias[1]))

    def position(self) -> tuple[float, float]:
        """The EKF's position (ENU metres): GPS's, dead-reckoned or held without it."""
        return self.ekf.position(self._gps_xy())

    def arming_blocker(self) -> str | None:
        if self.mode == INITIALISING:
            return "System not initialised"
        if self.gps_fix is None or self.gps_fix.fix_type < FIX_3D:
            return "GPS 1: Bad fix"
        if not self.ekf_ready:
            return "AHRS: waiting for home"
        return None

    # --- modes ---------------------------------------------------------------------------------
    def set_mode(self, mode: int) -> bool:
        """Rover::set_mode: True when the vehicle is now in `mode` (STATUSTEXT says why not)."""
        if mode not in MODE_NAMES or mode == INITIALISING:
            self.statustext(mavlink.MAV_SEVERITY_WARNING, f"No such mode {mode}")
            return False
        if mode == self.mode:
            return True
        name = MODE_NAMES[mode]
        # Mode::enter(): modes needing a position are refused only when armed (disarmed,
        # the arming checks catch it)
        if self.armed and mode in POSITION_MODES and not self.ekf_ready:
            self.statustext(
                mavlink.MAV_SEVERITY_WARNING, f"Mode change to {name} failed: requires position"
            )
            return False
        if mode == AUTO:
            self.statustext(mavlink.MAV_SEVERITY_NOTICE, "No Mission. Can't set AUTO.")
            return False
        if mode == RTL and self.home is None:
            self.statustext(mavlink.MAV_SEVERITY_WARNING, "Mode change to RTL failed: no home")
            return False
        self.mode = mode
        self.guidance.enter(mode)
        return True

    # --- failsafe ------------------------------------------------------------------------------
    def _failsafe_check(self) -> None:
        """Rover::gcs_failsafe_check + failsafe_trigger (action: Hold)."""
        p = self.params
        if not p["FS_GCS_ENABLE"] or self.gcs_seen is None:
            on = False
        else:
            on = self.t - self.gcs_seen >= p["FS_GCS_TIMEOUT"]
        if on and not self._fs_bits:
            self._fs_start = self.t
        if self.failsafe and not on:
            self.statustext(mavlink.MAV_SEVERITY_INFO, "GCS Failsafe Cleared")
            self.failsafe = False
        self._fs_bits = on
        if (
            on
            and not self.failsafe
            and self.t - self._fs_start > p["FS_TIMEOUT"]
            and self.mode not in (RTL, HOLD)
        ):
            self.failsafe = True
            self.statustext(mavlink.MAV_SEVERITY_WARNING, "GCS Failsafe")
            self.set_mode(HOLD)

    # --- battery -------------------------------------------------------------------------------
    def _update_battery(self, dt: float, throttle: float, steering: float) -> None:
        effort = min(1.0, abs(throttle) + 0.5 * abs(steering))
        self.current_a = 0.8 + 30.0 * effort**1.5 + (2.0 if self.pump_on else 0.0)
        self.mah_used += self.current_a * dt / 3.6

    def battery_remaining(self) -> float:
        """State of charge, 0..1."""
        return max(0.0, 1.0 - self.mah_used / self.params["BATT_CAPACITY"])

    def battery_voltage(self) -> float:
        return 4 * (3.2 + 0.95 * self.battery_remaining()) - 0.01 * self.current_a

    # --- messages out --------------------------------------------------------------------------
    def statustext(self, severity: int, text: str) -> None:
        """Send a STATUSTEXT to every link (and keep it for in-process callers)."""
        self._last_text = (self._last_text + [text])[-50:]
        self.log(f"[sim t={self.t:7.2f}] {text}")
        for link in self.links:
            link.send(link.mav.statustext_encode(severity, text.encode()[:50]))

    @property
    def time_boot_ms(self) -> int:
        return int(self.t * 1000)


# --- command line (`usvd sim`) ---------------------------------------------------------------
def _pair(text: str) -> tuple[float, float]:
    try:
        a, b = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected two numbers A,B, got {text!r}") from None
    return a, b


def _outage(text: str) -> tuple[float, float]:
    """AT_S:DURATION_S -> (start, end) simulated seconds."""
    try:
        at, duration = (float(v) for v in text.split(":"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected AT_S:DURATION_S, got {text!r}") from None
    if not (math.isfinite(at) and math.isfinite(duration) and at >= 0 and duration > 0):
        raise argparse.ArgumentTypeError(f"need AT_S >= 0 and DURATION_S > 0, got {text!r}")
    return at, at + duration


def _param(text: str) -> tuple[str, float]:
    name, sep, value = text.partition("=")
    if not sep or name not in ROVER_PARAMS:
        known = ", ".join(ROVER_PARAMS)
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE with NAME one of {known}")
    try:
        return name, float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{name}: {value!r} is not a number") from None


def _relays(text: str) -> tuple[int, ...]:
    try:
        instances = tuple(int(v) for v in text.split(",") if v.strip())
        relay_params(instances)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected relay numbers like 0,2: {exc}") from None
    return instances


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="usvd sim",
        description="Simulated boat + ArduPilot Rover autopilot serving MAVLink 2.",
    )
    src = ap.add_mutually_exclusive_group()
    src.add_argument("--world", default="paper30", help="paper30, paper80 or lake:SIZE:SEED")
    src.add_argument("--truth", metavar="FILE", help="truth chart file (ASCII, .png, .npy, .map)")
    ap.add_argument("--resolution", type=float, default=1.0, help="cell size of --truth, m")
    ap.add_argument("--start", type=_pair, metavar="ROW,COL", help="start cell (with --truth)")
    ap.add_argument("--heading", type=float, help="initial heading, degrees from north")
    ap.add_argument(
        "--home", type=_pair, default=(47.0, 8.0), metavar="LAT,LON", help="chart datum"
    )
    ap.add_argument(
        "--listen", action="append", metavar="URL",
        help="tcp:HOST:PORT (port 0 = any free port), udpin:HOST:PORT or udp:HOST:PORT; "
        "repeat for more links (default tcp:127.0.0.1:5760)",
    )  # fmt: skip
    ap.add_argument("--speedup", type=float, default=1.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--gps-fix-after", type=float, default=10.0, metavar="S")
    ap.add_argument("--ekf-after", type=float, default=40.0, metavar="S")
    ap.add_argument(
        "--gps-outage", type=_outage, action="append", default=[], metavar="AT_S:DURATION_S",
        help="GPS receiver off from AT_S for DURATION_S simulated seconds (repeatable); "
        "as SIM_GPS1_ENABLE=0 on SITL, which --param / PARAM_SET also do",
    )  # fmt: skip
    ap.add_argument("--stream-rate", type=float, default=1.0, metavar="HZ")
    ap.add_argument("--calm", action="store_true", help="no current or wind")
    ap.add_argument("--sensor-range", type=float, default=30.0, metavar="M")
    ap.add_argument(
        "--scanner-stamp", choices=STAMPS, default="unix",
        help="the scanner component's OBSTACLE_DISTANCE.time_usec: UNIX-epoch (default, as "
        "companion lidar drivers do) or its time since boot",
    )  # fmt: skip
    ap.add_argument("--scanner-rate", type=float, default=10.0, metavar="HZ")
    ap.add_argument(
        "--scanner-clock-offset", type=float, default=0.0, metavar="S",
        help="the scanner computer's UNIX clock minus GPS time (unix stamps)",
    )  # fmt: skip
    ap.add_argument("--propulsion", choices=("differential", "rudder"), default="differential")
    ap.add_argument("--fs-gcs-enable", action="store_true", help="FS_GCS_ENABLE=1")
    ap.add_argument("--fs-gcs-sysid", type=int, metavar="ID", help="SYSID_MYGCS (default 255)")
    ap.add_argument(
        "--relays", type=_relays, default=(0,), metavar="N,N",
        help="relay instances that exist (RELAYn_FUNCTION=1; default 0, as Rover SITL; "
        "'' for none); DO_SET_RELAY for any other is FAILED",
    )  # fmt: skip
    ap.add_argument("--param", type=_param, action="append", default=[], metavar="NAME=VALUE")
    ap.add_argument("--duration", type=float, metavar="S", help="stop after S simulated seconds")
    ap.add_argument(
        "--signing-key-file", metavar="FILE",
        help="MAVLink 2 signing: sign what we send, drop and count unsigned/invalid frames",
    )  # fmt: skip
    return ap


def _start_cell(grid: OccupancyGrid) -> tuple[int, int]:
    """The free cell nearest the chart's centre."""
    free = np.argwhere(grid.cells == FREE)
    if free.size == 0:
        raise ValueError("the truth chart has no free cell to start in")
    centre = (np.array(grid.shape) - 1) / 2
    r, c = free[np.argmin(np.hypot(*(free - centre).T))]
    return int(r), int(c)


def make_sim(args: argparse.Namespace) -> SimAutopilot:
    """The simulator `usvd sim` ARGS describe; ValueError naming a flag that makes no sense."""
    for flag, value in (("--heading", args.heading), ("--duration", args.duration)):
        if value is not None and not math.isfinite(value):
            raise ValueError(f"{flag} must be a finite number, got {value}")
    if args.duration is not None and args.duration <= 0:
        raise ValueError(f"--duration must be positive, got {args.duration}")
    params = {**relay_params(args.relays), **dict(args.param)}
    if args.fs_gcs_enable:
        params["FS_GCS_ENABLE"] = 1
    if args.fs_gcs_sysid is not None:
        params["SYSID_MYGCS"] = args.fs_gcs_sysid
    config = SimConfig(
        speedup=args.speedup,
        seed=args.seed,
        gps_fix_s=args.gps_fix_after,
        ekf_s=args.ekf_after,
        gps_outages=tuple(args.gps_outage),
        stream_rate_hz=args.stream_rate,
        sensor_range_m=args.sensor_range,
        scanner_stamp=args.scanner_stamp,
        scanner_rate_hz=args.scanner_rate,
        scanner_clock_offset_s=args.scanner_clock_offset,
        disturbances=not args.calm,
        params=params,
        signing_key=mavsign.signing_key(args.signing_key_file) if args.signing_key_file else None,
    )
    boat = BoatParams(propulsion=args.propulsion)
    if args.truth:
        truth = load_grid(args.truth, resolution=args.resolution)
        cell = tuple(int(v) for v in args.start) if args.start else _start_cell(truth)
        if not (0 <= cell[0] < truth.shape[0] and 0 <= cell[1] < truth.shape[1]):
            raise ValueError(f"start cell {cell} is off the {truth.shape} chart")
        if truth.cells[cell] != FREE:
            raise ValueError(f"start cell {cell} is not free water")
        heading = math.radians(args.heading or 0.0)
        sim = SimAutopilot(truth, truth.cell_to_xy(*cell), heading, args.home, config, boat)
    else:
        from sim.world import get_world

        sim = SimAutopilot.from_world(get_world(args.world), args.home, config, boat_params=boat)
        if args.heading is not None:
            sim.boat.state.heading = math.radians(args.heading) % (2 * math.pi)
    return sim


def main(argv: list[str] | None = None) -> int:
    """`usvd sim`: serve the simulated boat until SIGINT / SIGTERM (or --duration)."""
    args = build_parser().parse_args(argv)
    try:
        sim = make_sim(args)
        for url in args.listen or ["tcp:127.0.0.1:5760"]:
            link = sim.add_link(url)
            verb = "listening on" if not link.url.startswith("udp:") else "sending to"
            print(f"{verb} {link.url}", flush=True)
    except (ValueError, OSError) as exc:
        print(f"usvd sim: {exc}", file=sys.stderr)
        return 2
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: sim.stop())
    try:
        sim.run(args.duration)
    finally:
        if sim.config.signing_key is not None:
            dropped = sum(lk.rejected + mavsign.rejected(lk.mav) for lk in sim.links)
            print(f"dropped {dropped} unsigned or badly signed MAVLink frames", flush=True)
        sim.close()
    return 0
