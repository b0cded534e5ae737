"""What the simulated Rover obeys: its handlers of COMMAND_LONG / COMMAND_INT (with Rover's
COMMAND_ACK results), SET_MODE, REQUEST_DATA_STREAM, SET_POSITION_TARGET_GLOBAL_INT, the PARAM_*
protocol and the GCS heartbeat, as GCS_MAVLINK_Rover / GCS_Common handle them.

Apart from the vehicle so that each message's checks and answers read in one place; what the
accepted ones change is the vehicle's (modes, arming), its guidance's (targets) or its links'
(message intervals).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sim.autopilot import streams
from sim.autopilot.links import Link
from sim.autopilot.modes import AUTO, GUIDED, LOITER, RTL
from sim.autopilot.params import param_error

if TYPE_CHECKING:
    from sim.autopilot.vehicle import SimAutopilot

# SET_POSITION_TARGET type_mask bits, and the frames of a global position
POS_IGNORE, VEL_IGNORE, ACC_IGNORE = 0x007, 0x038, 0x1C0
YAW_IGNORE, YAW_RATE_IGNORE = 0x400, 0x800
GLOBAL_FRAMES = (0, 3, 5, 6, 10, 11)  # MAV_FRAME_GLOBAL*, *_RELATIVE_ALT*, *_TERRAIN_ALT*


class Commands:
    """The handlers of what `vehicle` receives on its links, by message type."""

    def __init__(self, vehicle: SimAutopilot) -> None:
        self.ap = vehicle
        self.handlers: dict[str, Callable[[Link, mavlink.MAVLink_message], None]] = {
            "HEARTBEAT": self._on_heartbeat,
            "COMMAND_LONG": self._on_command_long,
            "COMMAND_INT": self._on_command_int,
            "SET_MODE": self._on_set_mode,
            "REQUEST_DATA_STREAM": self._on_request_data_stream,
            "SET_POSITION_TARGET_GLOBAL_INT": self._on_position_target,
            "PARAM_REQUEST_LIST": self._on_param_request_list,
            "PARAM_REQUEST_READ": self._on_param_request_read,
            "PARAM_SET": self._on_param_set,
            **vehicle.fence.handlers,  # the mission protocol, mission_type FENCE
        }

    def handle(self, link: Link, msg: mavlink.MAVLink_message) -> None:
        """Handle one message received on `link` (types we do not handle are ignored)."""
        handler = self.handlers.get(msg.get_type())
        if handler is not None:
            handler(link, msg)

    def _for_us(self, msg) -> bool:
        ap = self.ap
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        return ts in (0, ap.sysid) and tc in (0, mavlink.MAV_COMP_ID_AUTOPILOT1)

    def _on_heartbeat(self, link: Link, msg) -> None:
        ap = self.ap
        if msg.get_srcSystem() == int(ap.params["SYSID_MYGCS"]):
            ap.gcs_seen = ap.t

    def _ack(self, link: Link, msg, command: int, result: int) -> None:
        link.send(
            link.mav.command_ack_encode(
                command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
            )
        )

    def _on_command_long(self, link: Link, msg) -> None:
        if not self._for_us(msg):
            return
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        if msg.command == mavlink.MAV_CMD_DO_REPOSITION:  # Rover handles it as COMMAND_INT only
            result = mavlink.MAV_RESULT_UNSUPPORTED
        else:
            result = self._command(link, msg.command, p, None, mavlink.MAV_FRAME_GLOBAL)
        self._ack(link, msg, msg.command, result)
        self._after_ack(link, msg.command, p)

    def _on_command_int(self, link: Link, msg) -> None:
        if not self._for_us(msg):
            return
        p = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z)
        result = self._command(link, msg.command, p, (msg.x, msg.y), msg.frame)
        self._ack(link, msg, msg.command, result)
        self._after_ack(link, msg.command, p)

    def _after_ack(self, link: Link, command: int, p) -> None:
        """Replies that follow the ACK (ArduPilot queues them; the ACK goes out first)."""
        ap = self.ap
        if command == mavlink.MAV_CMD_REQUEST_MESSAGE:
            name = ap.telemetry.message_name(p[0])
            if name:
                ap.telemetry.send(link, name)
        elif command == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES and p[0] == 1:
            ap.telemetry.send(link, "AUTOPILOT_VERSION")
        elif command == mavlink.MAV_CMD_GET_MESSAGE_INTERVAL:
            name = ap.telemetry.message_name(p[0])
            if name:
                interval = link.intervals.get(name, 0.0)
                us = int(interval * 1e6) if interval > 0 else -1
                link.send(link.mav.message_interval_encode(int(p[0]), us))

    def _command(self, link: Link, command: int, p, xy, frame: int) -> int:
        """handle_command_int_packet: the MAV_RESULT for one command (both message kinds)."""
        ap = self.ap
        c = mavlink
        if command == c.MAV_CMD_COMPONENT_ARM_DISARM:
            return self._arm_disarm(p[0], p[1])
        if command == c.MAV_CMD_DO_SET_MODE:
            return self._set_mode_common(p[0], p[1])
        if command == c.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return c.MAV_RESULT_ACCEPTED if ap.set_mode(RTL) else c.MAV_RESULT_FAILED
        if command == c.MAV_CMD_MISSION_START:
            if p[0] != 0 or p[1] != 0:
                return c.MAV_RESULT_DENIED
            return c.MAV_RESULT_ACCEPTED if ap.set_mode(AUTO) else c.MAV_RESULT_FAILED
        if command == c.MAV_CMD_SET_MESSAGE_INTERVAL:
            return self._set_message_interval(link, p[0], p[1])
        if command == c.MAV_CMD_GET_MESSAGE_INTERVAL:
            return c.MAV_RESULT_ACCEPTED if ap.telemetry.message_name(p[0]) else c.MAV_RESULT_FAILED
        if command == c.MAV_CMD_REQUEST_MESSAGE:
            return c.MAV_RESULT_ACCEPTED if ap.telemetry.message_name(p[0]) else c.MAV_RESULT_FAILED
        if command == c.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            return c.MAV_RESULT_ACCEPTED
        if command == c.MAV_CMD_DO_CHANGE_SPEED:
            return self._change_speed(p[0], p[1])
        if command == c.MAV_CMD_DO_REPOSITION:
            return self._reposition(p, xy, frame)
        if command == c.MAV_CMD_DO_SET_RELAY:
            return self._set_relay(p[0], p[1])
        if command == c.MAV_CMD_DO_SET_SERVO:
            return self._set_servo(p[0], p[1])
        return c.MAV_RESULT_UNSUPPORTED

    def _arm_disarm(self, p1: float, p2: float) -> int:
        """handle_command_component_arm_disarm: param2 2989 arms without the checks, as in
        ArduPilot (its forced disarm, 21196, is the same as a plain disarm here)."""
        ap = self.ap
        c = mavlink
        if p1 == 1.0:
            if ap.armed:
                return c.MAV_RESULT_ACCEPTED
            reason = ap.arming_blocker()
            if reason and p2 != 2989.0:  # the magic force-arm value
                ap.statustext(c.MAV_SEVERITY_CRITICAL, f"Arm: {reason}")
                return c.MAV_RESULT_FAILED
            ap.armed = True
            ap.guidance.pilot.reset()
            ap.statustext(c.MAV_SEVERITY_INFO, "Throttle armed")
            return c.MAV_RESULT_ACCEPTED
        if p1 == 0.0:
            if ap.armed:
                ap.armed = False
                ap.statustext(c.MAV_SEVERITY_INFO, "Throttle disarmed")
            return c.MAV_RESULT_ACCEPTED
        return c.MAV_RESULT_UNSUPPORTED

    def _set_mode_common(self, base_mode: float, custom_mode: float) -> int:
        """GCS_MAVLINK::_set_mode_common: only custom modes are accepted."""
        ap = self.ap
        c = mavlink
        if not math.isfinite(base_mode) or not math.isfinite(custom_mode):
            return c.MAV_RESULT_DENIED
        if int(base_mode) & c.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            ok = custom_mode == int(custom_mode) and ap.set_mode(int(custom_mode))
            return c.MAV_RESULT_ACCEPTED if ok else c.MAV_RESULT_FAILED
        return c.MAV_RESULT_DENIED

    def _set_message_interval(self, link: Link, msg_id: float, interval_us: float) -> int:
        """GCS_MAVLINK::set_message_interval (interval in microseconds; -1 off, 0 default)."""
        ap = self.ap
        name = ap.telemetry.message_name(msg_id)
        if name is None and msg_id in mavlink.mavlink_map:  # a message Rover does not send
            ap.statustext(mavlink.MAV_SEVERITY_INFO, f"No ap_message for mavlink id ({msg_id:g})")
            return mavlink.MAV_RESULT_DENIED
        if name is None or not math.isfinite(interval_us):
            return mavlink.MAV_RESULT_FAILED
        streams.set_message_interval(link, name, int(interval_us), ap.t)
        return mavlink.MAV_RESULT_ACCEPTED

    def _change_speed(self, speed_type: float, speed: float) -> int:
        ap = self.ap
        c = mavlink
        if speed_type not in (0, 1):  # climb / descent speeds (and unknown types) make no sense
            return c.MAV_RESULT_DENIED
        if not (math.isfinite(speed) and speed > 0):
            return c.MAV_RESULT_FAILED
        if ap.mode in (GUIDED, RTL) and ap.guidance.target is not None:
            ap.guidance.target.speed = speed
            return c.MAV_RESULT_ACCEPTED
        if ap.mode in (GUIDED, LOITER):
            ap.params["WP_SPEED"] = speed
            return c.MAV_RESULT_ACCEPTED
        return c.MAV_RESULT_FAILED

    def _reposition(self, p, xy, frame: int) -> int:
        """handle_command_int_do_reposition (Rover): GUIDED, or the change-mode flag."""
        ap = self.ap
        c = mavlink
        change_mode = (
            int(p[1]) & c.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE if math.isfinite(p[1]) else 0
        )
        if ap.mode != GUIDED and not change_mode:
            return c.MAV_RESULT_DENIED
        lat_e7, lon_e7 = xy
        if abs(lat_e7) > 90 * 10**7 or abs(lon_e7) > 180 * 10**7 or (lat_e7 == 0 and lon_e7 == 0):
            return c.MAV_RESULT_DENIED
        if frame not in GLOBAL_FRAMES:
            return c.MAV_RESULT_DENIED
        if ap.mode != GUIDED and not ap.set_mode(GUIDED):
            return c.MAV_RESULT_FAILED
        if not ap.ekf_ready:
            return c.MAV_RESULT_FAILED
        x, y = ap.frame.to_enu(lat_e7 / 1e7, lon_e7 / 1e7)
        speed = p[0] if math.isfinite(p[0]) and p[0] > 0 else None
        ap.guidance.set_destination(x, y, speed)
        return c.MAV_RESULT_ACCEPTED

    def _set_relay(self, instance: float, setting: float) -> int:
        """handle_command_do_set_relay: FAILED for a relay that is not configured (sim.relays)."""
        ap = self.ap
        if not ap.relays.set(instance, setting):
            return mavlink.MAV_RESULT_FAILED
        self._update_pump()
        return mavlink.MAV_RESULT_ACCEPTED

    def _set_servo(self, channel: float, pwm: float) -> int:
        """AP_ServoRelayEvents::do_set_servo: channels 1..16 not driving a motor."""
        ap = self.ap
        if not (math.isfinite(channel) and channel == int(channel) and math.isfinite(pwm)):
            return mavlink.MAV_RESULT_FAILED
        ch = int(channel)
        if not 1 <= ch <= 16 or not 0 <= pwm <= 65535:
            return mavlink.MAV_RESULT_FAILED
        if ch in (1, 3):
            ap.statustext(
                mavlink.MAV_SEVERITY_INFO, f"ServoRelayEvent: Channel {ch} is already in use"
            )
            return mavlink.MAV_RESULT_FAILED
        ap.servo_pwm[ch] = int(pwm)
        self._update_pump()
        return mavlink.MAV_RESULT_ACCEPTED

    def _update_pump(self) -> None:
        ap = self.ap
        cfg = ap.config
        on = ap.relays.is_on(cfg.pump_relay) or ap.servo_pwm.get(cfg.pump_servo, 0) >= 1500
        if on != ap.pump_on:
            ap.pump_on = on
            ap.statustext(mavlink.MAV_SEVERITY_INFO, f"SIM pump {'on' if on else 'off'}")
        for link in ap.links:
            ap.telemetry.send(link, "RELAY_STATUS")

    def _on_set_mode(self, link: Link, msg) -> None:
        ap = self.ap
        if msg.target_system not in (0, ap.sysid):
            return
        result = self._set_mode_common(msg.base_mode, msg.custom_mode)
        self._ack(link, msg, mavlink.MAV_CMD_DO_SET_MODE, result)

    def _on_request_data_stream(self, link: Link, msg) -> None:
        ap = self.ap
        if not self._for_us(msg) or msg.start_stop not in (0, 1):
            return
        hz = float(msg.req_message_rate) if msg.start_stop == 1 else 0.0
        if msg.req_stream_id == mavlink.MAV_DATA_STREAM_ALL:
            for stream in streams.STREAMS:
                streams.set_stream_rate(link, stream, hz, ap.t)
        elif msg.req_stream_id in streams.STREAMS:
            streams.set_stream_rate(link, msg.req_stream_id, hz, ap.t)

    def _on_position_target(self, link: Link, msg) -> None:
        """GCS_MAVLINK_Rover::handle_set_position_target_global_int."""
        ap = self.ap
        if not self._for_us(msg) or ap.mode != GUIDED:
            return  # silently ignored outside GUIDED
        if msg.coordinate_frame not in GLOBAL_FRAMES:
            return
        mask = msg.type_mask
        pos_ignore, vel_ignore = bool(mask & POS_IGNORE), bool(mask & VEL_IGNORE)
        yaw_ignore, rate_ignore = bool(mask & YAW_IGNORE), bool(mask & YAW_RATE_IGNORE)
        if not pos_ignore and (abs(msg.lat_int) > 90 * 10**7 or abs(msg.lon_int) > 180 * 10**7):
            return
        if not mask & ACC_IGNORE:
            ap.statustext(
                mavlink.MAV_SEVERITY_INFO,
                "Ignoring SET_POSITION_TARGET_GLOBAL_INT; set ACC_IGNORE in mask",
            )
            return
        used = ([] if vel_ignore else [msg.vx, msg.vy]) + ([] if yaw_ignore else [msg.yaw])
        if not all(map(math.isfinite, used + ([] if rate_ignore else [msg.yaw_rate]))):
            # not Rover (it would feed NaN to its controllers): refused, and said so
            ap.statustext(
                mavlink.MAV_SEVERITY_WARNING,
                "Ignoring SET_POSITION_TARGET_GLOBAL_INT; non-finite velocity or yaw",
            )
            return
        if not ap.ekf_ready:
            return  # no position estimate: the target cannot be used
        if not pos_ignore:
            ap.guidance.set_destination(*ap.frame.to_enu(msg.lat_int / 1e7, msg.lon_int / 1e7))
            return
        speed_max = ap.params["WP_SPEED"]
        speed = min(math.hypot(msg.vx, msg.vy), speed_max) if not vel_ignore else 0.0
        yaw = math.atan2(msg.vy, msg.vx) if not vel_ignore else ap.boat.state.heading
        if not yaw_ignore:
            yaw = msg.yaw
        if not vel_ignore and (not yaw_ignore or not rate_ignore) and msg.vx < 0:
            speed = -speed
        if not rate_ignore:
            ap.guidance.set_attitude_target("rate", msg.yaw_rate, speed)
        elif not vel_ignore or not yaw_ignore:
            ap.guidance.set_attitude_target("heading", yaw, speed)

    # --- parameters (PARAM_* protocol over the simulated parameter table) ---------------------
    def _param_value(self, link: Link, name: str) -> None:
        ap = self.ap
        names = list(ap.params)
        link.send(
            link.mav.param_value_encode(
                name.encode(), float(ap.params[name]), mavlink.MAV_PARAM_TYPE_REAL32,
                len(names), names.index(name),
            )
        )  # fmt: skip

    def _on_param_request_list(self, link: Link, msg) -> None:
        ap = self.ap
        if self._for_us(msg):
            for name in ap.params:
                self._param_value(link, name)

    def _on_param_request_read(self, link: Link, msg) -> None:
        ap = self.ap
        if not self._for_us(msg):
            return
        names = list(ap.params)
        name = msg.param_id if msg.param_index < 0 else None
        if msg.param_index >= 0 and msg.param_index < len(names):
            name = names[msg.param_index]
        if name in ap.params:
            self._param_value(link, name)

    def _on_param_set(self, link: Link, msg) -> None:
        ap = self.ap
        if not self._for_us(msg) or msg.param_id not in ap.params:
            return
        error = param_error(msg.param_id, msg.param_value)
        if error:  # refused: the sender sees why and gets the value that stays
            ap.statustext(mavlink.MAV_SEVERITY_WARNING, f"Param write denied ({error})")
        else:
            ap.params[msg.param_id] = float(msg.param_value)
        self._param_value(link, msg.param_id)
