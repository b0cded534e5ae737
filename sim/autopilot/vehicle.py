"""The simulated Rover itself: boat, sensors, boot / GPS / EKF timeline, mode switching, arming,
the GCS and EKF failsafes and battery, stepped on one simulated clock while it serves its links.

It owns the state; what it says is `telemetry`, what it obeys `commands`, how it drives in a
mode `guidance`; the links are `links` and the schedule `streams`.
"""

from __future__ import annotations

import math
import select
import sys
import threading
import time
from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sim.autopilot import streams
from sim.autopilot.angles import bearing
from sim.autopilot.battery import Battery, current_a
from sim.autopilot.commands import Commands
from sim.autopilot.config import SimConfig
from sim.autopilot.echosounder import Echosounder
from sim.autopilot.fence import SimFence
from sim.autopilot.guidance import Guidance
from sim.autopilot.links import Link, open_link
from sim.autopilot.modes import (
    AUTO,
    HOLD,
    INITIALISING,
    MANUAL,
    MODE_NAMES,
    POSITION_MODES,
    RTL,
)
from sim.autopilot.params import ROVER_PARAMS
from sim.autopilot.proximity import Proximity
from sim.autopilot.telemetry import Telemetry
from sim.boat import Boat, BoatParams, BoatState, Environment
from sim.ekf import EkfCheck, SimEkf
from sim.obstacle_sensor import ObstacleSensor
from sim.relays import Relays
from sim.routing import Router
from sim.scanner import Scanner
from sim.sensors import GpsModel, HeadingModel, ImuModel
from sim.sonde import Sonde
from sim.water import LakeFields
from usvd import mavsign
from usvd.estimation.inputs import FIX_3D
from usvd.geo import LocalFrame
from usvd.grid import OccupancyGrid

HOME_MINCHANGE_M = 0.5  # Rover's DISTANCE_HOME_MINCHANGE


class SimAutopilot:
    """Boat + sensors + Rover's modes and MAVLink handling, on one simulated clock.

    Use in-process with `add_link()` and `run()` (or `step()`), or through `usvd sim` (`cli`).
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
        self.home: tuple[float, float] | None = None  # ENU metres; follows the boat disarmed
        self.origin: tuple[float, float] | None = None  # the EKF origin, ENU metres
        self._next_home = 0.0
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
        self.battery = Battery(self.params["BATT_CAPACITY"])
        self.battery_failsafe = False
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
        self.fence = SimFence(self, cfg.fence)  # the geofence, its protocol and breach action
        self.proximity = Proximity(self)  # PRX1_TYPE 10 sectors, simple avoidance
        self.water = LakeFields(truth, cfg.seed)  # depth and water quality of the lake
        self.echosounder = Echosounder(self, self.water, cfg.seed + 29)  # WATER_DEPTH
        self.sonde: Sonde | None = None  # an NMEA sonde on the boat (`attach_sonde`)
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

    def attach_sonde(self, url: str) -> Sonde:
        """A sonde on the boat sending NMEA to `url` (`udp:HOST:PORT`, `sim.sonde`)."""
        self.sonde = Sonde(url, self.water, self.config.seed)
        return self.sonde

    def close(self) -> None:
        for link in self.links:
            link.close()
        self.links.clear()
        if self.sonde is not None:
            self.sonde.close()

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
        self.fence.check()
        self.fence.update_upload()
        self.throttle, self.steering = self.guidance.update(dt)
        powered = self.armed and not self.battery.empty  # an empty pack stops the motors
        throttle, steering = (self.throttle, self.steering) if powered else (0.0, 0.0)
        hit = self.boat.step(dt, throttle, steering)
        if hit is not None:
            self.statustext(mavlink.MAV_SEVERITY_CRITICAL, f"SIM {hit.describe()}")
        self._update_battery(dt, throttle, steering)
        self._scanner_step()
        if self.sonde is not None:
            self.sonde.step(self.t, self.boat.state.x, self.boat.state.y)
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
            self.origin = self.position()
            self._set_home(self.origin)
            self.statustext(mavlink.MAV_SEVERITY_INFO, "Home set")
        if not self.ekf.origin_set:
            return
        self._update_home()
        change = self.ekf_check.update(self.t, self.armed, self.ekf.position_ok)
        if change == "failsafe":
            self.statustext(mavlink.MAV_SEVERITY_CRITICAL, "EKF variance")
            self.statustext(mavlink.MAV_SEVERITY_CRITICAL, "EKF failsafe!")
            if self.mode in POSITION_MODES and self.params["FS_EKF_ACTION"] == 1:
                self.set_mode(HOLD)
        elif change == "cleared":
            self.statustext(mavlink.MAV_SEVERITY_CRITICAL, "EKF failsafe cleared")

    def _update_home(self) -> None:
        """Rover::update_home, once a second while disarmed: home follows the boat when it has
        moved DISTANCE_HOME_MINCHANGE (0.5 m), so it is where the boat armed; AP_AHRS sends
        the new HOME_POSITION."""
        if self.armed or self.t < self._next_home:
            return
        self._next_home = self.t + 1.0
        here = self.position()
        if self.home is None or math.dist(here, self.home) >= HOME_MINCHANGE_M:
            self._set_home(here)

    def _set_home(self, xy: tuple[float, float]) -> None:
        self.home = xy
        for link in self.links:
            self.telemetry.send(link, "HOME_POSITION")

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
        b = self.battery
        was_empty = b.empty
        b.capacity_mah = self.params["BATT_CAPACITY"]  # PARAM_SET may change it
        b.drain(dt, current_a(throttle, steering, self.pump_on))
        if b.empty and not was_empty:
            self.statustext(mavlink.MAV_SEVERITY_CRITICAL, "SIM battery empty: motors stopped")
        self._battery_failsafe_check()

    def _battery_failsafe_check(self) -> None:
        """AP_BattMonitor's low-capacity failsafe (BATT_LOW_MAH left; armed only), once, and
        Rover::handle_battery_failsafe's action (BATT_FS_LOW_ACT: 1 RTL, else Hold; 2 Hold)."""
        b, p = self.battery, self.params
        low = p["BATT_LOW_MAH"]
        if self.battery_failsafe or not self.armed or not low:
            return
        if b.consumed_mah < b.capacity_mah - low:
            return
        self.battery_failsafe = True
        self.statustext(
            mavlink.MAV_SEVERITY_CRITICAL,
            f"Battery 1 is low {b.voltage():.2f}V used {b.consumed_mah:.0f} mAh",
        )
        action = p["BATT_FS_LOW_ACT"]
        if action == 1 and self.set_mode(RTL):
            return
        if action in (1, 2):
            self.set_mode(HOLD)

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
