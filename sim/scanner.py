"""The forward scanner as a MAVLink component of its own, on a serial port of the autopilot.

ArduPilot does not stream OBSTACLE_DISTANCE: a lidar or depth-camera driver on the vehicle
sends it as a component of its own (here sysid 1, compid 158 MAV_COMP_ID_PERIPHERAL, HEARTBEAT
type ONBOARD_CONTROLLER, autopilot INVALID, 1 Hz), and the autopilot forwards it to its other
links (`sim.routing`). Such drivers stamp `time_usec` with their own clock: by default UNIX-epoch
microseconds (`stamp="unix"`, the companion's clock: the autopilot's GPS time plus
`clock_offset_s`, the companion clock's error - a computer with no network and no RTC battery
can be hours off), or the time since it started (`stamp="boot"`; it powers up with the
autopilot).

The scanner has its own MAVLink endpoint (its own sequence numbers). It listens to nothing:
what the autopilot forwards to its port is parsed and dropped, as a lidar driver does.
Time is the simulator's (sped up with it); a scan no link would receive is not ray-cast (the
simulator runs many times faster than real time, and a sweep costs about a millisecond).
"""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sim.obstacle_sensor import ObstacleSensor

STAMPS = ("unix", "boot")
COMPID = mavlink.MAV_COMP_ID_PERIPHERAL


class ScannerPort:
    """The scanner's end of its serial port: a routing channel that is always connected."""

    def __init__(self, scanner: Scanner) -> None:
        self.scanner = scanner

    def connected(self) -> bool:
        return True

    def send_bytes(self, data: bytes, droppable: bool = False) -> None:
        self.scanner.receive(data)


class Scanner:
    """Sends HEARTBEAT (1 Hz) and OBSTACLE_DISTANCE scans (`rate_hz`) from its own compid
    (settings checked by `sim.autopilot.config.SimConfig`)."""

    def __init__(
        self,
        sensor: ObstacleSensor,
        sysid: int,
        unix_at_boot: float,
        stamp: str = "unix",
        rate_hz: float = 10.0,
        clock_offset_s: float = 0.0,
        compid: int = COMPID,
    ) -> None:
        self.sensor, self.stamp, self.period = sensor, stamp, 1.0 / rate_hz
        self.unix_at_boot = unix_at_boot + clock_offset_s
        self.mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.mav.robust_parsing = True
        self.port = ScannerPort(self)
        self.received = 0
        self._next_scan = 0.0
        self._next_heartbeat = 0.0

    def time_usec(self, t: float) -> int:
        """Its stamp for simulated time `t` (seconds since the simulator started)."""
        return int(round(((self.unix_at_boot if self.stamp == "unix" else 0.0) + t) * 1e6))

    def step(self, t: float, x: float, y: float, heading: float, heard: bool = True) -> list:
        """The messages due at `t` with the boat at (x, y) ENU heading `heading` (compass, rad),
        packed (their bytes in `get_msgbuf()`), for the autopilot to route; no scan unless
        it is `heard`."""
        out = []
        if t + 1e-9 >= self._next_heartbeat:
            self._next_heartbeat = _next(self._next_heartbeat, 1.0, t)
            out.append(
                mavlink.MAVLink_heartbeat_message(
                    mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                    mavlink.MAV_AUTOPILOT_INVALID,
                    0,
                    0,
                    mavlink.MAV_STATE_ACTIVE,
                    3,
                )
            )
        if t + 1e-9 >= self._next_scan:
            self._next_scan = _next(self._next_scan, self.period, t)
            if heard:
                scan = self.sensor.scan(x, y, heading)
                fields = scan.mavlink_fields(self.time_usec(t))
                out.append(mavlink.MAVLink_obstacle_distance_message(**fields))
        for msg in out:
            msg.pack(self.mav)
        return out

    def receive(self, data: bytes) -> None:
        """Bytes the autopilot forwarded to the scanner's port: parsed, and left alone."""
        self.received += len(self.mav.parse_buffer(data) or [])


def _next(due: float, period: float, t: float) -> float:
    """The next time due after `due`, one period on (or from `t`, after a stall)."""
    return due + period if due + period > t else t + period
