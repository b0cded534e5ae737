"""When each message goes out on a link: Rover's stream groups (SRx_* rates, REQUEST_DATA_STREAM)
and the per-message intervals of MAV_CMD_SET_MESSAGE_INTERVAL.

The schedule lives on each `Link` (`intervals`, `next_due`, `stream_rates`), as ArduPilot keeps
one per channel; this module is the arithmetic on it, apart from what the messages say
(`sim.autopilot.telemetry`). Times are simulated seconds.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sim.autopilot.links import Link

# MAV_DATA_STREAM -> messages of Rover's stream groups (GCS_MAVLink_Rover.cpp / GCS.h); the
# others (HOME_POSITION, SCALED_IMU, AUTOPILOT_VERSION, HEARTBEAT) are sent only when asked
# for (SET_MESSAGE_INTERVAL / REQUEST_MESSAGE), or on events
STREAMS: dict[int, tuple[str, ...]] = {
    mavlink.MAV_DATA_STREAM_RAW_SENSORS: ("RAW_IMU",),
    mavlink.MAV_DATA_STREAM_EXTENDED_STATUS: (
        "SYS_STATUS",
        "GPS_RAW_INT",
        "NAV_CONTROLLER_OUTPUT",
        "POSITION_TARGET_GLOBAL_INT",
        "RELAY_STATUS",
        "FENCE_STATUS",
    ),
    mavlink.MAV_DATA_STREAM_RC_CHANNELS: ("SERVO_OUTPUT_RAW",),
    mavlink.MAV_DATA_STREAM_RAW_CONTROLLER: (),
    mavlink.MAV_DATA_STREAM_POSITION: ("GLOBAL_POSITION_INT", "LOCAL_POSITION_NED"),
    mavlink.MAV_DATA_STREAM_EXTRA1: ("ATTITUDE", "SIMSTATE"),
    mavlink.MAV_DATA_STREAM_EXTRA2: ("VFR_HUD",),
    mavlink.MAV_DATA_STREAM_EXTRA3: (
        "SYSTEM_TIME",
        "BATTERY_STATUS",
        "EKF_STATUS_REPORT",
        "DISTANCE_SENSOR",
        "WATER_DEPTH",
    ),
}


def set_stream_rate(link: Link, stream: int, hz: float, now: float) -> None:
    """Set a group's rate and reset its messages' intervals (initialise_message_intervals)."""
    link.stream_rates[stream] = hz
    for name in STREAMS[stream]:
        link.intervals[name] = 1.0 / hz if hz > 0 else 0.0
        link.next_due[name] = now


def set_message_interval(link: Link, name: str, interval_us: int, now: float) -> None:
    """GCS_MAVLINK::set_message_interval for a message we send: microseconds, -1 off, 0 the
    default (its group's rate; HEARTBEAT 1 Hz), at most 1 kHz and at least once a minute."""
    if interval_us == 0:
        stream = next((s for s, names in STREAMS.items() if name in names), None)
        if name == "HEARTBEAT":
            interval = 1.0
        else:
            hz = link.stream_rates.get(stream, 0.0) if stream is not None else 0.0
            interval = 1.0 / hz if hz > 0 else 0.0
    elif interval_us == -1:
        interval = 0.0
    elif interval_us < 1000:
        interval = 0.001
    else:
        interval = min(interval_us, 60_000_000) / 1e6
    link.intervals[name] = interval
    link.next_due[name] = now


def due(link: Link, now: float) -> list[str]:
    """The messages due on `link` at `now`, each rescheduled one interval on (or from `now`
    when it fell behind)."""
    names = []
    for name, interval in link.intervals.items():
        if interval <= 0:
            continue
        when = link.next_due.get(name, now)
        if now + 1e-9 >= when:
            link.next_due[name] = when + interval if when + interval > now else (now + interval)
            names.append(name)
    return names
